//! The procedural sound library: [`NUM_SOUNDS`] deterministic, distinct sounds in twelve
//! families, generated directly at any sample rate.
//!
//! Terms:
//! - *sound id*: `0..NUM_SOUNDS`. The *family* is `id % 12` (in the order of
//!   [`Family::ALL`]) and the *variant* is `id / 12`, so consecutive ids cycle through the
//!   families and every split holds many of them (train all 12, val 11, test all 12).
//! - *split*: train = ids `0..73`, val = `73..84`, test = `84..102` (fixed; other crates
//!   rely on it). Test sounds are the "unheard" sounds of the evaluation.
//! - *length*: a whole number of seconds in 3..=6, fixed per id ([`duration_secs`]), so a
//!   sound is `duration_secs(id) · rate` samples at every rate.
//! - *band limit*: content is kept below [`BAND_LIMIT_HZ`] (or 45 % of the rate, if that is
//!   lower): generators stop partials at ~6.5 kHz and a final Kaiser low-pass (cutoff
//!   7 kHz, stop band from 7.5 kHz) removes the rest, so a sound is the same sound at
//!   16 kHz and 44.1 kHz and nothing aliases at 16 kHz.
//! - *colouring*: after synthesis every sound passes two gentle random peaking filters
//!   (±3–8 dB), as if each were recorded on its own device, so that sounds of one sub-type
//!   differ in spectral envelope as well as in pattern.
//! - *level*: every sound is scaled to an RMS of [`TARGET_RMS`] (−20 dBFS), unless that
//!   would lift its peak above [`PEAK_LIMIT`]; then it is scaled so the peak is exactly
//!   `PEAK_LIMIT` (sparse sounds such as clicks end up quieter than dense ones).
//! - *deterministic*: the samples depend only on (id, rate): randomness comes from a
//!   SplitMix64 stream seeded from the id, and all arithmetic is sequential `f64`.

mod noisy;
mod synth;
mod tonal;
mod voice;

use std::ops::Range;

use crate::fir::{fft_filter_same, half_len_for_transition, lowpass_kernel};
use synth::{Biquad, Ctx, Random, Rng};

/// Number of procedural sounds.
pub const NUM_SOUNDS: usize = 102;

/// Ids of the training sounds.
pub const TRAIN_IDS: Range<usize> = 0..73;
/// Ids of the validation sounds.
pub const VAL_IDS: Range<usize> = 73..84;
/// Ids of the test ("unheard") sounds.
pub const TEST_IDS: Range<usize> = 84..NUM_SOUNDS;

/// Upper edge of the content of every sound, in Hz (the final low-pass's −6 dB point).
pub const BAND_LIMIT_HZ: f64 = 7_000.0;
/// RMS level every sound is scaled to, unless its peak would exceed [`PEAK_LIMIT`].
pub const TARGET_RMS: f64 = 0.1;
/// Largest absolute sample value of any sound.
pub const PEAK_LIMIT: f64 = 0.9;

/// Which part of an experiment may use a sound.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum SoundSplit {
    /// Sounds agents are trained on ("heard").
    Train,
    /// Sounds for model selection.
    Val,
    /// Held-out sounds for the "unheard" evaluation.
    Test,
}

impl SoundSplit {
    /// All splits, in id order.
    pub const ALL: [SoundSplit; 3] = [SoundSplit::Train, SoundSplit::Val, SoundSplit::Test];

    /// The procedural sound ids of this split.
    pub fn ids(self) -> Range<usize> {
        match self {
            SoundSplit::Train => TRAIN_IDS,
            SoundSplit::Val => VAL_IDS,
            SoundSplit::Test => TEST_IDS,
        }
    }

    /// Lower-case name, as used for folder names: `train`, `val`, `test`.
    pub fn as_str(self) -> &'static str {
        match self {
            SoundSplit::Train => "train",
            SoundSplit::Val => "val",
            SoundSplit::Test => "test",
        }
    }
}

/// The kind of source a procedural sound imitates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Family {
    /// Telephone ringing: two-tone bursts, warbles and trills in ring cadences.
    PhoneRing,
    /// Sirens and alarms: wail, yelp, hi-lo, beeping and whoop sweeps, square-ish timbre.
    Alarm,
    /// Speech-like babble: a glottal pulse train with an intonation contour through four
    /// gliding formant resonators, with fricative bursts and pauses.
    Speech,
    /// Melodies of harmonic notes with ADSR envelopes (flute, clarinet, string, organ).
    Music,
    /// Struck inharmonic partials that decay: bells, piano strings, mallet bars.
    Bell,
    /// Engines and motors: low firing harmonics plus amplitude-modulated noise.
    Engine,
    /// Water and noise: streams, rain, bubbling, surf (filtered noise and bubbles).
    Water,
    /// Bird-like FM chirps, trills and insect pulses.
    Chirp,
    /// Clicks and ticks: clocks, typing, metronomes, Geiger counters.
    Clicks,
    /// Steady hums: mains hum, fans, fridges, ventilation.
    Hum,
    /// Door knocks, footsteps and hammering: noise bursts through resonances.
    Knock,
    /// Dog-bark-like bursts, growls and yelps.
    Bark,
}

impl Family {
    /// The families in id order: sound `id` belongs to `ALL[id % 12]`.
    pub const ALL: [Family; 12] = [
        Family::PhoneRing,
        Family::Alarm,
        Family::Speech,
        Family::Music,
        Family::Bell,
        Family::Engine,
        Family::Water,
        Family::Chirp,
        Family::Clicks,
        Family::Hum,
        Family::Knock,
        Family::Bark,
    ];

    /// Snake-case name used as the prefix of sound names.
    pub fn as_str(self) -> &'static str {
        match self {
            Family::PhoneRing => "phone_ring",
            Family::Alarm => "alarm",
            Family::Speech => "speech",
            Family::Music => "music",
            Family::Bell => "bell",
            Family::Engine => "engine",
            Family::Water => "water",
            Family::Chirp => "chirp",
            Family::Clicks => "clicks",
            Family::Hum => "hum",
            Family::Knock => "knock",
            Family::Bark => "bark",
        }
    }
}

fn check_id(id: usize) {
    assert!(id < NUM_SOUNDS, "sound id {id} out of range 0..{NUM_SOUNDS}");
}

/// The family of sound `id`.
///
/// # Panics
/// If `id >= NUM_SOUNDS` (as do all functions here taking an id).
pub fn family(id: usize) -> Family {
    check_id(id);
    Family::ALL[id % Family::ALL.len()]
}

/// The variant number of sound `id` within its family.
pub fn variant(id: usize) -> usize {
    check_id(id);
    id / Family::ALL.len()
}

/// Unique name of sound `id`: family and variant, e.g. `phone_ring_03`.
pub fn name(id: usize) -> String {
    format!("{}_{:02}", family(id).as_str(), variant(id))
}

/// The split of sound `id`.
pub fn split(id: usize) -> SoundSplit {
    check_id(id);
    SoundSplit::ALL.into_iter().find(|s| s.ids().contains(&id)).expect("splits cover all ids")
}

/// Length of sound `id` in whole seconds, in 3..=6.
pub fn duration_secs(id: usize) -> u32 {
    check_id(id);
    // A fixed scramble so lengths vary within each family and each split.
    3 + ((id * 7 + id / 12) % 4) as u32
}

/// Number of samples of sound `id` at `sample_rate`.
pub fn num_samples(id: usize, sample_rate: u32) -> usize {
    duration_secs(id) as usize * sample_rate as usize
}

/// Generates sound `id` at `sample_rate` Hz: mono, [`num_samples`] long, band-limited and
/// levelled as described in the module docs. Rates of 8 kHz and up are meant; lower rates
/// work but lose the families that live above their band limit.
///
/// # Panics
/// If `id >= NUM_SOUNDS` or `sample_rate == 0`.
pub fn generate(id: usize, sample_rate: u32) -> Vec<f32> {
    check_id(id);
    assert!(sample_rate > 0, "sample rate must be positive");
    let sr = sample_rate as f64;
    let limit = BAND_LIMIT_HZ.min(0.45 * sr);
    let seed = 0x4D41_5354_4156_4E00 ^ (id as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    let mut ctx = Ctx {
        sr,
        n: num_samples(id, sample_rate),
        top: 0.93 * limit,
        variant: variant(id),
        rng: Rng::new(seed),
    };
    let raw = match family(id) {
        Family::PhoneRing => tonal::phone(&mut ctx),
        Family::Alarm => tonal::alarm(&mut ctx),
        Family::Speech => voice::speech(&mut ctx),
        Family::Music => tonal::music(&mut ctx),
        Family::Bell => tonal::bell(&mut ctx),
        Family::Engine => noisy::engine(&mut ctx),
        Family::Water => noisy::water(&mut ctx),
        Family::Chirp => tonal::chirp(&mut ctx),
        Family::Clicks => noisy::clicks(&mut ctx),
        Family::Hum => noisy::hum(&mut ctx),
        Family::Knock => noisy::knock(&mut ctx),
        Family::Bark => voice::bark(&mut ctx),
    };
    debug_assert_eq!(raw.len(), ctx.n);
    let raw = colour(&raw, sr, id);
    // Transition band from `limit − width/2` to `limit + width/2`: 6.5–7.5 kHz at 16 kHz.
    let width = (1_000.0f64).min(0.05 * sr);
    let kernel = lowpass_kernel(limit / sr, half_len_for_transition(width / sr));
    level(&fft_filter_same(&raw, &kernel))
}

/// Two gentle random peaking filters (±3–8 dB, 250 Hz–5 kHz), drawn from a stream of
/// their own: each sound sounds as if recorded by its own device in its own room, which
/// keeps sounds of the same sub-type spectrally apart.
fn colour(x: &[f64], sr: f64, id: usize) -> Vec<f64> {
    let mut rng = Rng::new(0xC010_0000_0000_0000 ^ id as u64);
    let mut eqs: Vec<Biquad> = (0..2)
        .map(|_| {
            let f = 250.0 * 20f64.powf(rng.unit());
            let gain = rng.uniform(3.0, 8.0) * if rng.chance(0.5) { 1.0 } else { -1.0 };
            Biquad::peaking(sr, f.min(0.4 * sr), rng.uniform(0.8, 2.0), gain)
        })
        .collect();
    x.iter().map(|v| eqs.iter_mut().fold(*v, |acc, eq| eq.process(acc))).collect()
}

/// Scales to [`TARGET_RMS`], or to a peak of [`PEAK_LIMIT`] if that is lower.
fn level(x: &[f64]) -> Vec<f32> {
    let peak = x.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let rms = (x.iter().map(|v| v * v).sum::<f64>() / x.len().max(1) as f64).sqrt();
    if peak == 0.0 {
        return vec![0.0; x.len()];
    }
    let gain = (TARGET_RMS / rms).min(PEAK_LIMIT / peak);
    x.iter().map(|v| (v * gain) as f32).collect()
}

#[cfg(test)]
mod tests;
