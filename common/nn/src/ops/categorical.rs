//! The categorical action distribution of the actor head. *Logits* [.., A] define
//! p = softmax(logits) per row; each row is one agent-step's distribution over A actions.
//! Differentiable: log-probability of given actions and entropy. Not differentiable:
//! sampling and the greedy action.

use crate::error::{NnError, Result};
use crate::kernels::categorical::*;
use crate::kernels::softmax::log_softmax_row;
use crate::op::Op;
use crate::shape::Shape;
use crate::tape::{Tape, Var};
use crate::tensor::Tensor;

fn rows_shape(op: &'static str, s: Shape) -> Result<Shape> {
    if s.rank() == 0 || s.last() == 0 {
        return Err(NnError::Rank { op, expected: "logits [.., actions] with actions > 0", got: s.to_vec() });
    }
    Shape::new(&s.dims()[..s.rank() - 1])
}

impl Tape<'_> {
    /// log p(actions[r]) for each row r of `logits`; shape: logits' without the last dim.
    pub fn categorical_log_prob(&mut self, logits: Var, actions: &[usize]) -> Result<Var> {
        let s = self.shape(logits);
        let out_shape = rows_shape("categorical_log_prob", s)?;
        let a = s.last();
        if actions.len() != s.rows() {
            return Err(NnError::ShapeMismatch {
                op: "categorical_log_prob",
                lhs: s.to_vec(),
                rhs: vec![actions.len()],
            });
        }
        if let Some(&bad) = actions.iter().find(|&&x| x >= a) {
            let what = format!("action {bad}");
            return Err(NnError::OutOfRange { op: "categorical_log_prob", what, shape: s.to_vec() });
        }
        let mut lp = vec![0.0; a];
        let mut out = Vec::with_capacity(actions.len());
        for (row, &act) in self.value(logits).data().chunks_exact(a).zip(actions) {
            log_softmax_row(row, &mut lp);
            out.push(lp[act]);
        }
        let actions = actions.to_vec();
        Ok(self.push(Tensor::from_parts(out_shape, out), &[logits], || Op::CategoricalLogProb {
            logits,
            actions,
        }))
    }

    /// Entropy −Σ p log p of each row of `logits`.
    pub fn categorical_entropy(&mut self, logits: Var) -> Result<Var> {
        let s = self.shape(logits);
        let out_shape = rows_shape("categorical_entropy", s)?;
        let a = s.last();
        let mut lp = vec![0.0; a];
        let mut out = Vec::with_capacity(s.rows());
        for row in self.value(logits).data().chunks_exact(a) {
            log_softmax_row(row, &mut lp);
            out.push(entropy_of(&lp));
        }
        Ok(self.push(Tensor::from_parts(out_shape, out), &[logits], || Op::CategoricalEntropy { logits }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gradcheck::{assert_grads, randn};
    use crate::rng::Rng;

    #[test]
    fn log_prob_and_entropy_gradcheck() {
        let logits = randn(&[3, 4], 1);
        assert_grads(std::slice::from_ref(&logits), |t, v| t.categorical_log_prob(v[0], &[0, 3, 1]));
        assert_grads(std::slice::from_ref(&logits), |t, v| t.categorical_entropy(v[0]));
        assert_grads(&[randn(&[2, 2, 4], 2)], |t, v| t.categorical_entropy(v[0]));
    }

    #[test]
    fn hand_derived_uniform_distribution() {
        // Uniform logits over 4 actions: log p = −ln 4, H = ln 4, dH/dz = −p (log p + H) = 0,
        // d log p_a / dz = onehot(a) − ¼.
        let mut t = Tape::new();
        let z = t.leaf(Tensor::zeros(&[1, 4]).unwrap());
        let lp = t.categorical_log_prob(z, &[2]).unwrap();
        assert!((t.value(lp).data()[0] + 4f32.ln()).abs() < 1e-6);
        let g = t.backward(lp).unwrap();
        assert_eq!(g.wrt(z).unwrap().data(), &[-0.25, -0.25, 0.75, -0.25]);
        let h = t.categorical_entropy(z).unwrap();
        assert!((t.value(h).data()[0] - 4f32.ln()).abs() < 1e-6);
        let g = t.backward(h).unwrap();
        assert!(g.wrt(z).unwrap().data().iter().all(|v| v.abs() < 1e-7));
    }

    #[test]
    fn bad_actions_are_refused() {
        let mut t = Tape::new();
        let z = t.constant(Tensor::zeros(&[2, 4]).unwrap());
        assert!(matches!(t.categorical_log_prob(z, &[0, 4]), Err(NnError::OutOfRange { .. })));
        assert!(matches!(t.categorical_log_prob(z, &[0]), Err(NnError::ShapeMismatch { .. })));
    }

    #[test]
    fn sampling_follows_the_distribution_and_argmax_picks_the_mode() {
        // p = softmax(ln 1, ln 3) = (¼, ¾).
        let logits = Tensor::from_vec(&[1, 2], vec![0.0, 3f32.ln()]).unwrap();
        let mut rng = Rng::new(3);
        let n = 20_000;
        let ones = (0..n).filter(|_| sample_categorical(&logits, &mut rng)[0] == 1).count();
        assert!((ones as f64 / n as f64 - 0.75).abs() < 0.015, "{ones}");
        let masked = Tensor::from_vec(&[1, 3], vec![f32::NEG_INFINITY, 0.0, f32::NEG_INFINITY]).unwrap();
        assert!((0..100).all(|_| sample_categorical(&masked, &mut rng) == [1]));
        let l = Tensor::from_vec(&[2, 3], vec![0., 2., 1., 5., 5., -1.]).unwrap();
        assert_eq!(argmax_rows(&l), vec![1, 0]);
    }
}
