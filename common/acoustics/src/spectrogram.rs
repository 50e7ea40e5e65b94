//! SoundSpaces' audio observation: per channel |STFT| with n_fft 512, hop
//! 160, a 400-sample periodic Hann window zero-padded to 512 (centred), and
//! centred frames (the signal reflect-padded by 256 on each side, librosa's
//! `center=True`); then 4×4 mean pooling over (frequency, time) with
//! zero-padded partial blocks (so the last frequency row is the Nyquist
//! bin / 4); then `log1p` ([`log1p`]: the crate's own, whose bits do not
//! depend on the system's libm). Output layout `[freq][frame][channel]`:
//! 65 × 26 × 2 for one second at 16 kHz, 65 × 69 × 2 at 44.1 kHz.

use std::sync::Arc;

use rustfft::num_complex::Complex;
use rustfft::{Fft, FftPlanner};

use mastavn_simd::{simd_dispatch, widest_dispatch};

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
    /// A frame that reaches past either end of the signal, reflected, per channel.
    edge: Box<[[f32; N_FFT]; 2]>,
    /// The frames of one pooled column, `POOL × N_FFT`, transformed in one call.
    buf: Vec<Complex<f32>>,
    scratch: Vec<Complex<f32>>,
    /// Spectrum bins 0..=N/2 and their mirrors N−k, split into planes
    /// (re, im, mirrored re, mirrored im) so the magnitude loop vectorises.
    planes: Box<[[f32; BINS]; 4]>,
    /// One frame's magnitudes per channel.
    mags: Box<[[f32; BINS]; 2]>,
    /// One pooled column's sums per channel.
    sums: Box<[[f32; ROWS]; 2]>,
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
            edge: Box::new([[0.0; N_FFT]; 2]),
            buf: vec![Complex::default(); POOL * N_FFT],
            scratch,
            planes: Box::new([[0.0; BINS]; 4]),
            mags: Box::new([[0.0; BINS]; 2]),
            sums: Box::new([[0.0; ROWS]; 2]),
        }
    }

    /// Writes the observation of `channels` (one or two equally long
    /// signals) into `out`, laid out `[row][frame][channel]`.
    pub fn compute(&mut self, channels: &[&[f32]], out: &mut [f32]) {
        let c = channels.len();
        assert!(c == 1 || c == 2, "1 or 2 channels");
        assert!(channels.iter().all(|x| x.len() == channels[0].len()), "channels of equal length");
        self.columns(Signal::Channels(channels), out);
    }

    /// [`Spectrogram::compute`] of two channels packed as `z = left + j·right`, each
    /// channel multiplied by `scale` first (an unscaled inverse FFT's output, read in
    /// place): the same observation, bit for bit, as `compute` of the two scaled channels.
    pub fn compute_packed(&mut self, z: &[Complex<f32>], scale: f32, out: &mut [f32]) {
        self.columns(Signal::Packed { z, scale }, out);
    }

    fn columns(&mut self, signal: Signal<'_>, out: &mut [f32]) {
        let (n, c) = (signal.len(), signal.channels());
        assert!(n > 0, "empty signal");
        let [rows, cols, _] = shape(n, c);
        assert_eq!(out.len(), rows * cols * c, "output size");
        let nf = frames(n);
        let half = N_FFT / 2;
        let inv = 1.0 / (POOL * POOL) as f32;
        // One pooled column at a time: its (up to) POOL frames in one FFT call, each
        // frame's magnitudes summed into the column's rows as they come. A row's sum
        // runs over its frames in order and, within a frame, over its bins in order,
        // as the definition reads.
        for col in 0..cols {
            let first = col * POOL;
            let count = (nf - first).min(POOL);
            for f in 0..count {
                // Frame t covers signal samples t·HOP − N/2 .. t·HOP + N/2: read in place
                // inside the signal, through the reflected edge buffers at its ends.
                let start = ((first + f) * HOP) as i64 - half as i64;
                let buf = &mut self.buf[f * N_FFT..(f + 1) * N_FFT];
                if start >= 0 && start as usize + N_FFT <= n {
                    let s = start as usize;
                    match signal {
                        Signal::Channels(x) => {
                            let right = (c == 2).then(|| &x[1][s..s + N_FFT]);
                            windowed(buf, &self.window, &x[0][s..s + N_FFT], right);
                        }
                        Signal::Packed { z, scale } => {
                            windowed_packed(buf, &self.window, &z[s..s + N_FFT], scale)
                        }
                    }
                } else {
                    let [left, right] = &mut *self.edge;
                    for (k, (l, r)) in left.iter_mut().zip(right.iter_mut()).enumerate() {
                        (*l, *r) = signal.at(reflect(start + k as i64, n));
                    }
                    windowed(buf, &self.window, &left[..], (c == 2).then_some(&right[..]));
                }
            }
            self.fft.process_with_scratch(&mut self.buf[..count * N_FFT], &mut self.scratch);
            self.sums.iter_mut().for_each(|s| s.fill(0.0));
            for f in 0..count {
                let [left, right] = &mut *self.mags;
                let right = (c == 2).then_some(&mut right[..]);
                magnitudes(&self.buf[f * N_FFT..(f + 1) * N_FFT], &mut self.planes, left, right);
                for (mags, sums) in self.mags[..c].iter().zip(self.sums.iter_mut()) {
                    pool_add(sums, mags);
                }
            }
            for row in 0..rows {
                for (ch, sums) in self.sums[..c].iter().enumerate() {
                    out[(row * cols + col) * c + ch] = sums[row] * inv;
                }
            }
        }
        log1p_in_place(out);
    }
}

/// `ln(1 + x)` of an `f32`, evaluated in `f64` and rounded once, so it is the correctly
/// rounded value but for inputs within ~1e-16 (relative) of a midpoint between two
/// floats (a test sweeps millions of inputs against `f64::ln_1p`). Written out instead of
/// `f32::ln_1p`, whose bits are the system libm's (glibc's `log1pf` is off by up to an ulp
/// and changes between versions), and vectorised over a slice by [`log1p_in_place`].
/// NaN, negative and infinite inputs, which no spectrogram holds, go to `f64::ln_1p`.
#[inline(always)]
pub fn log1p(x: f32) -> f32 {
    let v = x as f64;
    if !(0.0..f64::INFINITY).contains(&v) {
        return v.ln_1p() as f32;
    }
    log1p_nonnegative(v) as f32
}

/// `ln(1 + v)` for finite `v ≥ 0` that is an `f32` (so that `1 + v` loses no more than
/// the correction term restores), branch-free so that it vectorises: `1 + v = 2^k·m` with
/// `m` in [√½, √2), `ln m = 2·atanh(s)` with `s = (m − 1)/(m + 1)` (|s| ≤ 0.172) by its
/// series to s¹⁹ (the next term is below 1e-16 of the sum), and `(v − (u − 1))/u` for what
/// rounding `u = 1 + v` dropped. Plain products and sums, never fused, so every build
/// gives the same bits.
#[inline(always)]
fn log1p_nonnegative(v: f64) -> f64 {
    const SQRT_HALF: u64 = 0x3fe6_a09e_667f_3bcd;
    const MANTISSA: u64 = (1 << 52) - 1;
    // 2^52 + k as a double, less 2^52: k as a double without an integer conversion
    // (which AVX2 lacks for 64-bit lanes).
    const TWO_52: u64 = 0x4330_0000_0000_0000;
    let u = 1.0 + v;
    let t = u.to_bits() - SQRT_HALF;
    let k = f64::from_bits((t >> 52) | TWO_52) - f64::from_bits(TWO_52);
    let m = f64::from_bits((t & MANTISSA) + SQRT_HALF);
    let f = m - 1.0;
    let s = f / (2.0 + f);
    let z = s * s;
    let mut p = 1.0 / 19.0;
    for d in [17.0, 15.0, 13.0, 11.0, 9.0, 7.0, 5.0, 3.0] {
        p = p * z + 1.0 / d;
    }
    let ln_m = s * (2.0 + 2.0 * z * p);
    let dropped = (v - (u - 1.0)) / u;
    k * std::f64::consts::LN_2 + (ln_m + dropped)
}

widest_dispatch! {
    /// `x = log1p(x)` elementwise ([`log1p`]), in an AVX-512 or AVX2 build when the CPU has
    /// it (the same operations per element, so bit-identical).
    fn log1p_in_place / log1p_in_place_avx2(x: &mut [f32]) => log1p_in_place_body
}

#[inline(always)]
fn log1p_in_place_body(x: &mut [f32]) {
    // A fold without early exit, so that the test vectorises too.
    if x.iter().fold(true, |ok, &v| ok & (0.0..f32::INFINITY).contains(&v)) {
        x.iter_mut().for_each(|v| *v = log1p_nonnegative(*v as f64) as f32);
    } else {
        x.iter_mut().for_each(|v| *v = log1p(*v));
    }
}

/// The signal a spectrogram reads.
#[derive(Clone, Copy)]
enum Signal<'a> {
    /// One or two equally long channels.
    Channels(&'a [&'a [f32]]),
    /// Two channels packed as `left + j·right`, each to be multiplied by `scale`.
    Packed { z: &'a [Complex<f32>], scale: f32 },
}

impl Signal<'_> {
    fn len(&self) -> usize {
        match self {
            Signal::Channels(x) => x[0].len(),
            Signal::Packed { z, .. } => z.len(),
        }
    }

    fn channels(&self) -> usize {
        match self {
            Signal::Channels(x) => x.len(),
            Signal::Packed { .. } => 2,
        }
    }

    /// Sample `i` of (left, right); right is 0 for one channel.
    fn at(&self, i: usize) -> (f32, f32) {
        match self {
            Signal::Channels(x) => (x[0][i], x.get(1).map_or(0.0, |r| r[i])),
            Signal::Packed { z, scale } => (z[i].re * scale, z[i].im * scale),
        }
    }
}

/// The sample that signal index `j` (which may lie outside `0..n`) reads under numpy's
/// "reflect" padding by N/2 (mirrored without repeating the edge sample), clamped into the
/// signal for signals shorter than the padding.
fn reflect(j: i64, n: usize) -> usize {
    if j < 0 {
        ((-j) as usize).min(n - 1)
    } else if j as usize >= n {
        n.saturating_sub(2 + (j as usize - n))
    } else {
        j as usize
    }
}

simd_dispatch! {
    /// `sums[r] += ((m[4r] + m[4r+1]) + m[4r+2]) + m[4r+3]` over the pooled rows (the last
    /// row's block holds only the Nyquist bin), in an AVX2 build when the CPU has it: each
    /// block summed in bin order from zero, as `block.iter().sum()` does, so bit-identical.
    fn pool_add(sums: &mut [f32; ROWS], mags: &[f32; BINS]) => pool_add_body
}

#[inline(always)]
fn pool_add_body(sums: &mut [f32; ROWS], mags: &[f32; BINS]) {
    const FULL: usize = BINS / POOL;
    for (s, b) in sums[..FULL].iter_mut().zip(mags.chunks_exact(POOL)) {
        *s += ((b[0] + b[1]) + b[2]) + b[3];
    }
    for (s, b) in sums[FULL..].iter_mut().zip(mags[FULL * POOL..].chunks(POOL)) {
        *s += b.iter().sum::<f32>();
    }
}

widest_dispatch! {
    /// `buf = window ⊙ (scale·re(z) + j·scale·im(z))`: [`windowed`] of two scaled channels
    /// read from their packed form (the same products in the same order, so the same bits),
    /// in an AVX-512 or AVX2 build when the CPU has it.
    fn windowed_packed / windowed_packed_avx2(buf: &mut [Complex<f32>], window: &[f32], z: &[Complex<f32>], scale: f32) => windowed_packed_body
}

#[inline(always)]
fn windowed_packed_body(buf: &mut [Complex<f32>], window: &[f32], z: &[Complex<f32>], scale: f32) {
    for ((b, &w), v) in buf.iter_mut().zip(window).zip(z) {
        *b = Complex::new((v.re * scale) * w, (v.im * scale) * w);
    }
}

simd_dispatch! {
    /// `buf = window ⊙ (left + j·right)` (or `window ⊙ left` when `right` is `None`): two real
    /// frames packed into one complex FFT input, in an AVX2 build of the loop when the CPU has
    /// it (bit-identical: the same products).
    fn windowed(
        buf: &mut [Complex<f32>],
        window: &[f32],
        left: &[f32],
        right: Option<&[f32]>,
    ) => windowed_body
}

#[inline(always)]
fn windowed_body(buf: &mut [Complex<f32>], window: &[f32], left: &[f32], right: Option<&[f32]>) {
    match right {
        Some(right) => {
            for (((b, &w), &l), &r) in buf.iter_mut().zip(window).zip(left).zip(right) {
                *b = Complex::new(l * w, r * w);
            }
        }
        None => {
            for ((b, &w), &l) in buf.iter_mut().zip(window).zip(left) {
                *b = Complex::new(l * w, 0.0);
            }
        }
    }
}

widest_dispatch! {
    /// The magnitudes of one frame's bins 0..=N/2 from `z`, the FFT of
    /// `left + j·right` (or of `left` alone when `right` is `None`): two real
    /// signals packed as re + j·im give X[k] = (Z[k] + Z*[N−k])/2 and
    /// Y[k] = (Z[k] − Z*[N−k])/(2j). Runs an AVX-512 or AVX2 build when the CPU
    /// has it; the same operations in the same order as the baseline build
    /// (sqrt is correctly rounded in all), so the results are bit-identical.
    fn magnitudes / magnitudes_avx2(
        z: &[Complex<f32>],
        planes: &mut [[f32; BINS]; 4],
        left: &mut [f32],
        right: Option<&mut [f32]>,
    ) => magnitudes_body
}

#[inline(always)]
fn magnitudes_body(
    z: &[Complex<f32>],
    planes: &mut [[f32; BINS]; 4],
    left: &mut [f32],
    right: Option<&mut [f32]>,
) {
    let [re, im, mre, mim] = planes;
    for (k, v) in z[..BINS].iter().enumerate() {
        (re[k], im[k]) = (v.re, v.im);
    }
    // The mirror bin N − k; bin 0 is its own.
    (mre[0], mim[0]) = (z[0].re, z[0].im);
    for (k, w) in (1..BINS).zip(z[N_FFT - (BINS - 1)..].iter().rev()) {
        (mre[k], mim[k]) = (w.re, w.im);
    }
    let left = &mut left[..BINS];
    match right {
        Some(right) => {
            let right = &mut right[..BINS];
            for k in 0..BINS {
                // (Z + Z*_mirror)/2 and (Z − Z*_mirror)/2, then |·| as √(re² + im²)
                // (`norm()` calls hypot, several times slower, guarding a range we
                // never reach).
                let (a, b) = ((re[k] + mre[k]) * 0.5, (im[k] - mim[k]) * 0.5);
                left[k] = (a * a + b * b).sqrt();
                let (a, b) = ((re[k] - mre[k]) * 0.5, (im[k] + mim[k]) * 0.5);
                right[k] = (a * a + b * b).sqrt();
            }
        }
        None => {
            for k in 0..BINS {
                left[k] = (re[k] * re[k] + im[k] * im[k]).sqrt();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Uniform values in [-1, 1) from a xorshift sequence: deterministic test signals.
    fn uniform(mut seed: u64) -> impl FnMut() -> f32 {
        move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 40) as f32 / (1u64 << 23) as f32 - 1.0
        }
    }

    /// The planar magnitude loop computes exactly what the packed complex
    /// formula does, bin for bin and bit for bit, in both channel layouts and
    /// in the widest and the AVX2 builds.
    #[test]
    fn magnitudes_match_the_packed_complex_formula_bit_for_bit() {
        let mut next = uniform(0x9e37_79b9_7f4a_7c15);
        let z: Vec<Complex<f32>> = (0..N_FFT).map(|_| Complex::new(next() * 30.0, next() * 30.0)).collect();
        let mut planes = Box::new([[0.0; BINS]; 4]);
        let (mut l, mut r, mut mono) = (vec![0.0; BINS], vec![0.0; BINS], vec![0.0; BINS]);
        magnitudes(&z, &mut planes, &mut l, Some(&mut r));
        magnitudes(&z, &mut planes, &mut mono, None);
        let (mut l2, mut r2, mut mono2) = (vec![0.0; BINS], vec![0.0; BINS], vec![0.0; BINS]);
        magnitudes_avx2(&z, &mut planes, &mut l2, Some(&mut r2));
        magnitudes_avx2(&z, &mut planes, &mut mono2, None);
        assert!((l == l2) && (r == r2) && (mono == mono2), "the widest build against the AVX2 one");
        for k in 0..BINS {
            let (a, b) = (z[k], z[(N_FFT - k) % N_FFT].conj());
            assert_eq!(l[k].to_bits(), ((a + b) * 0.5).norm_sqr().sqrt().to_bits(), "left bin {k}");
            assert_eq!(r[k].to_bits(), ((a - b) * 0.5).norm_sqr().sqrt().to_bits(), "right bin {k}");
            assert_eq!(mono[k].to_bits(), a.norm_sqr().sqrt().to_bits(), "mono bin {k}");
        }
    }

    /// The observation by its definition, frame after frame: every frame's
    /// magnitudes, then each pooled block summed bin by bin in frame order.
    fn by_definition(channels: &[&[f32]]) -> Vec<f32> {
        let (c, n) = (channels.len(), channels[0].len());
        let [rows, cols, _] = shape(n, c);
        let s = Spectrogram::new();
        let half = N_FFT / 2;
        let padded: Vec<Vec<f32>> = channels
            .iter()
            .map(|x| {
                let at = |i: i64| {
                    x[if i < 0 {
                        -i
                    } else if i >= n as i64 {
                        2 * (n as i64 - 1) - i
                    } else {
                        i
                    } as usize]
                };
                (0..n + 2 * half).map(|i| at(i as i64 - half as i64)).collect()
            })
            .collect();
        let mut out = vec![0.0f32; rows * cols * c];
        for t in 0..frames(n) {
            let mut buf: Vec<Complex<f32>> = (0..N_FFT)
                .map(|k| {
                    let w = s.window[k];
                    let im = if c == 2 { padded[1][t * HOP + k] * w } else { 0.0 };
                    Complex::new(padded[0][t * HOP + k] * w, im)
                })
                .collect();
            s.fft.process(&mut buf);
            for ch in 0..c {
                let mags: Vec<f32> = (0..BINS)
                    .map(|k| {
                        let (a, b) = (buf[k], buf[(N_FFT - k) % N_FFT].conj());
                        let v = match (c, ch) {
                            (1, _) => a,
                            (_, 0) => (a + b) * 0.5,
                            _ => (a - b) * 0.5,
                        };
                        v.norm_sqr().sqrt()
                    })
                    .collect();
                for (row, block) in mags.chunks(POOL).enumerate() {
                    out[(row * cols + t / POOL) * c + ch] += block.iter().sum::<f32>();
                }
            }
        }
        out.iter().map(|&v| log1p(v / 16.0)).collect()
    }

    #[test]
    fn the_column_passes_are_bit_identical_to_the_definition() {
        let mut next = uniform(0x2545_f491_4f6c_dd1d);
        let mut s = Spectrogram::new();
        // Lengths whose last pooled column holds 1, 2, 3 or 4 frames.
        for n in [16_000, 44_100, 4_000, 3_999, 480, 640, 800] {
            let a: Vec<f32> = (0..n).map(|_| next() * 0.7).collect();
            let b: Vec<f32> = (0..n).map(|_| next() * 0.2).collect();
            for chans in [vec![&a[..], &b[..]], vec![&a[..]]] {
                let [rows, cols, c] = shape(n, chans.len());
                let mut out = vec![f32::NAN; rows * cols * c];
                s.compute(&chans, &mut out);
                let want = by_definition(&chans);
                for (i, (x, y)) in out.iter().zip(&want).enumerate() {
                    assert_eq!(x.to_bits(), y.to_bits(), "n {n}, {c} channels, entry {i}: {x} vs {y}");
                }
            }
        }
    }

    /// A packed, unscaled signal gives the observation of its two scaled channels, bit for
    /// bit: long signals (frames read in place) and short ones (every frame through the
    /// reflected edge buffers, some shorter than the padding).
    #[test]
    fn the_packed_signal_gives_the_bits_of_its_scaled_channels() {
        let mut next = uniform(0x6a09_e667_f3bc_c908);
        let mut s = Spectrogram::new();
        let scale = 1.0 / 69_984.0;
        for n in [44_100, 16_000, 3_999, 700, 300, 200, 3, 1] {
            let z: Vec<Complex<f32>> = (0..n).map(|_| Complex::new(next() * 5e4, next() * 2e4)).collect();
            let a: Vec<f32> = z.iter().map(|v| v.re * scale).collect();
            let b: Vec<f32> = z.iter().map(|v| v.im * scale).collect();
            let [rows, cols, c] = shape(n, 2);
            let (mut want, mut got) = (vec![f32::NAN; rows * cols * c], vec![f32::NAN; rows * cols * c]);
            s.compute(&[&a, &b], &mut want);
            s.compute_packed(&z, scale, &mut got);
            for (i, (x, y)) in got.iter().zip(&want).enumerate() {
                assert_eq!(x.to_bits(), y.to_bits(), "n {n}, entry {i}: {x} vs {y}");
            }
        }
    }

    /// `reflect` reads, for every padded position, the sample that numpy's "reflect"
    /// padding by N/2 puts there (clamped for signals shorter than the padding).
    #[test]
    fn reflect_reads_what_reflect_padding_puts_there() {
        let half = N_FFT / 2;
        for n in (1..40).chain([255, 256, 257, 511, 512, 513, 1000]) {
            let mut padded = vec![usize::MAX; n + 2 * half];
            for (i, p) in padded[half..half + n].iter_mut().enumerate() {
                *p = i;
            }
            for i in 0..half {
                padded[half - 1 - i] = (i + 1).min(n - 1);
                padded[half + n + i] = n.saturating_sub(2 + i);
            }
            for (q, &want) in padded.iter().enumerate() {
                assert_eq!(reflect(q as i64 - half as i64, n), want, "n {n}, padded index {q}");
            }
        }
    }

    /// `log1p` is `f64::ln_1p` rounded to `f32` on every input of a sweep of 2.4 million
    /// floats from 1e-30 to 1e5 (every 400th bit pattern, and every float from 0 up to a few
    /// hundred subnormals), and within an ulp of the libm's `f32::ln_1p`; the vector build
    /// gives the bits of the baseline one, non-finite and negative inputs included.
    #[test]
    fn log1p_is_the_correctly_rounded_value_on_every_build() {
        let (lo, hi) = (1e-30f32.to_bits(), 1e5f32.to_bits());
        let sweep: Vec<f32> = (0..300).chain((lo..hi).step_by(400)).map(f32::from_bits).collect();
        assert!(sweep.len() > 2_400_000);
        let mut libm_off = 0;
        for &x in &sweep {
            let got = log1p(x);
            assert_eq!(got.to_bits(), ((x as f64).ln_1p() as f32).to_bits(), "log1p({x:e})");
            let libm = x.ln_1p();
            assert!(got.to_bits().abs_diff(libm.to_bits()) <= 1, "log1p({x:e}): {got} vs libm {libm}");
            libm_off += (got != libm) as usize;
        }
        // How far the old observations were from these: reported, not a bound.
        eprintln!("libm's log1pf is off by one ulp on {libm_off} of {} inputs", sweep.len());
        let mut odd = sweep[..4096].to_vec();
        odd.extend([-0.0, -1.0, -0.5, -2.0, f32::INFINITY, f32::NAN, f32::MAX, 3.0]);
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for x in [&sweep[..100_000], &odd[..]] {
            let (mut widest, mut avx2, mut base) = (x.to_vec(), x.to_vec(), x.to_vec());
            log1p_in_place(&mut widest);
            log1p_in_place_avx2(&mut avx2);
            log1p_in_place_body(&mut base);
            assert_eq!(bits(&widest), bits(&base));
            assert_eq!(bits(&avx2), bits(&base));
            assert_eq!(bits(&base), bits(&x.iter().map(|&v| log1p(v)).collect::<Vec<_>>()));
        }
        assert_eq!(log1p(-1.0), f32::NEG_INFINITY);
        assert!(log1p(-2.0).is_nan() && log1p(f32::NAN).is_nan());
        assert_eq!((log1p(0.0), log1p(f32::INFINITY)), (0.0, f32::INFINITY));
    }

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
