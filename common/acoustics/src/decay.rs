//! Reverberation time measured from an impulse response, the way room
//! acousticians do (ISO 3382-2): the octave band is cut out, the energy
//! decay curve is Schroeder's backward integral of the squared response,
//! and T30 is the least-squares slope of that curve from −5 to −35 dB
//! extrapolated to 60 dB.
//!
//! The band filter is applied in the frequency domain to the zero-padded
//! response (nothing wraps around): flat over the octave, with raised-cosine
//! skirts 1/6 octave wide on either side of each edge. A brick-wall octave
//! rings for as long as its sinc does, which reads short decays long (a
//! 0.3 s decay read 0.37 s at 1 kHz); the skirts shorten that ringing to
//! milliseconds.

use rustfft::num_complex::Complex;
use rustfft::FftPlanner;

/// Schroeder's energy decay curve of `h` in dB relative to its start
/// (`−∞` once no energy is left).
pub fn energy_decay_db(h: &[f32]) -> Vec<f64> {
    let mut edc = vec![0.0f64; h.len()];
    let mut acc = 0.0;
    for i in (0..h.len()).rev() {
        acc += f64::from(h[i]) * f64::from(h[i]);
        edc[i] = acc;
    }
    let total = edc.first().copied().unwrap_or(0.0);
    edc.iter().map(|&e| 10.0 * (e / total).log10()).collect()
}

/// Reverberation time of `h` (sampled at `fs`) from the least-squares slope
/// of its decay curve between `−top_db` and `−bottom_db`, extrapolated to
/// 60 dB; `None` for a silent response. The response must run well past
/// the `−bottom_db` point (about 1.5 T60 for T30): a cut response's curve
/// plunges at its end and reads short.
pub fn decay_time(h: &[f32], fs: f32, top_db: f64, bottom_db: f64) -> Option<f32> {
    let db = energy_decay_db(h);
    let first = db.iter().position(|&v| v <= -top_db)?;
    let last = db.iter().position(|&v| v <= -bottom_db)?;
    if last <= first + 1 {
        return None;
    }
    let n = (last - first + 1) as f64;
    let (mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0);
    for (i, &y) in db.iter().enumerate().take(last + 1).skip(first) {
        let x = i as f64 / fs as f64;
        sx += x;
        sy += y;
        sxx += x * x;
        sxy += x * y;
    }
    let slope = (n * sxy - sx * sy) / (n * sxx - sx * sx);
    (slope < 0.0).then(|| (-60.0 / slope) as f32)
}

/// T30 (from −5 to −35 dB) of `h`.
pub fn t30(h: &[f32], fs: f32) -> Option<f32> {
    decay_time(h, fs, 5.0, 35.0)
}

/// Half-width of the filter's skirts, octaves.
const SKIRT_OCTAVES: f32 = 1.0 / 6.0;

/// Gain of the octave filter centred on `centre` at `f` Hz.
fn octave_gain(f: f32, centre: f32) -> f32 {
    if f <= 0.0 {
        return 0.0;
    }
    let x = (f / centre).log2().abs();
    if x <= 0.5 - SKIRT_OCTAVES {
        1.0
    } else if x >= 0.5 + SKIRT_OCTAVES {
        0.0
    } else {
        let u = (x - (0.5 - SKIRT_OCTAVES)) / (2.0 * SKIRT_OCTAVES);
        (0.5 + 0.5 * (std::f32::consts::PI * u).cos()).sqrt()
    }
}

/// `h` restricted to the octave band centred on `centre` Hz (edges at
/// `centre/√2` and `centre·√2`, where the power gain is ½), same length.
pub fn octave_band(h: &[f32], fs: f32, centre: f32) -> Vec<f32> {
    let n = (2 * h.len()).next_power_of_two();
    let mut planner = FftPlanner::<f32>::new();
    let mut x: Vec<Complex<f32>> = h
        .iter()
        .map(|&v| Complex::new(v, 0.0))
        .chain(std::iter::repeat(Complex::new(0.0, 0.0)))
        .take(n)
        .collect();
    planner.plan_fft_forward(n).process(&mut x);
    for (k, v) in x.iter_mut().enumerate() {
        *v *= octave_gain(k.min(n - k) as f32 * fs / n as f32, centre);
    }
    planner.plan_fft_inverse(n).process(&mut x);
    x[..h.len()].iter().map(|c| c.re / n as f32).collect()
}

/// T30 of `h` in the octave band centred on `centre` Hz.
pub fn band_t30(h: &[f32], fs: f32, centre: f32) -> Option<f32> {
    t30(&octave_band(h, fs, centre), fs)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Exponentially decaying noise with a known T60.
    fn decaying_noise(t60: f32, fs: f32, seconds: f32) -> Vec<f32> {
        let mut state = 0x1234_5678_u64;
        let rate = 6.907_755 / t60; // amplitude: 60 dB over t60
        (0..(fs * seconds) as usize)
            .map(|i| {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                let u = (state >> 11) as f32 / (1u64 << 53) as f32 - 0.5;
                u * (-rate * i as f32 / fs).exp()
            })
            .collect()
    }

    #[test]
    fn t30_reads_the_decay_of_exponential_noise() {
        for t60 in [0.3f32, 0.6, 1.5] {
            let h = decaying_noise(t60, 16_000.0, 2.5 * t60);
            let t = t30(&h, 16_000.0).unwrap();
            assert!((t / t60 - 1.0).abs() < 0.03, "T60 {t60}: measured {t}");
            let b = band_t30(&h, 16_000.0, 1000.0).unwrap();
            assert!((b / t60 - 1.0).abs() < 0.05, "T60 {t60}: 1 kHz band {b}");
        }
    }

    #[test]
    fn silence_has_no_t30() {
        assert_eq!(t30(&[0.0; 64], 16_000.0), None);
    }

    #[test]
    fn the_octave_filter_keeps_its_band_and_drops_the_others() {
        let fs = 16_000.0;
        let tone = |f: f32| {
            (0..4096).map(|i| (2.0 * std::f32::consts::PI * f * i as f32 / fs).sin()).collect::<Vec<_>>()
        };
        let rms = |x: &[f32]| (x[512..3584].iter().map(|v| v * v).sum::<f32>() / 3072.0).sqrt();
        assert!((rms(&octave_band(&tone(1000.0), fs, 1000.0)) / rms(&tone(1000.0)) - 1.0).abs() < 0.02);
        assert!(rms(&octave_band(&tone(4000.0), fs, 1000.0)) < 0.02);
    }
}
