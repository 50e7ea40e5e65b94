//! Masked multi-head scaled dot-product attention, fused: for queries Q [b, tq, d], keys
//! K [b, tk, d] and values V [b, tk, dv], head h uses the column block h of width d/heads
//! (dv/heads for V); scores S = Q_h K_hᵀ / √(d/heads) + mask, weights P = softmax(S) per
//! query row, output O_h = P V_h, heads concatenated back to [b, tq, dv]. A *mask* entry of
//! −∞ hides a key from a query; a query row with every key hidden outputs 0.
//!
//! The fused op keeps only P ([b, heads, tq, tk]) for backward and does every product
//! with faer on strided views, with no per-head copies. [`attention_naive`] builds the same
//! function from primitive ops; tests hold the two to agree, values and gradients.

use crate::error::Result;
use crate::kernels::attention::*;
use crate::op::Op;
use crate::shape::Shape;
use crate::tape::{Tape, Var};
use crate::tensor::Tensor;

impl Tape<'_> {
    /// Fused masked multi-head attention → [b, tq, dv].
    pub fn attention(&mut self, q: Var, k: Var, v: Var, heads: usize, mask: &Mask) -> Result<Var> {
        Ok(self.attention_impl(q, k, v, heads, mask, false)?.0)
    }

    /// [`Tape::attention`] that also returns the weights P [b, heads, tq, tk], for
    /// visualisation (not differentiable).
    pub fn attention_with_weights(
        &mut self,
        q: Var,
        k: Var,
        v: Var,
        heads: usize,
        mask: &Mask,
    ) -> Result<(Var, Tensor)> {
        let (out, w) = self.attention_impl(q, k, v, heads, mask, true)?;
        Ok((out, w.expect("weights requested")))
    }

    fn attention_impl(
        &mut self,
        q: Var,
        k: Var,
        v: Var,
        heads: usize,
        mask: &Mask,
        want_weights: bool,
    ) -> Result<(Var, Option<Tensor>)> {
        let n = Dims::check(self.shape(q), self.shape(k), self.shape(v), heads, mask)?;
        let keep = want_weights || self.would_record(&[q, k, v]);
        let heads_kept = if keep { n.b * n.heads } else { 1 };
        let mut probs = vec![0.0; heads_kept * n.tq * n.tk];
        let mut out = vec![0.0; n.b * n.tq * n.dv];
        forward(
            self.value(q).data(),
            self.value(k).data(),
            self.value(v).data(),
            mask,
            n,
            &mut probs,
            &mut out,
        );
        let weights = want_weights.then(|| {
            Tensor::from_parts(Shape::new(&[n.b, n.heads, n.tq, n.tk]).expect("rank 4"), probs.clone())
        });
        let y = Tensor::from_parts(Shape::new(&[n.b, n.tq, n.dv])?, out);
        let var = self.push(y, &[q, k, v], || Op::Attention { q, k, v, heads, probs });
        Ok((var, weights))
    }
}

/// The same function as [`Tape::attention`], written with primitive ops (narrow, bmm,
/// transpose, scale, add, softmax, concat): slow, obviously right, the reference for tests.
pub fn attention_naive(
    tape: &mut Tape<'_>,
    q: Var,
    k: Var,
    v: Var,
    heads: usize,
    mask: &Mask,
) -> Result<Var> {
    let n = Dims::check(tape.shape(q), tape.shape(k), tape.shape(v), heads, mask)?;
    let mask = match mask {
        Mask::None => None,
        Mask::Additive(t) => Some(tape.constant(t.clone())),
    };
    let mut outs = Vec::with_capacity(heads);
    for h in 0..heads {
        let qh = tape.narrow(q, 2, h * n.dh(), n.dh())?;
        let kh = tape.narrow(k, 2, h * n.dh(), n.dh())?;
        let vh = tape.narrow(v, 2, h * n.dvh(), n.dvh())?;
        let kt = tape.transpose_last2(kh)?;
        let s = tape.bmm(qh, kt)?;
        let mut s = tape.scale(s, n.scale());
        if let Some(m) = mask {
            s = tape.add(s, m)?;
        }
        let p = tape.softmax(s);
        outs.push(tape.bmm(p, vh)?);
    }
    tape.concat(&outs, 2)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::NnError;
    use crate::gradcheck::{assert_grads, compare_implementations, randn};
    use proptest::prelude::*;

    #[allow(clippy::too_many_arguments)]
    fn fused_vs_naive(
        b: usize,
        tq: usize,
        tk: usize,
        d: usize,
        dv: usize,
        heads: usize,
        mask: &Mask,
        seed: u64,
    ) {
        let inputs = [randn(&[b, tq, d], seed), randn(&[b, tk, d], seed + 1), randn(&[b, tk, dv], seed + 2)];
        let (dy, dg) = compare_implementations(
            &inputs,
            seed + 3,
            |t, v| t.attention(v[0], v[1], v[2], heads, mask),
            |t, v| attention_naive(t, v[0], v[1], v[2], heads, mask),
        )
        .unwrap();
        assert!(dy < 1e-5 && dg < 1e-4, "output diff {dy}, gradient diff {dg}");
    }

    #[test]
    fn fused_matches_naive_with_every_mask_kind() {
        fused_vs_naive(2, 4, 4, 8, 8, 2, &Mask::None, 1);
        fused_vs_naive(2, 4, 4, 8, 8, 2, &Mask::causal(4), 2);
        // Cross-attention, tq ≠ tk, dv ≠ d, a per-batch boolean mask.
        let allowed: Vec<bool> = (0..2 * 3 * 5).map(|i| i % 3 != 1).collect();
        fused_vs_naive(2, 3, 5, 6, 4, 2, &Mask::from_bool(&allowed, &[2, 3, 5]).unwrap(), 3);
        // Finite additive biases.
        fused_vs_naive(1, 3, 3, 4, 4, 1, &Mask::Additive(randn(&[3, 3], 9)), 4);
    }

    #[test]
    fn inference_scratch_path_matches_the_recorded_path() {
        // A no-grad tape reuses one [tq, tk] buffer for every head instead of keeping P.
        let (q, k) = (randn(&[3, 4, 6], 1), randn(&[3, 5, 6], 2));
        let mask = Mask::Additive(randn(&[4, 5], 3));
        let run = |mut t: Tape<'_>| {
            let (qv, kv) = (t.leaf(q.clone()), t.leaf(k.clone()));
            let y = t.attention(qv, kv, kv, 3, &mask).unwrap();
            t.value(y).clone()
        };
        assert_eq!(run(Tape::no_grad()), run(Tape::new()));
    }

    #[test]
    fn fused_attention_gradcheck() {
        let inputs = [randn(&[2, 3, 4], 1), randn(&[2, 3, 4], 2), randn(&[2, 3, 4], 3)];
        let mask = Mask::causal(3);
        assert_grads(&inputs, |t, v| t.attention(v[0], v[1], v[2], 2, &mask));
    }

    #[test]
    fn self_attention_of_one_tensor_sums_the_three_gradients() {
        // q = k = v = x: the rule takes x's buffer three times (see GradSlots::take).
        assert_grads(&[randn(&[1, 3, 4], 5)], |t, v| t.attention(v[0], v[0], v[0], 2, &Mask::None));
    }

    #[test]
    fn weights_are_distributions_that_respect_the_mask() {
        let mut t = Tape::new();
        let q = t.leaf(randn(&[1, 3, 4], 1));
        let k = t.constant(randn(&[1, 3, 4], 2));
        let (_, w) = t.attention_with_weights(q, k, k, 2, &Mask::causal(3)).unwrap();
        assert_eq!(w.dims(), &[1, 2, 3, 3]);
        for (r, row) in w.data().chunks(3).enumerate() {
            let i = r % 3; // query index
            assert!((row.iter().sum::<f32>() - 1.0).abs() < 1e-6);
            assert!(row[i + 1..].iter().all(|&p| p == 0.0), "query {i} sees the future: {row:?}");
        }
    }

    #[test]
    fn a_query_with_every_key_masked_outputs_zero_and_finite_gradients() {
        let mask = Mask::from_bool(&[true, true, false, false], &[2, 2]).unwrap();
        let mut t = Tape::new();
        let q = t.leaf(randn(&[1, 2, 2], 1));
        let kv = t.leaf(randn(&[1, 2, 2], 2));
        let y = t.attention(q, kv, kv, 1, &mask).unwrap();
        assert_eq!(&t.value(y).data()[2..], &[0.0, 0.0]);
        let l = t.sum(y);
        let g = t.backward(l).unwrap();
        assert!(g.wrt(q).unwrap().data().iter().chain(g.wrt(kv).unwrap().data()).all(|v| v.is_finite()));
    }

    #[test]
    fn bad_shapes_are_named() {
        let mut t = Tape::new();
        let q = t.constant(randn(&[1, 2, 6], 1));
        let k = t.constant(randn(&[1, 2, 4], 2));
        assert!(matches!(
            t.attention(q, k, k, 2, &Mask::None),
            Err(NnError::ShapeMismatch { op: "attention", .. })
        ));
        assert!(matches!(t.attention(q, q, q, 4, &Mask::None), Err(NnError::Invalid { .. })));
        let bad_mask = Mask::causal(3);
        assert!(matches!(t.attention(q, q, q, 2, &bad_mask), Err(NnError::ShapeMismatch { .. })));
    }

    proptest! {
        #![proptest_config(crate::gradcheck::prop_config(24))]
        #[test]
        fn prop_fused_matches_naive(
            b in 1usize..3, tq in 1usize..6, tk in 1usize..6, heads in 1usize..4,
            dh in 1usize..4, dvh in 1usize..4, causal_rows in proptest::bool::ANY, seed in 0u64..1000,
        ) {
            // With `causal_rows`, query i sees keys ≤ i (clamped so that none is fully masked
            // when tk < tq is not an issue: key 0 is always visible).
            let mask = if causal_rows {
                let allowed: Vec<bool> = (0..tq * tk).map(|i| i % tk <= i / tk).collect();
                Mask::from_bool(&allowed, &[tq, tk]).unwrap()
            } else {
                Mask::None
            };
            fused_vs_naive(b, tq, tk, heads * dh, heads * dvh, heads, &mask, seed);
        }
    }
}
