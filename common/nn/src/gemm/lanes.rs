//! The vectors the `gemm` module's own loops run on: one trait over the lanes of an
//! instruction set ([`Lanes`]), its AVX2 (`__m256`) and AVX-512 (`__m512`) builds, and the
//! builds a CPU runs ([`Isa`]). Each loop is written once, generic over [`Lanes`], and
//! instantiated inside a function compiled for each instruction set.

/// The instruction sets the loops have a build for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Isa {
    /// 8 lanes (AVX2 and FMA).
    Avx2,
    /// 16 lanes (AVX-512F, with AVX2 and FMA for the packing).
    Avx512,
}

impl Isa {
    /// The widest build this CPU runs, if any.
    pub(crate) fn best() -> Option<Isa> {
        Isa::available().last().copied()
    }

    /// Every build this CPU runs, narrowest first.
    pub(crate) fn available() -> &'static [Isa] {
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::is_x86_feature_detected as has;
            if has!("avx2") && has!("fma") {
                return if has!("avx512f") { &[Isa::Avx2, Isa::Avx512] } else { &[Isa::Avx2] };
            }
        }
        &[]
    }

    /// The build's name as the benches print it.
    pub(crate) fn name(self) -> &'static str {
        match self {
            Isa::Avx2 => "avx2",
            Isa::Avx512 => "avx512",
        }
    }
}

/// A vector of `L` f32 lanes and its operations, as intrinsics of one instruction set.
///
/// # Safety
///
/// Every method requires the CPU features of the vector's instruction set (AVX2 and FMA
/// for `__m256`, AVX-512F for `__m512`): the callers check them (`Isa::best` or
/// `Isa::available`) before entering a function compiled for them. [`Lanes::load`] and
/// [`Lanes::store`] also require `p` to be valid for reads (writes) of every lane the
/// mask selects (all `L` lanes without a mask).
#[cfg(target_arch = "x86_64")]
pub(crate) trait Lanes: Copy {
    /// Lanes of a vector.
    const L: usize;
    /// Which lanes a partial vector's loads and stores touch.
    type Mask: Copy;
    /// Lanes `0..tail`, for `tail` in `1..L`.
    ///
    /// # Safety
    ///
    /// The instruction set's features are present.
    unsafe fn tail_mask(tail: usize) -> Self::Mask;
    /// All lanes 0.
    ///
    /// # Safety
    ///
    /// The instruction set's features are present.
    unsafe fn zero() -> Self;
    /// Every lane `x`.
    ///
    /// # Safety
    ///
    /// The instruction set's features are present.
    unsafe fn splat(x: f32) -> Self;
    /// A vector from `p`, masked lanes read as 0 and touching no memory.
    ///
    /// # Safety
    ///
    /// The instruction set's features are present, and `p` is valid for reads of the
    /// lanes the mask selects (all `L` without one).
    unsafe fn load(p: *const f32, mask: Option<Self::Mask>) -> Self;
    /// `v` to `p`, masked lanes left as they are.
    ///
    /// # Safety
    ///
    /// The instruction set's features are present, and `p` is valid for writes of the
    /// lanes the mask selects (all `L` without one).
    unsafe fn store(p: *mut f32, v: Self, mask: Option<Self::Mask>);
    /// Lanewise `a·b`.
    ///
    /// # Safety
    ///
    /// The instruction set's features are present.
    unsafe fn mul(a: Self, b: Self) -> Self;
    /// Lanewise `a + b`.
    ///
    /// # Safety
    ///
    /// The instruction set's features are present.
    unsafe fn add(a: Self, b: Self) -> Self;
    /// `a·b + c`, one rounding.
    ///
    /// # Safety
    ///
    /// The instruction set's features are present.
    unsafe fn fma(a: Self, b: Self, c: Self) -> Self;
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    use super::Lanes;

    impl Lanes for __m256 {
        const L: usize = 8;
        type Mask = __m256i;

        #[inline(always)]
        unsafe fn tail_mask(tail: usize) -> __m256i {
            // SAFETY: the caller holds the instruction set's features (the trait's contract).
            unsafe {
                let idx = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
                _mm256_cmpgt_epi32(_mm256_set1_epi32(tail as i32), idx)
            }
        }

        #[inline(always)]
        unsafe fn zero() -> Self {
            // SAFETY: the caller holds the instruction set's features (the trait's contract).
            unsafe { _mm256_setzero_ps() }
        }

        #[inline(always)]
        unsafe fn splat(x: f32) -> Self {
            // SAFETY: the caller holds the instruction set's features (the trait's contract).
            unsafe { _mm256_set1_ps(x) }
        }

        #[inline(always)]
        unsafe fn load(p: *const f32, mask: Option<__m256i>) -> Self {
            // SAFETY: the caller holds the instruction set's features and `p` is valid for the
            // lanes the mask selects (the trait's contract).
            unsafe {
                match mask {
                    Some(m) => _mm256_maskload_ps(p, m),
                    None => _mm256_loadu_ps(p),
                }
            }
        }

        #[inline(always)]
        unsafe fn store(p: *mut f32, v: Self, mask: Option<__m256i>) {
            // SAFETY: the caller holds the instruction set's features and `p` is valid for the
            // lanes the mask selects (the trait's contract).
            unsafe {
                match mask {
                    Some(m) => _mm256_maskstore_ps(p, m, v),
                    None => _mm256_storeu_ps(p, v),
                }
            }
        }

        #[inline(always)]
        unsafe fn mul(a: Self, b: Self) -> Self {
            // SAFETY: the caller holds the instruction set's features (the trait's contract).
            unsafe { _mm256_mul_ps(a, b) }
        }

        #[inline(always)]
        unsafe fn add(a: Self, b: Self) -> Self {
            // SAFETY: the caller holds the instruction set's features (the trait's contract).
            unsafe { _mm256_add_ps(a, b) }
        }

        #[inline(always)]
        unsafe fn fma(a: Self, b: Self, c: Self) -> Self {
            // SAFETY: the caller holds the instruction set's features (the trait's contract).
            unsafe { _mm256_fmadd_ps(a, b, c) }
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use std::arch::x86_64::*;

    use super::Lanes;

    impl Lanes for __m512 {
        const L: usize = 16;
        type Mask = __mmask16;

        #[inline(always)]
        unsafe fn tail_mask(tail: usize) -> __mmask16 {
            (1u16 << tail) - 1
        }

        #[inline(always)]
        unsafe fn zero() -> Self {
            // SAFETY: the caller holds the instruction set's features (the trait's contract).
            unsafe { _mm512_setzero_ps() }
        }

        #[inline(always)]
        unsafe fn splat(x: f32) -> Self {
            // SAFETY: the caller holds the instruction set's features (the trait's contract).
            unsafe { _mm512_set1_ps(x) }
        }

        #[inline(always)]
        unsafe fn load(p: *const f32, mask: Option<__mmask16>) -> Self {
            // SAFETY: the caller holds the instruction set's features and `p` is valid for the
            // lanes the mask selects (the trait's contract).
            unsafe {
                match mask {
                    Some(m) => _mm512_maskz_loadu_ps(m, p),
                    None => _mm512_loadu_ps(p),
                }
            }
        }

        #[inline(always)]
        unsafe fn store(p: *mut f32, v: Self, mask: Option<__mmask16>) {
            // SAFETY: the caller holds the instruction set's features and `p` is valid for the
            // lanes the mask selects (the trait's contract).
            unsafe {
                match mask {
                    Some(m) => _mm512_mask_storeu_ps(p, m, v),
                    None => _mm512_storeu_ps(p, v),
                }
            }
        }

        #[inline(always)]
        unsafe fn mul(a: Self, b: Self) -> Self {
            // SAFETY: the caller holds the instruction set's features (the trait's contract).
            unsafe { _mm512_mul_ps(a, b) }
        }

        #[inline(always)]
        unsafe fn add(a: Self, b: Self) -> Self {
            // SAFETY: the caller holds the instruction set's features (the trait's contract).
            unsafe { _mm512_add_ps(a, b) }
        }

        #[inline(always)]
        unsafe fn fma(a: Self, b: Self, c: Self) -> Self {
            // SAFETY: the caller holds the instruction set's features (the trait's contract).
            unsafe { _mm512_fmadd_ps(a, b, c) }
        }
    }
}
