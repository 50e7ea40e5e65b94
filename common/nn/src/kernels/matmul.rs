//! The product half of the dense layer and the shape helper of batched products.

use crate::gemm::{gemm, View};
use crate::shape::Shape;
use crate::tensor::Tensor;

/// Leading batch count, m, k of a [.., m, k] shape of rank ≥ 2.
pub(crate) fn batch_dims(s: Shape) -> (usize, usize, usize) {
    let d = s.dims();
    let r = d.len();
    (d[..r - 2].iter().product(), d[r - 2], d[r - 1])
}

/// The product half of [`Tape::linear`] and of its inference twin: adds x [m, k] · w [k, n]
/// onto `out` [m, n], which holds m copies of the bias.
pub(crate) fn linear_accumulate(x: &[f32], m: usize, w: &Tensor, out: &mut [f32]) {
    let (k, n) = (w.dims()[0], w.dims()[1]);
    gemm(out, n, true, View::new(x, m, k), View::new(w.data(), k, n), 1.0);
}
