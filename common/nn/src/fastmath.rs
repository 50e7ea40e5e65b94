//! Branch-free f32 transcendental functions for the elementwise loops (softmax, GELU, the
//! GRU gates): libm's `expf`/`tanhf` are a call per element and, before these, took more
//! time than the matrix products of a MAST step. Every function here is written so that a
//! loop over a slice vectorises (no calls, no data-dependent branches), and each one is
//! held to an f64 reference by the tests below.
//!
//! [`map_in_place`], [`map_collect`] and the two backward loops run in an AVX-512 build when
//! the CPU has it, else in an AVX2 one, bit-identical to the baseline build (each element's
//! arithmetic is the same whatever the lane count): results do not depend on the machine
//! (see [`mastavn_simd`]). For these maps of transcendental functions sixteen lanes pay
//! (`cargo run --release -p mastavn-nn --example bench_ops`, the GELU row); elsewhere the
//! AVX2 builds stay.

use mastavn_simd::widest_dispatch;

const LOG2E: f32 = std::f32::consts::LOG2_E;
const LN2_HI: f32 = 0.693_145_75;
const LN2_LO: f32 = 1.428_606_8e-6;
/// 1.5·2²³: adding and subtracting it rounds to the nearest integer.
const ROUND: f32 = 12_582_912.0;
/// Inputs are clamped to `[EXP_LO, EXP_HI]`: below, e^x is subnormal; above, it overflows.
const EXP_LO: f32 = -87.3;
const EXP_HI: f32 = 88.7;

/// √(2/π), the GELU tanh-approximation constant.
pub(crate) const GELU_C: f32 = 0.797_884_6;
/// Cubic coefficient of the GELU tanh approximation.
pub(crate) const GELU_A: f32 = 0.044_715;

/// Splits a clamped `x` as x = n ln 2 + r with n = round(x log₂e) and |r| ≤ ln2/2 (ln 2 split
/// in two for exactness); returns (r, 2ⁿ).
#[inline(always)]
fn reduce(xc: f32) -> (f32, f32) {
    let shifted = xc * LOG2E + ROUND;
    let n = shifted - ROUND;
    let r = xc - n * LN2_HI - n * LN2_LO;
    // 2ⁿ from the bits of `shifted` = 1.5·2²³ + n, whose low mantissa bits hold n in two's
    // complement: a bit cast and integer adds, which vectorise (`n as i32` is a saturating
    // conversion that compiles to scalar code per lane).
    let n_bits = shifted.to_bits().wrapping_sub(ROUND.to_bits());
    (r, f32::from_bits(n_bits.wrapping_add(127) << 23))
}

/// e^x to about 2 ulp: e^x = 2ⁿ · e^r (see `reduce`), e^r by its degree-6 Taylor polynomial
/// (truncation r⁷/7! < 1.2e-7 relative). Below −87.3 (where e^x is subnormal) the result is
/// 0, so −∞ (a masked score) gives exactly 0.
#[inline]
pub(crate) fn fast_exp(x: f32) -> f32 {
    let (r, scale) = reduce(x.clamp(EXP_LO, EXP_HI));
    let p = 1.0
        + r * (1.0 + r * (0.5 + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
    if x < EXP_LO {
        0.0
    } else {
        p * scale
    }
}

/// e^x − 1 to a few ulp, also near 0 where e^x − 1 cancels: e^x − 1 = 2ⁿ(e^r − 1) + (2ⁿ − 1)
/// with e^r − 1 = r + r²/2! + … + r⁷/7! evaluated without the leading 1 (truncation
/// r⁸/8! < 6e-9 relative to e^r − 1 ≈ r) and 2ⁿ − 1 exact for every n where the sum
/// matters. −1 below −87.3.
#[inline]
pub(crate) fn fast_expm1(x: f32) -> f32 {
    let (r, scale) = reduce(x.clamp(EXP_LO, EXP_HI));
    let q = r
        * (1.0
            + r * (0.5
                + r * (1.0 / 6.0
                    + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0 + r * (1.0 / 5040.0)))))));
    if x < EXP_LO {
        -1.0
    } else {
        scale * q + (scale - 1.0)
    }
}

/// The logistic function 1 / (1 + e^−x). Finite everywhere: for x < −88.7 the clamped
/// exponential gives about 3e-39 instead of a smaller subnormal.
#[inline]
pub(crate) fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + fast_exp(-x))
}

/// tanh x = (e^2x − 1) / (e^2x − 1 + 2), through [`fast_expm1`] so that small |x| keep their
/// relative precision. |x| is clamped to 9, where tanh is ±1 in f32 already (1 − tanh 9 <
/// 3e-8), so that e^2x stays finite.
#[inline]
pub(crate) fn tanh(x: f32) -> f32 {
    let e = fast_expm1(2.0 * x.clamp(-9.0, 9.0));
    e / (e + 2.0)
}

/// GELU, tanh approximation (as GPT-2 and the MAT reference code): ½x(1 + tanh u) with
/// u = c(x + a x³), written as x σ(2u) (the same function: ½(1 + tanh u) = σ(2u)).
#[inline]
pub(crate) fn gelu(x: f32) -> f32 {
    let u = GELU_C * (x + GELU_A * x * x * x);
    x * sigmoid(2.0 * u)
}

/// d GELU / dx. With s = σ(2u) = ½(1 + tanh u), ½(1 − tanh² u) = 2s(1 − s), so
/// y' = ½(1 + t) + ½x(1 − t²) u' = s + 2x s(1 − s) c(1 + 3a x²).
#[inline]
pub(crate) fn gelu_deriv(x: f32) -> f32 {
    let u = GELU_C * (x + GELU_A * x * x * x);
    let s = sigmoid(2.0 * u);
    s + 2.0 * x * s * (1.0 - s) * GELU_C * (1.0 + 3.0 * GELU_A * x * x)
}

/// Σ of a row with eight running partial sums: a single accumulator is a serial chain of
/// dependent adds, which also keeps the compiler from vectorising the loop.
#[inline(always)]
pub(crate) fn sum8(row: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let chunks = row.chunks_exact(8);
    let tail: f32 = chunks.remainder().iter().sum();
    for c in chunks {
        for i in 0..8 {
            acc[i] += c[i];
        }
    }
    acc.iter().sum::<f32>() + tail
}

/// The maximum of a row (−∞ for an empty one) with eight running partial maxima: a fold
/// with `f32::max` is a serial chain that the compiler may not reorder (NaN rules), so it
/// does not vectorise. The maximum is exact, so the order does not change the result
/// (nor does taking an element twice): a row of 8 or more starts from its last eight, so
/// that there is no scalar tail, and the eight partial maxima meet in a tree.
#[inline(always)]
pub(crate) fn max8(row: &[f32]) -> f32 {
    let n = row.len();
    if n < 8 {
        return row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    }
    let mut acc: [f32; 8] = std::array::from_fn(|i| row[n - 8 + i]);
    for c in row.chunks_exact(8) {
        for i in 0..8 {
            acc[i] = acc[i].max(c[i]);
        }
    }
    let four: [f32; 4] = std::array::from_fn(|i| acc[i].max(acc[i + 4]));
    four[0].max(four[2]).max(four[1].max(four[3]))
}

widest_dispatch! {
    /// `x ← f(x)` for every element, in an AVX-512 build when the CPU has it, else in an
    /// AVX2 one (bit-identical, see [`mastavn_simd`]).
    pub(crate) fn map_in_place / map_in_place_avx2<F: Fn(f32) -> f32>(xs: &mut [f32], f: F) => map_body
}

widest_dispatch! {
    /// `f(x)` for every element of `xs`, into a new vector in one pass (no copy of `xs`
    /// first), in AVX-512 or AVX2 builds as [`map_in_place`].
    pub(crate) fn map_collect / map_collect_avx2<F: Fn(f32) -> f32>(xs: &[f32], f: F) -> Vec<f32> => map_collect_body
}

#[inline(always)]
fn map_collect_body<F: Fn(f32) -> f32>(xs: &[f32], f: F) -> Vec<f32> {
    // A plain loop over the spare capacity: `collect` goes through library code that is not
    // built for this function's target features, and does not vectorise.
    let mut out = Vec::with_capacity(xs.len());
    for (d, &x) in out.spare_capacity_mut().iter_mut().zip(xs) {
        d.write(f(x));
    }
    // SAFETY: the loop above initialised the first `xs.len()` elements (the capacity is at
    // least that).
    unsafe { out.set_len(xs.len()) };
    out
}

#[inline(always)]
fn map_body<F: Fn(f32) -> f32>(xs: &mut [f32], f: F) {
    xs.iter_mut().for_each(|x| *x = f(*x));
}

widest_dispatch! {
    /// `dst += f(a, b, c)` elementwise (a backward rule's accumulation), in AVX-512 or AVX2
    /// builds as [`map_in_place`].
    pub(crate) fn accumulate_in_place / accumulate_in_place_avx2<F: Fn(f32, f32, f32) -> f32>(
        dst: &mut [f32],
        a: &[f32],
        b: &[f32],
        c: &[f32],
        f: F,
    ) => accumulate_body
}

widest_dispatch! {
    /// `dst ← f(dst, b, c)` elementwise: [`accumulate_in_place`]'s term written over its
    /// first operand (a backward rule building a fresh buffer out of the upstream gradient),
    /// with the same bits as adding it onto zeros; AVX-512 or AVX2 builds as
    /// [`map_in_place`].
    pub(crate) fn transform_in_place / transform_in_place_avx2<F: Fn(f32, f32, f32) -> f32>(
        dst: &mut [f32],
        b: &[f32],
        c: &[f32],
        f: F,
    ) => transform_body
}

#[inline(always)]
fn transform_body<F: Fn(f32, f32, f32) -> f32>(dst: &mut [f32], b: &[f32], c: &[f32], f: F) {
    for ((d, &b), &c) in dst.iter_mut().zip(b).zip(c) {
        *d = f(*d, b, c);
    }
}

#[inline(always)]
fn accumulate_body<F: Fn(f32, f32, f32) -> f32>(dst: &mut [f32], a: &[f32], b: &[f32], c: &[f32], f: F) {
    for (((d, &a), &b), &c) in dst.iter_mut().zip(a).zip(b).zip(c) {
        *d += f(a, b, c);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Worst relative error of `f` against `reference` over `xs`, where the reference is
    /// above `floor` in magnitude, and worst absolute error everywhere.
    fn worst(xs: impl Iterator<Item = f32>, f: fn(f32) -> f32, reference: fn(f64) -> f64) -> (f64, f64) {
        let (mut rel, mut abs) = (0.0f64, 0.0f64);
        for x in xs {
            let (got, want) = (f(x) as f64, reference(x as f64));
            abs = abs.max((got - want).abs());
            if want.abs() > 1e-30 {
                rel = rel.max((got - want).abs() / want.abs());
            }
        }
        (rel, abs)
    }

    fn sweep(lo: f32, hi: f32, n: usize) -> impl Iterator<Item = f32> {
        (0..=n).map(move |i| lo + (hi - lo) * i as f32 / n as f32)
    }

    /// Tiny magnitudes of both signs, where e^x − 1 and tanh cancel if computed naively.
    fn tiny() -> impl Iterator<Item = f32> {
        (0..200).flat_map(|i| {
            let x = 10f32.powf(-30.0 + 0.15 * i as f32);
            [x, -x]
        })
    }

    #[test]
    fn fast_exp_is_within_3_ulp_of_exp() {
        let (rel, _) = worst(sweep(-87.0, 88.0, 200_000), fast_exp, f64::exp);
        assert!(rel < 3.0 * f32::EPSILON as f64, "worst relative error {rel:e}");
        assert_eq!(fast_exp(f32::NEG_INFINITY), 0.0);
        assert_eq!(fast_exp(0.0), 1.0);
    }

    #[test]
    fn fast_exp_matches_the_saturating_cast_formulation_bit_for_bit() {
        // The former 2ⁿ via `n as i32`, kept as the reference for the bit-cast version.
        fn reference(x: f32) -> f32 {
            let xc = x.clamp(-87.3, 88.7);
            let n = (xc * std::f32::consts::LOG2_E + 12_582_912.0) - 12_582_912.0;
            let r = xc - n * 0.693_145_75 - n * 1.428_606_8e-6;
            let p = 1.0
                + r * (1.0
                    + r * (0.5 + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
            let scale = f32::from_bits(((n as i32 + 127) as u32) << 23);
            if x < -87.3 {
                0.0
            } else {
                p * scale
            }
        }
        let edges = [f32::NEG_INFINITY, f32::INFINITY, -87.3, -87.29, 88.7, 88.69, -0.0, 1e-30];
        let sweep = (0..=400_000).map(|i| -100.0 + 200.0 * i as f32 / 400_000.0);
        for x in edges.into_iter().chain(sweep) {
            assert_eq!(fast_exp(x).to_bits(), reference(x).to_bits(), "x = {x}");
        }
        assert!(fast_exp(f32::NAN).is_nan());
    }

    #[test]
    fn fast_expm1_keeps_relative_precision_near_zero() {
        let xs = sweep(-87.0, 88.0, 200_000).chain(tiny());
        let (rel, _) = worst(xs, fast_expm1, f64::exp_m1);
        assert!(rel < 4.0 * f32::EPSILON as f64, "worst relative error {rel:e}");
        assert_eq!(fast_expm1(0.0), 0.0);
        assert_eq!(fast_expm1(f32::NEG_INFINITY), -1.0);
    }

    #[test]
    fn sigmoid_and_tanh_match_f64_and_saturate() {
        let xs = || sweep(-30.0, 30.0, 200_000).chain(tiny());
        let (rel, abs) = worst(xs(), sigmoid, |x| 1.0 / (1.0 + (-x).exp()));
        assert!(rel < 4.0 * f32::EPSILON as f64 && abs < 1e-7, "sigmoid: {rel:e} rel, {abs:e} abs");
        let (rel, abs) = worst(xs(), tanh, f64::tanh);
        assert!(rel < 6.0 * f32::EPSILON as f64 && abs < 2.5e-7, "tanh: {rel:e} rel, {abs:e} abs");
        for (x, s, t) in [(f32::INFINITY, 1.0, 1.0), (f32::NEG_INFINITY, 0.0, -1.0), (200.0, 1.0, 1.0)] {
            assert!((sigmoid(x) - s).abs() < 1e-30 && tanh(x) == t, "x = {x}");
        }
        assert_eq!(tanh(0.0), 0.0);
        assert_eq!(sigmoid(0.0), 0.5);
        assert!(sigmoid(f32::NAN).is_nan() && tanh(f32::NAN).is_nan());
    }

    #[test]
    fn gelu_matches_the_tanh_formula_in_f64_and_libm_in_f32() {
        // ½x(1 + tanh u) cancels for very negative x even in f64; x σ(2u) is the same
        // function without the cancellation.
        let f64_gelu = |x: f64| {
            let (c, a) = (GELU_C as f64, GELU_A as f64);
            x / (1.0 + (-2.0 * c * (x + a * x * x * x)).exp())
        };
        assert!(
            (f64_gelu(0.7)
                - 0.5 * 0.7 * (1.0 + (GELU_C as f64 * (0.7 + 0.7f64.powi(3) * GELU_A as f64)).tanh()))
            .abs()
                < 1e-15
        );
        // For negative x the rounding of u = c(x + a x³) in f32 is amplified by e^2u (by |2u|,
        // 25 at x = −6), in any f32 formula: the relative bound is looser there, and below
        // x = −6 (values under 1e-8) only the absolute error is bounded.
        let (rel, _) = worst(sweep(0.0, 12.0, 100_000).chain(tiny()), gelu, f64_gelu);
        assert!(rel < 8.0 * f32::EPSILON as f64, "gelu, x ≥ 0: {rel:e} rel");
        let (rel, _) = worst(sweep(-6.0, 0.0, 100_000), gelu, f64_gelu);
        let (_, abs) = worst(sweep(-12.0, 12.0, 200_000), gelu, f64_gelu);
        assert!(rel < 4e-6 && abs < 1e-6, "gelu: {rel:e} rel, {abs:e} abs");
        let xs = || sweep(-12.0, 12.0, 200_000).chain(tiny());
        // Against the former libm formula in f32 (what the tape computed before).
        let libm = |x: f32| 0.5 * x * (1.0 + (GELU_C * (x + GELU_A * x * x * x)).tanh());
        let worst_libm = xs().map(|x| (gelu(x) - libm(x)).abs() / libm(x).abs().max(1.0)).fold(0.0, f32::max);
        assert!(worst_libm < 1e-6, "{worst_libm:e}");
        assert_eq!(gelu(0.0), 0.0);
        assert_eq!(gelu(f32::INFINITY), f32::INFINITY);
        assert!(gelu(-1e6).abs() < 1e-30);
    }

    #[test]
    fn gelu_deriv_matches_a_central_difference_in_f64() {
        let f64_gelu = |x: f64| {
            let (c, a) = (GELU_C as f64, GELU_A as f64);
            0.5 * x * (1.0 + (c * (x + a * x * x * x)).tanh())
        };
        for x in sweep(-8.0, 8.0, 20_000) {
            let h = 1e-5;
            let want = (f64_gelu(x as f64 + h) - f64_gelu(x as f64 - h)) / (2.0 * h);
            let got = gelu_deriv(x) as f64;
            assert!((got - want).abs() < 1e-6 * (1.0 + want.abs()), "x = {x}: {got} vs {want}");
        }
    }

    #[test]
    fn partial_sums_and_maxima_equal_the_serial_ones() {
        let serial_max = |row: &[f32]| row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        for n in [0, 1, 7, 8, 9, 15, 16, 26, 52, 62] {
            let mut row: Vec<f32> = (0..n).map(|i| ((i * 37 % 11) as f32 - 5.0) * 0.25).collect();
            assert_eq!(max8(&row), serial_max(&row), "n = {n}");
            assert!((sum8(&row) - row.iter().sum::<f32>()).abs() < 1e-6, "n = {n}");
            // The maximum anywhere, hidden entries (−∞) around it, and an all-hidden row.
            for at in 0..n {
                let keep = row[at];
                row[at] = 9.0;
                assert_eq!(max8(&row), 9.0, "n = {n}, max at {at}");
                row[at] = f32::NEG_INFINITY;
                assert_eq!(max8(&row), serial_max(&row), "n = {n}, -inf at {at}");
                row[at] = keep;
            }
            assert_eq!(max8(&vec![f32::NEG_INFINITY; n]), f32::NEG_INFINITY, "n = {n}");
        }
    }

    #[test]
    fn the_vector_maps_are_bit_identical_to_the_scalar_loop() {
        let xs: Vec<f32> = sweep(-20.0, 20.0, 1001).collect();
        for f in [gelu, tanh, sigmoid, fast_exp, fast_expm1] {
            let base: Vec<f32> = xs.iter().map(|&x| f(x)).collect();
            let same = |v: &[f32]| {
                v.len() == base.len() && v.iter().zip(&base).all(|(a, b)| a.to_bits() == b.to_bits())
            };
            // The widest build the CPU has, the AVX2 one, and the baseline body.
            let (mut widest, mut avx2, mut plain) = (xs.clone(), xs.clone(), xs.clone());
            map_in_place(&mut widest, f);
            map_in_place_avx2(&mut avx2, f);
            map_body(&mut plain, f);
            assert!(same(&widest) && same(&avx2) && same(&plain));
            assert!(same(&map_collect(&xs, f)) && same(&map_collect_avx2(&xs, f)));
            assert!(same(&map_collect_body(&xs, f)));
            assert!(map_collect(&[], f).is_empty());
        }
    }

    #[test]
    fn the_gelu_gradient_written_in_place_is_the_one_added_onto_zeros_bit_for_bit() {
        let xs: Vec<f32> = sweep(-12.0, 12.0, 1003).collect();
        let g: Vec<f32> = xs.iter().map(|x| 0.3 - 0.1 * x).collect();
        let term = |g: f32, x: f32, _: f32| g * gelu_deriv(x);
        let mut added = vec![0.0; xs.len()];
        accumulate_in_place(&mut added, &g, &xs, &xs, term);
        let mut written = g.clone();
        transform_in_place(&mut written, &xs, &xs, term);
        let scalar: Vec<f32> = g.iter().zip(&xs).map(|(&g, &x)| term(g, x, x)).collect();
        for (w, (a, s)) in written.iter().zip(added.iter().zip(&scalar)) {
            assert_eq!((w.to_bits(), w.to_bits()), (a.to_bits(), s.to_bits()));
        }
    }
}
