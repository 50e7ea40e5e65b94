//! Small products without faer's per-call cost, bit for bit what faer computes.
//!
//! faer 0.24 hands every product with M·N·K ≤ 16³ (and M, N, K ≥ 2) to nano-gemm, which
//! plans the call, picks microkernels, and copies its left operand element by element when
//! that is not column-major; larger ones it plans, packs and blocks itself. At MAST's
//! per-head attention sizes (16×16×16 and 30×30×16 scores, 2×16×62 decoder scores, …) the
//! plan, dispatch and copies cost about as much as the arithmetic (`examples/gemm_peak.rs`,
//! its "small" rows, times both paths in one process). This module runs those products,
//! and the others of up to [`MAX_SIDE`] rows and columns, as one loop over register tiles
//! instead, an operand read transposed packed 8 × 8 at a time through the registers, with
//! each output element's arithmetic exactly as faer's path for its size does it, AVX2 and
//! AVX-512 alike (faer transposes a row-major product so that its lanes run along our
//! output's columns; the order of the lanes never changes an element):
//!
//! - nano-gemm (M·N·K ≤ 16³): acc = b[0,j]·a[i,0], then acc = fma(b[k,j], a[i,k], acc) for
//!   k = 1..K when K ≤ 16 (its fixed-depth kernels); from +0 with an fma for every k when
//!   K > 16 (its any-depth kernel starts from zeroed registers, which differs from the
//!   first form only in the sign of a sum of zeros); replace: dst = α·acc; accumulate:
//!   dst = fma(α, acc, dst), one rounding;
//! - faer's own kernels (larger products): from +0 with an fma for every k; replace:
//!   dst = α·acc; accumulate: dst = dst + α·acc, the product rounded before the sum.
//!
//! nano-gemm cuts the depth into blocks of 64 when it copies its operand, and then
//! accumulates block by block, so products deeper than [`MAX_DEPTH`] stay with faer, as do
//! CPUs without AVX2 and FMA. The loop has an AVX2 build (8 lanes) and an AVX-512 one (16
//! lanes, the same arithmetic per element: a 16-wide head is one vector per row) that
//! CPUs with AVX-512F run; the transposed packing is AVX2 in both. `tests` holds every
//! shape, layout and mode to faer's bits, on every build the CPU runs.

use std::mem::MaybeUninit;

use super::lanes::Isa;
use super::View;

/// faer's bound on M·N·K for nano-gemm (`NANO_GEMM_THRESHOLD`, 16³).
const NANO_LIMIT: usize = 16 * 16 * 16;

/// The deepest product taken here (nano-gemm's depth block when it copies an operand).
const MAX_DEPTH: usize = 64;

/// The most rows or columns of a product past nano-gemm's sizes taken here: MAST's
/// per-head attention (30 audio tokens) fits. Past it some products with a transposed
/// right operand (46 or 64 columns, whose packing is per call) ran slower than on faer.
const MAX_SIDE: usize = 32;

/// Depths up to this run nano-gemm's fixed-depth kernels (first product a multiply).
const FIXED_DEPTH: usize = 16;

/// Floats of the packed `b` (K rows of N padded to whole vectors): with M ≥ 2, K·N ≤
/// NANO_LIMIT / 2 and the padding adds at most 7 per row; past nano-gemm's sizes K ≤
/// MAX_DEPTH and N ≤ MAX_SIDE, a multiple of the padding, which is fewer.
const PACK: usize = NANO_LIMIT / 2 + 7 * MAX_DEPTH;
const _: () = assert!(MAX_DEPTH * MAX_SIDE <= PACK);

/// Whose arithmetic a product's elements follow (see the module's header).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Form {
    /// nano-gemm's (M·N·K ≤ 16³).
    Nano,
    /// faer's own kernels.
    Faer,
}

impl Form {
    /// The form faer computes an m×n×k product in, if the loop here takes it.
    fn of(m: usize, n: usize, k: usize) -> Option<Form> {
        // M or N of 1 goes to faer's matrix-vector code and K of 1 to its rank update.
        if m < 2 || n < 2 || !(2..=MAX_DEPTH).contains(&k) {
            None
        } else if m * n * k <= NANO_LIMIT {
            Some(Form::Nano)
        } else if m <= MAX_SIDE && n <= MAX_SIDE {
            Some(Form::Faer)
        } else {
            None
        }
    }
}

/// Computes `dst = alpha·a·b` or `dst += alpha·a·b` (as [`super::faer_gemm`]) if the loop
/// here takes the product (nano-gemm's sizes, or up to [`MAX_SIDE`] rows and columns) and
/// this CPU runs it (its widest build); returns false, having touched nothing, otherwise.
pub(super) fn try_gemm(
    dst: &mut [f32],
    dst_stride: usize,
    accumulate: bool,
    a: View<'_>,
    b: View<'_>,
    alpha: f32,
) -> bool {
    match Isa::best() {
        Some(isa) => run(isa, dst, dst_stride, accumulate, a, b, alpha),
        None => false,
    }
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
    assert!(Isa::available().contains(&isa), "small gemm: {isa:?} is not available on this CPU");
    run(isa, dst, dst_stride, accumulate, a, b, alpha)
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
    let (m, k, n) = (a.out_rows(), a.out_cols(), b.out_cols());
    let Some(form) = Form::of(m, n, k) else {
        return false;
    };
    #[cfg(target_arch = "x86_64")]
    {
        assert!(a.fits() && b.fits(), "gemm operand view past its data");
        assert!(dst_stride >= n && dst.len() >= (m - 1) * dst_stride + n, "gemm output past its data");
        let (ars, acs) = if a.trans { (1, a.stride) } else { (a.stride, 1) };
        let mut packed = [MaybeUninit::<f32>::uninit(); PACK];
        let (bp, bs) = if b.trans {
            // b[kk, j] = data[j·stride + kk]: its rows laid out one after another, each padded
            // to whole vectors, so that the loop's lanes are contiguous.
            let padded = n.next_multiple_of(8);
            debug_assert!(k * padded <= PACK);
            // SAFETY: AVX2 is present; the k × padded block fits `packed` (see PACK), and the
            // source reads stay inside the view checked above.
            unsafe {
                avx2::pack_transposed(b.data.as_ptr(), b.stride, k, n, packed.as_mut_ptr().cast(), padded)
            };
            (packed.as_ptr().cast::<f32>(), padded)
        } else {
            (b.data.as_ptr(), b.stride)
        };
        let shape = Shape { m, n, k, ars, acs, bs, ds: dst_stride, form };
        // SAFETY: the ISA's features are present (the callers' check: `Isa::best` or
        // `Isa::available`); every index the loop reads or writes lies inside the views just
        // checked, or inside the k packed rows, whose first n lanes are all written (the
        // loops' masked loads read no lane past n).
        unsafe {
            match isa {
                Isa::Avx512 => {
                    avx512::product(shape, dst.as_mut_ptr(), a.data.as_ptr(), bp, alpha, accumulate)
                }
                Isa::Avx2 => avx2::product(shape, dst.as_mut_ptr(), a.data.as_ptr(), bp, alpha, accumulate),
            }
        };
        true
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = (isa, dst, dst_stride, accumulate, alpha);
        false
    }
}

/// A product's dimensions and strides: a [m, k] read as `a[i, kk] = a[i·ars + kk·acs]`,
/// b [k, n] with unit column stride and row stride `bs`, dst [m, n] at row stride `ds`,
/// each element computed in `form`.
#[derive(Clone, Copy)]
struct Shape {
    m: usize,
    n: usize,
    k: usize,
    ars: usize,
    acs: usize,
    bs: usize,
    ds: usize,
    form: Form,
}

/// The loop, generic over the vector it runs on: each build below instantiates it inside
/// a function compiled for its instruction set, which everything here is inlined into.
#[cfg(target_arch = "x86_64")]
mod tiles {
    use super::{Form, Shape, FIXED_DEPTH};
    use crate::gemm::lanes::Lanes;

    /// The whole product: columns a pair of vectors at a time in tiles of 4 rows while two
    /// or more vectors are left, then one vector in tiles of 8 rows (eight fma chains in
    /// flight either way); the last vector masked when `n` is not a multiple of the lanes.
    #[inline(always)]
    pub(super) unsafe fn product<V: Lanes>(
        s: Shape,
        dst: *mut f32,
        a: *const f32,
        b: *const f32,
        alpha: f32,
        add: bool,
    ) {
        // SAFETY: the caller holds `V`'s features, and `dst`, `a` and `b` are valid for the
        // m × n, m × k and k × n views `s` describes (the caller checked them); each tile below
        // reads and writes inside them, its last vector masked past n.
        unsafe {
            let vectors = s.n.div_ceil(V::L);
            let tail = s.n % V::L;
            let mask = (tail != 0).then(|| V::tail_mask(tail));
            let mut v = 0;
            while v < vectors {
                let pair = v + 1 < vectors;
                let width = 1 + usize::from(pair);
                let last = if v + width == vectors { mask } else { None };
                let tile_rows = if pair { 4 } else { 8 };
                let mut i = 0;
                while i < s.m {
                    let rows = (s.m - i).min(tile_rows);
                    let (d, ap, bp) = (dst.add(i * s.ds + v * V::L), a.add(i * s.ars), b.add(v * V::L));
                    match (rows, pair) {
                        (4, true) => tile::<V, 4, 2>(s, d, ap, bp, alpha, add, last),
                        (3, true) => tile::<V, 3, 2>(s, d, ap, bp, alpha, add, last),
                        (2, true) => tile::<V, 2, 2>(s, d, ap, bp, alpha, add, last),
                        (_, true) => tile::<V, 1, 2>(s, d, ap, bp, alpha, add, last),
                        (8, false) => tile::<V, 8, 1>(s, d, ap, bp, alpha, add, last),
                        (7, false) => tile::<V, 7, 1>(s, d, ap, bp, alpha, add, last),
                        (6, false) => tile::<V, 6, 1>(s, d, ap, bp, alpha, add, last),
                        (5, false) => tile::<V, 5, 1>(s, d, ap, bp, alpha, add, last),
                        (4, false) => tile::<V, 4, 1>(s, d, ap, bp, alpha, add, last),
                        (3, false) => tile::<V, 3, 1>(s, d, ap, bp, alpha, add, last),
                        (2, false) => tile::<V, 2, 1>(s, d, ap, bp, alpha, add, last),
                        (_, false) => tile::<V, 1, 1>(s, d, ap, bp, alpha, add, last),
                    }
                    i += rows;
                }
                v += width;
            }
        }
    }

    /// One tile: `RR` rows from `a`'s row at `a`, `C` vectors of columns from `b`'s column
    /// at `b`, into `dst`; `last` masks the tile's last vector.
    #[inline(always)]
    unsafe fn tile<V: Lanes, const RR: usize, const C: usize>(
        s: Shape,
        dst: *mut f32,
        a: *const f32,
        b: *const f32,
        alpha: f32,
        add: bool,
        last: Option<V::Mask>,
    ) {
        // SAFETY: `product`'s contract: the RR rows at `a` and `dst` and the k rows of the C
        // vectors at `b` lie inside the views, the last vector's lanes past n masked.
        unsafe {
            let masks: [Option<V::Mask>; C] = std::array::from_fn(|c| if c + 1 == C { last } else { None });
            let mut acc = [[V::zero(); C]; RR];
            let mut kk = 0;
            if s.k <= FIXED_DEPTH && s.form == Form::Nano {
                let bv: [V; C] = std::array::from_fn(|c| V::load(b.add(c * V::L), masks[c]));
                for (r, acc) in acc.iter_mut().enumerate() {
                    let av = V::splat(*a.add(r * s.ars));
                    for c in 0..C {
                        acc[c] = V::mul(bv[c], av);
                    }
                }
                kk = 1;
            }
            while kk < s.k {
                let row = b.add(kk * s.bs);
                let bv: [V; C] = std::array::from_fn(|c| V::load(row.add(c * V::L), masks[c]));
                for (r, acc) in acc.iter_mut().enumerate() {
                    let av = V::splat(*a.add(r * s.ars + kk * s.acs));
                    for c in 0..C {
                        acc[c] = V::fma(bv[c], av, acc[c]);
                    }
                }
                kk += 1;
            }
            let al = V::splat(alpha);
            for (r, acc) in acc.iter().enumerate() {
                for c in 0..C {
                    let p = dst.add(r * s.ds + c * V::L);
                    let v = match (add, s.form) {
                        (false, _) => V::mul(al, acc[c]),
                        (true, Form::Nano) => V::fma(al, acc[c], V::load(p, masks[c])),
                        (true, Form::Faer) => V::add(V::load(p, masks[c]), V::mul(al, acc[c])),
                    };
                    V::store(p, v, masks[c]);
                }
            }
        }
    }
}

/// The AVX2 build (8 lanes) and the transposed packing both builds use.
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    use super::{tiles, Shape};
    use crate::gemm::lanes::Lanes;

    /// Lanes of a vector.
    const L: usize = 8;

    /// The whole product on 8 lanes ([`lanes::product`]).
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn product(
        s: Shape,
        dst: *mut f32,
        a: *const f32,
        b: *const f32,
        alpha: f32,
        add: bool,
    ) {
        // SAFETY: this function's features are `__m256`'s, and the views are the caller's contract.
        unsafe { tiles::product::<__m256>(s, dst, a, b, alpha, add) }
    }

    /// `dst[kk·padded + j] = src[j·stride + kk]` for kk < k, j < n (a transposed copy, 8 × 8
    /// blocks at a time through the registers); lanes n..padded of each row get zeros or
    /// nothing. `padded` is `n` rounded up to whole vectors.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn pack_transposed(
        src: *const f32,
        stride: usize,
        k: usize,
        n: usize,
        dst: *mut f32,
        padded: usize,
    ) {
        // SAFETY: AVX2 is present (the caller's contract), `src` is valid for the n rows of k
        // values at `stride` and `dst` for k rows of `padded`; the loads of a partial block are
        // masked to its k − kk columns, rows past n are not read, and only its rows below k are
        // stored.
        unsafe {
            let mut j = 0;
            while j < n {
                let rows = (n - j).min(L);
                let mut kk = 0;
                while kk < k {
                    let cols = (k - kk).min(L);
                    let part = (cols < L).then(|| __m256::tail_mask(cols));
                    // Rows past n are zeros, not reads.
                    let mut r: [__m256; L] = std::array::from_fn(|q| {
                        if q < rows {
                            __m256::load(src.add((j + q) * stride + kk), part)
                        } else {
                            _mm256_setzero_ps()
                        }
                    });
                    transpose8(&mut r);
                    for (q, v) in r.iter().enumerate().take(cols) {
                        _mm256_storeu_ps(dst.add((kk + q) * padded + j), *v);
                    }
                    kk += L;
                }
                j += L;
            }
        }
    }

    /// Transposes the 8 × 8 block whose rows are `r`.
    #[inline(always)]
    unsafe fn transpose8(r: &mut [__m256; L]) {
        // SAFETY: register shuffles only; its callers run with AVX2.
        unsafe {
            let t0 = _mm256_unpacklo_ps(r[0], r[1]);
            let t1 = _mm256_unpackhi_ps(r[0], r[1]);
            let t2 = _mm256_unpacklo_ps(r[2], r[3]);
            let t3 = _mm256_unpackhi_ps(r[2], r[3]);
            let t4 = _mm256_unpacklo_ps(r[4], r[5]);
            let t5 = _mm256_unpackhi_ps(r[4], r[5]);
            let t6 = _mm256_unpacklo_ps(r[6], r[7]);
            let t7 = _mm256_unpackhi_ps(r[6], r[7]);
            let u0 = _mm256_shuffle_ps::<0x44>(t0, t2);
            let u1 = _mm256_shuffle_ps::<0xEE>(t0, t2);
            let u2 = _mm256_shuffle_ps::<0x44>(t1, t3);
            let u3 = _mm256_shuffle_ps::<0xEE>(t1, t3);
            let u4 = _mm256_shuffle_ps::<0x44>(t4, t6);
            let u5 = _mm256_shuffle_ps::<0xEE>(t4, t6);
            let u6 = _mm256_shuffle_ps::<0x44>(t5, t7);
            let u7 = _mm256_shuffle_ps::<0xEE>(t5, t7);
            r[0] = _mm256_permute2f128_ps::<0x20>(u0, u4);
            r[1] = _mm256_permute2f128_ps::<0x20>(u1, u5);
            r[2] = _mm256_permute2f128_ps::<0x20>(u2, u6);
            r[3] = _mm256_permute2f128_ps::<0x20>(u3, u7);
            r[4] = _mm256_permute2f128_ps::<0x31>(u0, u4);
            r[5] = _mm256_permute2f128_ps::<0x31>(u1, u5);
            r[6] = _mm256_permute2f128_ps::<0x31>(u2, u6);
            r[7] = _mm256_permute2f128_ps::<0x31>(u3, u7);
        }
    }
}

/// The AVX-512 build (16 lanes): a 16-wide head is one vector per row.
#[cfg(target_arch = "x86_64")]
mod avx512 {
    use std::arch::x86_64::*;

    use super::{tiles, Shape};

    /// The whole product on 16 lanes ([`lanes::product`]).
    #[target_feature(enable = "avx512f,avx2,fma")]
    pub(super) unsafe fn product(
        s: Shape,
        dst: *mut f32,
        a: *const f32,
        b: *const f32,
        alpha: f32,
        add: bool,
    ) {
        // SAFETY: this function's features are `__m512`'s, and the views are the caller's contract.
        unsafe { tiles::product::<__m512>(s, dst, a, b, alpha, add) }
    }
}

#[cfg(test)]
mod tests {
    use super::super::faer_matmul;
    use super::super::testing::values_with;
    use super::*;

    /// Deterministic values with exact zeros of both signs among them (the sign of an
    /// all-zero sum is where nano-gemm's two kernel kinds differ).
    fn values(len: usize, seed: u64) -> Vec<f32> {
        values_with(len, seed, |s| match s % 11 {
            0 => Some(0.0),
            1 => Some(-0.0),
            _ => None,
        })
    }

    /// One product both ways, every layout of a and b (dense or inside wider rows, read as
    /// stored or transposed) and both modes, on mixed values and (`zeros`) on products that
    /// are all −0; panics on the first differing bit.
    fn check(m: usize, n: usize, k: usize, seed: u64) {
        check_values(m, n, k, seed, false);
        check_values(m, n, k, seed, true);
    }

    fn check_values(m: usize, n: usize, k: usize, seed: u64, zeros: bool) {
        for (at, bt, pad) in [(false, false, 0), (true, false, 3), (false, true, 1), (true, true, 0)] {
            let (ar, ac) = if at { (k, m) } else { (m, k) };
            let (br, bc) = if bt { (n, k) } else { (k, n) };
            let (mut ad, mut bd) = (values(ar * (ac + pad), seed), values(br * (bc + pad), seed + 1));
            if zeros {
                // Every product −0: a sum of negative zeros stays −0 from a first multiply and
                // turns +0 from a zeroed register.
                ad.fill(0.0);
                bd.iter_mut().for_each(|x| *x = -x.abs() - 0.5);
            }
            let av = View::strided(&ad, ar, ac, ac + pad);
            let bv = View::strided(&bd, br, bc, bc + pad);
            let (av, bv) = (if at { av.t() } else { av }, if bt { bv.t() } else { bv });
            for (accumulate, alpha) in [(false, 1.0), (false, 0.25), (true, 1.0), (true, -1.7)] {
                let ds = n + pad;
                let start = values(m * ds, seed + 2);
                let mut theirs = start.clone();
                faer_matmul(&mut theirs, ds, accumulate, av, bv, alpha);
                let mut ours = start.clone();
                let took = try_gemm(&mut ours, ds, accumulate, av, bv, alpha);
                assert_eq!(took, taken_here(m, n, k), "{m}x{n}x{k}: taken");
                if !took {
                    assert_eq!(ours, start, "untouched when not taken");
                    continue;
                }
                // The widest build (what try_gemm ran) and every narrower one this CPU has.
                for &isa in Isa::available() {
                    let mut ours = start.clone();
                    assert!(try_gemm_on(isa, &mut ours, ds, accumulate, av, bv, alpha));
                    for (idx, (x, y)) in ours.iter().zip(&theirs).enumerate() {
                        assert_eq!(
                            x.to_bits(),
                            y.to_bits(),
                            "{isa:?} {m}x{n}x{k} a.t {at} b.t {bt} pad {pad} zeros {zeros} acc {accumulate} \
                             alpha {alpha}: element {idx}: {x} vs faer {y}"
                        );
                    }
                }
                assert_eq!(
                    ours.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                    theirs.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
                );
            }
        }
    }

    /// Whether this machine takes an m×n×k product here: faer's nano-gemm sizes and the
    /// products of up to 32 rows and columns, depth up to 64, on AVX2 with FMA.
    fn taken_here(m: usize, n: usize, k: usize) -> bool {
        let sides = m * n * k <= 4096 || (m <= 32 && n <= 32);
        let sizes = m >= 2 && n >= 2 && (2..=64).contains(&k) && sides;
        #[cfg(target_arch = "x86_64")]
        let cpu = std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma");
        #[cfg(not(target_arch = "x86_64"))]
        let cpu = false;
        sizes && cpu
    }

    #[test]
    fn small_products_have_faers_bits_in_every_shape_layout_and_mode() {
        // Every shape up to 17 on each side (fixed and any-depth kernels, every tail width),
        // MAST's attention shapes, and depths up to the limit.
        for m in 1..=17 {
            for n in 1..=17 {
                for k in 1..=17 {
                    if m * n * k <= NANO_LIMIT + 64 {
                        check(m, n, k, (m * 400 + n * 20 + k) as u64);
                    }
                }
            }
        }
        for (m, n, k) in [(16, 16, 16), (15, 15, 16), (16, 15, 16), (2, 62, 16), (62, 2, 16), (2, 16, 62)] {
            check(m, n, k, 7);
        }
        for k in [18, 31, 32, 33, 63, 64, 65] {
            for (m, n) in [(2, 2), (2, 9), (7, 3), (4, 16)] {
                check(m, n, k, k as u64);
            }
        }
    }

    #[test]
    fn products_past_nano_gemms_sizes_have_faers_bits() {
        // faer's own kernels: every tail width and tile height around the vectors' sizes, up
        // to the bound and past it (untouched), and MAST's encoder attention (30 audio
        // tokens, heads of 16).
        let sides = [2, 3, 7, 8, 9, 15, 16, 17, 24, 30, 31, 33, 47, 62, 64];
        for &m in &sides {
            for &n in &sides {
                for k in [2, 3, 15, 16, 17, 30, 32, 33, 63, 64] {
                    if m * n * k > NANO_LIMIT {
                        check(m, n, k, (m * 4096 + n * 64 + k) as u64);
                    }
                }
            }
        }
        for (m, n, k) in [(30, 30, 16), (30, 16, 30), (16, 30, 30), (2, 92, 16), (92, 2, 16), (65, 64, 64)] {
            check(m, n, k, 11);
        }
    }

    #[test]
    fn products_faer_keeps_are_left_untouched() {
        let d = values(4096, 3);
        let mut out = vec![1.0f32; 4096];
        // A side past 32 with M·N·K past nano-gemm's bound, depth past 64, and a
        // matrix-vector product.
        for (m, n, k) in [(33, 16, 16), (16, 33, 16), (2, 2, 65), (1, 16, 16), (16, 1, 16), (16, 16, 1)] {
            let (a, b) = (View::new(&d[..m * k], m, k), View::new(&d[..k * n], k, n));
            assert!(!try_gemm(&mut out, n, false, a, b, 1.0), "{m}x{n}x{k}");
            for &isa in Isa::available() {
                assert!(!try_gemm_on(isa, &mut out, n, false, a, b, 1.0), "{isa:?} {m}x{n}x{k}");
            }
        }
        assert!(out.iter().all(|&x| x == 1.0));
    }
}
