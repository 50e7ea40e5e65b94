//! Tape-free forward kernels on caller-owned buffers: the inference path of the models
//! (`Policy::act`), which must not allocate once its buffers have grown to the batch.
//!
//! Each function computes what the tape op of the same name computes, through the same
//! kernel wherever the op has one (matrix products through the crate's faer wrapper,
//! LayerNorm rows, GELU, attention heads, GRU gates), so that an inference step and a tape
//! forward agree to rounding; the tests below hold every function to its tape op.
//!
//! Buffers are row-major slices; a *row* is the last dimension. Sizes that do not fit are a
//! bug in the caller, so they panic (with the sizes) rather than return an error.

use crate::fastmath;
use crate::gemm::{gemm, View};
use crate::kernels::attention::{self, Dims, Mask};
use crate::kernels::conv::{conv2d_forward, Conv2dConfig, Geometry};
use crate::kernels::gru::{add_rows, gru_gates};
use crate::kernels::matmul::linear_into;
use crate::kernels::norm::layer_norm_rows;
use crate::tensor::Tensor;

/// A growable f32 buffer for the inference path: [`Buffer::take`] hands out the first `len`
/// values, growing (and allocating) only when `len` exceeds every earlier request, and never
/// shrinks, so that a step repeated at one batch size allocates only the first time. The
/// values handed out are whatever the last user left there: callers overwrite them.
#[derive(Clone, Debug, Default)]
pub struct Buffer(Vec<f32>);

impl Buffer {
    /// The first `len` values, grown to `len` if needed.
    pub fn take(&mut self, len: usize) -> &mut [f32] {
        if self.0.len() < len {
            self.0.resize(len, 0.0);
        }
        &mut self.0[..len]
    }

    /// Values held (what the buffer has grown to).
    pub fn capacity(&self) -> usize {
        self.0.capacity()
    }
}

/// Rows and (in, out) widths of a product of `x` by the matrix `w` [in, out] into `out`.
fn product_dims(x: &[f32], w: &Tensor, out: &[f32]) -> (usize, usize, usize) {
    assert_eq!(w.dims().len(), 2, "weights must be a matrix, got {:?}", w.dims());
    let (k, n) = (w.dims()[0], w.dims()[1]);
    assert!(k > 0 && x.len().is_multiple_of(k), "x has {} values, not rows of {k}", x.len());
    let m = x.len() / k;
    assert_eq!(out.len(), m * n, "out for [{m}, {n}]");
    (m, k, n)
}

/// `out = x · w` for `x` [m, in] and `w` [in, out]: [`crate::Tape::matmul`].
pub fn matmul(x: &[f32], w: &Tensor, out: &mut [f32]) {
    let (m, k, n) = product_dims(x, w, out);
    gemm(out, n, false, View::new(x, m, k), View::new(w.data(), k, n), 1.0);
}

/// `out = x · w + b`: [`crate::Tape::linear`], the same bits.
pub fn linear(x: &[f32], w: &Tensor, b: &Tensor, out: &mut [f32]) {
    let (m, _, n) = product_dims(x, w, out);
    assert_eq!(b.dims(), [n], "bias");
    linear_into(x, m, w, b.data(), out);
}

/// `x += y` with `y` suffix-broadcast over `x` (a bias or embedding table added to every
/// row, or block of rows): [`crate::Tape::add`].
pub fn add_broadcast(x: &mut [f32], y: &[f32]) {
    assert!(!y.is_empty() && x.len().is_multiple_of(y.len()), "{} values onto {}", y.len(), x.len());
    add_rows(x, y);
}

/// LayerNorm of every row of `x` (width `gain.len()`), in place: [`crate::Tape::layer_norm`].
pub fn layer_norm(x: &mut [f32], gain: &Tensor, bias: &Tensor, eps: f32) {
    let d = gain.numel();
    assert!(d > 0 && bias.numel() == d && x.len().is_multiple_of(d), "rows of {d}, {} values", x.len());
    layer_norm_rows(x, gain.data(), bias.data(), eps, &mut []);
}

/// max(x, 0) in place: [`crate::Tape::relu`].
pub fn relu(x: &mut [f32]) {
    x.iter_mut().for_each(|v| *v = v.max(0.0));
}

/// Convolution of `x` [b, c, h, w] (`dims`) with `w` [o, c, kh, kw] and bias [o] into `out`
/// [b, o, ho, wo], with `cols` for a group's im2col matrix and product: [`crate::Tape::conv2d`]. Returns
/// the output dimensions.
pub fn conv2d(
    x: &[f32],
    dims: [usize; 4],
    w: &Tensor,
    bias: Option<&Tensor>,
    cfg: Conv2dConfig,
    cols: &mut Buffer,
    out: &mut Buffer,
) -> [usize; 4] {
    let shape = crate::Shape::new(&dims).expect("rank 4");
    let g = Geometry::new(shape, w.shape(), cfg).unwrap_or_else(|e| panic!("conv2d: {e}"));
    assert_eq!(x.len(), shape.numel(), "x for {dims:?}");
    if let Some(b) = bias {
        assert_eq!(b.dims(), [g.o], "bias");
    }
    let out = out.take(g.b * g.o * g.p());
    conv2d_forward(g, x, w.data(), bias.map(Tensor::data), cols.take(g.scratch_len()), out);
    [g.b, g.o, g.ho, g.wo]
}

/// GELU (tanh approximation) in place: [`crate::Tape::gelu`].
pub fn gelu(x: &mut [f32]) {
    fastmath::map_in_place(x, fastmath::gelu);
}

/// Sizes of one attention call: `batch` independent sequences, `queries` query rows and
/// `keys` key rows each, rows of `width` values split into `heads` heads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct AttentionShape {
    /// Independent sequences.
    pub batch: usize,
    /// Query rows per sequence.
    pub queries: usize,
    /// Key (and value) rows per sequence.
    pub keys: usize,
    /// Values per row of Q, K, V and the output.
    pub width: usize,
    /// Heads (dividing `width`).
    pub heads: usize,
}

impl AttentionShape {
    /// Scratch values [`attention`] needs: one score block.
    pub fn scratch_len(&self) -> usize {
        self.queries * self.keys
    }
}

/// Masked multi-head attention of `q` [batch, queries, width] over `k`, `v` [batch, keys,
/// width] into `out` [batch, queries, width], with `scratch` of at least
/// [`AttentionShape::scratch_len`] values: [`crate::Tape::attention`], whose kernel it is.
pub fn attention(
    q: &[f32],
    k: &[f32],
    v: &[f32],
    shape: AttentionShape,
    mask: &Mask,
    scratch: &mut [f32],
    out: &mut [f32],
) {
    let AttentionShape { batch, queries, keys, width, heads } = shape;
    assert!(heads > 0 && width.is_multiple_of(heads), "{heads} heads for width {width}");
    assert_eq!(q.len(), batch * queries * width, "q");
    assert_eq!(out.len(), batch * queries * width, "out");
    assert!(k.len() == batch * keys * width && v.len() == k.len(), "k, v");
    assert!(scratch.len() >= shape.scratch_len(), "scratch");
    if let Mask::Additive(m) = mask {
        let dims = m.dims();
        assert!(dims == [queries, keys] || dims == [batch, queries, keys], "mask {dims:?}");
    }
    let dims = Dims { b: batch, tq: queries, tk: keys, d: width, dv: width, heads };
    attention::forward(q, k, v, mask, dims, &mut scratch[..shape.scratch_len()], out);
}

/// Weights of a GRU cell, as [`crate::GruInputs`] holds them: w_ih [in, 3·hidden],
/// w_hh [hidden, 3·hidden], biases [3·hidden], gate columns in the order (r, z, n).
#[derive(Clone, Copy, Debug)]
pub struct GruWeights<'a> {
    /// Input weights.
    pub w_ih: &'a Tensor,
    /// Recurrent weights.
    pub w_hh: &'a Tensor,
    /// Input bias.
    pub b_ih: &'a Tensor,
    /// Recurrent bias.
    pub b_hh: &'a Tensor,
}

/// One GRU step from input `x` [b, in] and state `h` [b, hidden] into `out` [b, hidden],
/// with `gx`, `gh` scratch of `b · 3 · hidden` values each: [`crate::Tape::gru_cell`].
pub fn gru_cell(x: &[f32], h: &[f32], w: GruWeights<'_>, gx: &mut [f32], gh: &mut [f32], out: &mut [f32]) {
    let hd = w.w_hh.dims()[0];
    assert_eq!(h.len(), out.len(), "h and out");
    matmul(x, w.w_ih, gx);
    matmul(h, w.w_hh, gh);
    add_broadcast(gx, w.b_ih.data());
    add_broadcast(gh, w.b_hh.data());
    gru_gates(hd, gx, gh, h, out, None);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gradcheck::randn;
    use crate::ops::gru::GruInputs;
    use crate::tape::Tape;

    #[test]
    fn buffers_grow_to_the_largest_request_and_keep_it() {
        let mut b = Buffer::default();
        b.take(10).fill(1.0);
        let cap = b.capacity();
        assert_eq!(b.take(4), &[1.0; 4]);
        assert_eq!(b.take(10).len(), 10);
        assert_eq!(b.capacity(), cap);
        assert!(b.take(11).len() == 11 && b.capacity() >= 11);
    }

    #[test]
    fn dense_kernels_equal_their_tape_ops() {
        let (x, w, b) = (randn(&[5, 3, 4], 1), randn(&[4, 6], 2), randn(&[6], 3));
        let mut t = Tape::no_grad();
        let (xv, wv, bv) = (t.constant(x.clone()), t.constant(w.clone()), t.constant(b.clone()));
        let y = t.linear(xv, wv, bv).unwrap();
        let mut out = vec![0.0; 5 * 3 * 6];
        linear(x.data(), &w, &b, &mut out);
        assert_eq!(out, t.value(y).data());
        let p = t.matmul(xv, wv).unwrap();
        matmul(x.data(), &w, &mut out[..5 * 3 * 6]);
        assert_eq!(out, t.value(p).data());
        linear(x.data(), &w, &b, &mut out);

        let (g, beta) = (randn(&[6], 4), randn(&[6], 5));
        let (gv, betav) = (t.constant(g.clone()), t.constant(beta.clone()));
        let n = t.layer_norm(y, gv, betav, 1e-5).unwrap();
        layer_norm(&mut out, &g, &beta, 1e-5);
        assert_eq!(out, t.value(n).data());

        let a = t.gelu(n);
        gelu(&mut out);
        assert_eq!(out, t.value(a).data());

        let pos = randn(&[3, 6], 6);
        let pv = t.constant(pos.clone());
        let s = t.add(a, pv).unwrap();
        add_broadcast(&mut out, pos.data());
        assert_eq!(out, t.value(s).data());
    }

    #[test]
    fn conv2d_equals_the_tape_op() {
        let (x, w, b) = (randn(&[2, 3, 9, 8], 1), randn(&[4, 3, 3, 2], 2), randn(&[4], 3));
        let cfg = Conv2dConfig { stride: (2, 1), padding: (1, 0) };
        let mut t = Tape::no_grad();
        let (xv, wv, bv) = (t.constant(x.clone()), t.constant(w.clone()), t.constant(b.clone()));
        let y = t.conv2d(xv, wv, Some(bv), cfg).unwrap();
        let y = t.relu(y);
        let (mut cols, mut out) = (Buffer::default(), Buffer::default());
        let dims = conv2d(x.data(), [2, 3, 9, 8], &w, Some(&b), cfg, &mut cols, &mut out);
        assert_eq!(dims, t.value(y).dims());
        let out = out.take(dims.iter().product());
        relu(out);
        assert_eq!(out, t.value(y).data());
    }

    #[test]
    fn attention_equals_the_tape_op_with_masks() {
        let shape = AttentionShape { batch: 3, queries: 2, keys: 5, width: 8, heads: 2 };
        let (q, k, v) = (randn(&[3, 2, 8], 1), randn(&[3, 5, 8], 2), randn(&[3, 5, 8], 3));
        let allowed: Vec<bool> = (0..10).map(|i| i % 5 <= 2 + i / 5).collect();
        for mask in [Mask::None, Mask::from_bool(&allowed, &[2, 5]).unwrap()] {
            let mut t = Tape::no_grad();
            let (qv, kv, vv) = (t.constant(q.clone()), t.constant(k.clone()), t.constant(v.clone()));
            let y = t.attention(qv, kv, vv, 2, &mask).unwrap();
            let mut out = vec![0.0; 3 * 2 * 8];
            let mut scratch = vec![0.0; shape.scratch_len() + 3];
            attention(q.data(), k.data(), v.data(), shape, &mask, &mut scratch, &mut out);
            assert_eq!(out, t.value(y).data());
        }
    }

    #[test]
    fn gru_cell_equals_the_tape_op() {
        let (b, i, hd) = (3, 4, 5);
        let ts = [
            randn(&[b, i], 1),
            randn(&[b, hd], 2),
            randn(&[i, 3 * hd], 3),
            randn(&[hd, 3 * hd], 4),
            randn(&[3 * hd], 5),
            randn(&[3 * hd], 6),
        ];
        let mut t = Tape::no_grad();
        let v: Vec<_> = ts.iter().map(|x| t.constant(x.clone())).collect();
        let y = t
            .gru_cell(GruInputs { x: v[0], h: v[1], w_ih: v[2], w_hh: v[3], b_ih: v[4], b_hh: v[5] })
            .unwrap();
        let w = GruWeights { w_ih: &ts[2], w_hh: &ts[3], b_ih: &ts[4], b_hh: &ts[5] };
        let (mut gx, mut gh, mut out) = (vec![0.0; b * 3 * hd], vec![0.0; b * 3 * hd], vec![0.0; b * hd]);
        gru_cell(ts[0].data(), ts[1].data(), w, &mut gx, &mut gh, &mut out);
        assert_eq!(out, t.value(y).data());
    }
}
