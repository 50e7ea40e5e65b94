//! Softmax and log-softmax over the last dimension, max-shifted for stability. A row whose
//! entries are all −∞ (every key masked) gets softmax 0 everywhere rather than NaN.

use crate::op::Op;
use crate::tape::{Tape, Var};
use crate::tensor::Tensor;

/// e^x to about 2 ulp, branch-free so that row loops vectorise (libm's `expf` is a call per
/// element and dominated attention's time). e^x = 2ⁿ · e^r with n = round(x log₂e) and
/// r = x − n ln 2 (ln 2 split in two for exactness), |r| ≤ ln2/2, e^r by its degree-6
/// Taylor polynomial (truncation r⁷/7! < 1.2e-7 relative). Below −87.3 (where e^x is
/// subnormal) the result is 0, so −∞ (a masked score) gives exactly 0.
#[inline]
pub(crate) fn fast_exp(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    // 1.5·2²³: adding and subtracting it rounds to the nearest integer.
    const ROUND: f32 = 12_582_912.0;
    let xc = x.clamp(-87.3, 88.7);
    let shifted = xc * LOG2E + ROUND;
    let n = shifted - ROUND;
    let r = xc - n * LN2_HI - n * LN2_LO;
    let p = 1.0
        + r * (1.0 + r * (0.5 + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
    // 2ⁿ from the bits of `shifted` = 1.5·2²³ + n, whose low mantissa bits hold n in two's
    // complement: a bit cast and integer adds, which vectorise (`n as i32` is a saturating
    // conversion that compiles to scalar code per lane).
    let n_bits = shifted.to_bits().wrapping_sub(ROUND.to_bits());
    let scale = f32::from_bits(n_bits.wrapping_add(127) << 23);
    if x < -87.3 {
        0.0
    } else {
        p * scale
    }
}

/// Σ of a row with eight running partial sums: a single accumulator is a serial chain of
/// dependent adds, which also keeps the compiler from vectorising the loop.
#[inline]
pub(crate) fn sum8(row: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let chunks = row.chunks_exact(8);
    let tail: f32 = chunks.remainder().iter().sum();
    for c in chunks {
        for i in 0..8 {
            acc[i] += c[i];
        }
    }
    acc.iter().sum::<f32>() + tail
}

/// softmax of one row, in place. Separate passes (max, exp, sum, scale) so that each one
/// vectorises. Always inlined, so that callers compiled for wider vector units (see
/// `ops::attention`) get it at their width.
#[inline(always)]
pub(crate) fn softmax_in_place(row: &mut [f32]) {
    let m = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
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
    let m = x.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    if m == f32::NEG_INFINITY {
        out.fill(f32::NEG_INFINITY);
        return;
    }
    let ln_s = x.iter().map(|v| fast_exp(v - m)).sum::<f32>().ln();
    for (o, &v) in out.iter_mut().zip(x) {
        *o = (v - m) - ln_s;
    }
}

impl Tape<'_> {
    /// Softmax over the last dimension.
    pub fn softmax(&mut self, x: Var) -> Var {
        let s = self.shape(x);
        let d = s.last();
        let mut out = self.value(x).data().to_vec();
        for row in out.chunks_exact_mut(d) {
            softmax_in_place(row);
        }
        self.push(Tensor::from_parts(s, out), &[x], || Op::Softmax { x })
    }

    /// Log-softmax over the last dimension.
    pub fn log_softmax(&mut self, x: Var) -> Var {
        let s = self.shape(x);
        let d = s.last();
        let mut out = vec![0.0; s.numel()];
        for (xr, yr) in self.value(x).data().chunks_exact(d).zip(out.chunks_exact_mut(d)) {
            log_softmax_row(xr, yr);
        }
        self.push(Tensor::from_parts(s, out), &[x], || Op::LogSoftmax { x })
    }
}

#[cfg(test)]
mod tests {
    use crate::gradcheck::{assert_grads, randn};
    use crate::tape::Tape;
    use crate::tensor::Tensor;

    #[test]
    fn fast_exp_is_within_3_ulp_of_exp() {
        let mut worst = 0.0f64;
        for i in 0..=200_000 {
            let x = -87.0 + 175.0 * i as f32 / 200_000.0;
            let (got, want) = (super::fast_exp(x) as f64, (x as f64).exp());
            worst = worst.max((got - want).abs() / want);
        }
        assert!(worst < 3.0 * f32::EPSILON as f64, "worst relative error {worst:e}");
        assert_eq!(super::fast_exp(f32::NEG_INFINITY), 0.0);
        assert_eq!(super::fast_exp(0.0), 1.0);
    }

    #[test]
    fn fast_exp_matches_the_saturating_cast_formulation_bit_for_bit() {
        // The former 2ⁿ via `n as i32`, kept as the reference for the bit-cast version.
        fn reference(x: f32) -> f32 {
            let xc = x.clamp(-87.3, 88.7);
            let n = (xc * std::f32::consts::LOG2_E + 12_582_912.0) - 12_582_912.0;
            let r = xc - n * 0.693_145_75 - n * 1.428_606_8e-6;
            let p = 1.0
                + r * (1.0
                    + r * (0.5 + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
            let scale = f32::from_bits(((n as i32 + 127) as u32) << 23);
            if x < -87.3 {
                0.0
            } else {
                p * scale
            }
        }
        let edges = [f32::NEG_INFINITY, f32::INFINITY, -87.3, -87.29, 88.7, 88.69, -0.0, 1e-30];
        let sweep = (0..=400_000).map(|i| -100.0 + 200.0 * i as f32 / 400_000.0);
        for x in edges.into_iter().chain(sweep) {
            assert_eq!(super::fast_exp(x).to_bits(), reference(x).to_bits(), "x = {x}");
        }
        assert!(super::fast_exp(f32::NAN).is_nan());
    }

    #[test]
    fn softmax_and_log_softmax_gradcheck() {
        assert_grads(&[randn(&[3, 5], 1)], |t, v| Ok(t.softmax(v[0])));
        assert_grads(&[randn(&[2, 2, 4], 2)], |t, v| Ok(t.log_softmax(v[0])));
    }

    #[test]
    fn hand_derived_log_softmax_gradient() {
        // L = lsm(x)_0 for x = (0, 0): d/dx = onehot(0) − softmax(x) = (0.5, −0.5).
        let mut t = Tape::new();
        let x = t.leaf(Tensor::zeros(&[2]).unwrap());
        let y = t.log_softmax(x);
        let w = t.constant(Tensor::from_vec(&[2], vec![1.0, 0.0]).unwrap());
        let l = t.mul(y, w).unwrap();
        let l = t.sum(l);
        let g = t.backward(l).unwrap();
        assert_eq!(g.wrt(x).unwrap().data(), &[0.5, -0.5]);
    }

    #[test]
    fn softmax_is_stable_and_handles_fully_masked_rows() {
        let mut t = Tape::no_grad();
        let ninf = f32::NEG_INFINITY;
        let x = t.constant(Tensor::from_vec(&[3, 2], vec![1000.0, 1000.0, ninf, 0.0, ninf, ninf]).unwrap());
        let y = t.softmax(x);
        assert_eq!(t.value(y).data(), &[0.5, 0.5, 0.0, 1.0, 0.0, 0.0]);
        let ls = t.log_softmax(x);
        assert!((t.value(ls).data()[0] + std::f32::consts::LN_2).abs() < 1e-6);
    }
}
