//! Matrix products on faer: `matmul` (a [.., k] times a shared weight b [k, n], one GEMM
//! over all leading rows), `linear` (the same plus a bias, fused: the bias is added as the
//! product is stored, by the dense layer's own loop or by faer onto bias rows, one tensor
//! fewer than matmul + bias_add; `kernels::matmul::linear_rows`) and `bmm` (batched: one GEMM per leading index of [.., m, k]).

use crate::error::{NnError, Result};
use crate::gemm::{gemm, View};
use crate::kernels::matmul::*;
use crate::op::Op;
use crate::shape::Shape;
use crate::tape::{Tape, Var};
use crate::tensor::Tensor;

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

    /// x [.., k] · w [k, n] + b [n] → [.., n]: the dense layer, fused (see the module header).
    pub fn linear(&mut self, x: Var, w: Var, b: Var) -> Result<Var> {
        let (sx, sw, sb) = (self.shape(x), self.shape(w), self.shape(b));
        if sx.rank() == 0 || sw.rank() != 2 || sx.last() != sw.dims()[0] {
            return Err(NnError::ShapeMismatch { op: "linear", lhs: sx.to_vec(), rhs: sw.to_vec() });
        }
        if sb.dims() != [sw.dims()[1]] {
            return Err(NnError::ShapeMismatch { op: "linear bias", lhs: sw.to_vec(), rhs: sb.to_vec() });
        }
        let mut dims = sx.to_vec();
        *dims.last_mut().expect("rank >= 1") = sw.dims()[1];
        let out = linear_rows(self.value(x).data(), sx.rows(), self.value(w), self.value(b).data());
        let y = Tensor::from_parts(Shape::new(&dims)?, out);
        Ok(self.push(y, &[x, w, b], || Op::Linear { x, w, b }))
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
    fn linear_gradcheck_and_equals_matmul_plus_bias() {
        let inputs = [randn(&[2, 3, 4], 1), randn(&[4, 5], 2), randn(&[5], 3)];
        assert_grads(&inputs, |t, v| t.linear(v[0], v[1], v[2]));
        let mut t = Tape::no_grad();
        let v: Vec<_> = inputs.iter().map(|x| t.constant(x.clone())).collect();
        let fused = t.linear(v[0], v[1], v[2]).unwrap();
        let y = t.matmul(v[0], v[1]).unwrap();
        let y = t.bias_add(y, v[2]).unwrap();
        assert_eq!(t.value(fused).dims(), &[2, 3, 5]);
        assert!(t.value(fused).max_abs_diff(t.value(y)) < 1e-6);
        assert!(t.linear(v[0], v[1], v[1]).is_err(), "a matrix is no bias");
    }

    #[test]
    fn hand_derived_linear_bias_gradient() {
        // L = Σ (x W + b): dL/db = number of rows, per output.
        let mut t = Tape::new();
        let x = t.constant(randn(&[3, 2], 1));
        let w = t.constant(randn(&[2, 2], 2));
        let b = t.leaf(Tensor::zeros(&[2]).unwrap());
        let y = t.linear(x, w, b).unwrap();
        let l = t.sum(y);
        assert_eq!(t.backward(l).unwrap().wrt(b).unwrap().data(), &[3.0, 3.0]);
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
