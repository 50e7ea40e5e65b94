//! The GRU cell that carries each agent's temporal state, fused, in PyTorch's gate order
//! (r reset, z update, n candidate):
//!   r = σ(x W_ir + b_ir + h W_hr + b_hr),  z = σ(x W_iz + b_iz + h W_hz + b_hz),
//!   n = tanh(x W_in + b_in + r ⊙ (h W_hn + b_hn)),  h' = (1 − z) ⊙ n + z ⊙ h.
//! Weights are stored input-major, w_ih [in, 3·hidden] and w_hh [hidden, 3·hidden], columns
//! in the order (r, z, n): the transpose of PyTorch's `weight_ih_l0`. [`gru_cell_naive`] is
//! the same cell from primitive ops, the reference for tests.

use crate::error::{NnError, Result};
use crate::gemm::{gemm, View};
use crate::kernels::gru::*;
use crate::op::Op;
use crate::tape::{Tape, Var};
use crate::tensor::Tensor;

/// The six inputs of a GRU cell.
#[derive(Clone, Copy, Debug)]
pub struct GruInputs {
    /// Input x [b, in].
    pub x: Var,
    /// Previous state h [b, hidden].
    pub h: Var,
    /// Input weights [in, 3·hidden].
    pub w_ih: Var,
    /// Recurrent weights [hidden, 3·hidden].
    pub w_hh: Var,
    /// Input bias [3·hidden].
    pub b_ih: Var,
    /// Recurrent bias [3·hidden].
    pub b_hh: Var,
}

/// (batch, input width, hidden width) after checking every shape.
pub(crate) fn gru_dims(t: &Tape<'_>, g: &GruInputs) -> Result<(usize, usize, usize)> {
    let (sx, sh) = (t.shape(g.x), t.shape(g.h));
    if sx.rank() != 2 || sh.rank() != 2 || sx.dims()[0] != sh.dims()[0] {
        return Err(NnError::ShapeMismatch { op: "gru_cell", lhs: sx.to_vec(), rhs: sh.to_vec() });
    }
    let (b, i, hd) = (sx.dims()[0], sx.dims()[1], sh.dims()[1]);
    for (v, want) in [
        (g.w_ih, vec![i, 3 * hd]),
        (g.w_hh, vec![hd, 3 * hd]),
        (g.b_ih, vec![3 * hd]),
        (g.b_hh, vec![3 * hd]),
    ] {
        if t.shape(v).dims() != want.as_slice() {
            return Err(NnError::ShapeMismatch { op: "gru_cell", lhs: want, rhs: t.shape(v).to_vec() });
        }
    }
    Ok((b, i, hd))
}

impl Tape<'_> {
    /// One GRU step → h' [b, hidden].
    pub fn gru_cell(&mut self, g: GruInputs) -> Result<Var> {
        let (b, i, hd) = gru_dims(self, &g)?;
        let (xv, hv) = (self.value(g.x).data(), self.value(g.h).data());
        let mut gx = vec![0.0; b * 3 * hd];
        let mut gh = vec![0.0; b * 3 * hd];
        gemm(
            &mut gx,
            3 * hd,
            false,
            View::new(xv, b, i),
            View::new(self.value(g.w_ih).data(), i, 3 * hd),
            1.0,
        );
        gemm(
            &mut gh,
            3 * hd,
            false,
            View::new(hv, b, hd),
            View::new(self.value(g.w_hh).data(), hd, 3 * hd),
            1.0,
        );
        add_rows(&mut gx, self.value(g.b_ih).data());
        add_rows(&mut gh, self.value(g.b_hh).data());
        let mut out = vec![0.0; b * hd];
        let mut gates = vec![0.0; b * 4 * hd];
        gru_gates(hd, &gx, &gh, hv, &mut out, Some(&mut gates));
        let y = Tensor::from_parts(self.shape(g.h), out);
        let GruInputs { x, h, w_ih, w_hh, b_ih, b_hh } = g;
        Ok(self.push(y, &[x, h, w_ih, w_hh, b_ih, b_hh], || Op::Gru { x, h, w_ih, w_hh, b_ih, b_hh, gates }))
    }
}

/// The GRU cell from primitive ops (matmul, bias_add, narrow, sigmoid, tanh, mul, sub, add).
pub fn gru_cell_naive(t: &mut Tape<'_>, g: GruInputs) -> Result<Var> {
    let (_, _, hd) = gru_dims(t, &g)?;
    let gx = t.matmul(g.x, g.w_ih)?;
    let gx = t.bias_add(gx, g.b_ih)?;
    let gh = t.matmul(g.h, g.w_hh)?;
    let gh = t.bias_add(gh, g.b_hh)?;
    let part = |t: &mut Tape<'_>, m: Var, k: usize| t.narrow(m, 1, k * hd, hd);
    let (xr, xz, xn) = (part(t, gx, 0)?, part(t, gx, 1)?, part(t, gx, 2)?);
    let (hr, hz, hn) = (part(t, gh, 0)?, part(t, gh, 1)?, part(t, gh, 2)?);
    let r = t.add(xr, hr)?;
    let r = t.sigmoid(r);
    let z = t.add(xz, hz)?;
    let z = t.sigmoid(z);
    let rn = t.mul(r, hn)?;
    let n = t.add(xn, rn)?;
    let n = t.tanh(n);
    // h' = n + z ⊙ (h − n)
    let hmn = t.sub(g.h, n)?;
    let zh = t.mul(z, hmn)?;
    t.add(n, zh)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gradcheck::{assert_grads, compare_implementations, randn};

    fn inputs(b: usize, i: usize, h: usize, seed: u64) -> Vec<Tensor> {
        vec![
            randn(&[b, i], seed),
            randn(&[b, h], seed + 1),
            randn(&[i, 3 * h], seed + 2),
            randn(&[h, 3 * h], seed + 3),
            randn(&[3 * h], seed + 4),
            randn(&[3 * h], seed + 5),
        ]
    }

    fn gi(v: &[Var]) -> GruInputs {
        GruInputs { x: v[0], h: v[1], w_ih: v[2], w_hh: v[3], b_ih: v[4], b_hh: v[5] }
    }

    #[test]
    fn fused_gru_matches_naive() {
        for (b, i, h, seed) in [(1, 1, 1, 1), (3, 4, 5, 2), (2, 7, 3, 3)] {
            let (dy, dg) = compare_implementations(
                &inputs(b, i, h, seed),
                seed,
                |t, v| t.gru_cell(gi(v)),
                |t, v| gru_cell_naive(t, gi(v)),
            )
            .unwrap();
            assert!(dy < 1e-5 && dg < 1e-4, "({b},{i},{h}): output diff {dy}, gradient diff {dg}");
        }
    }

    #[test]
    fn fused_gru_gradcheck() {
        assert_grads(&inputs(2, 3, 4, 7), |t, v| t.gru_cell(gi(v)));
    }

    #[test]
    fn hand_derived_gru_with_zero_weights() {
        // With all weights and biases zero: r = z = ½, n = 0, so h' = ½ h and dh'/dh = ½
        // (the candidate path contributes nothing since ∂n/∂h = 0 with W_hh = 0).
        let mut t = Tape::new();
        let x = t.constant(randn(&[1, 2], 1));
        let h = t.leaf(Tensor::from_vec(&[1, 2], vec![2.0, -4.0]).unwrap());
        let w_ih = t.constant(Tensor::zeros(&[2, 6]).unwrap());
        let w_hh = t.constant(Tensor::zeros(&[2, 6]).unwrap());
        let bias = t.constant(Tensor::zeros(&[6]).unwrap());
        let y = t.gru_cell(GruInputs { x, h, w_ih, w_hh, b_ih: bias, b_hh: bias }).unwrap();
        assert_eq!(t.value(y).data(), &[1.0, -2.0]);
        let l = t.sum(y);
        let g = t.backward(l).unwrap();
        assert_eq!(g.wrt(h).unwrap().data(), &[0.5, 0.5]);
    }

    #[test]
    fn shapes_are_checked() {
        let mut t = Tape::new();
        let v: Vec<Var> = inputs(2, 3, 4, 1).into_iter().map(|x| t.constant(x)).collect();
        let mut bad = gi(&v);
        bad.w_hh = v[2];
        assert!(matches!(t.gru_cell(bad), Err(NnError::ShapeMismatch { op: "gru_cell", .. })));
    }
}
