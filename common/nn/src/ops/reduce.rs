//! Reductions: sum and mean of all elements (to a scalar) and along one axis (which is
//! removed from the shape).

use crate::error::{NnError, Result};
use crate::op::Op;
use crate::shape::Shape;
use crate::tape::{Tape, Var};
use crate::tensor::Tensor;

impl Tape<'_> {
    fn sum_scaled(&mut self, x: Var, scale: f32) -> Var {
        // f64 accumulation: losses sum many terms and the gradient checks difference them.
        let s: f64 = self.value(x).data().iter().map(|&v| v as f64).sum();
        self.push(Tensor::scalar((s * scale as f64) as f32), &[x], || Op::Sum { x, scale })
    }

    /// Σ x, a scalar.
    pub fn sum(&mut self, x: Var) -> Var {
        self.sum_scaled(x, 1.0)
    }

    /// Mean of all elements, a scalar.
    pub fn mean(&mut self, x: Var) -> Var {
        let n = self.shape(x).numel().max(1);
        self.sum_scaled(x, 1.0 / n as f32)
    }

    fn sum_axis_scaled(&mut self, x: Var, axis: usize, mean: bool) -> Result<Var> {
        let s = self.shape(x);
        if axis >= s.rank() {
            return Err(NnError::OutOfRange {
                op: "sum_axis",
                what: format!("axis {axis}"),
                shape: s.to_vec(),
            });
        }
        let (outer, n, inner) = s.split_at_axis(axis);
        let scale = if mean { 1.0 / n.max(1) as f32 } else { 1.0 };
        let mut dims = s.to_vec();
        dims.remove(axis);
        let xv = self.value(x).data();
        let mut out = vec![0.0; outer * inner];
        for o in 0..outer {
            let dst = &mut out[o * inner..(o + 1) * inner];
            for i in 0..n {
                let src = &xv[(o * n + i) * inner..(o * n + i + 1) * inner];
                dst.iter_mut().zip(src).for_each(|(d, v)| *d += v);
            }
            dst.iter_mut().for_each(|d| *d *= scale);
        }
        let y = Tensor::from_parts(Shape::new(&dims)?, out);
        Ok(self.push(y, &[x], || Op::SumAxis { x, axis, scale }))
    }

    /// Σ along `axis`, which is removed.
    pub fn sum_axis(&mut self, x: Var, axis: usize) -> Result<Var> {
        self.sum_axis_scaled(x, axis, false)
    }

    /// Mean along `axis`, which is removed.
    pub fn mean_axis(&mut self, x: Var, axis: usize) -> Result<Var> {
        self.sum_axis_scaled(x, axis, true)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gradcheck::{assert_grads, randn};

    #[test]
    fn reductions_gradcheck() {
        let x = randn(&[2, 3, 4], 1);
        assert_grads(std::slice::from_ref(&x), |t, v| Ok(t.sum(v[0])));
        assert_grads(std::slice::from_ref(&x), |t, v| Ok(t.mean(v[0])));
        for axis in 0..3 {
            assert_grads(std::slice::from_ref(&x), |t, v| t.sum_axis(v[0], axis));
            assert_grads(std::slice::from_ref(&x), |t, v| t.mean_axis(v[0], axis));
        }
    }

    #[test]
    fn hand_derived_reduction_gradients() {
        let mut t = Tape::new();
        let x = t.leaf(Tensor::from_vec(&[2, 2], vec![1., 2., 3., 4.]).unwrap());
        let m = t.mean_axis(x, 0).unwrap();
        assert_eq!(t.value(m).data(), &[2., 3.]);
        let s = t.sum_axis(x, 1).unwrap();
        assert_eq!(t.value(s).data(), &[3., 7.]);
        // L = mean(x): dL/dx = 1/n = 1/4 everywhere.
        let l = t.mean(x);
        assert_eq!(t.value(l).item().unwrap(), 2.5);
        let g = t.backward(l).unwrap();
        assert_eq!(g.wrt(x).unwrap().data(), &[0.25; 4]);
    }
}
