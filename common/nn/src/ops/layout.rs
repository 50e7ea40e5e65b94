//! Ops that move data without arithmetic: concat, narrow (a slice along one axis), reshape
//! and transpose of the last two dimensions. For an axis, *outer* is the product of the
//! dimensions before it and *inner* the product of those after it.

use crate::error::{NnError, Result};
use crate::kernels::layout::*;
use crate::op::Op;
use crate::shape::Shape;
use crate::tape::{Tape, Var};
use crate::tensor::Tensor;

fn check_axis(op: &'static str, s: Shape, axis: usize) -> Result<()> {
    if axis >= s.rank() {
        return Err(NnError::OutOfRange { op, what: format!("axis {axis}"), shape: s.to_vec() });
    }
    Ok(())
}

impl Tape<'_> {
    /// Joins tensors along `axis`; all other dimensions must agree.
    pub fn concat(&mut self, xs: &[Var], axis: usize) -> Result<Var> {
        let first = *xs.first().ok_or(NnError::Invalid { op: "concat", msg: "no inputs".into() })?;
        let s0 = self.shape(first);
        check_axis("concat", s0, axis)?;
        let mut total = 0;
        for &x in xs {
            let s = self.shape(x);
            let same_rest =
                s.rank() == s0.rank() && (0..s.rank()).all(|i| i == axis || s.dims()[i] == s0.dims()[i]);
            if !same_rest {
                return Err(NnError::ShapeMismatch { op: "concat", lhs: s0.to_vec(), rhs: s.to_vec() });
            }
            total += s.dims()[axis];
        }
        let mut dims = s0.to_vec();
        dims[axis] = total;
        let shape = Shape::new(&dims)?;
        let (outer, _, inner) = shape.split_at_axis(axis);
        let mut out = Vec::with_capacity(shape.numel());
        for o in 0..outer {
            for &x in xs {
                let chunk = self.shape(x).dims()[axis] * inner;
                out.extend_from_slice(&self.value(x).data()[o * chunk..(o + 1) * chunk]);
            }
        }
        let inputs = xs.to_vec();
        Ok(self.push(Tensor::from_parts(shape, out), xs, || Op::Concat { inputs, axis }))
    }

    /// Elements `start..start + len` along `axis`.
    pub fn narrow(&mut self, x: Var, axis: usize, start: usize, len: usize) -> Result<Var> {
        let s = self.shape(x);
        check_axis("narrow", s, axis)?;
        if start + len > s.dims()[axis] {
            let what = format!("range {start}..{} on axis {axis}", start + len);
            return Err(NnError::OutOfRange { op: "narrow", what, shape: s.to_vec() });
        }
        let (outer, n, inner) = s.split_at_axis(axis);
        let mut dims = s.to_vec();
        dims[axis] = len;
        let mut out = Vec::with_capacity(outer * len * inner);
        let xv = self.value(x).data();
        for o in 0..outer {
            let base = (o * n + start) * inner;
            out.extend_from_slice(&xv[base..base + len * inner]);
        }
        let y = Tensor::from_parts(Shape::new(&dims)?, out);
        Ok(self.push(y, &[x], || Op::Narrow { x, axis, start }))
    }

    /// The same elements under new dimensions of equal product.
    pub fn reshape(&mut self, x: Var, dims: &[usize]) -> Result<Var> {
        let y = self.value(x).clone().reshape(dims)?;
        Ok(self.push(y, &[x], || Op::Reshape { x }))
    }

    /// Swaps the last two dimensions ([.., m, n] → [.., n, m]).
    pub fn transpose_last2(&mut self, x: Var) -> Result<Var> {
        let s = self.shape(x);
        if s.rank() < 2 {
            return Err(NnError::Rank { op: "transpose_last2", expected: "rank >= 2", got: s.to_vec() });
        }
        let r = s.rank();
        let (m, n) = (s.dims()[r - 2], s.dims()[r - 1]);
        let mut dims = s.to_vec();
        dims.swap(r - 2, r - 1);
        let mut out = vec![0.0; s.numel()];
        transpose_last2_into(self.value(x).data(), &mut out, m, n, false);
        let y = Tensor::from_parts(Shape::new(&dims)?, out);
        Ok(self.push(y, &[x], || Op::TransposeLast2 { x }))
    }

    /// Rows `idx` of a table [v, d] → [idx.len(), d] (embedding lookup: agent index,
    /// modality, position).
    pub fn gather_rows(&mut self, table: Var, idx: &[usize]) -> Result<Var> {
        let s = self.shape(table);
        if s.rank() != 2 {
            return Err(NnError::Rank { op: "gather_rows", expected: "a rank-2 table", got: s.to_vec() });
        }
        let (v, d) = (s.dims()[0], s.dims()[1]);
        if let Some(&bad) = idx.iter().find(|&&i| i >= v) {
            return Err(NnError::OutOfRange {
                op: "gather_rows",
                what: format!("row {bad}"),
                shape: s.to_vec(),
            });
        }
        let tv = self.value(table).data();
        let mut out = Vec::with_capacity(idx.len() * d);
        for &i in idx {
            out.extend_from_slice(&tv[i * d..(i + 1) * d]);
        }
        let y = Tensor::from_parts(Shape::new(&[idx.len(), d])?, out);
        let idx = idx.to_vec();
        Ok(self.push(y, &[table], || Op::GatherRows { table, idx }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gradcheck::{assert_grads, randn};

    #[test]
    fn concat_narrow_reshape_transpose_gradcheck() {
        let (a, b) = (randn(&[2, 3, 4], 1), randn(&[2, 2, 4], 2));
        assert_grads(&[a.clone(), b], |t, v| t.concat(&[v[0], v[1]], 1));
        assert_grads(&[a.clone(), randn(&[2, 3, 1], 3)], |t, v| t.concat(&[v[1], v[0], v[1]], 2));
        assert_grads(&[a.clone(), randn(&[1, 3, 4], 4)], |t, v| t.concat(&[v[0], v[1]], 0));
        for axis in 0..3 {
            assert_grads(std::slice::from_ref(&a), |t, v| t.narrow(v[0], axis, 1, 1));
        }
        assert_grads(std::slice::from_ref(&a), |t, v| t.reshape(v[0], &[6, 4]));
        assert_grads(std::slice::from_ref(&a), |t, v| t.transpose_last2(v[0]));
        assert_grads(&[randn(&[5, 3], 5)], |t, v| t.gather_rows(v[0], &[4, 0, 4, 2]));
    }

    #[test]
    fn layout_values_and_hand_derived_gradients() {
        let mut t = Tape::new();
        let x = t.leaf(Tensor::from_vec(&[2, 3], vec![1., 2., 3., 4., 5., 6.]).unwrap());
        let xt = t.transpose_last2(x).unwrap();
        assert_eq!(t.value(xt).data(), &[1., 4., 2., 5., 3., 6.]);
        let col = t.narrow(x, 1, 1, 2).unwrap();
        assert_eq!(t.value(col).data(), &[2., 3., 5., 6.]);
        let c = t.concat(&[col, x], 1).unwrap();
        assert_eq!(t.value(c).dims(), &[2, 5]);
        assert_eq!(t.value(c).data(), &[2., 3., 1., 2., 3., 5., 6., 4., 5., 6.]);
        // Row 1 gathered twice: its gradient is 2 per element.
        let rows = t.gather_rows(x, &[1, 1]).unwrap();
        let l = t.sum(rows);
        let g = t.backward(l).unwrap();
        assert_eq!(g.wrt(x).unwrap().data(), &[0., 0., 0., 2., 2., 2.]);
    }

    #[test]
    fn out_of_range_is_refused() {
        let mut t = Tape::new();
        let x = t.constant(Tensor::zeros(&[2, 3]).unwrap());
        assert!(matches!(t.narrow(x, 1, 2, 2), Err(NnError::OutOfRange { op: "narrow", .. })));
        assert!(matches!(t.narrow(x, 2, 0, 1), Err(NnError::OutOfRange { .. })));
        assert!(t.reshape(x, &[4]).is_err());
        assert!(t.gather_rows(x, &[2]).is_err());
        let y = t.constant(Tensor::zeros(&[2, 2]).unwrap());
        assert!(matches!(t.concat(&[x, y], 0), Err(NnError::ShapeMismatch { op: "concat", .. })));
        assert!(t.concat(&[x, y], 1).is_ok());
        assert!(t.concat(&[], 0).is_err());
    }
}
