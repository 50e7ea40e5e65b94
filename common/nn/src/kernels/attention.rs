//! Fused multi-head scaled dot-product attention: its checked dimensions, forward (the
//! probabilities kept or one scratch reused per head) and backward.

use crate::error::{NnError, Result};
use crate::fastmath::{fast_exp, max8, sum8};
use crate::gemm::{gemm, View};
use crate::kernels::softmax::softmax_in_place;
use crate::shape::Shape;
use crate::tensor::Tensor;
use mastavn_simd::simd_dispatch;

/// Which keys each query may see.
#[derive(Clone, Debug, PartialEq)]
pub enum Mask {
    /// Every query sees every key.
    None,
    /// Added to the scores: shape [tq, tk] (shared by the batch) or [b, tq, tk];
    /// 0 lets through, −∞ hides, finite values bias.
    Additive(Tensor),
}

impl Mask {
    /// From booleans (true = may attend) of shape [tq, tk] or [b, tq, tk].
    pub fn from_bool(allowed: &[bool], dims: &[usize]) -> Result<Mask> {
        let data = allowed.iter().map(|&a| if a { 0.0 } else { f32::NEG_INFINITY }).collect();
        Ok(Mask::Additive(Tensor::from_vec(dims, data)?))
    }

    /// Query i sees keys 0..=i (agent j attends to agents ≤ j).
    pub fn causal(t: usize) -> Mask {
        let allowed: Vec<bool> = (0..t * t).map(|i| i % t <= i / t).collect();
        Mask::from_bool(&allowed, &[t, t]).expect("t x t fits")
    }

    /// The additive rows for batch `b`, or `None`.
    fn rows(&self, b: usize, tq: usize, tk: usize) -> Option<&[f32]> {
        match self {
            Mask::None => None,
            Mask::Additive(t) if t.shape().rank() == 2 => Some(t.data()),
            Mask::Additive(t) => Some(&t.data()[b * tq * tk..(b + 1) * tq * tk]),
        }
    }
}

/// Checked dimensions of one attention call.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Dims {
    pub b: usize,
    pub tq: usize,
    pub tk: usize,
    pub d: usize,
    pub dv: usize,
    pub heads: usize,
}

impl Dims {
    /// Checks the shapes of q, k, v (and the mask's) and the head count.
    pub(crate) fn check(q: Shape, k: Shape, v: Shape, heads: usize, mask: &Mask) -> Result<Dims> {
        let mismatch = |lhs: Shape, rhs: Shape| NnError::ShapeMismatch {
            op: "attention",
            lhs: lhs.to_vec(),
            rhs: rhs.to_vec(),
        };
        for s in [q, k, v] {
            if s.rank() != 3 {
                return Err(NnError::Rank { op: "attention", expected: "rank 3 [b, t, d]", got: s.to_vec() });
            }
        }
        let (qd, kd, vd) = (q.dims(), k.dims(), v.dims());
        if qd[0] != kd[0] || qd[2] != kd[2] {
            return Err(mismatch(q, k));
        }
        if kd[0] != vd[0] || kd[1] != vd[1] {
            return Err(mismatch(k, v));
        }
        let dims = Dims { b: qd[0], tq: qd[1], tk: kd[1], d: qd[2], dv: vd[2], heads };
        if heads == 0 || dims.d / heads * heads != dims.d || dims.dv / heads * heads != dims.dv {
            let msg = format!("{heads} heads do not divide widths {} and {}", dims.d, dims.dv);
            return Err(NnError::Invalid { op: "attention", msg });
        }
        if let Mask::Additive(m) = mask {
            let ok = m.dims() == [dims.tq, dims.tk] || m.dims() == [dims.b, dims.tq, dims.tk];
            if !ok {
                return Err(NnError::ShapeMismatch {
                    op: "attention mask",
                    lhs: q.to_vec(),
                    rhs: m.dims().to_vec(),
                });
            }
        }
        Ok(dims)
    }

    /// Width of one head's queries and keys.
    pub(crate) fn dh(&self) -> usize {
        self.d / self.heads
    }

    /// Width of one head's values.
    pub(crate) fn dvh(&self) -> usize {
        self.dv / self.heads
    }

    pub fn scale(&self) -> f32 {
        1.0 / (self.dh() as f32).sqrt()
    }
}

/// Forward: fills `out` [b, tq, dv] and `probs`, which is either [b, heads, tq, tk] (kept
/// for backward or display) or a single [tq, tk] scratch reused by every head (inference).
pub(crate) fn forward(
    q: &[f32],
    k: &[f32],
    v: &[f32],
    mask: &Mask,
    n: Dims,
    probs: &mut [f32],
    out: &mut [f32],
) {
    let (dh, dvh, pp) = (n.dh(), n.dvh(), n.tq * n.tk);
    let keep = probs.len() > pp;
    for b in 0..n.b {
        let m = mask.rows(b, n.tq, n.tk);
        for h in 0..n.heads {
            let p = if keep { &mut probs[(b * n.heads + h) * pp..][..pp] } else { &mut probs[..pp] };
            let qh = View::strided(&q[b * n.tq * n.d + h * dh..], n.tq, dh, n.d);
            let kh = View::strided(&k[b * n.tk * n.d + h * dh..], n.tk, dh, n.d);
            gemm(p, n.tk, false, qh, kh.t(), n.scale());
            masked_softmax_rows(p, n.tk, m);
            let vh = View::strided(&v[b * n.tk * n.dv + h * dvh..], n.tk, dvh, n.dv);
            gemm(&mut out[b * n.tq * n.dv + h * dvh..], n.dv, false, View::new(p, n.tq, n.tk), vh, 1.0);
        }
    }
}

/// Backward: accumulates dQ, dK, dV (each optional) from the output gradient `g`.
/// dV_h = Pᵀ dO_h; dP = dO_h V_hᵀ; dS = P ⊙ (dP − rowsum(dP ⊙ P)); dQ_h = s dS K_h;
/// dK_h = s dSᵀ Q_h (s the 1/√dh scale).
#[allow(clippy::too_many_arguments)]
pub(crate) fn backward(
    q: &[f32],
    k: &[f32],
    v: &[f32],
    probs: &[f32],
    g: &[f32],
    n: Dims,
    mut dq: Option<&mut [f32]>,
    mut dk: Option<&mut [f32]>,
    mut dv: Option<&mut [f32]>,
) {
    let (dh, dvh, pp) = (n.dh(), n.dvh(), n.tq * n.tk);
    let mut ds = vec![0.0f32; pp];
    for b in 0..n.b {
        for h in 0..n.heads {
            let p = &probs[(b * n.heads + h) * pp..][..pp];
            let go = View::strided(&g[b * n.tq * n.dv + h * dvh..], n.tq, dvh, n.dv);
            if let Some(dv) = dv.as_deref_mut() {
                gemm(&mut dv[b * n.tk * n.dv + h * dvh..], n.dv, true, View::new(p, n.tq, n.tk).t(), go, 1.0);
            }
            if dq.is_none() && dk.is_none() {
                continue;
            }
            let vh = View::strided(&v[b * n.tk * n.dv + h * dvh..], n.tk, dvh, n.dv);
            gemm(&mut ds, n.tk, false, go, vh.t(), 1.0);
            softmax_backward_rows(&mut ds, p, n.tk);
            let dsv = View::new(&ds, n.tq, n.tk);
            if let Some(dq) = dq.as_deref_mut() {
                let kh = View::strided(&k[b * n.tk * n.d + h * dh..], n.tk, dh, n.d);
                gemm(&mut dq[b * n.tq * n.d + h * dh..], n.d, true, dsv, kh, n.scale());
            }
            if let Some(dk) = dk.as_deref_mut() {
                let qh = View::strided(&q[b * n.tq * n.d + h * dh..], n.tq, dh, n.d);
                gemm(&mut dk[b * n.tk * n.d + h * dh..], n.d, true, dsv.t(), qh, n.scale());
            }
        }
    }
}

simd_dispatch! {
    /// Scores to weights, in place: adds the additive `mask` rows (if any) to the [tq, tk]
    /// block `p`, then softmax per row of width `tk`. In an AVX2 build when the CPU has it
    /// (bit-identical, see [`mastavn_simd`]).
    fn masked_softmax_rows(p: &mut [f32], tk: usize, mask: Option<&[f32]>) => masked_softmax_rows_body
}

/// Blocks of at most this many scores run each stage of the row loops as one pass over the
/// whole block, the per-row maxima, sums or dot products spread over their rows in a
/// scratch block: rows as short as MAST's (16 visual or 15 to 30 audio tokens per head,
/// 62 or 92 keys) otherwise spend most of their time in the scalar tails past the last full
/// vector. 1024 takes the replica preset's 30 × 30 audio blocks, which row by row run the
/// op's forward and backward 1.07–1.21× slower (BENCHMARKS.md, Model, "Measurements behind
/// the design"). Larger blocks go row by row. Either way every element gets the same
/// operations, so the results are the same bit for bit.
const FLAT: usize = 1024;

/// [`masked_softmax_rows`] row by row (blocks over [`FLAT`]; the reference for the flat
/// passes in tests).
#[inline(always)]
fn softmax_rows_one_by_one(p: &mut [f32], tk: usize) {
    for row in p.chunks_exact_mut(tk) {
        softmax_in_place(row);
    }
}

#[inline(always)]
fn masked_softmax_rows_body(p: &mut [f32], tk: usize, mask: Option<&[f32]>) {
    if let Some(m) = mask {
        p.iter_mut().zip(m).for_each(|(s, a)| *s += a);
    }
    if p.is_empty() {
        return;
    }
    if p.len() > FLAT {
        return softmax_rows_one_by_one(p, tk);
    }
    // softmax_in_place's steps, each over the whole block: x − max, e^·, × 1/Σ.
    let mut spread = [0.0f32; FLAT];
    let spread = &mut spread[..p.len()];
    for (row, r) in p.chunks_exact(tk).zip(spread.chunks_exact_mut(tk)) {
        r.fill(max8(row));
    }
    p.iter_mut().zip(spread.iter()).for_each(|(v, &m)| *v = fast_exp(*v - m));
    for (row, r) in p.chunks_exact_mut(tk).zip(spread.chunks_exact_mut(tk)) {
        if r[0] == f32::NEG_INFINITY {
            // Every key hidden: the row outputs 0 (its e^· above was of NaN).
            row.fill(0.0);
            r.fill(0.0);
        } else {
            r.fill(1.0 / sum8(row));
        }
    }
    p.iter_mut().zip(spread.iter()).for_each(|(v, &inv)| *v *= inv);
}

simd_dispatch! {
    /// The softmax backward per row of width `tk`, in place on `ds` (holding dP on entry):
    /// dS = P ⊙ (dP − rowsum(dP ⊙ P)). AVX2 build when available, as
    /// [`masked_softmax_rows`].
    fn softmax_backward_rows(ds: &mut [f32], p: &[f32], tk: usize) => softmax_backward_rows_body
}

#[inline(always)]
fn softmax_backward_rows_body(ds: &mut [f32], p: &[f32], tk: usize) {
    if ds.is_empty() {
        return;
    }
    if ds.len() > FLAT {
        return softmax_backward_one_by_one(ds, p, tk);
    }
    // The row dot products spread over their rows, then one pass over the block (see FLAT).
    let mut spread = [0.0f32; FLAT];
    let spread = &mut spread[..ds.len()];
    for ((dsr, pr), r) in ds.chunks_exact(tk).zip(p.chunks_exact(tk)).zip(spread.chunks_exact_mut(tk)) {
        r.fill(dot8(dsr, pr));
    }
    ds.iter_mut().zip(p).zip(spread.iter()).for_each(|((d, &pv), &dot)| *d = pv * (*d - dot));
}

/// [`softmax_backward_rows`] row by row (blocks over [`FLAT`]; the reference in tests).
#[inline(always)]
fn softmax_backward_one_by_one(ds: &mut [f32], p: &[f32], tk: usize) {
    for (dsr, pr) in ds.chunks_exact_mut(tk).zip(p.chunks_exact(tk)) {
        let dot = dot8(dsr, pr);
        dsr.iter_mut().zip(pr).for_each(|(d, &pv)| *d = pv * (*d - dot));
    }
}

/// Σ aᵢbᵢ with eight running partial sums (a single accumulator is a serial chain that
/// does not vectorise).
#[inline(always)]
fn dot8(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: f32 = ca.remainder().iter().zip(cb.remainder()).map(|(x, y)| x * y).sum();
    for (x, y) in ca.zip(cb) {
        for i in 0..8 {
            acc[i] += x[i] * y[i];
        }
    }
    acc.iter().sum::<f32>() + tail
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gradcheck::randn;

    #[test]
    fn vector_builds_of_the_row_loops_are_bit_identical_to_the_baseline_build() {
        // Rows of width 13 (a vector tail), with a row fully masked and finite biases.
        let (tq, tk) = (5, 13);
        let scores = randn(&[tq, tk], 1).into_vec().iter().map(|x| 4.0 * x).collect::<Vec<_>>();
        let mut mask = randn(&[tq, tk], 2).into_vec();
        mask[2 * tk..3 * tk].fill(f32::NEG_INFINITY);
        mask[7] = f32::NEG_INFINITY;
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for m in [None, Some(&mask[..])] {
            let (mut fast, mut base) = (scores.clone(), scores.clone());
            masked_softmax_rows(&mut fast, tk, m);
            masked_softmax_rows_body(&mut base, tk, m);
            assert_eq!(bits(&fast), bits(&base));
            let dp = randn(&[tq, tk], 3).into_vec();
            let (mut fast_ds, mut base_ds) = (dp.clone(), dp);
            softmax_backward_rows(&mut fast_ds, &fast, tk);
            softmax_backward_rows_body(&mut base_ds, &base, tk);
            assert_eq!(bits(&fast_ds), bits(&base_ds));
        }
    }

    #[test]
    fn flat_block_passes_are_bit_identical_to_row_by_row() {
        // Widths with and without vector tails, blocks from one row to past FLAT (which
        // take the row-by-row path themselves), hidden rows and keys, and finite biases.
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for (tq, tk) in [
            (1, 1),
            (2, 2),
            (1, 62),
            (2, 62),
            (2, 92),
            (15, 15),
            (16, 16),
            (3, 8),
            (7, 9),
            (30, 30),
            (32, 32),
            (33, 31),
            (33, 32),
        ] {
            let scores: Vec<f32> = randn(&[tq, tk], tk as u64).into_vec().iter().map(|x| 6.0 * x).collect();
            let mut mask = randn(&[tq, tk], 2).into_vec();
            mask[(tq / 2) * tk..(tq / 2 + 1) * tk].fill(f32::NEG_INFINITY);
            mask[tk - 1] = f32::NEG_INFINITY;
            for m in [None, Some(&mask[..])] {
                let mut flat = scores.clone();
                masked_softmax_rows_body(&mut flat, tk, m);
                let mut rows = scores.clone();
                if let Some(m) = m {
                    rows.iter_mut().zip(m).for_each(|(s, a)| *s += a);
                }
                softmax_rows_one_by_one(&mut rows, tk);
                assert_eq!(bits(&flat), bits(&rows), "softmax {tq}x{tk}, mask {}", m.is_some());
                assert!(flat.iter().all(|v| v.is_finite()));
                let dp: Vec<f32> = randn(&[tq, tk], 3).into_vec();
                let (mut flat_ds, mut rows_ds) = (dp.clone(), dp);
                softmax_backward_rows_body(&mut flat_ds, &flat, tk);
                softmax_backward_one_by_one(&mut rows_ds, &rows, tk);
                assert_eq!(bits(&flat_ds), bits(&rows_ds), "backward {tq}x{tk}, mask {}", m.is_some());
            }
        }
    }
}
