//! Windowed-sinc building blocks shared by the resampler and the sound synthesiser.
//!
//! Terms: a *normalised frequency* is a frequency divided by the sample rate (cycles per
//! sample, so Nyquist is 0.5). A *windowed-sinc* kernel is the ideal low-pass impulse
//! response `2·fc·sinc(2·fc·x)` multiplied by a *Kaiser window*, which trades main-lobe
//! width (transition band) against side-lobe height (stop-band attenuation) through its
//! shape parameter `beta`.

use std::f64::consts::PI;

use rustfft::{num_complex::Complex, FftPlanner};

/// Kaiser `beta` used throughout the crate: about 80 dB of stop-band attenuation.
pub(crate) const KAISER_BETA: f64 = 8.0;

/// Modified Bessel function of the first kind, order zero, by its power series
/// `I0(x) = Σ ((x/2)^k / k!)²`, which converges quickly for the arguments a Kaiser window
/// needs (|x| ≤ beta).
pub(crate) fn bessel_i0(x: f64) -> f64 {
    let half = x / 2.0;
    let mut term = 1.0;
    let mut sum = 1.0;
    for k in 1..64 {
        let f = half / k as f64;
        term *= f * f;
        sum += term;
        if term < sum * 1e-17 {
            break;
        }
    }
    sum
}

/// Kaiser window at position `t` in [-1, 1] (0 at the centre); zero outside.
pub(crate) fn kaiser(t: f64, beta: f64) -> f64 {
    if t.abs() >= 1.0 {
        return 0.0;
    }
    bessel_i0(beta * (1.0 - t * t).sqrt()) / bessel_i0(beta)
}

/// `sin(πx)/(πx)`, with the removable singularity filled in.
pub(crate) fn sinc(x: f64) -> f64 {
    if x.abs() < 1e-12 {
        1.0
    } else {
        (PI * x).sin() / (PI * x)
    }
}

/// Odd-length linear-phase low-pass FIR with normalised cutoff `fc` (−6 dB point) and
/// `half_len` taps either side of the centre; the taps sum to exactly one (unit DC gain).
pub(crate) fn lowpass_kernel(fc: f64, half_len: usize) -> Vec<f64> {
    let n = 2 * half_len + 1;
    let mut h: Vec<f64> = (0..n)
        .map(|i| {
            let x = i as f64 - half_len as f64;
            2.0 * fc * sinc(2.0 * fc * x) * kaiser(x / (half_len as f64 + 1.0), KAISER_BETA)
        })
        .collect();
    let sum: f64 = h.iter().sum();
    h.iter_mut().for_each(|v| *v /= sum);
    h
}

/// Taps either side of the centre for a low-pass whose transition band is `width`
/// (normalised) wide, from Kaiser's design rule `N ≈ (A − 8) / (2.285 · 2π · width)` with
/// A = 80 dB.
pub(crate) fn half_len_for_transition(width: f64) -> usize {
    let n = (80.0 - 8.0) / (2.285 * 2.0 * PI * width);
    (n / 2.0).ceil() as usize + 1
}

/// [`filter_same`] by FFT: one transform of the whole zero-padded signal, so the cost is
/// `O(n log n)` instead of `O(n · taps)` (a 225-tap low-pass over 6 s at 44.1 kHz is 60 M
/// multiply-adds directly). Agrees with the direct form to rounding.
pub(crate) fn fft_filter_same(x: &[f64], h: &[f64]) -> Vec<f64> {
    if x.is_empty() {
        return Vec::new();
    }
    let len = (x.len() + h.len() - 1).next_power_of_two();
    let mut planner = FftPlanner::<f64>::new();
    let (fwd, inv) = (planner.plan_fft_forward(len), planner.plan_fft_inverse(len));
    let padded = |v: &[f64]| {
        let mut buf = vec![Complex::new(0.0, 0.0); len];
        buf.iter_mut().zip(v).for_each(|(b, v)| b.re = *v);
        buf
    };
    let (mut xf, mut hf) = (padded(x), padded(h));
    fwd.process(&mut xf);
    fwd.process(&mut hf);
    xf.iter_mut().zip(&hf).for_each(|(a, b)| *a *= b);
    inv.process(&mut xf);
    // The full convolution is delayed by the kernel's half length; drop that and scale
    // by 1/len for the unnormalised inverse transform.
    let half = h.len() / 2;
    xf[half..half + x.len()].iter().map(|c| c.re / len as f64).collect()
}

/// Convolves `x` with the centred odd-length kernel `h`, zero-padding the edges, and
/// returns a signal of the same length (no delay). The slow reference for
/// [`fft_filter_same`].
#[cfg_attr(not(test), allow(dead_code))]
pub(crate) fn filter_same(x: &[f64], h: &[f64]) -> Vec<f64> {
    let half = h.len() / 2;
    let n = x.len();
    let mut y = vec![0.0; n];
    for (i, out) in y.iter_mut().enumerate() {
        // y[i] = Σ_k h[k] · x[i + half − k]
        let k_lo = (i + half + 1).saturating_sub(n);
        let k_hi = (i + half).min(h.len() - 1);
        let mut acc = 0.0;
        for k in k_lo..=k_hi {
            acc += h[k] * x[i + half - k];
        }
        *out = acc;
    }
    y
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bessel_i0_matches_tabulated_values() {
        // Abramowitz & Stegun table 9.8: I0(1) = 1.266065878, I0(5) = 27.23987182.
        assert!((bessel_i0(0.0) - 1.0).abs() < 1e-15);
        assert!((bessel_i0(1.0) - 1.266_065_878).abs() < 1e-8);
        assert!((bessel_i0(5.0) - 27.239_871_82).abs() < 1e-6);
    }

    #[test]
    fn lowpass_passes_dc_and_passband_and_stops_stopband() {
        let fc = 0.2;
        let half = half_len_for_transition(0.05);
        let h = lowpass_kernel(fc, half);
        let gain = |f: f64| {
            let (mut re, mut im) = (0.0, 0.0);
            for (i, v) in h.iter().enumerate() {
                let ph = 2.0 * PI * f * i as f64;
                re += v * ph.cos();
                im += v * ph.sin();
            }
            (re * re + im * im).sqrt()
        };
        assert!((gain(0.0) - 1.0).abs() < 1e-12);
        assert!((gain(0.15) - 1.0).abs() < 1e-3, "passband gain {}", gain(0.15));
        assert!(gain(0.25) < 1e-3, "stopband gain {}", gain(0.25));
        assert!(gain(0.4) < 1e-3);
    }

    #[test]
    fn fft_filter_matches_direct_convolution() {
        let x: Vec<f64> = (0..1_000).map(|i| ((i * 7919) % 211) as f64 / 105.0 - 1.0).collect();
        for h in [lowpass_kernel(0.2, 40), vec![0.0, 0.0, 1.0], vec![0.25, 0.5, 0.25]] {
            let (fast, slow) = (fft_filter_same(&x, &h), filter_same(&x, &h));
            assert_eq!(fast.len(), x.len());
            for (a, b) in fast.iter().zip(&slow) {
                assert!((a - b).abs() < 1e-12, "{a} vs {b}");
            }
        }
        assert!(fft_filter_same(&[], &[1.0]).is_empty());
    }

    #[test]
    fn filter_same_with_unit_impulse_kernel_is_identity() {
        let x = [1.0, -2.0, 3.0, 0.5];
        assert_eq!(filter_same(&x, &[0.0, 1.0, 0.0]), x.to_vec());
        // A pure delay-by-one kernel, centred, shifts the signal by one sample.
        assert_eq!(filter_same(&x, &[0.0, 0.0, 1.0]), vec![0.0, 1.0, -2.0, 3.0]);
    }
}
