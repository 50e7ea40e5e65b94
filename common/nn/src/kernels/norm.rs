//! Layer normalisation over rows: forward (saving or not saving the row statistics) and
//! backward.

use crate::fastmath::sum8;
use mastavn_simd::simd_dispatch;

simd_dispatch! {
    /// LayerNorm of every row (of width `gain.len()`) of `x`, in place: the kernel of the
    /// tape op and of the inference path. With a non-empty `stats` (2 per row) it keeps
    /// (μ, 1/σ) per row for backward. Sums run over eight partial accumulators, in an AVX2
    /// build when the CPU has it (bit-identical, see [`mastavn_simd`]).
    pub(crate) fn layer_norm_rows(
        x: &mut [f32],
        gain: &[f32],
        bias: &[f32],
        eps: f32,
        stats: &mut [f32],
    ) => layer_norm_rows_body
}

#[inline(always)]
fn layer_norm_rows_body(x: &mut [f32], gain: &[f32], bias: &[f32], eps: f32, stats: &mut [f32]) {
    let d = gain.len();
    for (r, row) in x.chunks_exact_mut(d).enumerate() {
        let (mean, rstd) = row_stats(row, eps);
        for ((v, g), b) in row.iter_mut().zip(gain).zip(bias) {
            *v = (*v - mean) * rstd * g + b;
        }
        if !stats.is_empty() {
            (stats[2 * r], stats[2 * r + 1]) = (mean, rstd);
        }
    }
}

simd_dispatch! {
    /// [`layer_norm_rows`] from `x` onto the end of `out` (the tape op's output, written
    /// once instead of copied and then normalised in place), keeping (μ, 1/σ) per row in
    /// `stats`. The same operations per element, so the same bits.
    pub(crate) fn layer_norm_rows_into(
        x: &[f32],
        out: &mut Vec<f32>,
        gain: &[f32],
        bias: &[f32],
        eps: f32,
        stats: &mut [f32],
    ) => layer_norm_rows_into_body
}

#[inline(always)]
fn layer_norm_rows_into_body(
    x: &[f32],
    out: &mut Vec<f32>,
    gain: &[f32],
    bias: &[f32],
    eps: f32,
    stats: &mut [f32],
) {
    let d = gain.len();
    for (row, st) in x.chunks_exact(d).zip(stats.chunks_exact_mut(2)) {
        let (mean, rstd) = row_stats(row, eps);
        out.extend(row.iter().zip(gain).zip(bias).map(|((v, g), b)| (v - mean) * rstd * g + b));
        (st[0], st[1]) = (mean, rstd);
    }
}

/// (μ, 1/√(σ² + ε)) of one row; the sums run over eight partial accumulators.
#[inline(always)]
fn row_stats(row: &[f32], eps: f32) -> (f32, f32) {
    let d = row.len();
    let mean = sum8(row) / d as f32;
    let mut acc = [0.0f32; 8];
    let chunks = row.chunks_exact(8);
    let tail: f32 = chunks.remainder().iter().map(|v| (v - mean) * (v - mean)).sum();
    for c in chunks {
        for i in 0..8 {
            acc[i] += (c[i] - mean) * (c[i] - mean);
        }
    }
    let var = (acc.iter().sum::<f32>() + tail) / d as f32;
    (mean, 1.0 / (var + eps).sqrt())
}

simd_dispatch! {
    /// Backward of [`Tape::layer_norm`], accumulating into whichever gradients are wanted:
    /// dβ = Σ_rows g, dγ = Σ_rows g ⊙ x̂, dx = rstd · (ĝ − mean(ĝ) − x̂ · mean(ĝ ⊙ x̂)),
    /// ĝ = g ⊙ γ. AVX2 build when available, as [`layer_norm_rows`].
    pub(crate) fn layer_norm_backward(
        x: &[f32],
        gain: &[f32],
        stats: &[f32],
        g: &[f32],
        dx: Option<&mut [f32]>,
        dgain: Option<&mut [f32]>,
        dbias: Option<&mut [f32]>,
    ) => layer_norm_backward_body
}

/// One loop per output, so that each vectorises; the two row means run over eight partial
/// sums (see [`sum8`]).
#[inline(always)]
fn layer_norm_backward_body(
    x: &[f32],
    gain: &[f32],
    stats: &[f32],
    g: &[f32],
    mut dx: Option<&mut [f32]>,
    mut dgain: Option<&mut [f32]>,
    mut dbias: Option<&mut [f32]>,
) {
    let d = gain.len();
    for (r, (xr, gr)) in x.chunks_exact(d).zip(g.chunks_exact(d)).enumerate() {
        let (mean, rstd) = (stats[2 * r], stats[2 * r + 1]);
        let (mut mg, mut mgx) = ([0.0f32; 8], [0.0f32; 8]);
        let (xc, gc, wc) = (xr.chunks_exact(8), gr.chunks_exact(8), gain.chunks_exact(8));
        let (mut tg, mut tgx) = (0.0f32, 0.0f32);
        for ((&xv, &gv), &wv) in xc.remainder().iter().zip(gc.remainder()).zip(wc.remainder()) {
            tg += gv * wv;
            tgx += gv * wv * ((xv - mean) * rstd);
        }
        for ((xv, gv), wv) in xc.zip(gc).zip(wc) {
            for i in 0..8 {
                let gh = gv[i] * wv[i];
                mg[i] += gh;
                mgx[i] += gh * ((xv[i] - mean) * rstd);
            }
        }
        let mg = (mg.iter().sum::<f32>() + tg) / d as f32;
        let mgx = (mgx.iter().sum::<f32>() + tgx) / d as f32;
        // Zipped slices, not indices: with no bounds checks left in them the loops vectorise.
        if let Some(dg) = dgain.as_deref_mut() {
            for ((dgv, &gv), &xv) in dg[..d].iter_mut().zip(gr).zip(xr) {
                *dgv += gv * ((xv - mean) * rstd);
            }
        }
        if let Some(db) = dbias.as_deref_mut() {
            db.iter_mut().zip(gr).for_each(|(b, g)| *b += g);
        }
        if let Some(dx) = dx.as_deref_mut() {
            let dxr = &mut dx[r * d..(r + 1) * d];
            for (((v, &gv), &xv), &wv) in dxr.iter_mut().zip(gr).zip(xr).zip(gain) {
                let xh = (xv - mean) * rstd;
                *v += rstd * (gv * wv - mg - xh * mgx);
            }
        }
    }
}
