//! The one door to faer's matrix product. Every product in the crate (dense layers,
//! attention, im2col convolution, GRU) goes through [`gemm`] on row-major views of our own
//! buffers, sequentially (`Par::Seq`): parallelism belongs to the caller, over the batch.
//!
//! A *view* is (slice, rows, cols, row stride, transposed?): row-major storage whose element
//! (i, j) sits at `i * stride + j`; `transposed` reads it as its transpose without copying.
//!
//! Two kinds of product do not go to faer as they come, both weight gradients `Xᵀ G` (X
//! [rows, m] read transposed, G [rows, n] as stored) over [`WIDE_MIN_ROWS`] rows or more:
//! - up to [`deep::MAX_WIDTH`] columns of G (every MAST layer's), [`deep`]'s loop sums the
//!   rows' outer products in place, without faer's copies of both operands;
//! - wider, with m ≥ [`WIDE_TRANSPOSED`], the product is computed as `(Gᵀ X)ᵀ` into a
//!   scratch block and added transposed: on an X that is not in cache (as in backward, long
//!   after the forward pass made it) faer ran a 598 × 64 gradient at ~45–50 GFLOP/s in the
//!   first form and ~90 in the second (`cargo run --release -p mastavn-nn --example
//!   gemm_peak`, the "weight gradient" rows; such gradients now take the deep loop, and
//!   for G wider than 256, which only AV-Nav has, the two are not measured against each
//!   other).
//!
//! Accumulated products `dst += α·A·B` with A as stored, a depth of at most
//! [`tall::MAX_DEPTH`] and at least [`tall::MIN_ROWS`] rows (a dense layer's input gradient
//! `dX += G Wᵀ`, Wᵀ packed as stored first) run on [`tall`]'s loop, faer's bits without
//! faer's copies; the dense layer's forward product takes it too, through
//! `kernels::matmul`.
//!
//! Neither over fewer rows: a product over a few rows (a GRU's weight gradient of one step,
//! 8 rows of 1024 × 1536) is cheaper on faer than copying its output once more (AV-Nav's
//! step-by-step GRU backward spent 38% of its learner's time in that copy; `perf` on
//! `learner/examples/learn_fixed.rs`).

pub(crate) mod deep;
pub(crate) mod lanes;
pub(crate) mod small;
pub(crate) mod tall;

use std::cell::RefCell;

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};

/// `Xᵀ G` products whose output has at least this many rows run as `(Gᵀ X)ᵀ`.
pub(crate) const WIDE_TRANSPOSED: usize = 384;

/// ... when X has at least this many rows (the product's depth): below it the product costs
/// fewer than 2·64 flops per output element, about what the transposed copy of that element
/// costs. [`deep::MIN_DEPTH`] is the same bound.
pub(crate) const WIDE_MIN_ROWS: usize = deep::MIN_DEPTH;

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

    /// Rows of the matrix as read (after the optional transpose).
    fn out_rows(&self) -> usize {
        if self.trans {
            self.cols
        } else {
            self.rows
        }
    }

    /// Columns of the matrix as read.
    fn out_cols(&self) -> usize {
        if self.trans {
            self.rows
        } else {
            self.cols
        }
    }

    /// Whether every element as stored (`rows × cols` at row stride `stride`, at least one
    /// row) is inside the data.
    fn fits(&self) -> bool {
        self.stride >= self.cols && self.data.len() >= (self.rows - 1) * self.stride + self.cols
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
    let (m, n) = (a.out_rows(), b.out_cols());
    debug_assert_eq!(a.out_cols(), b.out_rows(), "gemm inner dimensions");
    if deep::try_gemm(dst, dst_stride, accumulate, a, b, alpha) {
        return;
    }
    if accumulate && PACK.with_borrow_mut(|pack| tall::try_accumulate(dst, dst_stride, a, b, alpha, pack)) {
        return;
    }
    if a.trans && !b.trans && m >= WIDE_TRANSPOSED && a.out_cols() >= WIDE_MIN_ROWS {
        SCRATCH.with_borrow_mut(|t| {
            t.clear();
            t.resize(n * m, 0.0);
            faer_gemm(t, m, false, b.t(), a.t(), alpha);
            add_transposed(dst, dst_stride, accumulate, t, n, m);
        });
        return;
    }
    faer_gemm(dst, dst_stride, accumulate, a, b, alpha);
}

/// Side of the square tiles [`add_transposed`] copies: a tile's `TILE` source rows and
/// `TILE` destination rows stay in L1 while it is copied.
const TILE: usize = 32;

/// `dst[i, j] = t[j, i]` (or `+=` when `accumulate`) for the `n × m` row-major `t` and
/// the `m × n` block `dst` at row stride `dst_stride`, tile by tile: read down a column of
/// a wide `t` one element at a time, every element is a cache line of its own.
fn add_transposed(dst: &mut [f32], dst_stride: usize, accumulate: bool, t: &[f32], n: usize, m: usize) {
    for i0 in (0..m).step_by(TILE) {
        let i1 = (i0 + TILE).min(m);
        for j0 in (0..n).step_by(TILE) {
            let j1 = (j0 + TILE).min(n);
            for i in i0..i1 {
                let row = &mut dst[i * dst_stride + j0..i * dst_stride + j1];
                let col = t[j0 * m + i..].iter().step_by(m);
                if accumulate {
                    row.iter_mut().zip(col).for_each(|(d, &v)| *d += v);
                } else {
                    row.iter_mut().zip(col).for_each(|(d, &v)| *d = v);
                }
            }
        }
    }
}

thread_local! {
    /// The transposed block of a wide weight gradient, reused across calls.
    static SCRATCH: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
    /// A transposed right operand of [`tall`]'s loop (a layer's weights) packed as stored.
    static PACK: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

/// [`gemm`]'s product exactly as faer computes it: the small ones (nano-gemm's sizes, and up to
/// 32 rows and columns) through [`small`]'s loop (the same bits without the per-call cost), the rest
/// on faer.
pub(crate) fn faer_gemm(
    dst: &mut [f32],
    dst_stride: usize,
    accumulate: bool,
    a: View<'_>,
    b: View<'_>,
    alpha: f32,
) {
    if !small::try_gemm(dst, dst_stride, accumulate, a, b, alpha) {
        faer_matmul(dst, dst_stride, accumulate, a, b, alpha);
    }
}

/// The product on faer itself.
pub(crate) fn faer_matmul(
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

/// Operand values for the loops' tests against faer.
#[cfg(test)]
pub(crate) mod testing {
    /// Deterministic values in [−1.5, 1.5), varied by `seed`.
    pub(crate) fn values(len: usize, seed: u64) -> Vec<f32> {
        values_with(len, seed, |_| None)
    }

    /// [`values`], but `special(state)` replaces a value where it returns one (the state is
    /// the generator's 64 bits for that value).
    pub(crate) fn values_with(len: usize, seed: u64, special: impl Fn(u64) -> Option<f32>) -> Vec<f32> {
        let mut s = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
        (0..len)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                special(s).unwrap_or(((s >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * 3.0)
            })
            .collect()
    }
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

    #[test]
    fn weight_gradients_take_their_forms_and_match_loops() {
        // X [rows, m] read transposed times G [rows, n], m at and past the wide threshold,
        // into a strided dst whose spare columns must stay untouched; set and accumulate,
        // alpha ≠ 1; n within the deep loop's bound and past it (the transposed form, its
        // last tile partial); rows below and at the depth either form needs.
        for (rows, m, n) in [7, WIDE_MIN_ROWS, WIDE_MIN_ROWS + 3].into_iter().flat_map(|rows| {
            [WIDE_TRANSPOSED - 1, WIDE_TRANSPOSED, WIDE_TRANSPOSED + 5]
                .into_iter()
                .flat_map(move |m| [(rows, m, 3), (rows, m, deep::MAX_WIDTH + 2 * TILE + 6)])
        }) {
            let x: Vec<f32> = (0..rows * m).map(|i| ((i * 37 % 101) as f32 - 50.0) * 0.01).collect();
            let g: Vec<f32> = (0..rows * n).map(|i| ((i * 53 % 97) as f32 - 48.0) * 0.1).collect();
            for accumulate in [false, true] {
                let stride = n + 2;
                let mut dst = vec![0.5f32; m * stride];
                gemm(&mut dst, stride, accumulate, View::new(&x, rows, m).t(), View::new(&g, rows, n), -1.5);
                for i in 0..m {
                    for j in 0..n {
                        let s: f32 = (0..rows).map(|r| x[r * m + i] * g[r * n + j]).sum();
                        let want = if accumulate { 0.5 - 1.5 * s } else { -1.5 * s };
                        let got = dst[i * stride + j];
                        assert!(
                            (got - want).abs() < 1e-5 * (1.0 + want.abs()),
                            "rows {rows} m {m} n {n} ({i},{j}): {got} vs {want}"
                        );
                    }
                    assert_eq!(
                        &dst[i * stride + n..(i + 1) * stride],
                        &[0.5, 0.5],
                        "rows {rows} m {m} row {i}"
                    );
                }
            }
        }
    }
}
