//! Frequency bands and the causal band-shaping kernels every path is
//! rendered with.
//!
//! A path's frequency response is given as one amplitude gain per octave
//! band (125 Hz … up to the Nyquist frequency). It is realised in the time
//! domain as a telescoping sum of low-pass kernels:
//! `g(f) ≈ g_top + Σ_e (g_e − g_{e+1}) · LP_e(f)`, where `LP_e` is a causal
//! low-pass at the edge between bands `e` and `e+1`. When all gains are equal
//! the sum is exactly a (fractionally delayed) impulse, so flat paths keep
//! their exact arrival time. Kernels are tabulated for [`FRACTIONS`]
//! sub-sample offsets, each already convolved with a windowed-sinc
//! fractional delay: the arrival time of a path is resolved to 1/32 sample
//! (never rounded to a whole sample).

use std::f64::consts::PI;

use mastavn_simd::simd_dispatch;

/// Octave-band centres in Hz, from 125 Hz upward.
pub const BAND_CENTRES: [f32; 8] = [125.0, 250.0, 500.0, 1000.0, 2000.0, 4000.0, 8000.0, 16000.0];

/// Most bands a sample rate can use.
pub const MAX_BANDS: usize = BAND_CENTRES.len();

/// Sub-sample positions tabulated per sample.
pub const FRACTIONS: usize = 32;

/// Taps of the fractional-delay sinc; its centre is at `SINC_TAPS / 2`.
pub const SINC_TAPS: usize = 32;

/// Per-band amplitude gains (unused upper entries are ignored).
pub type BandGains = [f32; MAX_BANDS];

/// Number of bands whose centre lies below the Nyquist frequency.
pub fn bands_for(sample_rate: u32) -> usize {
    BAND_CENTRES.iter().filter(|&&f| f < sample_rate as f32 * 0.5).count()
}

/// Tabulated kernels for one sample rate.
pub struct KernelBank {
    sample_rate: u32,
    bands: usize,
    /// Length of every tabulated kernel.
    len: usize,
    /// `delta[f]`: the fractional-delay sinc for fraction `f`.
    delta: Vec<Vec<f32>>,
    /// `lowpass[e][f]`: low-pass at edge `e` convolved with `delta[f]`.
    lowpass: Vec<Vec<Vec<f32>>>,
}

/// Impulse response of a 2nd-order Butterworth low-pass (bilinear
/// transform, pre-warped), truncated to `taps` with a half-Hann fade and
/// normalised to unit DC gain so the telescoping sum stays exact at DC.
fn butterworth_lowpass(cutoff: f64, sample_rate: f64, taps: usize) -> Vec<f64> {
    let k = (PI * cutoff / sample_rate).tan();
    let q = std::f64::consts::FRAC_1_SQRT_2;
    let norm = 1.0 / (1.0 + k / q + k * k);
    let b0 = k * k * norm;
    let (b1, b2) = (2.0 * b0, b0);
    let a1 = 2.0 * (k * k - 1.0) * norm;
    let a2 = (1.0 - k / q + k * k) * norm;
    let (mut x1, mut x2, mut y1, mut y2) = (0.0, 0.0, 0.0, 0.0);
    let mut h = Vec::with_capacity(taps);
    for n in 0..taps {
        let x = if n == 0 { 1.0 } else { 0.0 };
        let y = b0 * x + b1 * x1 + b2 * x2 - a1 * y1 - a2 * y2;
        x2 = x1;
        x1 = x;
        y2 = y1;
        y1 = y;
        h.push(y);
    }
    let fade = taps / 4;
    for i in 0..fade {
        let w = 0.5 * (1.0 + (PI * (i as f64 + 1.0) / (fade as f64 + 1.0)).cos());
        h[taps - fade + i] *= w;
    }
    let dc: f64 = h.iter().sum();
    h.iter_mut().for_each(|v| *v /= dc);
    h
}

/// Windowed-sinc (Blackman) fractional delay: a unit impulse at
/// `SINC_TAPS / 2 + frac` samples.
fn fractional_sinc(frac: f64) -> Vec<f64> {
    let centre = (SINC_TAPS / 2) as f64 + frac;
    let mut h: Vec<f64> = (0..SINC_TAPS)
        .map(|n| {
            let t = n as f64 - centre;
            let sinc = if t.abs() < 1e-12 { 1.0 } else { (PI * t).sin() / (PI * t) };
            // Blackman window centred on the delay, spanning the taps.
            let x = (n as f64 - centre) / SINC_TAPS as f64 + 0.5;
            let w = if (0.0..=1.0).contains(&x) {
                0.42 - 0.5 * (2.0 * PI * x).cos() + 0.08 * (4.0 * PI * x).cos()
            } else {
                0.0
            };
            sinc * w
        })
        .collect();
    let dc: f64 = h.iter().sum();
    h.iter_mut().for_each(|v| *v /= dc);
    h
}

fn convolve(a: &[f64], b: &[f64], len: usize) -> Vec<f32> {
    let mut out = vec![0.0f64; len];
    for (i, &x) in a.iter().enumerate() {
        for (j, &y) in b.iter().enumerate() {
            if i + j < len {
                out[i + j] += x * y;
            }
        }
    }
    out.into_iter().map(|v| v as f32).collect()
}

impl KernelBank {
    /// Builds the tables for `sample_rate` (a few milliseconds; done once
    /// per rate and shared).
    pub fn new(sample_rate: u32) -> KernelBank {
        let fs = sample_rate as f64;
        let bands = bands_for(sample_rate).max(1);
        // Long enough for the lowest edge's low-pass to ring down (~6 ms).
        let taps = ((fs * 0.006) as usize).next_power_of_two().max(64);
        let len = taps + SINC_TAPS - 1;
        let fractions: Vec<Vec<f64>> =
            (0..FRACTIONS).map(|f| fractional_sinc(f as f64 / FRACTIONS as f64)).collect();
        let delta = fractions
            .iter()
            .map(|s| s.iter().map(|&v| v as f32).chain(std::iter::repeat_n(0.0, len - SINC_TAPS)).collect())
            .collect();
        let lowpass = (0..bands - 1)
            .map(|e| {
                let edge = BAND_CENTRES[e] as f64 * std::f64::consts::SQRT_2;
                let lp = butterworth_lowpass(edge, fs, taps);
                fractions.iter().map(|s| convolve(&lp, s, len)).collect()
            })
            .collect();
        KernelBank { sample_rate, bands, len, delta, lowpass }
    }

    /// The sample rate.
    pub fn sample_rate(&self) -> u32 {
        self.sample_rate
    }

    /// Bands in use at this rate.
    pub fn bands(&self) -> usize {
        self.bands
    }

    /// Length of a rendered path kernel.
    pub fn kernel_len(&self) -> usize {
        self.len
    }

    /// Adds `gains`-shaped impulse arriving at `time` samples into `out`
    /// (parts falling outside `out` are dropped).
    pub fn add_path(&self, out: &mut [f32], time: f64, gains: &BandGains) {
        let whole = time.floor();
        let frac = ((time - whole) * FRACTIONS as f64).round() as usize;
        let (whole, frac) = if frac == FRACTIONS { (whole as i64 + 1, 0) } else { (whole as i64, frac) };
        let start = whole - (SINC_TAPS / 2) as i64;
        let b = self.bands;
        let top = gains[b - 1];
        let lo = (-start).max(0) as usize;
        let hi = ((out.len() as i64 - start).min(self.len as i64)).max(0) as usize;
        if lo >= hi {
            return;
        }
        let dst = &mut out[(start + lo as i64) as usize..(start + hi as i64) as usize];
        // The delta's term, then each low-pass step whose coefficient is not 0 (a term
        // of 0 is skipped, not added: −0 + 0 would be +0), in band order.
        let mut terms: [(f32, &[f32]); MAX_BANDS] = [(0.0, &[]); MAX_BANDS];
        terms[0] = (top, &self.delta[frac][lo..hi]);
        let mut count = 1;
        for e in 0..b - 1 {
            let c = gains[e] - gains[e + 1];
            if c != 0.0 {
                terms[count] = (c, &self.lowpass[e][frac][lo..hi]);
                count += 1;
            }
        }
        add_terms(dst, &terms[..count]);
    }
}

/// Samples of `dst` [`add_terms`] keeps in registers while it adds every term to them.
const TERM_BLOCK: usize = 32;

simd_dispatch! {
    /// `dst[i] += c·k[i]` for each term `(c, k)` in turn: per sample, the products added
    /// in term order, as one loop per term adds them, with `dst` read and written once
    /// per block of [`TERM_BLOCK`] samples instead of once per term; in an AVX2 build
    /// when the CPU has it (a multiply and an add per term, never fused: the same bits).
    fn add_terms(dst: &mut [f32], terms: &[(f32, &[f32])]) => add_terms_body
}

#[inline(always)]
fn add_terms_body(dst: &mut [f32], terms: &[(f32, &[f32])]) {
    let n = dst.len();
    let mut i = 0;
    while i + TERM_BLOCK <= n {
        let mut acc: [f32; TERM_BLOCK] = dst[i..i + TERM_BLOCK].try_into().expect("a block");
        for &(c, k) in terms {
            for (a, &v) in acc.iter_mut().zip(&k[i..i + TERM_BLOCK]) {
                *a += c * v;
            }
        }
        dst[i..i + TERM_BLOCK].copy_from_slice(&acc);
        i += TERM_BLOCK;
    }
    // The last, shorter block the same way: every term over its samples in turn.
    let rest = n - i;
    if rest > 0 {
        let mut acc = [0.0f32; TERM_BLOCK];
        acc[..rest].copy_from_slice(&dst[i..]);
        for &(c, k) in terms {
            for (a, &v) in acc[..rest].iter_mut().zip(&k[i..n]) {
                *a += c * v;
            }
        }
        dst[i..].copy_from_slice(&acc[..rest]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flat_gains_give_a_delayed_impulse_with_exact_peak() {
        let bank = KernelBank::new(16_000);
        let mut out = vec![0.0; 400];
        bank.add_path(&mut out, 100.25, &[0.5; MAX_BANDS]);
        let sum: f32 = out.iter().sum();
        assert!((sum - 0.5).abs() < 1e-4, "DC gain {sum}");
        // The band-limited impulse peaks at the whole sample next to the
        // arrival time, and its centroid sits at the arrival time itself.
        let peak = (0..out.len()).max_by(|&a, &b| out[a].abs().total_cmp(&out[b].abs())).unwrap();
        assert_eq!(peak, 100);
        let centroid: f64 =
            out.iter().enumerate().map(|(i, &v)| i as f64 * v as f64).sum::<f64>() / sum as f64;
        assert!((centroid - 100.25).abs() < 0.05, "centroid {centroid}");
    }

    /// `add_path` as one loop per term: the delta's, then each non-zero low-pass step's.
    fn add_path_by_term(bank: &KernelBank, out: &mut [f32], time: f64, gains: &BandGains) {
        let whole = time.floor();
        let frac = ((time - whole) * FRACTIONS as f64).round() as usize;
        let (whole, frac) = if frac == FRACTIONS { (whole as i64 + 1, 0) } else { (whole as i64, frac) };
        let start = whole - (SINC_TAPS / 2) as i64;
        let lo = (-start).max(0) as usize;
        let hi = ((out.len() as i64 - start).min(bank.len as i64)).max(0) as usize;
        if lo >= hi {
            return;
        }
        let dst = &mut out[(start + lo as i64) as usize..(start + hi as i64) as usize];
        let b = bank.bands;
        for (o, &d) in dst.iter_mut().zip(&bank.delta[frac][lo..hi]) {
            *o += gains[b - 1] * d;
        }
        for e in 0..b - 1 {
            let c = gains[e] - gains[e + 1];
            if c != 0.0 {
                for (o, &k) in dst.iter_mut().zip(&bank.lowpass[e][frac][lo..hi]) {
                    *o += c * k;
                }
            }
        }
    }

    /// Every term added to a block held in registers gives the bits of one loop per term:
    /// paths inside, across either end of and outside the response, gains with equal
    /// neighbours (skipped steps) and all equal, on top of samples that include −0.
    #[test]
    fn add_path_has_the_bits_of_one_loop_per_term() {
        let mut state = 0x5EED_u64;
        let mut uniform = || (mastavn_mix::splitmix64(&mut state) >> 40) as f32 / (1u64 << 24) as f32;
        for fs in [16_000u32, 44_100] {
            let bank = KernelBank::new(fs);
            let n = 3 * bank.kernel_len() / 2;
            for case in 0..60 {
                let time = match case % 5 {
                    0 => -(bank.kernel_len() as f64) * 0.5,
                    1 => n as f64 - 20.0 + uniform() as f64,
                    2 => 2.0 * n as f64,
                    _ => uniform() as f64 * n as f64,
                };
                let mut gains: BandGains = std::array::from_fn(|_| uniform());
                if case % 3 == 0 {
                    gains[2] = gains[3];
                    gains[5] = gains[6];
                }
                if case % 7 == 0 {
                    gains = [0.25; MAX_BANDS];
                }
                let mut a: Vec<f32> =
                    (0..n).map(|i| if i % 5 == 0 { -0.0 } else { uniform() - 0.5 }).collect();
                let mut b = a.clone();
                bank.add_path(&mut a, time, &gains);
                add_path_by_term(&bank, &mut b, time, &gains);
                let diff = a.iter().zip(&b).position(|(x, y)| x.to_bits() != y.to_bits());
                assert_eq!(diff, None, "fs {fs} case {case} time {time}");
            }
        }
    }

    #[test]
    fn band_gains_shape_the_spectrum() {
        let fs = 44_100u32;
        let bank = KernelBank::new(fs);
        // Low bands at 1, high bands at 0.1: a low-pass path.
        let mut g = [0.1f32; MAX_BANDS];
        g[..3].iter_mut().for_each(|v| *v = 1.0);
        let mut out = vec![0.0; 4096];
        bank.add_path(&mut out, 200.0, &g);
        let mag = |f: f64| {
            let (mut re, mut im) = (0.0f64, 0.0f64);
            for (n, &v) in out.iter().enumerate() {
                let ph = -2.0 * PI * f * n as f64 / fs as f64;
                re += v as f64 * ph.cos();
                im += v as f64 * ph.sin();
            }
            (re * re + im * im).sqrt()
        };
        assert!((mag(125.0) - 1.0).abs() < 0.1, "{}", mag(125.0));
        assert!((mag(8000.0) - 0.1).abs() < 0.03, "{}", mag(8000.0));
    }
}
