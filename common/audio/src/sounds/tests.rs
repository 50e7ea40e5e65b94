use std::collections::{BTreeSet, HashSet};
use std::sync::OnceLock;

use rustfft::{num_complex::Complex, FftPlanner};

use super::*;

const SR: u32 = 16_000;

/// All sounds at 16 kHz, generated once and shared by the tests below.
fn all_16k() -> &'static [Vec<f32>] {
    static SOUNDS: OnceLock<Vec<Vec<f32>>> = OnceLock::new();
    SOUNDS.get_or_init(|| (0..NUM_SOUNDS).map(|id| generate(id, SR)).collect())
}

/// Welch power spectrum: Hann-windowed frames of `frame` samples, hop `frame / 2`,
/// averaged; bin `k` is at `k · rate / frame` Hz.
fn power_spectrum(x: &[f32], frame: usize) -> Vec<f64> {
    let fft = FftPlanner::<f64>::new().plan_fft_forward(frame);
    let window: Vec<f64> =
        (0..frame).map(|i| 0.5 - 0.5 * (std::f64::consts::TAU * i as f64 / frame as f64).cos()).collect();
    let mut acc = vec![0.0; frame / 2 + 1];
    let mut frames = 0;
    for start in (0..x.len().saturating_sub(frame)).step_by(frame / 2) {
        let mut buf: Vec<Complex<f64>> =
            (0..frame).map(|i| Complex::new(x[start + i] as f64 * window[i], 0.0)).collect();
        fft.process(&mut buf);
        for (a, b) in acc.iter_mut().zip(&buf) {
            *a += b.norm_sqr();
        }
        frames += 1;
    }
    acc.iter_mut().for_each(|a| *a /= frames as f64);
    acc
}

/// Magnitude spectrum: the square root of the Welch power in the 31.25 Hz bins from
/// 62.5 Hz to 7.5 kHz (frames of rate / 32 samples, so the bins are the same at any rate).
fn magnitude_envelope(x: &[f32], rate: u32) -> Vec<f64> {
    let p = power_spectrum(x, rate as usize / 32);
    (2..=240).map(|k| p[k].sqrt()).collect()
}

/// Mel-band envelope: log power (dB, floored 60 dB below the loudest band) in 40 bands
/// equally spaced on the mel scale `2595·log10(1 + f/700)` from 50 Hz to 7.5 kHz. Log
/// power in mel bands weighs the spectrum as hearing does, so two sounds that differ only
/// where one is 60 dB down do not count as different.
fn mel_envelope(x: &[f32], rate: u32) -> Vec<f64> {
    let frame = rate as usize / 32;
    let p = power_spectrum(x, frame);
    let mel = |f: f64| 2595.0 * (1.0 + f / 700.0).log10();
    let (lo, hi) = (mel(50.0), mel(7_500.0));
    let mut bands = vec![0.0; 40];
    for (k, pk) in p.iter().enumerate() {
        let m = mel(k as f64 * rate as f64 / frame as f64);
        if (lo..hi).contains(&m) {
            bands[((m - lo) / (hi - lo) * 40.0) as usize] += pk;
        }
    }
    let max = bands.iter().cloned().fold(0.0, f64::max);
    bands.iter().map(|b| 10.0 * b.max(max * 1e-6).log10()).collect()
}

/// The most similar pair of sounds under `envelope`: (correlation, id, id).
fn most_similar_pair(envelope: fn(&[f32], u32) -> Vec<f64>) -> (f64, usize, usize) {
    let envs: Vec<Vec<f64>> = all_16k().iter().map(|x| envelope(x, SR)).collect();
    let mut worst = (f64::MIN, 0, 0);
    for a in 0..NUM_SOUNDS {
        for b in a + 1..NUM_SOUNDS {
            let r = correlation(&envs[a], &envs[b]);
            if r > worst.0 {
                worst = (r, a, b);
            }
        }
    }
    worst
}

/// Pearson correlation.
fn correlation(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma).powi(2);
        sbb += (y - mb).powi(2);
    }
    sab / (saa * sbb).sqrt()
}

fn rms(x: &[f32]) -> f64 {
    (x.iter().map(|v| (*v as f64).powi(2)).sum::<f64>() / x.len() as f64).sqrt()
}

#[test]
fn there_are_102_sounds_with_unique_names() {
    assert_eq!(NUM_SOUNDS, 102);
    let names: HashSet<String> = (0..NUM_SOUNDS).map(name).collect();
    assert_eq!(names.len(), NUM_SOUNDS);
    assert_eq!(name(3), "music_00");
    assert_eq!(name(12), "phone_ring_01");
    assert_eq!(name(101), "engine_08");
}

#[test]
fn splits_have_73_11_18_sounds_each_with_many_families() {
    for (s, want, min_families) in
        [(SoundSplit::Train, 73, 12), (SoundSplit::Val, 11, 11), (SoundSplit::Test, 18, 12)]
    {
        let ids: Vec<usize> = (0..NUM_SOUNDS).filter(|&id| split(id) == s).collect();
        assert_eq!(ids.len(), want, "{s:?}");
        assert_eq!(ids, s.ids().collect::<Vec<_>>(), "{s:?} ids are contiguous");
        let families: BTreeSet<Family> = ids.iter().map(|&id| family(id)).collect();
        assert!(families.len() >= min_families, "{s:?} has families {families:?}");
    }
}

#[test]
#[should_panic(expected = "out of range")]
fn id_past_the_end_panics() {
    generate(NUM_SOUNDS, SR);
}

#[test]
fn every_sound_is_finite_in_range_audible_levelled_and_of_its_length() {
    for (id, x) in all_16k().iter().enumerate() {
        let secs = duration_secs(id);
        assert!((3..=6).contains(&secs), "{}: {secs} s", name(id));
        assert_eq!(x.len(), secs as usize * SR as usize, "{}", name(id));
        assert!(x.iter().all(|v| v.is_finite()), "{} has non-finite samples", name(id));
        let peak = x.iter().fold(0.0f32, |m, v| m.max(v.abs())) as f64;
        let r = rms(x);
        assert!(peak <= PEAK_LIMIT + 1e-6, "{}: peak {peak}", name(id));
        assert!(r > 0.02, "{}: rms {r}", name(id));
        // Either at the target RMS, or peak-limited below it.
        let at_rms = (r - TARGET_RMS).abs() < 1e-4;
        let at_peak = (peak - PEAK_LIMIT).abs() < 1e-5 && r < TARGET_RMS;
        assert!(at_rms || at_peak, "{}: rms {r}, peak {peak}", name(id));
        // No second of the sound is silent (the simulator plays it one second at a time).
        for (s, second) in x.chunks(SR as usize).enumerate() {
            let q = rms(second) / r;
            assert!(q > 0.1, "{}: second {s} is nearly silent ({q:.3} of the sound's rms)", name(id));
        }
    }
}

#[test]
fn generation_is_deterministic_to_the_bit() {
    let bits = |x: &[f32]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    for (id, first) in all_16k().iter().enumerate().step_by(5) {
        assert_eq!(bits(&generate(id, SR)), bits(first), "{}", name(id));
    }
}

#[test]
fn no_energy_above_7500_hz_at_16_khz() {
    for (id, x) in all_16k().iter().enumerate() {
        let p = power_spectrum(x, 512);
        let total: f64 = p.iter().sum();
        // Bin k of a 512-point frame at 16 kHz is at 31.25·k Hz: 7.5 kHz is bin 240.
        let above: f64 = p[240..].iter().sum();
        assert!(above / total < 0.01, "{}: {:.4} of the energy above 7.5 kHz", name(id), above / total);
    }
}

#[test]
fn no_two_sounds_have_nearly_the_same_spectral_envelope() {
    for (what, envelope) in [
        ("magnitude spectrum", magnitude_envelope as fn(&[f32], u32) -> Vec<f64>),
        ("mel-band envelope", mel_envelope),
    ] {
        let (r, a, b) = most_similar_pair(envelope);
        println!("most similar {what}: {} and {} ({r:.4})", name(a), name(b));
        assert!(r < 0.99, "{} and {} have {what} correlation {r:.4}", name(a), name(b));
    }
}

#[test]
fn a_sound_at_44100_hz_is_the_same_sound_as_at_16000_hz() {
    for id in (0..12).map(|f| f + 12 * (f % 3)) {
        let x = generate(id, 44_100);
        assert_eq!(x.len(), duration_secs(id) as usize * 44_100);
        assert!(x.iter().all(|v| v.is_finite() && v.abs() <= PEAK_LIMIT as f32 + 1e-6));
        let r = correlation(&mel_envelope(&x, 44_100), &mel_envelope(&all_16k()[id], SR));
        assert!(r > 0.9, "{}: envelope correlation across rates {r:.3}", name(id));
    }
}
