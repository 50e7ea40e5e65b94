//! The dense layer's product and the shape helper of batched products.

use crate::gemm::{gemm, tall, View};
use crate::shape::Shape;
use crate::tensor::Tensor;

/// Leading batch count, m, k of a [.., m, k] shape of rank ≥ 2.
pub(crate) fn batch_dims(s: Shape) -> (usize, usize, usize) {
    let d = s.dims();
    let r = d.len();
    (d[..r - 2].iter().product(), d[r - 2], d[r - 1])
}

/// [`Tape::linear`]'s value, x [m, k] · w [k, n] + b [n], in a new buffer: written once by
/// the dense layer's own loop ([`tall`]) where it takes the product, else as m copies of the
/// bias that faer accumulates the product onto (the same bits either way).
pub(crate) fn linear_rows(x: &[f32], m: usize, w: &Tensor, b: &[f32]) -> Vec<f32> {
    let (k, n) = (w.dims()[0], w.dims()[1]);
    let (xv, wv) = (View::new(x, m, k), View::new(w.data(), k, n));
    let mut out = Vec::with_capacity(m * n);
    // SAFETY: `out` has room for the m × n output, which the loop writes whole when it
    // takes the product.
    if unsafe { tall::try_bias_product(out.as_mut_ptr(), b, xv, wv) } {
        // SAFETY: every one of the m × n floats was just written.
        unsafe { out.set_len(m * n) };
        return out;
    }
    // `repeat` copies without zeroing first.
    let mut out = b.repeat(m);
    gemm(&mut out, n, true, xv, wv, 1.0);
    out
}

/// [`linear_rows`] into `out` [m, n]: the dense layer of inference.
pub(crate) fn linear_into(x: &[f32], m: usize, w: &Tensor, b: &[f32], out: &mut [f32]) {
    let (k, n) = (w.dims()[0], w.dims()[1]);
    assert_eq!(out.len(), m * n, "output size");
    let (xv, wv) = (View::new(x, m, k), View::new(w.data(), k, n));
    // SAFETY: `out` holds the m × n output.
    if unsafe { tall::try_bias_product(out.as_mut_ptr(), b, xv, wv) } {
        return;
    }
    linear_on_faer(x, m, w, b, out);
}

/// [`linear_into`] as faer computes it whatever the shape: `out` [m, n] set to m copies of
/// the bias, the product accumulated onto them (the same bits as the dense layer's loop).
pub(crate) fn linear_on_faer(x: &[f32], m: usize, w: &Tensor, b: &[f32], out: &mut [f32]) {
    let (k, n) = (w.dims()[0], w.dims()[1]);
    for row in out.chunks_exact_mut(n) {
        row.copy_from_slice(b);
    }
    gemm(out, n, true, View::new(x, m, k), View::new(w.data(), k, n), 1.0);
}
