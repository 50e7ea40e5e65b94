//! The dense layer's forward product, `Y = bias + X·W` with X [m, k] and W [k, n] as stored,
//! bit for bit what faer computes from bias rows it accumulates onto, without those rows;
//! and, on the same loop, accumulated products `Y += α·X·W` (backward's `dX += G Wᵀ`, the
//! weights packed as stored first), faer's bits too.
//!
//! A dense layer's output over a training minibatch is tens of MB (the audio encoder's 64 →
//! 256 MLP layer over one replica learner thread's part: 30,720 token rows of 256 values,
//! 31 MB), past the caches. Written as m copies of the bias that faer then reads back and
//! adds its product to, it crosses memory three times; here each register tile of Y (6 rows
//! by up to 4 vectors of columns) sums its products over the whole depth in registers, adds
//! the bias from L1 and is stored once, into memory that need not be initialised. X's rows
//! are read in place (a strip of 6 stays in L1 while every tile across Y's columns takes
//! its turn), W's rows as vectors.
//!
//! Each element's arithmetic is that of faer's own kernels (`small`'s header): from +0
//! with an fma for every k in order, then `y = bias + acc`, one rounding, which is faer's
//! `dst + α·acc` with α = 1 on a destination holding the bias. faer splits no depth of up
//! to [`MAX_DEPTH`], so the loop takes only those, and only those of [`MIN_ROWS`] rows or
//! more; it leaves to faer (and [`super::small`]) the rest, and the products faer runs
//! through nano-gemm or its matrix-vector code. `tests` hold every build to faer's bits
//! over a grid of shapes, MAST's among them.

use super::lanes::Isa;
use super::View;

/// The deepest product taken here. faer's (private-gemm-x86 0.1's) depth blocks are
/// `min(depth, 512)` on every CPU, so it sums each element in one chain up to 512, and the
/// loop gives its bits there too; but past 64 the product's arithmetic, not the bias rows'
/// traffic, bounds it, and the loop was no faster than faer on MAST's 256- and 338-deep
/// layers (0.9–1.04×, `examples/gemm_peak.rs`'s dense rows with the bound raised).
pub(crate) const MAX_DEPTH: usize = 64;

/// The fewest rows of Y a product taken here has: on fewer (the smoke preset's minibatch,
/// the decoder's and GRU's per-step products) faer ran the learner faster
/// (`learner/examples/learn_fixed.rs 12 smoke`, three interleaved rounds: 2,228–2,606
/// agent-steps/s with every product taken, 2,343–3,278 from 1,024 rows, 2,967–3,372 with
/// none), where the replica preset's encoders (16,384 rows and more per learner thread)
/// gained (`learn_fixed 4 replica`: 1,825–2,033 from 1,024 rows, 1,530–1,696 with none).
pub(crate) const MIN_ROWS: usize = 1024;

/// Rows of Y per register tile.
const TILE_ROWS: usize = 6;

/// Strips of rows ahead of the one being computed that the loop asks the cache for X's
/// rows: the hardware prefetchers left the tiles waiting on X (`perf annotate` of
/// `learner/examples/learn_fixed.rs`).
const PREFETCH_STRIPS: usize = 2;

/// faer's bound on M·N·K for nano-gemm (`NANO_GEMM_THRESHOLD`, 16³).
const NANO_LIMIT: usize = 16 * 16 * 16;

/// Whether `bias + a·b` is a product the loop takes: both operands as stored, a depth of 2
/// to [`MAX_DEPTH`], at least [`MIN_ROWS`] rows (so past the small loop's sizes) and 2
/// columns, past nano-gemm's sizes.
pub(crate) fn takes(a: &View<'_>, b: &View<'_>) -> bool {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    m >= MIN_ROWS
        && !a.trans
        && !b.trans
        && b.rows == k
        && (2..=MAX_DEPTH).contains(&k)
        && n >= 2
        && m * n * k > NANO_LIMIT
}

/// Writes `dst[i·n + j] = bias[j] + Σ_k a[i, k]·b[k, j]` for the `m × n` output (row stride
/// n) when the loop [`takes`] the product and this CPU runs it (its widest build), and
/// returns true; returns false, having written nothing, otherwise.
///
/// # Safety
///
/// `dst` is valid for writes of `a.rows × b.cols` floats; it need not be initialised, and
/// is when this returns true.
pub(crate) unsafe fn try_bias_product(dst: *mut f32, bias: &[f32], a: View<'_>, b: View<'_>) -> bool {
    // SAFETY: the caller's contract, passed on.
    takes(&a, &b) && Isa::best().is_some_and(|isa| unsafe { run(isa, dst, bias, a, b) })
}

/// [`try_bias_product`] on the loop built for `isa`, which this CPU must run (one of
/// [`Isa::available`]; panics otherwise), into an initialised `dst`.
#[cfg(test)]
pub(crate) fn try_bias_product_on(isa: Isa, dst: &mut [f32], bias: &[f32], a: View<'_>, b: View<'_>) -> bool {
    assert!(Isa::available().contains(&isa), "tall gemm: {isa:?} is not available on this CPU");
    assert!(dst.len() >= a.rows * b.cols, "gemm output past its data");
    // SAFETY: `dst` holds the output, just checked.
    unsafe { run(isa, dst.as_mut_ptr(), bias, a, b) }
}

/// [`try_bias_product`] for an `isa` the caller has checked this CPU runs.
///
/// # Safety
///
/// As [`try_bias_product`].
unsafe fn run(isa: Isa, dst: *mut f32, bias: &[f32], a: View<'_>, b: View<'_>) -> bool {
    if !takes(&a, &b) {
        return false;
    }
    let (m, k, n) = (a.rows, a.cols, b.cols);
    assert_eq!(bias.len(), n, "one bias per output column");
    #[cfg(target_arch = "x86_64")]
    {
        assert!(a.fits() && b.fits(), "gemm operand view past its data");
        let s = Shape { m, k, n, xs: a.stride, ws: b.stride, ds: n, starts: 0, alpha: 1.0 };
        // SAFETY: the ISA's features are present (the callers' check: `Isa::best` or
        // `Isa::available`); every index the loop reads lies inside the views and the bias
        // just checked, and every one it writes inside the caller's m × n output (the last
        // vector of a row masked past n).
        unsafe {
            match isa {
                Isa::Avx512 => avx512::product(s, dst, a.data.as_ptr(), b.data.as_ptr(), bias.as_ptr()),
                Isa::Avx2 => avx2::product(s, dst, a.data.as_ptr(), b.data.as_ptr(), bias.as_ptr()),
            }
        };
        true
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = (isa, dst, m, k, n);
        false
    }
}

/// `dst += alpha·a·b` into the `m × n` block `dst` at row stride `dst_stride` (faer's
/// accumulating form, `dst + α·acc`, the same bits), `b` read as its transpose when it is
/// a transposed view (packed row-major into `pack` first: a layer's weights, k × n), when
/// the loop [`takes`] the product as stored and this CPU runs it; returns false, having
/// touched nothing, otherwise.
pub(crate) fn try_accumulate(
    dst: &mut [f32],
    dst_stride: usize,
    a: View<'_>,
    b: View<'_>,
    alpha: f32,
    pack: &mut Vec<f32>,
) -> bool {
    let (k, n) = (b.out_rows(), b.out_cols());
    let probe = View { trans: false, rows: k, cols: n, stride: n, data: b.data };
    if !takes(&a, &probe) {
        return false;
    }
    let Some(isa) = Isa::best() else { return false };
    assert!(a.fits() && b.fits(), "gemm operand view past its data");
    let m = a.rows;
    assert!(dst_stride >= n && dst.len() >= (m - 1) * dst_stride + n, "gemm output past its data");
    let (w, ws) = if b.trans {
        pack.clear();
        pack.extend((0..k).flat_map(|kk| (0..n).map(move |j| b.data[j * b.stride + kk])));
        (&pack[..], n)
    } else {
        (b.data, b.stride)
    };
    #[cfg(target_arch = "x86_64")]
    {
        let s = Shape { m, k, n, xs: a.stride, ws, ds: dst_stride, starts: dst_stride, alpha };
        let d = dst.as_mut_ptr();
        // SAFETY: the ISA's features are present (`Isa::best`); every index the loop reads
        // lies inside `a`, the k × n weights at `w` (row stride `ws`) and `dst`, checked
        // above, and every one it writes inside `dst` (the last vector of a row masked past
        // n), which is also what the sums are added to.
        unsafe {
            match isa {
                Isa::Avx512 => avx512::product(s, d, a.data.as_ptr(), w.as_ptr(), d),
                Isa::Avx2 => avx2::product(s, d, a.data.as_ptr(), w.as_ptr(), d),
            }
        };
        true
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = (isa, dst, m, k, n);
        false
    }
}

/// The product's sizes, row strides and α: X [m, k] at `xs`, W [k, n] at `ws`, Y [m, n] at
/// `ds`.
#[derive(Clone, Copy)]
struct Shape {
    m: usize,
    k: usize,
    n: usize,
    xs: usize,
    ws: usize,
    /// Y's row stride.
    ds: usize,
    /// The row stride of what the sums are added to: 0 for bias rows, `ds` for Y itself.
    starts: usize,
    alpha: f32,
}

/// The loop, generic over the vector it runs on and the widest tile (`CMAX` vectors of
/// columns) its registers hold.
#[cfg(target_arch = "x86_64")]
mod tiles {
    use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};

    use super::{Shape, PREFETCH_STRIPS};
    use crate::gemm::lanes::Lanes;

    /// The whole product: for each strip of `RMAX` rows of Y, every tile of up to `CMAX`
    /// vectors across its columns; `start` is what the sums are added to (row stride
    /// `s.starts`).
    #[inline(always)]
    pub(super) unsafe fn product<V: Lanes, const RMAX: usize, const CMAX: usize>(
        s: Shape,
        dst: *mut f32,
        x: *const f32,
        w: *const f32,
        start: *const f32,
    ) {
        // SAFETY: the caller holds `V`'s features, `x`, `w` and `start` are valid for the
        // views `s` describes and `dst` for the m × n output at row stride `s.ds`; each tile
        // reads and writes inside them, its last vector masked past n.
        unsafe {
            let full = s.n / V::L;
            let tail = s.n % V::L;
            let mut i = 0;
            while i < s.m {
                let rr = (s.m - i).min(RMAX);
                let (d, xp, sp) = (dst.add(i * s.ds), x.add(i * s.xs), start.add(i * s.starts));
                // A hint only: an address past X's data is not read and does not fault.
                let ahead = xp.wrapping_add(PREFETCH_STRIPS * RMAX * s.xs);
                for r in 0..RMAX {
                    for line in (0..s.k).step_by(16) {
                        _mm_prefetch::<_MM_HINT_T0>(ahead.wrapping_add(r * s.xs + line).cast());
                    }
                }
                // Whole vectors CMAX at a time (no masks: on AVX2 a mask takes a vector
                // register of the sixteen), then the last, partial one alone.
                let mut v = 0;
                while v < full {
                    let c = (full - v).min(CMAX);
                    let (d, wp, spv) = (d.add(v * V::L), w.add(v * V::L), sp.add(v * V::L));
                    match c {
                        4 => rows_of::<V, 4>(rr, s, d, xp, wp, spv, None),
                        3 => rows_of::<V, 3>(rr, s, d, xp, wp, spv, None),
                        2 => rows_of::<V, 2>(rr, s, d, xp, wp, spv, None),
                        _ => rows_of::<V, 1>(rr, s, d, xp, wp, spv, None),
                    }
                    v += c;
                }
                if tail != 0 {
                    let o = full * V::L;
                    let mask = Some(V::tail_mask(tail));
                    rows_of::<V, 1>(rr, s, d.add(o), xp, w.add(o), sp.add(o), mask);
                }
                i += rr;
            }
        }
    }

    /// A tile of `rr` (1 to [`super::TILE_ROWS`]) rows by `C` vectors; `last` masks its
    /// last vector.
    #[inline(always)]
    unsafe fn rows_of<V: Lanes, const C: usize>(
        rr: usize,
        s: Shape,
        dst: *mut f32,
        x: *const f32,
        w: *const f32,
        start: *const f32,
        last: Option<V::Mask>,
    ) {
        // SAFETY: `product`'s contract, passed on.
        unsafe {
            match rr {
                6 => tile::<V, 6, C>(s, dst, x, w, start, last),
                5 => tile::<V, 5, C>(s, dst, x, w, start, last),
                4 => tile::<V, 4, C>(s, dst, x, w, start, last),
                3 => tile::<V, 3, C>(s, dst, x, w, start, last),
                2 => tile::<V, 2, C>(s, dst, x, w, start, last),
                _ => tile::<V, 1, C>(s, dst, x, w, start, last),
            }
        }
    }

    /// One tile: `RR` rows of Y at `dst` (X's rows from `x`), `C` vectors of its columns
    /// (W's from `w`), summed over the whole depth, then `y = start + α·sum`.
    #[inline(always)]
    unsafe fn tile<V: Lanes, const RR: usize, const C: usize>(
        s: Shape,
        dst: *mut f32,
        x: *const f32,
        w: *const f32,
        start: *const f32,
        last: Option<V::Mask>,
    ) {
        // SAFETY: `product`'s contract: the RR rows of k values at `x`, the k rows of C
        // vectors at `w`, the RR rows of C vectors at `start` and at `dst` lie inside the
        // views and the output, the last vector's lanes past n masked.
        unsafe {
            let masks: [Option<V::Mask>; C] = std::array::from_fn(|c| if c + 1 == C { last } else { None });
            let mut acc = [[V::zero(); C]; RR];
            for kk in 0..s.k {
                let wr = w.add(kk * s.ws);
                let wv: [V; C] = std::array::from_fn(|c| V::load(wr.add(c * V::L), masks[c]));
                for (ii, acc) in acc.iter_mut().enumerate() {
                    let xv = V::splat(*x.add(ii * s.xs + kk));
                    for c in 0..C {
                        acc[c] = V::fma(wv[c], xv, acc[c]);
                    }
                }
            }
            let al = V::splat(s.alpha);
            for (ii, acc) in acc.iter().enumerate() {
                for c in 0..C {
                    let sv = V::load(start.add(ii * s.starts + c * V::L), masks[c]);
                    V::store(dst.add(ii * s.ds + c * V::L), V::add(sv, V::mul(al, acc[c])), masks[c]);
                }
            }
        }
    }
}

/// The AVX2 build: 8 lanes, tiles of 6 rows by 2 vectors (12 accumulators of 16 registers).
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::__m256;

    use super::{tiles, Shape, TILE_ROWS};

    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn product(s: Shape, dst: *mut f32, x: *const f32, w: *const f32, start: *const f32) {
        // SAFETY: this function's features are `__m256`'s, and the views are the caller's contract.
        unsafe { tiles::product::<__m256, TILE_ROWS, 2>(s, dst, x, w, start) }
    }
}

/// The AVX-512 build: 16 lanes, tiles of 6 rows by 4 vectors (24 accumulators of 32
/// registers), so a 64-wide layer is one tile across.
#[cfg(target_arch = "x86_64")]
mod avx512 {
    use std::arch::x86_64::__m512;

    use super::{tiles, Shape, TILE_ROWS};

    #[target_feature(enable = "avx512f,avx2,fma")]
    pub(super) unsafe fn product(s: Shape, dst: *mut f32, x: *const f32, w: *const f32, start: *const f32) {
        // SAFETY: this function's features are `__m512`'s, and the views are the caller's contract.
        unsafe { tiles::product::<__m512, TILE_ROWS, 4>(s, dst, x, w, start) }
    }
}

#[cfg(test)]
mod tests {
    use super::super::faer_matmul;
    use super::super::testing::values;
    use super::*;

    /// Bias rows accumulated onto by faer, and the loop on every build the CPU runs, give
    /// the same bits; X and W inside wider rows.
    fn check(m: usize, k: usize, n: usize, seed: u64) {
        let (xs, ws) = (k + 3, n + 5);
        let (x, w, bias) = (values(m * xs, seed), values(k * ws, seed + 1), values(n, seed + 2));
        let (a, b) = (View::strided(&x, m, k, xs), View::strided(&w, k, n, ws));
        assert!(takes(&a, &b), "{m}x{k}x{n} is taken");
        let mut faer: Vec<f32> = bias.repeat(m);
        faer_matmul(&mut faer, n, true, a, b, 1.0);
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for &isa in Isa::available() {
            let mut ours = vec![f32::NAN; m * n];
            assert!(try_bias_product_on(isa, &mut ours, &bias, a, b), "{isa:?} taken");
            assert_eq!(bits(&ours), bits(&faer), "{isa:?} {m}x{k}x{n}");
        }
    }

    #[test]
    fn bias_products_are_faers_bits_on_every_build() {
        // MAST's layers over a minibatch's token rows (64 → 192, 64, 256) and a few rows,
        // every tile height and width with masked tails, the depth's bounds.
        for (m, k, n) in [
            (4_700, 64, 192),
            (4_700, 64, 64),
            (4_701, 64, 256),
            (1_027, 64, 4),
            (1_024, 64, 64),
            (1_025, 2, 1_000),
            (1_028, 63, 33),
            (1_029, 17, 70),
            (1_031, 64, 40),
            (1_030, 5, 2),
        ] {
            check(m, k, n, (m * 7 + k * 3 + n) as u64);
        }
    }

    /// `dst += α·a·b` as faer accumulates it and on the loop: the same bits, with `b` as
    /// stored and read transposed (a layer's weights in backward), into a wider block whose
    /// spare columns stay untouched.
    #[test]
    fn accumulated_products_are_faers_bits() {
        for (m, k, n) in
            [(4_700, 64, 64), (3_001, 64, 256), (1_028, 63, 33), (1_025, 2, 1_000), (1_029, 17, 70)]
        {
            let (xs, ds) = (k + 3, n + 2);
            let x = values(m * xs, (m + k) as u64);
            let w = values(k * n, (k + n) as u64);
            let a = View::strided(&x, m, k, xs);
            for (trans, alpha) in [(false, 1.0f32), (true, 1.0), (true, -0.7)] {
                // W as stored [k, n], or its transpose stored [n, k] and read transposed.
                let wt: Vec<f32> = (0..n * k).map(|i| w[(i % k) * n + i / k]).collect();
                let b = if trans { View::new(&wt, n, k).t() } else { View::new(&w, k, n) };
                let start = values(m * ds, 9);
                let mut faer = start.clone();
                faer_matmul(&mut faer, ds, true, a, b, alpha);
                let mut ours = start.clone();
                assert!(try_accumulate(&mut ours, ds, a, b, alpha, &mut Vec::new()), "{m}x{k}x{n} taken");
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&ours), bits(&faer), "{m}x{k}x{n} transposed {trans} alpha {alpha}");
            }
        }
    }

    #[test]
    fn only_shallow_products_as_stored_past_the_small_sizes_are_taken() {
        let d = values(65 * MIN_ROWS, 5);
        let v = |rows: usize, cols: usize| View::new(&d[..rows * cols], rows, cols);
        assert!(takes(&v(MIN_ROWS, 64), &v(64, 64)));
        assert!(!takes(&v(MIN_ROWS - 1, 64), &v(64, 64)), "fewer rows than the bound");
        assert!(!takes(&v(MIN_ROWS, 65), &v(65, 64)), "deeper than the bound");
        assert!(!takes(&v(MIN_ROWS, 1), &v(1, 64)), "a rank-one update");
        assert!(!takes(&v(MIN_ROWS, 64), &v(64, 1)), "a matrix-vector product");
        assert!(!takes(&v(16, 16), &v(16, 16)), "nano-gemm's");
        assert!(!takes(&v(64, MIN_ROWS).t(), &v(64, 64)), "X read transposed");
        assert!(!takes(&v(MIN_ROWS, 64), &v(64, 64).t()), "W read transposed");
        let mut out = vec![1.0f32; 64 * 64];
        // SAFETY: `out` holds the 16 × 16 output.
        assert!(!unsafe { try_bias_product(out.as_mut_ptr(), &[0.0; 16], v(16, 16), v(16, 16)) });
        assert!(out.iter().all(|&x| x == 1.0), "nothing written");
    }
}
