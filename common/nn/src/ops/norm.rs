//! Layer normalisation over the last dimension: x̂ = (x − μ) / √(σ² + ε), y = γ ⊙ x̂ + β,
//! with μ, σ² the mean and (biased) variance of each row. Fused forward and backward; the
//! textbook version lives in the tests beside it.

use crate::error::{NnError, Result};
use crate::kernels::norm::*;
use crate::op::Op;
use crate::tape::{Tape, Var};
use crate::tensor::Tensor;

impl Tape<'_> {
    /// LayerNorm of x [.., d] with gain γ [d] and bias β [d].
    pub fn layer_norm(&mut self, x: Var, gain: Var, bias: Var, eps: f32) -> Result<Var> {
        let (sx, sg, sb) = (self.shape(x), self.shape(gain), self.shape(bias));
        let d = sx.last();
        for s in [sg, sb] {
            if s.dims() != [d] || sx.rank() == 0 {
                return Err(NnError::ShapeMismatch { op: "layer_norm", lhs: sx.to_vec(), rhs: s.to_vec() });
            }
        }
        let (xv, gv, bv) = (self.value(x).data(), self.value(gain).data(), self.value(bias).data());
        let mut out = Vec::with_capacity(xv.len());
        let mut stats = vec![0.0; 2 * sx.rows()];
        layer_norm_rows_into(xv, &mut out, gv, bv, eps, &mut stats);
        let y = Tensor::from_parts(sx, out);
        Ok(self.push(y, &[x, gain, bias], || Op::LayerNorm { x, gain, bias, stats }))
    }
}

#[cfg(test)]
mod tests {
    use crate::gradcheck::{assert_grads, randn};
    use crate::tape::Tape;
    use crate::tensor::Tensor;
    use proptest::prelude::*;

    /// Textbook LayerNorm in f64: the slow reference for the fused kernel.
    fn reference(x: &Tensor, g: &[f32], b: &[f32], eps: f64) -> Vec<f64> {
        let d = g.len();
        let mut out = Vec::new();
        for row in x.data().chunks(d) {
            let mean = row.iter().map(|&v| v as f64).sum::<f64>() / d as f64;
            let var = row.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / d as f64;
            for j in 0..d {
                out.push((row[j] as f64 - mean) / (var + eps).sqrt() * g[j] as f64 + b[j] as f64);
            }
        }
        out
    }

    #[test]
    fn layer_norm_gradcheck() {
        let inputs = [randn(&[2, 3, 5], 1), randn(&[5], 2), randn(&[5], 3)];
        assert_grads(&inputs, |t, v| t.layer_norm(v[0], v[1], v[2], 1e-5));
    }

    #[test]
    fn hand_derived_layer_norm_bias_and_gain_gradients() {
        // L = Σ LN(x): dL/dβ = number of rows, dL/dγ = Σ_rows x̂ (here ±1 for a two-wide row).
        let mut t = Tape::new();
        let x = t.constant(Tensor::from_vec(&[2, 2], vec![1., 3., 5., -5.]).unwrap());
        let g = t.leaf(Tensor::from_vec(&[2], vec![1., 1.]).unwrap());
        let b = t.leaf(Tensor::zeros(&[2]).unwrap());
        let y = t.layer_norm(x, g, b, 0.0).unwrap();
        let l = t.sum(y);
        let gr = t.backward(l).unwrap();
        assert_eq!(gr.wrt(b).unwrap().data(), &[2., 2.]);
        // x̂ rows: (−1, 1) and (1, −1)
        let dg = gr.wrt(g).unwrap().data();
        assert!(dg.iter().all(|v| v.abs() < 1e-6), "{dg:?}");
    }

    proptest! {
        #![proptest_config(crate::gradcheck::prop_config(24))]
        #[test]
        fn prop_fused_matches_textbook(rows in 1usize..5, d in 2usize..20, shift in -50.0f32..50.0, seed in 0u64..1000) {
            let mut x = randn(&[rows, d], seed);
            x.data_mut().iter_mut().for_each(|v| *v += shift);
            let (g, b) = (randn(&[d], seed + 1), randn(&[d], seed + 2));
            let mut t = Tape::no_grad();
            let (xv, gv, bv) = (t.constant(x.clone()), t.constant(g.clone()), t.constant(b.clone()));
            let y = t.layer_norm(xv, gv, bv, 1e-5).unwrap();
            let want = reference(&x, g.data(), b.data(), 1e-5);
            for (a, w) in t.value(y).data().iter().zip(&want) {
                prop_assert!((*a as f64 - w).abs() < 1e-3 * (1.0 + w.abs()), "{a} vs {w}");
            }
        }

        /// The tape's out-of-place rows and the inference path's in-place rows: the same bits
        /// and the same statistics.
        #[test]
        fn prop_out_of_place_rows_match_in_place_bit_for_bit(rows in 1usize..6, d in 1usize..40, seed in 0u64..1000) {
            let x = randn(&[rows, d], seed);
            let (g, b) = (randn(&[d], seed + 1), randn(&[d], seed + 2));
            let mut inplace = x.data().to_vec();
            let mut stats_in = vec![0.0; 2 * rows];
            super::layer_norm_rows(&mut inplace, g.data(), b.data(), 1e-5, &mut stats_in);
            let mut out = Vec::new();
            let mut stats_out = vec![0.0; 2 * rows];
            super::layer_norm_rows_into(x.data(), &mut out, g.data(), b.data(), 1e-5, &mut stats_out);
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            prop_assert_eq!(bits(&out), bits(&inplace));
            prop_assert_eq!(bits(&stats_out), bits(&stats_in));
        }

        #[test]
        fn prop_layer_norm_gradcheck(rows in 1usize..3, d in 2usize..7, seed in 0u64..1000) {
            // The curvature of LN scales as 1/σ of the row, so values are spread at least 0.4
            // apart (σ ≥ 0.2): a row of nearly equal values defeats the 1e-2 difference step,
            // which says nothing about the rule.
            let mut x = randn(&[rows, d], seed);
            x.data_mut().iter_mut().enumerate().for_each(|(i, v)| *v = (i % d) as f32 + 0.3 * v.clamp(-1.0, 1.0));
            let inputs = [x, randn(&[d], seed + 1), randn(&[d], seed + 2)];
            assert_grads(&inputs, |t, v| t.layer_norm(v[0], v[1], v[2], 1e-5));
        }
    }
}
