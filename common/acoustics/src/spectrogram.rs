//! SoundSpaces' audio observation: per channel |STFT| with n_fft 512, hop
//! 160, a 400-sample periodic Hann window zero-padded to 512 (centred), and
//! centred frames (the signal reflect-padded by 256 on each side, librosa's
//! `center=True`); then 4×4 mean pooling over (frequency, time) with
//! zero-padded partial blocks (so the last frequency row is the Nyquist
//! bin / 4); then `log1p`. Output layout `[freq][frame][channel]`:
//! 65 × 26 × 2 for one second at 16 kHz, 65 × 69 × 2 at 44.1 kHz.

use std::sync::Arc;

use rustfft::num_complex::Complex;
use rustfft::{Fft, FftPlanner};

/// FFT size.
pub const N_FFT: usize = 512;
/// Hop between frames.
pub const HOP: usize = 160;
/// Window length.
pub const WIN: usize = 400;
/// Pooling block (frequency and time).
pub const POOL: usize = 4;
/// Frequency bins of the STFT.
pub const BINS: usize = N_FFT / 2 + 1;
/// Pooled frequency rows.
pub const ROWS: usize = BINS.div_ceil(POOL);

/// STFT frames for `samples` samples.
pub fn frames(samples: usize) -> usize {
    1 + samples / HOP
}

/// Shape `(rows, pooled frames, channels)` of the observation.
pub fn shape(samples: usize, channels: usize) -> [usize; 3] {
    [ROWS, frames(samples).div_ceil(POOL), channels]
}

/// Computes spectrograms, reusing its FFT plan and buffers.
pub struct Spectrogram {
    fft: Arc<dyn Fft<f32>>,
    window: Vec<f32>,
    padded: [Vec<f32>; 2],
    buf: Vec<Complex<f32>>,
    scratch: Vec<Complex<f32>>,
    mags: Vec<f32>,
}

impl Default for Spectrogram {
    fn default() -> Self {
        Spectrogram::new()
    }
}

impl Spectrogram {
    /// A new spectrogram engine.
    pub fn new() -> Self {
        let fft = FftPlanner::new().plan_fft_forward(N_FFT);
        let mut window = vec![0.0f32; N_FFT];
        let off = (N_FFT - WIN) / 2;
        for n in 0..WIN {
            window[off + n] = (0.5 - 0.5 * (2.0 * std::f64::consts::PI * n as f64 / WIN as f64).cos()) as f32;
        }
        let scratch = vec![Complex::default(); fft.get_inplace_scratch_len()];
        Spectrogram {
            fft,
            window,
            padded: [Vec::new(), Vec::new()],
            buf: vec![Complex::default(); N_FFT],
            scratch,
            mags: Vec::new(),
        }
    }

    /// Writes the observation of `channels` (one or two equally long
    /// signals) into `out`, laid out `[row][frame][channel]`.
    pub fn compute(&mut self, channels: &[&[f32]], out: &mut [f32]) {
        let c = channels.len();
        assert!(c == 1 || c == 2, "1 or 2 channels");
        let n = channels[0].len();
        assert!(channels.iter().all(|x| x.len() == n), "channels of equal length");
        let [rows, cols, _] = shape(n, c);
        assert_eq!(out.len(), rows * cols * c, "output size");
        let nf = frames(n);
        let half = N_FFT / 2;
        for (ch, x) in channels.iter().enumerate() {
            let p = &mut self.padded[ch];
            p.clear();
            p.resize(n + 2 * half, 0.0);
            p[half..half + n].copy_from_slice(x);
            // numpy's "reflect": mirror without repeating the edge sample.
            for i in 0..half {
                p[half - 1 - i] = x[(i + 1).min(n - 1)];
                p[half + n + i] = x[n.saturating_sub(2 + i)];
            }
        }
        self.mags.clear();
        self.mags.resize(c * nf * BINS, 0.0);
        for t in 0..nf {
            let s = t * HOP;
            let left = &self.padded[0][s..s + N_FFT];
            if c == 2 {
                let right = &self.padded[1][s..s + N_FFT];
                for (((b, &w), &l), &r) in self.buf.iter_mut().zip(&self.window).zip(left).zip(right) {
                    *b = Complex::new(l * w, r * w);
                }
            } else {
                for ((b, &w), &l) in self.buf.iter_mut().zip(&self.window).zip(left) {
                    *b = Complex::new(l * w, 0.0);
                }
            }
            self.fft.process_with_scratch(&mut self.buf, &mut self.scratch);
            // Two real signals packed as re + j·im: X[k] = (Z[k] + Z*[N−k])/2,
            // Y[k] = (Z[k] − Z*[N−k])/(2j).
            for k in 0..BINS {
                let z = self.buf[k];
                let zc = self.buf[(N_FFT - k) % N_FFT].conj();
                // sqrt of the squared norm: `norm()` calls hypot, which is
                // several times slower and guards a range we never reach.
                if c == 2 {
                    self.mags[t * BINS + k] = ((z + zc) * 0.5).norm_sqr().sqrt();
                    self.mags[nf * BINS + t * BINS + k] = ((z - zc) * 0.5).norm_sqr().sqrt();
                } else {
                    self.mags[t * BINS + k] = z.norm_sqr().sqrt();
                }
            }
        }
        out.iter_mut().for_each(|v| *v = 0.0);
        for ch in 0..c {
            let m = &self.mags[ch * nf * BINS..(ch + 1) * nf * BINS];
            for t in 0..nf {
                let col = t / POOL;
                let frame = &m[t * BINS..(t + 1) * BINS];
                for (row, block) in frame.chunks(POOL).enumerate() {
                    out[(row * cols + col) * c + ch] += block.iter().sum::<f32>();
                }
            }
        }
        let inv = 1.0 / (POOL * POOL) as f32;
        for v in out.iter_mut() {
            *v = (*v * inv).ln_1p();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shapes_match_soundspaces() {
        assert_eq!(shape(16_000, 2), [65, 26, 2]);
        assert_eq!(shape(44_100, 2), [65, 69, 2]);
    }

    #[test]
    fn a_pure_tone_peaks_in_its_row_and_silence_is_zero() {
        let fs = 16_000.0;
        let f = 1000.0;
        let x: Vec<f32> =
            (0..16_000).map(|n| (2.0 * std::f64::consts::PI * f * n as f64 / fs).sin() as f32).collect();
        let [rows, cols, _] = shape(x.len(), 1);
        let mut s = Spectrogram::new();
        let mut out = vec![0.0; rows * cols];
        s.compute(&[&x], &mut out);
        // 1 kHz is bin 1000 / (16000/512) = 32 → pooled row 8.
        let col = 10;
        let best = (0..rows).max_by(|&a, &b| out[a * cols + col].total_cmp(&out[b * cols + col])).unwrap();
        assert_eq!(best, 8);
        // Against a naive DFT of the same block: frames 40..44, bins 32..36.
        let window: Vec<f64> = (0..N_FFT)
            .map(|k| {
                let n = k as f64 - 56.0;
                if (0.0..400.0).contains(&n) {
                    0.5 - 0.5 * (2.0 * std::f64::consts::PI * n / 400.0).cos()
                } else {
                    0.0
                }
            })
            .collect();
        let mut sum = 0.0f64;
        for t in 4 * col..4 * col + 4 {
            for bin in 32..36 {
                let (mut re, mut im) = (0.0f64, 0.0f64);
                for (k, w) in window.iter().enumerate() {
                    // Frame t starts at t·160 − 256 in signal time.
                    let n = (t * HOP + k) as i64 - 256;
                    let v = x[n as usize] as f64 * w;
                    let ph = -2.0 * std::f64::consts::PI * (bin * k) as f64 / N_FFT as f64;
                    re += v * ph.cos();
                    im += v * ph.sin();
                }
                sum += (re * re + im * im).sqrt();
            }
        }
        let expect = (sum / 16.0).ln_1p() as f32;
        assert!((out[8 * cols + col] - expect).abs() < 1e-3, "{} vs {expect}", out[8 * cols + col]);
        let z = vec![0.0f32; 16_000];
        let mut out2 = vec![1.0; rows * cols * 2];
        s.compute(&[&z, &z], &mut out2);
        assert!(out2.iter().all(|&v| v == 0.0));
    }

    #[test]
    fn stereo_packing_equals_two_mono_runs() {
        let a: Vec<f32> = (0..4000).map(|n| ((n * 37 % 101) as f32 / 50.0 - 1.0) * 0.3).collect();
        let b: Vec<f32> = (0..4000).map(|n| ((n as f32) * 0.05).sin()).collect();
        let [rows, cols, _] = shape(4000, 2);
        let mut s = Spectrogram::new();
        let mut both = vec![0.0; rows * cols * 2];
        s.compute(&[&a, &b], &mut both);
        let (mut ma, mut mb) = (vec![0.0; rows * cols], vec![0.0; rows * cols]);
        s.compute(&[&a], &mut ma);
        s.compute(&[&b], &mut mb);
        for i in 0..rows * cols {
            assert!((both[2 * i] - ma[i]).abs() < 1e-4 && (both[2 * i + 1] - mb[i]).abs() < 1e-4);
        }
    }
}
