//! Softmax and log-softmax over the last dimension, max-shifted for stability. A row whose
//! entries are all −∞ (every key masked) gets softmax 0 everywhere rather than NaN.

use crate::kernels::softmax::*;
use crate::op::Op;
use crate::tape::{Tape, Var};
use crate::tensor::Tensor;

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
