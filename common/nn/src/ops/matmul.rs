//! Matrix products on faer: `matmul` (a [.., k] times a shared weight b [k, n], one GEMM
//! over all leading rows) and `bmm` (batched: one GEMM per leading index of [.., m, k]).

use crate::error::{NnError, Result};
use crate::gemm::{gemm, View};
use crate::op::Op;
use crate::shape::Shape;
use crate::tape::{Tape, Var};
use crate::tensor::Tensor;

/// Leading batch count, m, k of a [.., m, k] shape of rank ≥ 2.
pub(crate) fn batch_dims(s: Shape) -> (usize, usize, usize) {
    let d = s.dims();
    let r = d.len();
    (d[..r - 2].iter().product(), d[r - 2], d[r - 1])
}

impl Tape<'_> {
    /// a [.., k] · b [k, n] → [.., n]: the dense layer's product.
    pub fn matmul(&mut self, a: Var, b: Var) -> Result<Var> {
        let (sa, sb) = (self.shape(a), self.shape(b));
        if sa.rank() == 0 || sb.rank() != 2 || sa.last() != sb.dims()[0] {
            return Err(NnError::ShapeMismatch { op: "matmul", lhs: sa.to_vec(), rhs: sb.to_vec() });
        }
        let (m, k, n) = (sa.rows(), sa.last(), sb.dims()[1]);
        let mut dims = sa.to_vec();
        *dims.last_mut().expect("rank >= 1") = n;
        let mut out = vec![0.0; m * n];
        gemm(
            &mut out,
            n,
            false,
            View::new(self.value(a).data(), m, k),
            View::new(self.value(b).data(), k, n),
            1.0,
        );
        let y = Tensor::from_parts(Shape::new(&dims)?, out);
        Ok(self.push(y, &[a, b], || Op::MatMul { a, b }))
    }

    /// a [.., m, k] · b [.., k, n] → [.., m, n], leading dimensions equal.
    pub fn bmm(&mut self, a: Var, b: Var) -> Result<Var> {
        let (sa, sb) = (self.shape(a), self.shape(b));
        let err = || NnError::ShapeMismatch { op: "bmm", lhs: sa.to_vec(), rhs: sb.to_vec() };
        if sa.rank() < 2 || sa.rank() != sb.rank() {
            return Err(err());
        }
        let (r, da, db) = (sa.rank(), sa.dims(), sb.dims());
        if da[..r - 2] != db[..r - 2] || da[r - 1] != db[r - 2] {
            return Err(err());
        }
        let ((batch, m, k), n) = (batch_dims(sa), db[r - 1]);
        let mut dims = sa.to_vec();
        dims[r - 1] = n;
        let mut out = vec![0.0; batch * m * n];
        let (av, bv) = (self.value(a).data(), self.value(b).data());
        for i in 0..batch {
            gemm(
                &mut out[i * m * n..(i + 1) * m * n],
                n,
                false,
                View::new(&av[i * m * k..(i + 1) * m * k], m, k),
                View::new(&bv[i * k * n..(i + 1) * k * n], k, n),
                1.0,
            );
        }
        let y = Tensor::from_parts(Shape::new(&dims)?, out);
        Ok(self.push(y, &[a, b], || Op::BatchMatMul { a, b }))
    }
}

#[cfg(test)]
mod tests {
    use crate::gradcheck::{assert_grads, randn};
    use crate::tape::Tape;
    use crate::tensor::Tensor;
    use crate::NnError;
    use proptest::prelude::*;

    #[test]
    fn hand_derived_matmul_gradient() {
        // L = Σ (X W): dL/dX = 1 Wᵀ (row sums of W per column of X), dL/dW = Xᵀ 1.
        let mut t = Tape::new();
        let x = t.leaf(Tensor::from_vec(&[2, 2], vec![1., 2., 3., 4.]).unwrap());
        let w = t.leaf(Tensor::from_vec(&[2, 3], vec![1., 0., -1., 2., 1., 0.]).unwrap());
        let y = t.matmul(x, w).unwrap();
        assert_eq!(t.value(y).data(), &[5., 2., -1., 11., 4., -3.]);
        let l = t.sum(y);
        let g = t.backward(l).unwrap();
        assert_eq!(g.wrt(x).unwrap().data(), &[0., 3., 0., 3.]);
        assert_eq!(g.wrt(w).unwrap().data(), &[4., 4., 4., 6., 6., 6.]);
    }

    #[test]
    fn matmul_rejects_bad_inner_dims() {
        let mut t = Tape::new();
        let a = t.constant(Tensor::zeros(&[4, 3]).unwrap());
        let b = t.constant(Tensor::zeros(&[5, 2]).unwrap());
        assert_eq!(
            t.matmul(a, b),
            Err(NnError::ShapeMismatch { op: "matmul", lhs: vec![4, 3], rhs: vec![5, 2] })
        );
        assert!(t.bmm(a, b).is_err());
    }

    #[test]
    fn bmm_gradcheck_rank3_and_rank4() {
        assert_grads(&[randn(&[2, 3, 4], 1), randn(&[2, 4, 2], 2)], |t, v| t.bmm(v[0], v[1]));
        assert_grads(&[randn(&[2, 2, 3, 2], 3), randn(&[2, 2, 2, 3], 4)], |t, v| t.bmm(v[0], v[1]));
    }

    proptest! {
        #![proptest_config(crate::gradcheck::prop_config(24))]
        #[test]
        fn prop_matmul_gradcheck(b in 1usize..3, m in 1usize..4, k in 1usize..6, n in 1usize..5, seed in 0u64..1000) {
            assert_grads(&[randn(&[b, m, k], seed), randn(&[k, n], seed + 7)], |t, v| t.matmul(v[0], v[1]));
        }

        #[test]
        fn prop_matmul_matches_loops(m in 1usize..40, k in 1usize..40, n in 1usize..40, seed in 0u64..1000) {
            let (a, b) = (randn(&[m, k], seed), randn(&[k, n], seed + 1));
            let mut t = Tape::no_grad();
            let (av, bv) = (t.constant(a.clone()), t.constant(b.clone()));
            let y = t.matmul(av, bv).unwrap();
            for i in 0..m {
                for j in 0..n {
                    let s: f32 = (0..k).map(|p| a.data()[i * k + p] * b.data()[p * n + j]).sum();
                    prop_assert!((t.value(y).data()[i * n + j] - s).abs() < 1e-4 * (k as f32));
                }
            }
        }
    }
}
