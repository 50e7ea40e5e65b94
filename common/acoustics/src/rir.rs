//! Room impulse responses: propagation paths rendered to sampled,
//! binaural (or omnidirectional) impulse responses.
//!
//! Each discrete path is placed at its exact arrival time with the
//! fractional-delay band kernels of [`crate::bands`]; binaurally, every path
//! gets the Woodworth delay and Brown–Duda shadow of [`crate::head`] from its
//! arrival direction relative to the listener's heading. The late tail is
//! band-limited noise, a different noise per ear (decorrelated), decaying
//! per band with the room's RT60 and carrying the room's reverberant energy.

use std::sync::{Arc, Mutex, OnceLock};

use rustfft::num_complex::Complex;
use rustfft::FftPlanner;

use crate::bands::{bands_for, KernelBank, BAND_CENTRES, MAX_BANDS};
use crate::head::ears;
use crate::paths::{Propagation, Tail};
use mastavn_mix::splitmix64;
use mastavn_simd::simd_dispatch;

/// A sampled impulse response, channel-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Rir {
    /// Samples per second.
    pub sample_rate: u32,
    /// 1 (omnidirectional) or 2 (left, right).
    pub channels: usize,
    /// Samples per channel.
    pub len: usize,
    /// `channels × len` samples.
    pub data: Vec<f32>,
}

impl Rir {
    /// A silent response.
    pub fn zeros(sample_rate: u32, channels: usize, len: usize) -> Rir {
        Rir { sample_rate, channels, len, data: vec![0.0; channels * len] }
    }

    /// Channel `c`.
    pub fn channel(&self, c: usize) -> &[f32] {
        &self.data[c * self.len..(c + 1) * self.len]
    }

    /// Bytes of sample storage.
    pub fn bytes(&self) -> usize {
        self.data.len() * 4
    }
}

/// Band-limited white noise split per band and ear, one second long,
/// read circularly; shared per sample rate.
pub struct NoiseBank {
    len: usize,
    /// `[channel][band]` noise.
    noise: Vec<Vec<Vec<f32>>>,
}

impl NoiseBank {
    fn new(sample_rate: u32) -> NoiseBank {
        let len = sample_rate as usize;
        let bands = bands_for(sample_rate).max(1);
        let mut planner = FftPlanner::<f32>::new();
        let fft = planner.plan_fft_forward(len);
        let ifft = planner.plan_fft_inverse(len);
        let mut state = 0x05EE_D0FA_C005_71C5_u64;
        let mut gauss = move || {
            // Box–Muller on a SplitMix64 stream.
            let mut u = || (splitmix64(&mut state) >> 11) as f64 / (1u64 << 53) as f64;
            let (a, b) = (u().max(1e-300), u());
            ((-2.0 * a.ln()).sqrt() * (2.0 * std::f64::consts::PI * b).cos()) as f32
        };
        let edges: Vec<f32> = (0..bands - 1).map(|e| BAND_CENTRES[e] * std::f32::consts::SQRT_2).collect();
        let noise = (0..2)
            .map(|_| {
                let mut white: Vec<Complex<f32>> = (0..len).map(|_| Complex::new(gauss(), 0.0)).collect();
                fft.process(&mut white);
                (0..bands)
                    .map(|b| {
                        let lo = if b == 0 { 0.0 } else { edges[b - 1] };
                        let hi = if b + 1 == bands { f32::INFINITY } else { edges[b] };
                        let mut spec: Vec<Complex<f32>> = white
                            .iter()
                            .enumerate()
                            .map(|(k, &v)| {
                                let f = k.min(len - k) as f32 * sample_rate as f32 / len as f32;
                                if f >= lo && f < hi {
                                    v
                                } else {
                                    Complex::new(0.0, 0.0)
                                }
                            })
                            .collect();
                        ifft.process(&mut spec);
                        // Unscaled inverse: divide by len. Each band keeps
                        // the variance of its share of the (unit) white
                        // spectrum, so the bands sum to white noise, like the
                        // discrete paths' flat spectra.
                        let k = 1.0 / len as f32;
                        spec.iter().map(|c| c.re * k).collect()
                    })
                    .collect()
            })
            .collect();
        NoiseBank { len, noise }
    }
}

/// Kernel and noise tables per sample rate, built on first use.
pub struct Tables {
    /// Band kernels.
    pub kernels: KernelBank,
    /// Tail noise.
    pub noise: NoiseBank,
}

/// The tables for `sample_rate` (built once per process).
pub fn tables(sample_rate: u32) -> Arc<Tables> {
    static CACHE: OnceLock<Mutex<Vec<Arc<Tables>>>> = OnceLock::new();
    let cache = CACHE.get_or_init(|| Mutex::new(Vec::new()));
    let mut list = cache.lock().expect("tables lock");
    if let Some(t) = list.iter().find(|t| t.kernels.sample_rate() == sample_rate) {
        return t.clone();
    }
    let t = Arc::new(Tables { kernels: KernelBank::new(sample_rate), noise: NoiseBank::new(sample_rate) });
    list.push(t.clone());
    t
}

/// How the listener hears.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Ears {
    /// One omnidirectional channel, no head.
    Omni,
    /// Two ears on a spherical head whose left ear points along `left`
    /// (unit vector in the map frame).
    Binaural {
        /// Left-ear axis.
        left: [f32; 3],
    },
}

/// Renders `prop` into `out` (cleared first; its length and channel count
/// are kept).
pub fn render(prop: &Propagation, ears_of: Ears, tables: &Tables, out: &mut Rir) {
    out.data.fill(0.0);
    render_onto(prop, ears_of, tables, out);
}

/// [`render`] without the clearing: adds `prop`'s response onto `out` (for a response
/// just made by [`Rir::zeros`], the same samples as `render`).
pub fn render_onto(prop: &Propagation, ears_of: Ears, tables: &Tables, out: &mut Rir) {
    let fs = out.sample_rate as f64;
    let len = out.len;
    for p in &prop.paths {
        match ears_of {
            Ears::Omni => tables.kernels.add_path(&mut out.data[..len], p.delay as f64 * fs, &p.gains),
            Ears::Binaural { left } => {
                for (c, (offset, shadow)) in ears(p.dir, left).iter().enumerate() {
                    let mut g = p.gains;
                    for b in 0..MAX_BANDS {
                        g[b] *= shadow[b];
                    }
                    let t = (p.delay + offset) as f64 * fs;
                    tables.kernels.add_path(&mut out.data[c * len..(c + 1) * len], t, &g);
                }
            }
        }
    }
    if let Some(t) = &prop.tail {
        add_tail(t, tables, out);
    }
}

/// Where the tail starts in a response and how each band decays there.
struct TailDecay {
    /// First sample of the tail.
    start: usize,
    /// Noise-bank offset of the room.
    offset: usize,
    /// Per band, the amplitude at `start` (0 for bands the rate lacks).
    amp: [f32; MAX_BANDS],
    /// Per band, the amplitude's factors over 0..GROUP samples (`r^j`).
    powers: [[f32; GROUP]; MAX_BANDS],
    /// Per band, the factor over one group of samples (`r^GROUP`), in `f64`: the chain
    /// over a response's groups drifts by ~1e-12, not by its length times an `f32`'s
    /// rounding of the factor.
    leap: [f64; MAX_BANDS],
}

/// Samples of a tail whose amplitudes come from one amplitude per band: `a₀·r^(GROUP·q)`
/// at sample GROUP·q by a multiply chain over the groups (in `f64`, rounded to `f32`),
/// times `r^j` at sample GROUP·q + j; one vector of products per group instead of one
/// serial product per sample.
const GROUP: usize = 8;

impl TailDecay {
    /// `None` when the tail starts after the response ends.
    fn of(t: &Tail, tables: &Tables, out: &Rir) -> Option<TailDecay> {
        let fs = out.sample_rate as f32;
        let start = (t.start * fs).ceil().max(0.0) as usize;
        if start >= out.len {
            return None;
        }
        // Energy E decaying as exp(−13.8 (t − origin)/T) has per-sample variance
        // E·13.8/(T·fs)·exp(−13.8 (t − origin)/T): amplitude a₀·rⁿ per band.
        let mut amp = [0.0f32; MAX_BANDS];
        let mut powers = [[0.0f32; GROUP]; MAX_BANDS];
        let mut leap = [0.0f64; MAX_BANDS];
        let elapsed = start as f32 / fs - t.origin;
        for b in 0..tables.kernels.bands() {
            let rate = 13.815_51 / t.rt60[b].max(1e-3);
            amp[b] = (t.energy[b] * rate / fs).sqrt() * (-0.5 * rate * elapsed).exp();
            // r^j = e^(−rate·j/(2·fs)), each rounded once from f64.
            let r = |j: usize| (-0.5 * rate as f64 * j as f64 / fs as f64).exp();
            powers[b] = std::array::from_fn(|j| r(j) as f32);
            leap[b] = r(GROUP);
        }
        let offset = (t.seed % tables.noise.len as u64) as usize;
        Some(TailDecay { start, offset, amp, powers, leap })
    }
}

/// Samples of the tail's per-band amplitudes computed at once (and the run
/// length after which [`add_tail`] tests whether every band has decayed); a
/// whole number of groups.
const TAIL_BLOCK: usize = 256;
const _: () = assert!(TAIL_BLOCK.is_multiple_of(GROUP));

/// A band's amplitude below which the tail ends (tested at run ends).
const TAIL_FLOOR: f32 = 1e-9;

/// Adds the late tail: per band, noise times an exponential decay, summed over
/// bands. Each channel reads its own noise offset, in runs of up to
/// [`TAIL_BLOCK`] samples that also end where the noise bank wraps, and stops
/// after the first run at whose end every band's amplitude is below
/// [`TAIL_FLOOR`]. The amplitudes are [`GROUP`]'s (one multiply chain per
/// band over the groups, a vector of powers within each), computed a block
/// at a time for both channels; the sum over bands runs per sample in band
/// order and is added to the output after, so every sample is the same sum
/// of the same products as a sample-by-sample loop gives (the test below
/// keeps that loop).
fn add_tail(t: &Tail, tables: &Tables, out: &mut Rir) {
    let bands = tables.kernels.bands();
    let Some(TailDecay { start, offset, amp, powers, leap }) = TailDecay::of(t, tables, out) else {
        return;
    };
    let mut amp = amp.map(f64::from);
    let bank = &tables.noise;
    let len = out.len - start;
    let channels = out.channels;
    // Per channel: the noise index at sample 0 of the tail, the end of its run
    // in progress, and where it stops once a run end has said so.
    let k0: [usize; 2] = std::array::from_fn(|c| (offset + start + c * 7919) % bank.len);
    let run_end =
        |c: usize, from: usize| from + (bank.len - (k0[c] + from) % bank.len).min(len - from).min(TAIL_BLOCK);
    let mut next_end: [usize; 2] = std::array::from_fn(|c| run_end(c, 0));
    let mut stop: [Option<usize>; 2] = [None; 2];
    let mut table = [[0.0f32; TAIL_BLOCK]; MAX_BANDS];
    let mut n = 0;
    let writes = |stop: Option<usize>, n: usize| stop.is_none_or(|e| n < e);
    while n < len && (0..channels).any(|c| writes(stop[c], n)) {
        let blk = TAIL_BLOCK.min(len - n);
        // Every band (the unused ones stay 0) a group at a time, the chains side by side;
        // a last partial block fills its last group whole and leaves `amp` past its end,
        // where nothing reads it (the run there ends the tail).
        for q in (0..blk).step_by(GROUP) {
            for (((row, a), p), l) in table.iter_mut().zip(&mut amp).zip(&powers).zip(&leap) {
                let a32 = *a as f32;
                for (v, &pj) in row[q..q + GROUP].iter_mut().zip(p) {
                    *v = a32 * pj;
                }
                *a *= l;
            }
        }
        // The amplitude of band b at sample p of this block, or just after it.
        let at = |b: usize, p: usize| if p < n + blk { table[b][p - n] } else { amp[b] as f32 };
        for c in 0..channels {
            if !writes(stop[c], n) {
                continue;
            }
            while stop[c].is_none() && next_end[c] <= n + blk {
                let e = next_end[c];
                if e == len || (0..bands).all(|b| at(b, e) < TAIL_FLOOR) {
                    stop[c] = Some(e);
                } else {
                    next_end[c] = run_end(c, e);
                }
            }
            let hi = stop[c].map_or(n + blk, |e| e.min(n + blk));
            let dst = &mut out.data[c * out.len + start..(c + 1) * out.len];
            // The block in at most two pieces, split where the noise bank wraps.
            let mut p = n;
            while p < hi {
                let k = (k0[c] + p) % bank.len;
                let piece = (bank.len - k).min(hi - p);
                let noise: [&[f32]; MAX_BANDS] =
                    std::array::from_fn(|b| if b < bands { &bank.noise[c][b][k..k + piece] } else { &[] });
                let rows: [&[f32]; MAX_BANDS] = std::array::from_fn(|b| &table[b][p - n..p - n + piece]);
                tail_piece(&mut dst[p..p + piece], &rows[..bands], &noise[..bands]);
                p += piece;
            }
        }
        n += blk;
    }
}

/// Samples of a tail piece whose band sum [`tail_piece`] keeps in registers at once.
const PIECE_BLOCK: usize = 32;

simd_dispatch! {
    /// `dst[i] += Σ_b amp[b][i] · noise[b][i]`, the sum from 0 in band order, in an AVX2
    /// build when the CPU has it (a multiply and an add per term, never fused: the same
    /// bits as the scalar loop). A block of [`PIECE_BLOCK`] samples at a time sums every
    /// band in registers before it is added to `dst`, so the partial sums never go
    /// through memory.
    fn tail_piece(dst: &mut [f32], amp: &[&[f32]], noise: &[&[f32]]) => tail_piece_body
}

#[inline(always)]
fn tail_piece_body(dst: &mut [f32], amp: &[&[f32]], noise: &[&[f32]]) {
    let n = dst.len();
    let mut i = 0;
    while i + PIECE_BLOCK <= n {
        let mut acc = [0.0f32; PIECE_BLOCK];
        for (a, x) in amp.iter().zip(noise) {
            for ((s, &a), &x) in acc.iter_mut().zip(&a[i..i + PIECE_BLOCK]).zip(&x[i..i + PIECE_BLOCK]) {
                *s += a * x;
            }
        }
        for (d, &s) in dst[i..i + PIECE_BLOCK].iter_mut().zip(&acc) {
            *d += s;
        }
        i += PIECE_BLOCK;
    }
    // The last, shorter block the same way.
    let rest = n - i;
    if rest > 0 {
        let mut acc = [0.0f32; PIECE_BLOCK];
        for (a, x) in amp.iter().zip(noise) {
            for ((s, &a), &x) in acc[..rest].iter_mut().zip(&a[i..n]).zip(&x[i..n]) {
                *s += a * x;
            }
        }
        for (d, &s) in dst[i..].iter_mut().zip(&acc[..rest]) {
            *d += s;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The tail as a sample-by-sample loop: bands innermost, each band's amplitude at
    /// sample m its group's amplitude times `r^(m mod GROUP)`, the group's amplitude
    /// advanced by `r^GROUP` after the group's last sample, runs of up to 256 samples
    /// ending also where the noise wraps, stopping after the first run at whose end every
    /// band is below 1e-9.
    fn add_tail_by_sample(t: &Tail, tables: &Tables, out: &mut Rir) {
        let bands = tables.kernels.bands();
        let Some(TailDecay { start, offset, amp: amp0, powers, leap }) = TailDecay::of(t, tables, out) else {
            return;
        };
        let bank = &tables.noise;
        for c in 0..out.channels {
            let dst = &mut out.data[c * out.len + start..(c + 1) * out.len];
            let noise = &bank.noise[c];
            let mut base = amp0.map(f64::from);
            let mut k = (offset + start + c * 7919) % bank.len;
            let mut n = 0;
            while n < dst.len() {
                let run = (bank.len - k).min(dst.len() - n).min(256);
                for (i, o) in dst[n..n + run].iter_mut().enumerate() {
                    let m = n + i;
                    let mut acc = 0.0;
                    for b in 0..bands {
                        acc += base[b] as f32 * powers[b][m % GROUP] * noise[b][k + i];
                        if (m + 1) % GROUP == 0 {
                            base[b] *= leap[b];
                        }
                    }
                    *o += acc;
                }
                n += run;
                k = (k + run) % bank.len;
                if (0..bands).all(|b| base[b] as f32 * powers[b][n % GROUP] < 1e-9) {
                    break;
                }
            }
        }
    }

    /// The group chain keeps each band's amplitude on its exponential: over a 1.5 s
    /// response at 44.1 kHz, within 3e-7 (relative: two roundings to `f32` and a product)
    /// of a₀·e^(−rate·m/(2·fs)) in f64.
    #[test]
    fn tail_amplitudes_follow_their_exponentials() {
        let fs = 44_100u32;
        let tables = tables(fs);
        let tail = Tail {
            origin: 0.004,
            start: 0.02,
            energy: [0.3; MAX_BANDS],
            rt60: [1.9, 1.5, 1.1, 0.9, 0.8, 0.7, 0.5, 0.3],
            seed: 5,
        };
        let out = Rir::zeros(fs, 2, 3 * fs as usize / 2);
        let d = TailDecay::of(&tail, &tables, &out).expect("a tail inside the response");
        for b in 0..tables.kernels.bands() {
            let rate = 13.815_51f32 / tail.rt60[b];
            let mut base = d.amp[b] as f64;
            for m in 0..out.len - d.start {
                let got = (base as f32 * d.powers[b][m % GROUP]) as f64;
                let want = d.amp[b] as f64 * (-0.5 * rate as f64 * m as f64 / fs as f64).exp();
                assert!((got - want).abs() <= 3e-7 * want, "band {b} sample {m}: {got} vs {want}");
                if (m + 1) % GROUP == 0 {
                    base *= d.leap[b];
                }
            }
        }
    }

    /// Blocked over bands and shared between the ears, the tail has the bits of the
    /// sample-by-sample loop: long and short decays (the early stop inside and after a
    /// wrap of the noise bank), starts before and after the first sample, mono and
    /// binaural, on top of existing samples.
    #[test]
    fn tail_in_blocks_has_the_bits_of_the_sample_loop() {
        let mut state = 7u64;
        let mut uniform = || (splitmix64(&mut state) >> 40) as f32 / (1u64 << 24) as f32;
        for fs in [16_000u32, 44_100] {
            let tables = tables(fs);
            for case in 0..40 {
                let rt = [0.002, 0.05, 0.3, 0.9, 3.0][case % 5];
                let tail = Tail {
                    origin: 0.01 * uniform(),
                    start: if case % 7 == 0 { 0.6 } else { 0.05 * uniform() },
                    energy: std::array::from_fn(|_| 0.01 + uniform()),
                    rt60: std::array::from_fn(|_| rt * (0.5 + uniform())),
                    seed: (uniform().to_bits() as u64) << 20 ^ case as u64,
                };
                for channels in [1, 2] {
                    let len = [fs as usize / 2, 1000, 3 * fs as usize / 2][case % 3];
                    let mut a = Rir::zeros(fs, channels, len);
                    a.data
                        .iter_mut()
                        .enumerate()
                        .for_each(|(i, v)| *v = ((i * 37 % 101) as f32 - 50.0) * 1e-3);
                    let mut b = a.clone();
                    add_tail(&tail, &tables, &mut a);
                    add_tail_by_sample(&tail, &tables, &mut b);
                    let diff = a.data.iter().zip(&b.data).position(|(x, y)| x.to_bits() != y.to_bits());
                    assert_eq!(diff, None, "fs {fs} case {case} channels {channels} rt {rt}");
                }
            }
        }
    }
}
