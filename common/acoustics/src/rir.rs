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
            let mut u = || {
                state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
                let mut z = state;
                z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
                z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
                ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
            };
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
    out.data.iter_mut().for_each(|v| *v = 0.0);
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

fn add_tail(t: &Tail, tables: &Tables, out: &mut Rir) {
    let fs = out.sample_rate as f32;
    let bands = tables.kernels.bands();
    let start = (t.start * fs).ceil().max(0.0) as usize;
    if start >= out.len {
        return;
    }
    let bank = &tables.noise;
    let offset = (t.seed % bank.len as u64) as usize;
    // Energy E decaying as exp(−13.8 (t − origin)/T) has per-sample variance
    // E·13.8/(T·fs)·exp(−13.8 (t − origin)/T): amplitude a₀·rⁿ per band.
    let mut amp0 = [0.0f32; MAX_BANDS];
    let mut step = [0.0f32; MAX_BANDS];
    let elapsed = start as f32 / fs - t.origin;
    for b in 0..bands {
        let rate = 13.815_51 / t.rt60[b].max(1e-3);
        amp0[b] = (t.energy[b] * rate / fs).sqrt() * (-0.5 * rate * elapsed).exp();
        step[b] = (-0.5 * rate / fs).exp();
    }
    for c in 0..out.channels {
        let dst = &mut out.data[c * out.len + start..(c + 1) * out.len];
        let noise = &bank.noise[c];
        let mut amp = amp0;
        let mut k = (offset + start + c * 7919) % bank.len;
        // Bands innermost: their decays are independent, so the loop is not
        // bound by one multiply chain.
        let mut n = 0;
        while n < dst.len() {
            let run = (bank.len - k).min(dst.len() - n).min(256);
            for (i, o) in dst[n..n + run].iter_mut().enumerate() {
                let mut acc = 0.0;
                for b in 0..bands {
                    acc += amp[b] * noise[b][k + i];
                    amp[b] *= step[b];
                }
                *o += acc;
            }
            n += run;
            k = (k + run) % bank.len;
            if amp[..bands].iter().all(|&a| a < 1e-9) {
                break;
            }
        }
    }
}
