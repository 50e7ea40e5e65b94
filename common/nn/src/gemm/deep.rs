//! Weight gradients over many rows, `dW = α·Xᵀ G` (or `dW += α·Xᵀ G`) with X [rows, m]
//! and G [rows, n] row-major, as a dense layer's backward forms them: row r of the batch
//! adds the outer product of X's row r and G's row r to every element of dW.
//!
//! Backward reaches these operands long after the forward pass made them, out of cache;
//! there faer ran MAST's at 55–130 GFLOP/s, the 7,680 × 338 audio patch embedding's the
//! slowest, against 170–180 for the tall products of the same layers (Zen 5,
//! `examples/gemm_peak.rs`, its "weight gradient" rows). The loop here reads them in
//! place: a register tile of dW (6 rows of X's columns by up to 4 vectors of G's) sums its
//! outer products over a block of rows, each row of G loaded once per tile and each value
//! of X broadcast from where it lies, X's rows asked for [`PREFETCH_ROWS`] ahead; the
//! block's rows of G ([`BLOCK_FLOATS`]) stay in L1 while every tile of dW takes its turn
//! over them.
//!
//! Each element of dW is a sum over the rows, block by block: from +0 with an fma per row
//! inside a block, then `dW = α·sum` for the first block (replace) and `dW = fma(α, sum,
//! dW)` for the others (and for every block when accumulating). faer blocks its depth
//! differently, so the two agree to rounding, not to the bit (`tests`: both against a sum
//! in f64, within the same bound).

use super::lanes::Isa;
use super::View;

/// Products at least this deep (rows of X and G) take the loop ...
pub(crate) const MIN_DEPTH: usize = 64;

/// ... when G is at most this wide: wider ones (AV-Nav's 1,536-wide GRU gates) ran faster
/// on faer.
pub(crate) const MAX_WIDTH: usize = 256;

/// Floats of G one block of rows spans (its rows times n): 16 KB, in L1 beside the strip of
/// X the tiles of one row of dW read. 128 KB (in L2) ran the 7,680 × 338 gradient at half
/// the rate, 32 KB at three quarters (`examples/gemm_peak.rs`'s weight gradient rows).
const BLOCK_FLOATS: usize = 4 * 1024;

/// ... but at least this many rows, so that a wide G's tiles of dW still sum a run of rows
/// between their loads and stores.
const BLOCK_ROWS: usize = 32;

/// Rows of dW per register tile.
const TILE_ROWS: usize = 6;
const _: () = assert!(TILE_ROWS <= 6, "tiles::rows_of has arms for up to 6 rows");

/// Rows ahead of the one being summed that a tile asks the cache for X's row: a wide X
/// (the audio patch embedding's 338 values per row) is read down a column, one cache line
/// per row, which the hardware prefetchers do not follow; 96 rows of a 6 × 4 tile are
/// ~1,000 cycles of FMAs, about a trip to memory. On the 7,680 × 338 gradient
/// (`examples/gemm_peak.rs`, the constant changed) the loop ran twice as fast as with no
/// prefetch, and 1.7× as fast as with 24 rows.
const PREFETCH_ROWS: usize = 96;

/// Computes `dst = alpha·a·b` or `dst += alpha·a·b` for `a` = Xᵀ (X read transposed) and
/// `b` = G (read as stored) when the loop [`takes`] the product and this CPU runs it (its
/// widest build); returns false, having touched nothing, otherwise.
pub(super) fn try_gemm(
    dst: &mut [f32],
    dst_stride: usize,
    accumulate: bool,
    a: View<'_>,
    b: View<'_>,
    alpha: f32,
) -> bool {
    // Most products are not this loop's: tell them before asking for the CPU's builds.
    takes(&a, &b) && Isa::best().is_some_and(|isa| run(isa, dst, dst_stride, accumulate, a, b, alpha))
}

/// [`try_gemm`] on the loop built for `isa`, which this CPU must run (one of
/// [`Isa::available`]; panics otherwise).
pub(crate) fn try_gemm_on(
    isa: Isa,
    dst: &mut [f32],
    dst_stride: usize,
    accumulate: bool,
    a: View<'_>,
    b: View<'_>,
    alpha: f32,
) -> bool {
    assert!(Isa::available().contains(&isa), "deep gemm: {isa:?} is not available on this CPU");
    run(isa, dst, dst_stride, accumulate, a, b, alpha)
}

/// Whether an `a·b` product is one the loop takes: `a` read transposed, `b` as stored, at
/// least [`MIN_DEPTH`] deep, at most [`MAX_WIDTH`] wide, and not empty.
pub(crate) fn takes(a: &View<'_>, b: &View<'_>) -> bool {
    a.trans && !b.trans && a.rows >= MIN_DEPTH && (1..=MAX_WIDTH).contains(&b.cols) && a.cols > 0
}

/// [`try_gemm_on`] for an `isa` the caller has checked this CPU runs.
fn run(
    isa: Isa,
    dst: &mut [f32],
    dst_stride: usize,
    accumulate: bool,
    a: View<'_>,
    b: View<'_>,
    alpha: f32,
) -> bool {
    if !takes(&a, &b) {
        return false;
    }
    // X is a's storage: [depth, m]; G is b's: [depth, n].
    let (depth, m, n) = (a.rows, a.cols, b.cols);
    assert_eq!(b.rows, depth, "gemm inner dimensions");
    #[cfg(target_arch = "x86_64")]
    {
        assert!(a.fits() && b.fits(), "gemm operand view past its data");
        assert!(dst_stride >= n && dst.len() >= (m - 1) * dst_stride + n, "gemm output past its data");
        let s = Shape { depth, m, n, xs: a.stride, gs: b.stride, ds: dst_stride };
        // SAFETY: the ISA's features are present (the callers' check: `Isa::best` or
        // `Isa::available`); every index the loop reads or writes lies inside the views and
        // the output just checked (the last vector of a row masked past n).
        unsafe {
            match isa {
                Isa::Avx512 => {
                    avx512::product(s, dst.as_mut_ptr(), a.data.as_ptr(), b.data.as_ptr(), alpha, accumulate)
                }
                Isa::Avx2 => {
                    avx2::product(s, dst.as_mut_ptr(), a.data.as_ptr(), b.data.as_ptr(), alpha, accumulate)
                }
            }
        };
        true
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = (isa, dst, dst_stride, accumulate, alpha, depth, m, n);
        false
    }
}

/// The product's sizes and row strides: X [depth, m] at `xs`, G [depth, n] at `gs`, dW
/// [m, n] at `ds`.
#[derive(Clone, Copy)]
struct Shape {
    depth: usize,
    m: usize,
    n: usize,
    xs: usize,
    gs: usize,
    ds: usize,
}

/// The loop, generic over the vector it runs on and the widest tile (`CMAX` vectors of
/// columns) its registers hold.
#[cfg(target_arch = "x86_64")]
mod tiles {
    use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};

    use super::{Shape, BLOCK_FLOATS, BLOCK_ROWS, PREFETCH_ROWS};
    use crate::gemm::lanes::Lanes;

    /// The whole product, a block of rows at a time; within a block, for each strip of
    /// `RMAX` rows of dW, every tile of up to `CMAX` vectors across its columns.
    #[inline(always)]
    pub(super) unsafe fn product<V: Lanes, const RMAX: usize, const CMAX: usize>(
        s: Shape,
        dst: *mut f32,
        x: *const f32,
        g: *const f32,
        alpha: f32,
        accumulate: bool,
    ) {
        // SAFETY: the caller holds `V`'s features, and `dst`, `x` and `g` are valid for the
        // views `s` describes (the caller checked them); each tile reads and writes inside
        // them, its last vector masked past n.
        unsafe {
            let full = s.n / V::L;
            let tail = s.n % V::L;
            let block = (BLOCK_FLOATS / s.n).max(BLOCK_ROWS);
            let mut r0 = 0;
            while r0 < s.depth {
                let rows = (s.depth - r0).min(block);
                let t = Tile { rows, xs: s.xs, gs: s.gs, ds: s.ds, alpha, add: accumulate || r0 > 0 };
                let (xb, gb) = (x.add(r0 * s.xs), g.add(r0 * s.gs));
                let mut i = 0;
                while i < s.m {
                    let rr = (s.m - i).min(RMAX);
                    let (d, xp) = (dst.add(i * s.ds), xb.add(i));
                    // Whole vectors CMAX at a time (no masks: on AVX2 a mask takes a vector
                    // register of the sixteen), then the last, partial one alone.
                    let mut v = 0;
                    while v < full {
                        let c = (full - v).min(CMAX);
                        let (d, gp) = (d.add(v * V::L), gb.add(v * V::L));
                        match c {
                            4 => rows_of::<V, 4>(rr, t, d, xp, gp, None),
                            3 => rows_of::<V, 3>(rr, t, d, xp, gp, None),
                            2 => rows_of::<V, 2>(rr, t, d, xp, gp, None),
                            _ => rows_of::<V, 1>(rr, t, d, xp, gp, None),
                        }
                        v += c;
                    }
                    if tail != 0 {
                        let mask = Some(V::tail_mask(tail));
                        rows_of::<V, 1>(rr, t, d.add(full * V::L), xp, gb.add(full * V::L), mask);
                    }
                    i += rr;
                }
                r0 += rows;
            }
        }
    }

    /// A tile of `rr` (1 to [`super::TILE_ROWS`]) rows by `C` vectors; `last` masks its
    /// last vector.
    #[inline(always)]
    unsafe fn rows_of<V: Lanes, const C: usize>(
        rr: usize,
        t: Tile,
        dst: *mut f32,
        x: *const f32,
        g: *const f32,
        last: Option<V::Mask>,
    ) {
        // SAFETY: `product`'s contract, passed on.
        unsafe {
            match rr {
                6 => tile::<V, 6, C>(t, dst, x, g, last),
                5 => tile::<V, 5, C>(t, dst, x, g, last),
                4 => tile::<V, 4, C>(t, dst, x, g, last),
                3 => tile::<V, 3, C>(t, dst, x, g, last),
                2 => tile::<V, 2, C>(t, dst, x, g, last),
                _ => tile::<V, 1, C>(t, dst, x, g, last),
            }
        }
    }

    /// What one tile needs besides its pointers: the block's rows, the strides, α, and
    /// whether it adds to dW.
    #[derive(Clone, Copy)]
    struct Tile {
        rows: usize,
        xs: usize,
        gs: usize,
        ds: usize,
        alpha: f32,
        add: bool,
    }

    /// One tile: `RR` rows of dW at `dst` (X's columns from `x`), `C` vectors of its
    /// columns (G's from `g`), summed over the block's rows.
    #[inline(always)]
    unsafe fn tile<V: Lanes, const RR: usize, const C: usize>(
        t: Tile,
        dst: *mut f32,
        x: *const f32,
        g: *const f32,
        last: Option<V::Mask>,
    ) {
        // SAFETY: `product`'s contract: the block's rows of the RR columns at `x` and the C
        // vectors at `g`, and the RR × C vectors at `dst`, lie inside the views, the last
        // vector's lanes past n masked.
        unsafe {
            let masks: [Option<V::Mask>; C] = std::array::from_fn(|c| if c + 1 == C { last } else { None });
            let mut acc = [[V::zero(); C]; RR];
            for r in 0..t.rows {
                let (xr, gr) = (x.add(r * t.xs), g.add(r * t.gs));
                // A hint only: an address past X's data is not read and does not fault.
                _mm_prefetch::<_MM_HINT_T0>(xr.wrapping_add(PREFETCH_ROWS * t.xs).cast());
                let gv: [V; C] = std::array::from_fn(|c| V::load(gr.add(c * V::L), masks[c]));
                for (ii, acc) in acc.iter_mut().enumerate() {
                    let xv = V::splat(*xr.add(ii));
                    for c in 0..C {
                        acc[c] = V::fma(gv[c], xv, acc[c]);
                    }
                }
            }
            let al = V::splat(t.alpha);
            for (ii, acc) in acc.iter().enumerate() {
                for c in 0..C {
                    let p = dst.add(ii * t.ds + c * V::L);
                    let v = if t.add { V::fma(al, acc[c], V::load(p, masks[c])) } else { V::mul(al, acc[c]) };
                    V::store(p, v, masks[c]);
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
    pub(super) unsafe fn product(
        s: Shape,
        dst: *mut f32,
        x: *const f32,
        g: *const f32,
        alpha: f32,
        accumulate: bool,
    ) {
        // SAFETY: this function's features are `__m256`'s, and the views are the caller's contract.
        unsafe { tiles::product::<__m256, TILE_ROWS, 2>(s, dst, x, g, alpha, accumulate) }
    }
}

/// The AVX-512 build: 16 lanes, tiles of 6 rows by 4 vectors (24 accumulators of 32
/// registers), so a 64-wide layer's gradient is one tile across.
#[cfg(target_arch = "x86_64")]
mod avx512 {
    use std::arch::x86_64::__m512;

    use super::{tiles, Shape, TILE_ROWS};

    #[target_feature(enable = "avx512f,avx2,fma")]
    pub(super) unsafe fn product(
        s: Shape,
        dst: *mut f32,
        x: *const f32,
        g: *const f32,
        alpha: f32,
        accumulate: bool,
    ) {
        // SAFETY: this function's features are `__m512`'s, and the views are the caller's contract.
        unsafe { tiles::product::<__m512, TILE_ROWS, 4>(s, dst, x, g, alpha, accumulate) }
    }
}

#[cfg(test)]
mod tests {
    use super::super::faer_matmul;
    use super::super::testing::values;
    use super::*;

    /// dW = start (when accumulating) + α·Xᵀ G on every build the CPU runs (the same bits)
    /// and on faer,
    /// X and G inside wider rows and dW inside a wider block (whose spare columns must stay
    /// untouched), each element within the bound of a sum of `depth` f32 terms of the f64
    /// sum: |error| ≤ depth·ε·Σ|α·x·g| (+ 2|start|·ε), the bound of a sum computed term by
    /// term; faer is held to it too.
    fn check(depth: usize, m: usize, n: usize, seed: u64) {
        let (xs, gs, ds) = (m + 3, n + 1, n + 2);
        let (x, g) = (values(depth * xs, seed), values(depth * gs, seed + 1));
        let a = View::strided(&x, depth, m, xs).t();
        let b = View::strided(&g, depth, n, gs);
        for (accumulate, alpha) in [(false, 1.0f32), (true, -0.7)] {
            let start = values(m * ds, seed + 2);
            let mut faer = start.clone();
            faer_matmul(&mut faer, ds, accumulate, a, b, alpha);
            let mut results = vec![("faer", faer)];
            for &isa in Isa::available() {
                let mut ours = start.clone();
                assert!(try_gemm_on(isa, &mut ours, ds, accumulate, a, b, alpha), "{isa:?} taken");
                results.push((isa.name(), ours));
            }
            // Each element's operations do not depend on the lanes: every build, the same bits
            // (so a run's weights do not depend on the CPU's vector width).
            for (name, out) in &results[1..] {
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(out), bits(&results[1].1), "{name} against {}", results[1].0);
            }
            for i in 0..m {
                for j in 0..n {
                    let (mut exact, mut size) = (0.0f64, 0.0f64);
                    for r in 0..depth {
                        let p = alpha as f64 * x[r * xs + i] as f64 * g[r * gs + j] as f64;
                        exact += p;
                        size += p.abs();
                    }
                    let s0 = if accumulate { start[i * ds + j] as f64 } else { 0.0 };
                    let bound = (depth as f64 * size + 2.0 * s0.abs()) * f32::EPSILON as f64;
                    for (name, out) in &results {
                        let err = (out[i * ds + j] as f64 - (s0 + exact)).abs();
                        assert!(
                            err <= bound,
                            "{name} {depth}x{m}x{n} acc {accumulate} ({i},{j}): error {err} > {bound}"
                        );
                    }
                }
                for (name, out) in &results {
                    assert_eq!(
                        &out[i * ds + n..(i + 1) * ds],
                        &start[i * ds + n..(i + 1) * ds],
                        "{name} row {i}"
                    );
                }
            }
        }
    }

    #[test]
    fn deep_weight_gradients_agree_with_an_f64_sum_on_every_build() {
        // Depths at the bound and across several blocks (a 64-wide G's block is 64 rows),
        // every tile height and width with masked tails, and MAST's audio patch embedding.
        for (depth, m, n) in
            [(MIN_DEPTH, 2, 2), (300, 7, 9), (1100, 13, 64), (700, 64, 70), (600, 338, 64), (520, 6, 200)]
        {
            check(depth, m, n, (depth + m + n) as u64);
        }
    }

    #[test]
    fn deep_weight_gradients_are_exact_where_every_sum_is() {
        // Small integers: every product and partial sum is an integer below 2²⁴, so any
        // order of summation gives the exact result, and so must every build.
        for (depth, m, n) in [(MIN_DEPTH, 3, 17), (1300, 11, 64), (900, 338, 64)] {
            let int =
                |len: usize, seed: u64| -> Vec<f32> { values(len, seed).iter().map(|v| v.round()).collect() };
            let (x, g) = (int(depth * m, 1), int(depth * n, 2));
            let (a, b) = (View::new(&x, depth, m).t(), View::new(&g, depth, n));
            let start = int(m * n, 3);
            for &isa in Isa::available() {
                let mut out = start.clone();
                assert!(try_gemm_on(isa, &mut out, n, true, a, b, 2.0));
                for i in 0..m {
                    for j in 0..n {
                        let sum: f32 = (0..depth).map(|r| x[r * m + i] * g[r * n + j]).sum();
                        assert_eq!(
                            out[i * n + j],
                            start[i * n + j] + 2.0 * sum,
                            "{isa:?} {depth}x{m}x{n} ({i},{j})"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn only_deep_transposed_products_are_taken() {
        let d = values(MIN_DEPTH * (MAX_WIDTH + 1), 5);
        let mut out = vec![1.0f32; 64 * 64];
        let shallow = View::new(&d[..(MIN_DEPTH - 1) * 8], MIN_DEPTH - 1, 8);
        let deep = View::new(&d[..MIN_DEPTH * 8], MIN_DEPTH, 8);
        let wide = View::new(&d[..MIN_DEPTH * (MAX_WIDTH + 1)], MIN_DEPTH, MAX_WIDTH + 1);
        assert!(!try_gemm(&mut out, 8, false, shallow.t(), shallow, 1.0), "shallower than the bound");
        assert!(!try_gemm(&mut out, MAX_WIDTH + 1, false, deep.t(), wide, 1.0), "G wider than the bound");
        let empty = View::new(&d[..0], MIN_DEPTH, 0);
        assert!(!try_gemm(&mut out, 8, false, empty.t(), deep, 1.0), "X without columns");
        assert!(!try_gemm(&mut out, 0, false, deep.t(), empty, 1.0), "G without columns");
        assert!(!try_gemm(&mut out, 8, false, deep, deep.t(), 1.0), "X not read transposed");
        assert!(!try_gemm(&mut out, MIN_DEPTH, false, deep.t(), deep.t(), 1.0), "G read transposed");
        assert!(out.iter().all(|&v| v == 1.0));
    }
}
