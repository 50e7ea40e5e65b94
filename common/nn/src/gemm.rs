//! The one door to faer's matrix product. Every product in the crate (dense layers,
//! attention, im2col convolution, GRU) goes through [`gemm`] on row-major views of our own
//! buffers, sequentially (`Par::Seq`): parallelism belongs to the caller, over the batch.
//!
//! A *view* is (slice, rows, cols, row stride, transposed?): row-major storage whose element
//! (i, j) sits at `i * stride + j`; `transposed` reads it as its transpose without copying.

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};

/// A read-only row-major matrix view, optionally read transposed.
#[derive(Clone, Copy)]
pub(crate) struct View<'a> {
    pub data: &'a [f32],
    pub rows: usize,
    pub cols: usize,
    pub stride: usize,
    pub trans: bool,
}

impl<'a> View<'a> {
    /// A dense row-major `rows x cols` matrix.
    pub fn new(data: &'a [f32], rows: usize, cols: usize) -> Self {
        View { data, rows, cols, stride: cols, trans: false }
    }

    /// A row-major matrix whose rows are `stride` apart (a column block of a wider matrix).
    pub fn strided(data: &'a [f32], rows: usize, cols: usize, stride: usize) -> Self {
        View { data, rows, cols, stride, trans: false }
    }

    /// The same storage read as its transpose.
    pub fn t(self) -> Self {
        View { trans: !self.trans, ..self }
    }

    fn as_faer(&self) -> MatRef<'a, f32> {
        let m = MatRef::from_row_major_slice_with_stride(self.data, self.rows, self.cols, self.stride);
        if self.trans {
            m.transpose()
        } else {
            m
        }
    }
}

/// `dst = alpha * a * b` (`accumulate == false`) or `dst += alpha * a * b`, where `dst` is a
/// row-major `m x n` block with row stride `dst_stride`.
pub(crate) fn gemm(
    dst: &mut [f32],
    dst_stride: usize,
    accumulate: bool,
    a: View<'_>,
    b: View<'_>,
    alpha: f32,
) {
    let a = a.as_faer();
    let b = b.as_faer();
    let (m, n) = (a.nrows(), b.ncols());
    debug_assert_eq!(a.ncols(), b.nrows(), "gemm inner dimensions");
    // Not `MatMut::from_row_major_slice_with_stride_mut`: in faer 0.24.4 it passes the
    // strides swapped (a column-major view); the test below pins this workaround.
    let dst = MatMut::from_column_major_slice_with_stride_mut(dst, n, m, dst_stride).transpose_mut();
    let accum = if accumulate { Accum::Add } else { Accum::Replace };
    matmul(dst, accum, a, b, alpha, Par::Seq);
    clear_upper_simd_state();
}

/// faer's x86 kernels (AVX2/AVX-512) can return with the upper halves of the vector
/// registers dirty; every later SSE instruction in code built for the baseline target (this
/// crate's elementwise loops, libm's exp) then pays a state-transition penalty, measured
/// here at 20x on softmax. `vzeroupper` clears that state.
#[inline]
fn clear_upper_simd_state() {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx") {
            // SAFETY: the instruction exists on every CPU with AVX, checked just above, and
            // only zeroes register halves that no live Rust value occupies across this call.
            unsafe { vzeroupper() }
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn vzeroupper() {
    std::arch::x86_64::_mm256_zeroupper();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strided_transposed_product_into_strided_dst_matches_loops() {
        // a: 2x3 stored inside a 2x5 buffer; b^T stored as 4x3.
        let a_buf = [1., 2., 3., 9., 9., 4., 5., 6., 9., 9.];
        let bt = [1., 0., 2., 0., 1., 0., 3., 1., 1., -1., 2., 0.];
        // dst: 2x4 inside a 2x6 buffer; the two spare columns must stay untouched.
        let mut dst = [1.0f32; 12];
        gemm(&mut dst, 6, true, View::strided(&a_buf, 2, 3, 5), View::new(&bt, 4, 3).t(), 2.0);
        for i in 0..2 {
            for j in 0..4 {
                let s: f32 = (0..3).map(|k| a_buf[i * 5 + k] * bt[j * 3 + k]).sum();
                assert_eq!(dst[i * 6 + j], 1.0 + 2.0 * s, "({i},{j})");
            }
            assert_eq!(&dst[i * 6 + 4..i * 6 + 6], &[1.0, 1.0]);
        }
    }
}
