//! Band-limited sample-rate conversion by windowed-sinc interpolation.
//!
//! Terms: the *lower Nyquist* is half the smaller of the two sample rates; content above it
//! cannot be represented at the output (downsampling) or does not exist in the input
//! (upsampling), so the interpolation kernel is a low-pass at that frequency. Output sample
//! `j` sits at input position `t = j · from / to`; its *phase* is the fractional part of
//! `t`. When the reduced ratio has few distinct phases (44.1 kHz ↔ 16 kHz has 160 or 441)
//! one kernel per phase is tabulated; otherwise each kernel is computed on the fly from
//! the same formula, so both paths give the same numbers.

use crate::fir::{kaiser, sinc, KAISER_BETA};

/// Kernel half-width in zero crossings of the lower rate. With the Kaiser window of
/// `KAISER_BETA` (≈ 80 dB) this gives a transition band of about 4 % of the lower rate
/// (≈ 630 Hz at 16 kHz).
const ZERO_CROSSINGS: f64 = 64.0;

/// Cutoff as a fraction of the lower Nyquist. Slightly below one so that the transition
/// band ends at the lower Nyquist and nothing aliases (≈ 7.3–7.9 kHz at 16 kHz).
const ROLLOFF: f64 = 0.95;

/// Largest number of distinct phases for which kernels are tabulated up front.
const MAX_TABLE_PHASES: u64 = 4096;

/// Converts `input` sampled at `from_rate` Hz to `to_rate` Hz.
///
/// The output has `ceil(len · to / from)` samples; signal beyond the ends is taken as
/// silence. Equal rates return the input unchanged. The result depends only on the
/// arguments (no state, no randomness).
///
/// # Panics
/// If either rate is zero.
pub fn resample(input: &[f32], from_rate: u32, to_rate: u32) -> Vec<f32> {
    assert!(from_rate > 0 && to_rate > 0, "sample rates must be positive ({from_rate} → {to_rate})");
    if from_rate == to_rate || input.is_empty() {
        return input.to_vec();
    }
    let g = gcd(from_rate as u64, to_rate as u64);
    let (p, q) = (from_rate as u64 / g, to_rate as u64 / g);
    let n_out = ((input.len() as u64 * q).div_ceil(p)) as usize;
    let kernel = Kernel::new(from_rate, to_rate);
    let table: Option<Vec<Vec<f64>>> =
        (q <= MAX_TABLE_PHASES).then(|| (0..q).map(|ph| kernel.taps(ph as f64 / q as f64)).collect());

    let mut out = Vec::with_capacity(n_out);
    for j in 0..n_out as u64 {
        let pos = j * p;
        let (base, phase) = ((pos / q) as i64, pos % q);
        let computed;
        let taps = match &table {
            Some(t) => &t[phase as usize],
            None => {
                computed = kernel.taps(phase as f64 / q as f64);
                &computed
            }
        };
        let first = base - kernel.reach;
        let mut acc = 0.0;
        for (k, h) in taps.iter().enumerate() {
            let i = first + k as i64;
            if i >= 0 && (i as usize) < input.len() {
                acc += h * input[i as usize] as f64;
            }
        }
        out.push(acc as f32);
    }
    out
}

/// The interpolation kernel for one rate pair, in units of input samples.
struct Kernel {
    /// Normalised cutoff relative to the input rate.
    fc: f64,
    /// Half-width of the window in input samples.
    half_width: f64,
    /// Taps reach this many whole input samples either side of the base sample.
    reach: i64,
}

impl Kernel {
    fn new(from_rate: u32, to_rate: u32) -> Self {
        // Relative to the input rate, the lower Nyquist is 0.5 · min(1, to/from).
        let scale = (to_rate as f64 / from_rate as f64).min(1.0);
        let half_width = ZERO_CROSSINGS / scale;
        Kernel { fc: 0.5 * ROLLOFF * scale, half_width, reach: half_width.ceil() as i64 }
    }

    /// Taps for input samples `base − reach ..= base + reach + 1` around an output at
    /// `base + frac`, normalised to unit sum so constant signals pass unchanged.
    fn taps(&self, frac: f64) -> Vec<f64> {
        let mut taps: Vec<f64> = (-self.reach..=self.reach + 1)
            .map(|k| {
                let x = k as f64 - frac;
                2.0 * self.fc * sinc(2.0 * self.fc * x) * kaiser(x / self.half_width, KAISER_BETA)
            })
            .collect();
        let sum: f64 = taps.iter().sum();
        taps.iter_mut().for_each(|t| *t /= sum);
        taps
    }
}

fn gcd(mut a: u64, mut b: u64) -> u64 {
    while b != 0 {
        (a, b) = (b, a % b);
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn sine(freq: f64, rate: u32, secs: f64) -> Vec<f32> {
        let n = (secs * rate as f64) as usize;
        (0..n).map(|i| (2.0 * PI * freq * i as f64 / rate as f64).sin() as f32).collect()
    }

    /// Amplitude of the component at `freq`, by correlating the middle of `x` (edges hold
    /// the zero-padding transient) with a complex exponential: for A·sin the result is A.
    fn amplitude_at(x: &[f32], rate: u32, freq: f64) -> f64 {
        let (lo, hi) = (x.len() / 4, 3 * x.len() / 4);
        let (mut re, mut im) = (0.0, 0.0);
        for (i, v) in x.iter().enumerate().take(hi).skip(lo) {
            let ph = 2.0 * PI * freq * i as f64 / rate as f64;
            re += *v as f64 * ph.cos();
            im += *v as f64 * ph.sin();
        }
        2.0 * (re * re + im * im).sqrt() / (hi - lo) as f64
    }

    /// Zero crossings per second in the middle half of `x`, halved: the frequency of a sine.
    fn zero_crossing_freq(x: &[f32], rate: u32) -> f64 {
        let mid = &x[x.len() / 4..3 * x.len() / 4];
        let crossings = mid.windows(2).filter(|w| (w[0] < 0.0) != (w[1] < 0.0)).count();
        crossings as f64 / 2.0 / (mid.len() as f64 / rate as f64)
    }

    #[test]
    fn sine_1khz_44100_to_16000_keeps_frequency_and_amplitude() {
        let out = resample(&sine(1000.0, 44_100, 1.0), 44_100, 16_000);
        assert_eq!(out.len(), 16_000);
        let f = zero_crossing_freq(&out, 16_000);
        assert!((f - 1000.0).abs() < 5.0, "zero-crossing frequency {f}");
        let a = amplitude_at(&out, 16_000, 1000.0);
        assert!((a - 1.0).abs() < 0.01, "amplitude {a}");
        // The reference: comparing against the ideal sine sample by sample in the middle.
        let ideal = sine(1000.0, 16_000, 1.0);
        let max_err = (4_000..12_000).map(|i| (out[i] - ideal[i]).abs()).fold(0.0f32, f32::max);
        assert!(max_err < 0.01, "max deviation from the ideal 16 kHz sine {max_err}");
    }

    #[test]
    fn sine_1khz_16000_to_44100_keeps_amplitude() {
        let out = resample(&sine(1000.0, 16_000, 1.0), 16_000, 44_100);
        assert_eq!(out.len(), 44_100);
        let a = amplitude_at(&out, 44_100, 1000.0);
        assert!((a - 1.0).abs() < 0.01, "amplitude {a}");
    }

    #[test]
    fn same_rate_is_identity() {
        let x = sine(1234.5, 16_000, 0.3);
        assert_eq!(resample(&x, 16_000, 16_000), x);
    }

    #[test]
    fn content_above_the_lower_nyquist_is_removed_not_aliased() {
        // 10 kHz at 44.1 kHz would alias to 6 kHz at 16 kHz.
        let out = resample(&sine(10_000.0, 44_100, 1.0), 44_100, 16_000);
        let a = amplitude_at(&out, 16_000, 6_000.0);
        assert!(a < 1e-3, "aliased amplitude {a}");
        let rms = (out[4_000..12_000].iter().map(|v| (*v as f64).powi(2)).sum::<f64>() / 8_000.0).sqrt();
        assert!(rms < 1e-3, "residual rms {rms}");
    }

    #[test]
    fn constant_signal_stays_constant_away_from_the_edges() {
        let out = resample(&[0.5; 4410], 44_100, 16_000);
        for v in &out[300..out.len() - 300] {
            assert!((v - 0.5).abs() < 1e-4, "{v}");
        }
    }

    /// Slow reference: every output sample as an explicit sum over all input samples of
    /// the windowed sinc centred at its position, divided by the kernel's sum.
    fn resample_reference(x: &[f32], from: u32, to: u32) -> Vec<f32> {
        let k = Kernel::new(from, to);
        let w = |d: f64| 2.0 * k.fc * sinc(2.0 * k.fc * d) * kaiser(d / k.half_width, KAISER_BETA);
        let n_out = (x.len() as u64 * to as u64).div_ceil(from as u64) as usize;
        (0..n_out)
            .map(|j| {
                let t = j as f64 * from as f64 / to as f64;
                let frac = t - t.floor();
                let norm: f64 = (-k.reach..=k.reach + 1).map(|m| w(m as f64 - frac)).sum();
                let acc: f64 = x.iter().enumerate().map(|(i, v)| w(i as f64 - t) * *v as f64).sum();
                (acc / norm) as f32
            })
            .collect()
    }

    #[test]
    fn tabulated_and_on_the_fly_paths_match_the_slow_reference() {
        let x: Vec<f32> = (0..300).map(|i| ((i * 7919) % 211) as f32 / 105.0 - 1.0).collect();
        // 44100 → 16000 has 160 phases (tabulated); 16000 → 16001 has 16001 (on the fly).
        for (from, to) in [(44_100, 16_000), (16_000, 16_001), (16_000, 44_100)] {
            let fast = resample(&x, from, to);
            let slow = resample_reference(&x, from, to);
            assert_eq!(fast.len(), slow.len());
            for (a, b) in fast.iter().zip(&slow) {
                assert!((a - b).abs() < 1e-5, "{from}->{to}: {a} vs {b}");
            }
        }
        let out = resample(&sine(440.0, 16_000, 0.5), 16_000, 16_001);
        let a = amplitude_at(&out, 16_001, 440.0);
        assert!((a - 1.0).abs() < 0.01, "amplitude {a}");
    }

    #[test]
    fn output_length_is_ceil_of_scaled_length() {
        assert_eq!(resample(&[0.0; 441], 44_100, 16_000).len(), 160);
        assert_eq!(resample(&[0.0; 442], 44_100, 16_000).len(), 161);
        assert_eq!(resample(&[0.0; 3], 8_000, 48_000).len(), 18);
        assert!(resample(&[], 8_000, 48_000).is_empty());
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(24))]
        #[test]
        fn any_rate_pair_gives_the_promised_length_and_bounded_output(
            from in 4_000u32..50_000,
            to in 4_000u32..50_000,
            x in proptest::collection::vec(-1.0f32..1.0, 0..300),
        ) {
            let y = resample(&x, from, to);
            proptest::prop_assert_eq!(y.len(), (x.len() as u64 * to as u64).div_ceil(from as u64) as usize);
            // Sum of |taps| of a windowed sinc stays well below 2, so neither does the output.
            proptest::prop_assert!(y.iter().all(|v| v.is_finite() && v.abs() < 2.0));
        }
    }
}
