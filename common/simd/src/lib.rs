//! The one SIMD dispatch of the workspace's elementwise loops: the acoustics crate's
//! (FFT-input packing, spectrum products, the impulse response's path kernels and tail
//! band sums, spectrogram windowing and magnitudes) and the nn crate's (fast
//! transcendental maps, softmax rows, LayerNorm, GRU gates, the Adam update and the
//! gradient norm).
//!
//! `simd_dispatch!(fn name(args) => body)` defines `fn name(args)` that runs `body(args)`
//! (an `#[inline(always)]` function, so that its loops are compiled for the chosen build)
//! in an AVX2 build when the CPU has it (eight lanes instead of the baseline target's
//! four), else as is. A single generic parameter (`fn name<F: Fn(f32) -> f32>(…)`) and a
//! return type are allowed. Rust never fuses a multiply and an add unless asked to, and
//! the loops' sums run over explicit partial accumulators whose order the lane count does
//! not change, so both builds give bit-identical results: results do not depend on the
//! machine.
//!
//! `widest_dispatch!(fn name / name_avx2(args) => body)` adds an AVX-512 build (sixteen
//! lanes) in front of those two, run when the CPU has AVX-512F, with `name_avx2` the
//! [`simd_dispatch!`] function behind it (kept callable, so that tests can hold the builds
//! to each other's bits). It serves the kernels where it was measured faster: the
//! elementwise maps of `mastavn-nn`'s fastmath (GELU and its gradient over whole tensors)
//! and the spectrogram's windowing, magnitudes and log1p (the sample counts `perf` gave
//! them on `mastavn bench sim --set replica-like --case miss` and `--case stream --config
//! replica`, against the FFT rows' counts in the same run: 27–42% fewer). An AVX-512 build
//! of every kernel at once was measured and not kept: on rows of 31 to 64 elements it was no
//! faster overall (`mastavn bench model`, three interleaved pairs: the GELU map and the
//! softmax rows gained, the GRU gates and LayerNorm backward lost); nor was one of the
//! attention's softmax rows alone (`bench model --config replica`, four interleaved pairs,
//! training 0.88–0.94× in three), nor of the spectrum product and the late tail's band
//! sum, which memory bounds (within 7% of the AVX2 builds' counts).

#[macro_export]
macro_rules! simd_dispatch {
    (
        $(#[$meta:meta])*
        $vis:vis fn $name:ident $(<$g:ident: $bound:path>)? ($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)? => $body:ident
    ) => {
        $(#[$meta])*
        #[inline]
        $vis fn $name $(<$g: $bound>)? ($($arg: $ty),*) $(-> $ret)? {
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx2") {
                #[target_feature(enable = "avx2")]
                unsafe fn avx2 $(<$g: $bound>)? ($($arg: $ty),*) $(-> $ret)? {
                    $body($($arg),*)
                }
                // SAFETY: the CPU supports AVX2, checked just above.
                return unsafe { avx2($($arg),*) };
            }
            $body($($arg),*)
        }
    };
}

#[macro_export]
macro_rules! widest_dispatch {
    (
        $(#[$meta:meta])*
        $vis:vis fn $name:ident / $avx2:ident $(<$g:ident: $bound:path>)? ($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)? => $body:ident
    ) => {
        $(#[$meta])*
        #[inline]
        $vis fn $name $(<$g: $bound>)? ($($arg: $ty),*) $(-> $ret)? {
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx512f") {
                #[target_feature(enable = "avx512f")]
                unsafe fn avx512 $(<$g: $bound>)? ($($arg: $ty),*) $(-> $ret)? {
                    $body($($arg),*)
                }
                // SAFETY: the CPU supports AVX-512F, checked just above.
                return unsafe { avx512($($arg),*) };
            }
            $avx2($($arg),*)
        }

        $crate::simd_dispatch! {
            $vis fn $avx2 $(<$g: $bound>)? ($($arg: $ty),*) $(-> $ret)? => $body
        }
    };
}
