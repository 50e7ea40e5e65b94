//! Elementwise ops: activations (ReLU, GELU, tanh, sigmoid; the last three from
//! [`crate::fastmath`], vectorised), exp/log/clamp/affine, and the
//! binary ops add / sub / mul (second operand suffix-broadcast, see [`crate::op`]) and
//! min / max (equal shapes).

use crate::error::{NnError, Result};
use crate::op::{Op, Unary};
use crate::tape::{Tape, Var};
use crate::tensor::Tensor;

impl Tape<'_> {
    fn unary(&mut self, x: Var, f: Unary) -> Var {
        let data = f.apply_collect(self.value(x).data());
        let y = Tensor::from_parts(self.shape(x), data);
        self.push(y, &[x], || Op::Unary { x, f })
    }

    /// max(x, 0).
    pub fn relu(&mut self, x: Var) -> Var {
        self.unary(x, Unary::Relu)
    }

    /// GELU, tanh approximation (as GPT-2 and the MAT reference code).
    pub fn gelu(&mut self, x: Var) -> Var {
        self.unary(x, Unary::Gelu)
    }

    /// tanh(x).
    pub fn tanh(&mut self, x: Var) -> Var {
        self.unary(x, Unary::Tanh)
    }

    /// 1 / (1 + e^-x).
    pub fn sigmoid(&mut self, x: Var) -> Var {
        self.unary(x, Unary::Sigmoid)
    }

    /// e^x.
    pub fn exp(&mut self, x: Var) -> Var {
        self.unary(x, Unary::Exp)
    }

    /// ln x.
    pub fn log(&mut self, x: Var) -> Var {
        self.unary(x, Unary::Log)
    }

    /// min(max(x, lo), hi); the gradient is zero where clamped (PPO's ratio clip).
    pub fn clamp(&mut self, x: Var, lo: f32, hi: f32) -> Var {
        self.unary(x, Unary::Clamp(lo, hi))
    }

    /// s · x.
    pub fn scale(&mut self, x: Var, s: f32) -> Var {
        self.unary(x, Unary::Affine(s, 0.0))
    }

    /// x + c.
    pub fn add_scalar(&mut self, x: Var, c: f32) -> Var {
        self.unary(x, Unary::Affine(1.0, c))
    }

    /// −x.
    pub fn neg(&mut self, x: Var) -> Var {
        self.unary(x, Unary::Affine(-1.0, 0.0))
    }

    fn broadcast(&mut self, op: &'static str, a: Var, b: Var, f: impl Fn(f32, f32) -> f32) -> Result<Tensor> {
        let (sa, sb) = (self.shape(a), self.shape(b));
        if !sa.ends_with(&sb) {
            return Err(NnError::ShapeMismatch { op, lhs: sa.to_vec(), rhs: sb.to_vec() });
        }
        let (av, bv) = (self.value(a).data(), self.value(b).data());
        let mut out = Vec::with_capacity(av.len());
        for chunk in av.chunks_exact(bv.len().max(1)) {
            out.extend(chunk.iter().zip(bv).map(|(&x, &y)| f(x, y)));
        }
        Ok(Tensor::from_parts(sa, out))
    }

    /// a + b; b's shape must be a suffix of a's (bias, position embedding, scalar).
    pub fn add(&mut self, a: Var, b: Var) -> Result<Var> {
        let y = self.broadcast("add", a, b, |x, y| x + y)?;
        Ok(self.push(y, &[a, b], || Op::Add { a, b }))
    }

    /// x + b for a bias b of shape [n] over x [.., n] (an alias of [`Tape::add`]).
    pub fn bias_add(&mut self, x: Var, b: Var) -> Result<Var> {
        if self.shape(b).rank() != 1 {
            return Err(NnError::Rank {
                op: "bias_add",
                expected: "a rank-1 bias",
                got: self.shape(b).to_vec(),
            });
        }
        self.add(x, b)
    }

    /// a − b; b suffix-broadcast.
    pub fn sub(&mut self, a: Var, b: Var) -> Result<Var> {
        let y = self.broadcast("sub", a, b, |x, y| x - y)?;
        Ok(self.push(y, &[a, b], || Op::Sub { a, b }))
    }

    /// a ⊙ b; b suffix-broadcast.
    pub fn mul(&mut self, a: Var, b: Var) -> Result<Var> {
        let y = self.broadcast("mul", a, b, |x, y| x * y)?;
        Ok(self.push(y, &[a, b], || Op::Mul { a, b }))
    }

    fn same_shape(&self, op: &'static str, a: Var, b: Var) -> Result<()> {
        if self.shape(a) != self.shape(b) {
            return Err(NnError::ShapeMismatch {
                op,
                lhs: self.shape(a).to_vec(),
                rhs: self.shape(b).to_vec(),
            });
        }
        Ok(())
    }

    /// Elementwise minimum of equal shapes; the gradient goes to the smaller (to `a` on ties).
    pub fn minimum(&mut self, a: Var, b: Var) -> Result<Var> {
        self.same_shape("minimum", a, b)?;
        let y = self.broadcast("minimum", a, b, f32::min)?;
        Ok(self.push(y, &[a, b], || Op::Minimum { a, b }))
    }

    /// Elementwise maximum of equal shapes; the gradient goes to the larger (to `a` on ties).
    pub fn maximum(&mut self, a: Var, b: Var) -> Result<Var> {
        self.same_shape("maximum", a, b)?;
        let y = self.broadcast("maximum", a, b, f32::max)?;
        Ok(self.push(y, &[a, b], || Op::Maximum { a, b }))
    }
}

#[cfg(test)]
mod tests {
    use crate::gradcheck::{assert_grads, randn, randn_away_from_zero};
    use crate::tape::Tape;
    use crate::tensor::Tensor;
    use crate::NnError;
    use proptest::prelude::*;

    fn t(dims: &[usize], v: &[f32]) -> Tensor {
        Tensor::from_vec(dims, v.to_vec()).unwrap()
    }

    #[test]
    fn hand_derived_gradients() {
        let mut tape = Tape::new();
        let x = tape.leaf(t(&[3], &[1.0, -2.0, 0.5]));
        // d/dx Σ x⊙x = 2x
        let xx = tape.mul(x, x).unwrap();
        let l = tape.sum(xx);
        let g = tape.backward(l).unwrap();
        assert_eq!(g.wrt(x).unwrap().data(), &[2.0, -4.0, 1.0]);

        let mut tape = Tape::new();
        let x = tape.leaf(t(&[2], &[0.0, 1.0]));
        // d/dx Σ σ(x) = σ(x)(1 − σ(x)): 0.25 at 0, σ(1)(1 − σ(1)) = 0.196612 at 1
        let s = tape.sigmoid(x);
        let l = tape.sum(s);
        let g = tape.backward(l).unwrap();
        let gx = g.wrt(x).unwrap().data();
        assert!((gx[0] - 0.25).abs() < 1e-6 && (gx[1] - 0.196_612).abs() < 1e-6, "{gx:?}");

        let mut tape = Tape::new();
        let x = tape.leaf(t(&[3], &[-1.0, 0.5, 2.0]));
        // d/dx Σ relu(x) = [x > 0]; d/dx Σ 3x − 1 = 3
        let r = tape.relu(x);
        let a = tape.scale(x, 3.0);
        let a = tape.add_scalar(a, -1.0);
        let s = tape.add(r, a).unwrap();
        let l = tape.sum(s);
        let g = tape.backward(l).unwrap();
        assert_eq!(g.wrt(x).unwrap().data(), &[3.0, 4.0, 4.0]);
    }

    #[test]
    fn gelu_matches_known_values() {
        let mut tape = Tape::no_grad();
        let x = tape.constant(t(&[3], &[0.0, 1.0, -1.0]));
        let y = tape.gelu(x);
        // GELU_tanh(1) = 0.841192, GELU_tanh(−1) = −0.158808
        let yv = tape.value(y).data();
        assert!(yv[0] == 0.0 && (yv[1] - 0.841_192).abs() < 1e-5 && (yv[2] + 0.158_808).abs() < 1e-5);
    }

    #[test]
    fn activations_gradcheck() {
        let x = randn_away_from_zero(&[3, 5], 11, 0.05);
        assert_grads(std::slice::from_ref(&x), |t, v| Ok(t.relu(v[0])));
        assert_grads(std::slice::from_ref(&x), |t, v| Ok(t.gelu(v[0])));
        assert_grads(std::slice::from_ref(&x), |t, v| Ok(t.tanh(v[0])));
        assert_grads(std::slice::from_ref(&x), |t, v| Ok(t.sigmoid(v[0])));
        assert_grads(std::slice::from_ref(&x), |t, v| Ok(t.exp(v[0])));
        assert_grads(std::slice::from_ref(&x), |t, v| Ok(t.scale(v[0], -1.5)));
        assert_grads(std::slice::from_ref(&x), |t, v| Ok(t.neg(v[0])));
        assert_grads(std::slice::from_ref(&x), |t, v| Ok(t.add_scalar(v[0], 2.0)));
        let mut pos = x.clone();
        pos.data_mut().iter_mut().for_each(|v| *v = v.abs() + 0.5);
        assert_grads(&[pos], |t, v| Ok(t.log(v[0])));
        // Clamp at ±0.5, inputs kept away from the clamp points.
        let mut c = x;
        c.data_mut().iter_mut().for_each(|v| *v = if (v.abs() - 0.5).abs() < 0.05 { *v * 2.0 } else { *v });
        assert_grads(&[c], |t, v| Ok(t.clamp(v[0], -0.5, 0.5)));
    }

    #[test]
    fn binary_ops_gradcheck_with_broadcast() {
        let a = randn(&[2, 3, 4], 1);
        let same = randn(&[2, 3, 4], 2);
        let bias = randn(&[4], 3);
        let pos = randn(&[3, 4], 4);
        for b in [same.clone(), bias.clone(), pos, Tensor::scalar(0.7)] {
            assert_grads(&[a.clone(), b.clone()], |t, v| t.add(v[0], v[1]));
            assert_grads(&[a.clone(), b.clone()], |t, v| t.sub(v[0], v[1]));
            assert_grads(&[a.clone(), b.clone()], |t, v| t.mul(v[0], v[1]));
        }
        assert_grads(&[a.clone(), bias], |t, v| t.bias_add(v[0], v[1]));
        // min/max: operands kept apart so that no element sits at the switch.
        let mut far = same;
        far.data_mut().iter_mut().zip(a.data()).for_each(|(b, a)| {
            if (*b - a).abs() < 0.05 {
                *b = a + 0.3
            }
        });
        assert_grads(&[a.clone(), far.clone()], |t, v| t.minimum(v[0], v[1]));
        assert_grads(&[a, far], |t, v| t.maximum(v[0], v[1]));
    }

    #[test]
    fn broadcast_rejects_non_suffix_shapes() {
        let mut tape = Tape::new();
        let a = tape.constant(Tensor::zeros(&[2, 3]).unwrap());
        let b = tape.constant(Tensor::zeros(&[2]).unwrap());
        assert_eq!(tape.add(a, b), Err(NnError::ShapeMismatch { op: "add", lhs: vec![2, 3], rhs: vec![2] }));
        assert!(tape.minimum(a, b).is_err());
        let bias2 = tape.constant(Tensor::zeros(&[1, 3]).unwrap());
        assert!(matches!(tape.bias_add(a, bias2), Err(NnError::Rank { .. })));
    }

    #[test]
    fn constants_record_nothing() {
        let mut tape = Tape::new();
        let a = tape.constant(randn(&[4], 1));
        let y = tape.tanh(a);
        assert!(!tape.requires_grad(y));
        let l = tape.sum(y);
        let g = tape.backward(l).unwrap();
        assert!(g.wrt(a).is_none());
    }

    proptest! {
        #![proptest_config(crate::gradcheck::prop_config(24))]
        #[test]
        fn prop_mul_broadcast_gradcheck(rows in 1usize..4, cols in 1usize..5, seed in 0u64..1000) {
            let a = randn(&[rows, cols], seed);
            let b = randn(&[cols], seed + 1);
            assert_grads(&[a, b], |t, v| { let m = t.mul(v[0], v[1])?; Ok(t.gelu(m)) });
        }
    }
}
