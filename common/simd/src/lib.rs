//! The one SIMD dispatch of the workspace's elementwise loops: the acoustics crate's
//! (FFT-input packing, spectrum products, spectrogram windowing and magnitudes) and the
//! nn crate's (fast transcendental maps, softmax rows, LayerNorm, GRU gates, the Adam
//! update and the gradient norm).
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
//! An AVX-512 build (sixteen lanes) of every kernel was measured and not kept: on rows of 31
//! to 64 elements it was no faster overall (`mastavn bench model`, three interleaved pairs:
//! the GELU map and the softmax rows gained, the GRU gates and LayerNorm backward lost). The
//! elementwise maps of `mastavn-nn`'s fastmath (GELU and its gradient over whole tensors)
//! do take an AVX-512 build of their own, where they gained.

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
