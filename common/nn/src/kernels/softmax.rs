//! Softmax and log-softmax of one row, max-shifted for stability (an all −∞ row gets
//! softmax 0, log-softmax −∞).

use crate::fastmath::{fast_exp, max8, sum8};

/// softmax of one row, in place. Separate passes (max, exp, sum, scale) so that each one
/// vectorises. Always inlined, so that callers compiled for wider vector units (see
/// `ops::attention`) get it at their width.
#[inline(always)]
pub(crate) fn softmax_in_place(row: &mut [f32]) {
    let m = max8(row);
    if m == f32::NEG_INFINITY {
        row.fill(0.0);
        return;
    }
    row.iter_mut().for_each(|v| *v = fast_exp(*v - m));
    let inv = 1.0 / sum8(row);
    row.iter_mut().for_each(|v| *v *= inv);
}

/// log-softmax of `x` into `out`: (x − max) − ln Σ e^(x − max), subtracting in that order
/// so that large logits lose no precision. An all −∞ row stays −∞.
pub(crate) fn log_softmax_row(x: &[f32], out: &mut [f32]) {
    let m = max8(x);
    if m == f32::NEG_INFINITY {
        out.fill(f32::NEG_INFINITY);
        return;
    }
    let ln_s = x.iter().map(|v| fast_exp(v - m)).sum::<f32>().ln();
    for (o, &v) in out.iter_mut().zip(x) {
        *o = (v - m) - ln_s;
    }
}
