//! The GRU cell's kernels: gates forward, backward, the bias rows.

use crate::fastmath::{sigmoid, tanh};
use crate::gemm::{gemm, View};
use mastavn_simd::simd_dispatch;

/// rows [b, w] ← rows + bias [w].
pub(crate) fn add_rows(m: &mut [f32], bias: &[f32]) {
    for row in m.chunks_exact_mut(bias.len()) {
        row.iter_mut().zip(bias).for_each(|(v, b)| *v += b);
    }
}

simd_dispatch! {
    /// The gate arithmetic of one GRU step, shared by the tape op and the inference path:
    /// from the pre-activations gx = x W_ih + b_ih and gh = h W_hh + b_hh ([b, 3·hd] each),
    /// the state h [b, hd] → h' into `out`; with `gates` ([b, 4·hd]) also keeps r, z, n and
    /// gh_n per row for backward. Runs an AVX2 build when the CPU has it (bit-identical,
    /// see [`mastavn_simd`]).
    pub(crate) fn gru_gates(
        hd: usize,
        gx: &[f32],
        gh: &[f32],
        h: &[f32],
        out: &mut [f32],
        gates: Option<&mut [f32]>,
    ) => gru_gates_body
}

#[inline(always)]
fn gru_gates_body(
    hd: usize,
    gx: &[f32],
    gh: &[f32],
    h: &[f32],
    out: &mut [f32],
    mut gates: Option<&mut [f32]>,
) {
    for row in 0..h.len() / hd {
        let (gxr, ghr) = (&gx[row * 3 * hd..][..3 * hd], &gh[row * 3 * hd..][..3 * hd]);
        let (xr, rest) = gxr.split_at(hd);
        let (xz, xn) = rest.split_at(hd);
        let (hr, rest) = ghr.split_at(hd);
        let (hz, hn) = rest.split_at(hd);
        let (hv, o) = (&h[row * hd..][..hd], &mut out[row * hd..][..hd]);
        let mut sv = gates.as_deref_mut().map(|g| &mut g[row * 4 * hd..][..4 * hd]);
        for j in 0..hd {
            let r = sigmoid(xr[j] + hr[j]);
            let z = sigmoid(xz[j] + hz[j]);
            let n = tanh(xn[j] + r * hn[j]);
            o[j] = (1.0 - z) * n + z * hv[j];
            if let Some(sv) = sv.as_deref_mut() {
                (sv[j], sv[hd + j], sv[2 * hd + j], sv[3 * hd + j]) = (r, z, n, hn[j]);
            }
        }
    }
}

/// Gradient buffers of the six GRU inputs, each optional.
pub(crate) struct GruGrads<'g> {
    pub x: Option<&'g mut [f32]>,
    pub h: Option<&'g mut [f32]>,
    pub w_ih: Option<&'g mut [f32]>,
    pub w_hh: Option<&'g mut [f32]>,
    pub b_ih: Option<&'g mut [f32]>,
    pub b_hh: Option<&'g mut [f32]>,
}

/// Backward of the GRU cell ([`crate::Tape::gru_cell`]); the rule is written out in `backprop`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn gru_backward(
    (b, i, hd): (usize, usize, usize),
    x: &[f32],
    h: &[f32],
    w_ih: &[f32],
    w_hh: &[f32],
    gates: &[f32],
    dy: &[f32],
    d: GruGrads<'_>,
) {
    let w3 = 3 * hd;
    let mut dgx = vec![0.0; b * w3];
    let mut dgh = vec![0.0; b * w3];
    let mut dh_direct = vec![0.0; b * hd];
    for row in 0..b {
        let sv = &gates[row * 4 * hd..][..4 * hd];
        for j in 0..hd {
            let (r, z, n, ghn) = (sv[j], sv[hd + j], sv[2 * hd + j], sv[3 * hd + j]);
            let g = dy[row * hd + j];
            let da_n = g * (1.0 - z) * (1.0 - n * n);
            let da_z = g * (h[row * hd + j] - n) * z * (1.0 - z);
            let da_r = da_n * ghn * r * (1.0 - r);
            (dgx[row * w3 + j], dgx[row * w3 + hd + j], dgx[row * w3 + 2 * hd + j]) = (da_r, da_z, da_n);
            (dgh[row * w3 + j], dgh[row * w3 + hd + j], dgh[row * w3 + 2 * hd + j]) = (da_r, da_z, da_n * r);
            dh_direct[row * hd + j] = g * z;
        }
    }
    let col_sums = |db: &mut [f32], m: &[f32]| {
        for row in m.chunks_exact(w3) {
            db.iter_mut().zip(row).for_each(|(d, v)| *d += v);
        }
    };
    if let Some(dx) = d.x {
        gemm(dx, i, true, View::new(&dgx, b, w3), View::new(w_ih, i, w3).t(), 1.0);
    }
    if let Some(dw) = d.w_ih {
        gemm(dw, w3, true, View::new(x, b, i).t(), View::new(&dgx, b, w3), 1.0);
    }
    if let Some(db) = d.b_ih {
        col_sums(db, &dgx);
    }
    if let Some(dh) = d.h {
        dh.iter_mut().zip(&dh_direct).for_each(|(d, v)| *d += v);
        gemm(dh, hd, true, View::new(&dgh, b, w3), View::new(w_hh, hd, w3).t(), 1.0);
    }
    if let Some(dw) = d.w_hh {
        gemm(dw, w3, true, View::new(h, b, hd).t(), View::new(&dgh, b, w3), 1.0);
    }
    if let Some(db) = d.b_hh {
        col_sums(db, &dgh);
    }
}
