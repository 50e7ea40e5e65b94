//! FFT convolution of a looping source with a two-channel impulse response.
//!
//! The observation at step t is one second of `source ⊛ rir`, where the
//! source loops (second t cycles through its seconds) and the reverb tail of
//! what played before is carried in: output samples `[t·fs, (t+1)·fs)` of the
//! convolution of the endless looped source. They depend on the input
//! window `[t·fs − (L−1), (t+1)·fs)` only (L the RIR length), so one
//! circular convolution of size `n ≥ fs + L − 1` gives them exactly, with
//! the wrap-around confined to the discarded first `L − 1` outputs. At
//! t = 0 the source is taken to have been looping already.

use std::sync::Arc;

use rustfft::num_complex::Complex;
use rustfft::{Fft, FftPlanner};

use crate::rir::Rir;
use mastavn_simd::simd_dispatch;

/// The smallest 3-smooth number (2^a 3^b) ≥ `n`. Measured with rustfft on
/// this machine, such sizes beat the nearest sizes with a factor 5 (69,984
/// points: 145 µs against 188 µs for 67,500) and powers of two up to 2×
/// larger.
pub fn fft_size(n: usize) -> usize {
    let mut m = n.max(1);
    loop {
        let mut k = m;
        for p in [2, 3] {
            while k.is_multiple_of(p) {
                k /= p;
            }
        }
        if k == 1 {
            return m;
        }
        m += 1;
    }
}

/// Convolves one second of a looping source with RIRs of a fixed length.
pub struct Convolver {
    window: usize,
    rir_len: usize,
    n: usize,
    fft: Arc<dyn Fft<f32>>,
    ifft: Arc<dyn Fft<f32>>,
    x: Vec<Complex<f32>>,
    h: Vec<Complex<f32>>,
    scratch: Vec<Complex<f32>>,
}

impl Convolver {
    /// For outputs of `window` samples and RIRs of `rir_len` samples.
    pub fn new(window: usize, rir_len: usize) -> Self {
        let n = fft_size(window + rir_len - 1);
        let mut planner = FftPlanner::new();
        let fft = planner.plan_fft_forward(n);
        let ifft = planner.plan_fft_inverse(n);
        let scratch_len = fft.get_inplace_scratch_len().max(ifft.get_inplace_scratch_len());
        Convolver {
            window,
            rir_len,
            n,
            fft,
            ifft,
            x: vec![Complex::default(); n],
            h: vec![Complex::default(); n],
            scratch: vec![Complex::default(); scratch_len],
        }
    }

    /// FFT size in use.
    pub fn fft_len(&self) -> usize {
        self.n
    }

    /// Writes output second `step` of `source` (looping) ⊛ `rir` into one
    /// slice per RIR channel.
    pub fn second(&mut self, source: &[f32], step: u64, rir: &Rir, out: &mut [&mut [f32]]) {
        let mut x = std::mem::take(&mut self.x);
        self.source_spectrum(source, step, &mut x);
        self.second_from_spectrum(&x, rir, out);
        self.x = x;
    }

    /// The spectrum (length [`Convolver::fft_len`]) of the source window
    /// that output second `step` of `source` (looping) reads: it depends on
    /// the source and the second only, not on the RIR, so a caller may keep
    /// it for [`Convolver::second_from_spectrum`] with other RIRs.
    pub fn source_spectrum(&mut self, source: &[f32], step: u64, spectrum: &mut Vec<Complex<f32>>) {
        assert!(!source.is_empty(), "empty source");
        let (n, l, w) = (self.n, self.rir_len, self.window);
        spectrum.clear();
        spectrum.reserve(n);
        let len = source.len() as i64;
        let first = step as i64 * w as i64 - (l as i64 - 1);
        // The cyclic window in runs up to the end of the source, then the zero padding.
        let mut pos = first.rem_euclid(len) as usize;
        while spectrum.len() < w + l - 1 {
            let run = (source.len() - pos).min(w + l - 1 - spectrum.len());
            spectrum.extend(source[pos..pos + run].iter().map(|&s| Complex::new(s, 0.0)));
            pos = 0;
        }
        spectrum.resize(n, Complex::default());
        self.fft.process_with_scratch(spectrum, &mut self.scratch);
    }

    /// [`Convolver::second`] from the source window's spectrum (see
    /// [`Convolver::source_spectrum`]).
    pub fn second_from_spectrum(&mut self, spectrum: &[Complex<f32>], rir: &Rir, out: &mut [&mut [f32]]) {
        assert_eq!(out.len(), rir.channels, "one output per channel");
        self.packed_from_spectrum(spectrum, rir);
        self.unpack_into(out);
    }

    /// [`Convolver::second_from_spectrum`] with the second left packed as
    /// `left + j·right` and unscaled: returns the samples and the scale (1/n) that
    /// `second_from_spectrum` multiplies them by, for a reader that takes them in place
    /// ([`crate::spectrogram::Spectrogram::compute_packed`]).
    pub fn packed_from_spectrum(&mut self, spectrum: &[Complex<f32>], rir: &Rir) -> (&[Complex<f32>], f32) {
        assert_eq!(spectrum.len(), self.n, "spectrum length");
        let mut h = std::mem::take(&mut self.h);
        self.rir_spectrum(rir, &mut h);
        // h = left + j·right. With X the (real) source spectrum,
        // X·H = X·Left + j·X·Right, whose inverse is (x⊛left) + j(x⊛right):
        // both outputs from one inverse FFT, no unpacking needed.
        multiply(&mut h, spectrum);
        self.h = h;
        self.inverse()
    }

    /// The spectrum (length [`Convolver::fft_len`]) of `rir`'s channels packed as
    /// `left + j·right`: it depends on the RIR only, so a caller may keep it for
    /// [`Convolver::second_from_spectra`] with other seconds and sources.
    pub fn rir_spectrum(&mut self, rir: &Rir, spectrum: &mut Vec<Complex<f32>>) {
        // The FFT input: the packed channels, then the zero padding.
        assert_eq!(rir.len, self.rir_len, "RIR length");
        let l = self.rir_len;
        let left = &rir.data[..l];
        spectrum.clear();
        spectrum.reserve(self.n);
        // Written once: the channels, then zeros (no zero fill under the channels).
        if rir.channels == 2 {
            spectrum.extend(left.iter().zip(&rir.data[l..2 * l]).map(|(&re, &im)| Complex::new(re, im)));
        } else {
            spectrum.extend(left.iter().map(|&re| Complex::new(re, 0.0)));
        }
        spectrum.resize(self.n, Complex::default());
        self.fft.process_with_scratch(spectrum, &mut self.scratch);
    }

    /// [`Convolver::second`] from the source window's spectrum and the RIR's (see
    /// [`Convolver::rir_spectrum`]), one output per RIR channel (one or two): the
    /// same products and inverse FFT as [`Convolver::second_from_spectrum`], so
    /// the same bits.
    pub fn second_from_spectra(
        &mut self,
        spectrum: &[Complex<f32>],
        rir_spectrum: &[Complex<f32>],
        out: &mut [&mut [f32]],
    ) {
        assert!(out.len() == 1 || out.len() == 2, "one or two channels");
        self.packed_from_spectra(spectrum, rir_spectrum);
        self.unpack_into(out);
    }

    /// [`Convolver::second_from_spectra`] with the second left packed and unscaled, as
    /// [`Convolver::packed_from_spectrum`] returns it.
    pub fn packed_from_spectra(
        &mut self,
        spectrum: &[Complex<f32>],
        rir_spectrum: &[Complex<f32>],
    ) -> (&[Complex<f32>], f32) {
        assert!(spectrum.len() == self.n && rir_spectrum.len() == self.n, "spectrum length");
        multiply_into(&mut self.h, spectrum, rir_spectrum);
        self.inverse()
    }

    /// The inverse FFT of the product in `self.h`, unscaled: the second's samples
    /// (`left + j·right`) and the scale 1/n.
    fn inverse(&mut self) -> (&[Complex<f32>], f32) {
        let (n, l, w) = (self.n, self.rir_len, self.window);
        self.ifft.process_with_scratch(&mut self.h, &mut self.scratch);
        (&self.h[l - 1..l - 1 + w], 1.0 / n as f32)
    }

    /// The second [`Convolver::inverse`] left in `self.h`, scaled, written into `out` (the
    /// real part into the first channel, the imaginary part into the second).
    fn unpack_into(&self, out: &mut [&mut [f32]]) {
        let (n, l, w) = (self.n, self.rir_len, self.window);
        let scale = 1.0 / n as f32;
        let y = &self.h[l - 1..l - 1 + w];
        for (c, o) in out.iter_mut().enumerate() {
            let o = &mut o[..w];
            if c == 0 {
                o.iter_mut().zip(y).for_each(|(v, z)| *v = z.re * scale);
            } else {
                o.iter_mut().zip(y).for_each(|(v, z)| *v = z.im * scale);
            }
        }
    }
}

simd_dispatch! {
    /// `h = x · h` elementwise (complex), in an AVX2 build when the CPU has it: the same
    /// products and sums as `Complex`'s `*`, so bit-identical.
    fn multiply(h: &mut [Complex<f32>], x: &[Complex<f32>]) => multiply_body
}

#[inline(always)]
fn multiply_body(h: &mut [Complex<f32>], x: &[Complex<f32>]) {
    for (h, x) in h.iter_mut().zip(x) {
        *h = *x * *h;
    }
}

simd_dispatch! {
    /// `out = x · h` elementwise (complex): [`multiply`] out of place, the same products.
    fn multiply_into(out: &mut [Complex<f32>], x: &[Complex<f32>], h: &[Complex<f32>]) => multiply_into_body
}

#[inline(always)]
fn multiply_into_body(out: &mut [Complex<f32>], x: &[Complex<f32>], h: &[Complex<f32>]) {
    for ((o, x), h) in out.iter_mut().zip(x).zip(h) {
        *o = *x * *h;
    }
}

/// The full linear convolution of `x` with `h` (length `x + h − 1`), by FFT.
pub fn convolve_full(x: &[f32], h: &[f32]) -> Vec<f32> {
    if x.is_empty() || h.is_empty() {
        return Vec::new();
    }
    let out_len = x.len() + h.len() - 1;
    let n = fft_size(out_len);
    let mut planner = FftPlanner::new();
    let fft = planner.plan_fft_forward(n);
    let ifft = planner.plan_fft_inverse(n);
    // x in the real part, h in the imaginary part: one forward FFT gives
    // both spectra, X[k] = (Z[k] + Z*[n−k])/2 and H[k] = (Z[k] − Z*[n−k])/2j.
    let mut z: Vec<Complex<f32>> = (0..n)
        .map(|i| Complex::new(x.get(i).copied().unwrap_or(0.0), h.get(i).copied().unwrap_or(0.0)))
        .collect();
    fft.process(&mut z);
    let mut y: Vec<Complex<f32>> = (0..n)
        .map(|k| {
            let (a, b) = (z[k], z[(n - k) % n].conj());
            let xs = (a + b) * 0.5;
            let hs = (a - b) * Complex::new(0.0, -0.5);
            xs * hs
        })
        .collect();
    ifft.process(&mut y);
    y[..out_len].iter().map(|c| c.re / n as f32).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn full_convolution_matches_the_direct_sum() {
        let x: Vec<f32> = (0..50).map(|i| (i as f32 * 0.7).sin()).collect();
        let h: Vec<f32> = (0..13).map(|i| 1.0 / (1.0 + i as f32)).collect();
        let y = convolve_full(&x, &h);
        assert_eq!(y.len(), 62);
        for (n, &v) in y.iter().enumerate() {
            let e: f32 = (0..h.len()).filter(|&k| n >= k && n - k < x.len()).map(|k| x[n - k] * h[k]).sum();
            assert!((v - e).abs() < 1e-4, "{n}: {v} vs {e}");
        }
    }

    #[test]
    fn fft_sizes_are_smooth() {
        assert_eq!(fft_size(1000), 1024);
        assert_eq!(fft_size(1025), 1152);
        assert_eq!(fft_size(66_149), 69_984);
        assert_eq!(fft_size(23_999), 24_576);
    }

    /// A kept RIR spectrum gives the bits of transforming the RIR each time.
    #[test]
    fn second_from_spectra_equals_second_from_spectrum_bit_for_bit() {
        let (w, l) = (90, 41);
        let src: Vec<f32> = (0..200).map(|i| ((i * 37 % 101) as f32 / 50.0 - 1.0) * 0.7).collect();
        let mut rir = Rir::zeros(90, 2, l);
        rir.data.iter_mut().enumerate().for_each(|(i, v)| *v = ((i * 13 % 29) as f32 - 14.0) / 14.0);
        let mut conv = Convolver::new(w, l);
        let (mut x, mut h) = (Vec::new(), Vec::new());
        conv.rir_spectrum(&rir, &mut h);
        assert_eq!(h.len(), conv.fft_len());
        let (mut a, mut b, mut c, mut d) = (vec![0.0; w], vec![0.0; w], vec![0.0; w], vec![0.0; w]);
        for step in [0u64, 1, 3] {
            conv.source_spectrum(&src, step, &mut x);
            conv.second_from_spectrum(&x, &rir, &mut [&mut a, &mut b]);
            conv.second_from_spectra(&x, &h, &mut [&mut c, &mut d]);
            let same = |p: &[f32], q: &[f32]| p.iter().zip(q).all(|(u, v)| u.to_bits() == v.to_bits());
            assert!(same(&a, &c) && same(&b, &d), "step {step}");
            assert!(a.iter().any(|&v| v != 0.0) && b.iter().any(|&v| v != 0.0));
        }
    }

    /// FFT convolution equals the direct sum over the looped source.
    #[test]
    fn matches_direct_convolution_with_carried_tail() {
        let w = 100;
        let l = 37;
        let src: Vec<f32> = (0..250).map(|i| (i * 7919 % 113) as f32 / 56.0 - 1.0).collect();
        let mut rir = Rir::zeros(100, 2, l);
        for i in 0..l {
            rir.data[i] = ((i * 31 % 17) as f32 - 8.0) / 8.0;
            rir.data[l + i] = (i as f32 * 0.3).cos();
        }
        let mut conv = Convolver::new(w, l);
        let (mut a, mut b) = (vec![0.0; w], vec![0.0; w]);
        for step in [0u64, 1, 2, 7] {
            conv.second(&src, step, &rir, &mut [&mut a, &mut b]);
            for i in 0..w {
                let t = step as i64 * w as i64 + i as i64;
                let mut ea = 0.0f64;
                let mut eb = 0.0f64;
                for k in 0..l {
                    let s = src[(t - k as i64).rem_euclid(src.len() as i64) as usize] as f64;
                    ea += s * rir.data[k] as f64;
                    eb += s * rir.data[l + k] as f64;
                }
                assert!(
                    (a[i] as f64 - ea).abs() < 1e-4 && (b[i] as f64 - eb).abs() < 1e-4,
                    "step {step} i {i}"
                );
            }
        }
    }
}
