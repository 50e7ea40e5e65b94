//! The one AVX2 dispatch of the crate's elementwise loops (FFT-input packing, spectrum
//! products, spectrogram windowing and magnitudes).

/// `avx2_dispatch!(fn name(args) => body)` defines `fn name(args)` that runs `body(args)` (an
/// `#[inline(always)]` function) in an AVX2 build when the CPU has it (eight lanes instead of
/// the baseline target's four), else as is. `body` is inlined into the AVX2 function, so its
/// loops are compiled for it; Rust never fuses a multiply and an add unless asked to, so both
/// builds give bit-identical results.
macro_rules! avx2_dispatch {
    ($(#[$meta:meta])* fn $name:ident($($arg:ident: $ty:ty),* $(,)?) => $body:ident) => {
        $(#[$meta])*
        fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx2") {
                #[target_feature(enable = "avx2")]
                unsafe fn avx2($($arg: $ty),*) {
                    $body($($arg),*)
                }
                // SAFETY: the CPU supports AVX2, checked just above.
                return unsafe { avx2($($arg),*) };
            }
            $body($($arg),*)
        }
    };
}

pub(crate) use avx2_dispatch;
