//! Synthesis primitives for the procedural sounds.
//!
//! Terms: a *phase accumulator* integrates an instantaneous frequency into a phase, so
//! frequency can glide without clicks. An *additive* tone is a sum of harmonics `k·f0`,
//! each faded out as it approaches the band limit, so nothing is generated that the final
//! low-pass would have to remove (and nothing folds back as aliasing). A *resonator* is a
//! two-pole band-pass filter (RBJ cookbook "constant 0 dB peak gain") used for formants
//! and the modes of knocked or struck objects. Everything runs in `f64`; the only source
//! of randomness is [`Rng`], a SplitMix64 generator whose stream is fixed by `mastavn_mix`.

use std::f64::consts::{PI, TAU};

/// The sounds' generator: SplitMix64 ([`mastavn_mix::SplitMix`]), its draws those of
/// [`Random`]; its output sequence for a seed is defined by those few lines, so sounds never
/// change with a dependency update.
pub(crate) use mastavn_mix::{Random, SplitMix as Rng};

/// An element of `items` chosen by [`Random::range_mod`] (the draw the sounds were made with).
pub(crate) fn pick<T: Copy>(rng: &mut Rng, items: &[T]) -> T {
    items[rng.range_mod(0, items.len() - 1)]
}

/// What every family generator gets: the rate, the length, the band limit, the variant
/// number within the family, and the sound's own random stream.
pub(crate) struct Ctx {
    /// Sample rate in Hz.
    pub(crate) sr: f64,
    /// Number of samples to produce.
    pub(crate) n: usize,
    /// Highest frequency a generator should produce, in Hz.
    pub(crate) top: f64,
    /// Index of the sound within its family (0, 1, 2, …).
    pub(crate) variant: usize,
    pub(crate) rng: Rng,
}

impl Ctx {
    /// Length in seconds.
    pub(crate) fn secs(&self) -> f64 {
        self.n as f64 / self.sr
    }

    pub(crate) fn zeros(&self) -> Vec<f64> {
        vec![0.0; self.n]
    }

    /// Sample index of time `t` seconds (may lie past the end).
    pub(crate) fn at(&self, t: f64) -> usize {
        (t.max(0.0) * self.sr).round() as usize
    }

    /// Gain for a component at `f` Hz: one well below the band limit, a raised-cosine fade
    /// over its top 10 %, zero above.
    pub(crate) fn band_gain(&self, f: f64) -> f64 {
        let knee = 0.9 * self.top;
        if f <= knee {
            1.0
        } else if f >= self.top {
            0.0
        } else {
            0.5 + 0.5 * (PI * (f - knee) / (self.top - knee)).cos()
        }
    }

    /// One sample of a harmonic tone with fundamental `f0` at `phase` (radians):
    /// `Σ amps[k-1] · sin(k·phase)`, each harmonic weighted by [`Ctx::band_gain`].
    /// Uses the recurrence `sin((k+1)θ) = 2cosθ·sin(kθ) − sin((k−1)θ)`.
    pub(crate) fn harmonics(&self, phase: f64, f0: f64, amps: &[f64]) -> f64 {
        let (s1, c1) = phase.sin_cos();
        let (mut prev, mut cur) = (0.0, s1);
        let mut acc = 0.0;
        for (k, a) in amps.iter().enumerate() {
            let f = f0 * (k + 1) as f64;
            if f >= self.top {
                break;
            }
            acc += a * self.band_gain(f) * cur;
            (prev, cur) = (cur, 2.0 * c1 * cur - prev);
        }
        acc
    }

    /// Adds a decaying sinusoid (a struck mode) starting at `t0` seconds.
    pub(crate) fn add_mode(&self, out: &mut [f64], t0: f64, freq: f64, amp: f64, tau: f64) {
        let g = amp * self.band_gain(freq);
        if g == 0.0 {
            return;
        }
        let start = self.at(t0);
        let len = ((tau * 7.0 * self.sr) as usize).min(out.len().saturating_sub(start));
        let w = TAU * freq / self.sr;
        let decay = (-1.0 / (tau * self.sr)).exp();
        // A 1 ms raised-cosine onset avoids a broadband click at the start.
        let ramp = (0.001 * self.sr).max(1.0);
        let mut env = 1.0;
        for i in 0..len {
            let onset = if (i as f64) < ramp { 0.5 - 0.5 * (PI * i as f64 / ramp).cos() } else { 1.0 };
            out[start + i] += g * env * onset * (w * i as f64).sin();
            env *= decay;
        }
    }
}

/// Integrates frequency (Hz) into phase (radians, kept in [0, 2π)).
#[derive(Debug, Clone, Default)]
pub(crate) struct Phase(f64);

impl Phase {
    /// Returns the current phase, then advances by one sample at `freq`.
    pub(crate) fn step(&mut self, freq: f64, sr: f64) -> f64 {
        let p = self.0;
        self.0 = (self.0 + TAU * freq / sr).rem_euclid(TAU);
        p
    }
}

/// Second-order IIR section in direct form I with RBJ-cookbook designs.
#[derive(Debug, Clone, Default)]
pub(crate) struct Biquad {
    b: [f64; 3],
    a: [f64; 2],
    x: [f64; 2],
    y: [f64; 2],
}

impl Biquad {
    fn with(b: [f64; 3], a0: f64, a: [f64; 2]) -> Self {
        let mut f = Biquad::default();
        f.set(b, a0, a);
        f
    }

    fn set(&mut self, b: [f64; 3], a0: f64, a: [f64; 2]) {
        self.b = [b[0] / a0, b[1] / a0, b[2] / a0];
        self.a = [a[0] / a0, a[1] / a0];
    }

    fn terms(sr: f64, freq: f64, q: f64) -> (f64, f64) {
        let w = TAU * (freq / sr).clamp(1e-5, 0.49);
        (w.cos(), w.sin() / (2.0 * q))
    }

    /// Band-pass with unit gain at `freq` and bandwidth `freq / q`.
    pub(crate) fn bandpass(sr: f64, freq: f64, q: f64) -> Self {
        let mut f = Biquad::default();
        f.retune_bandpass(sr, freq, q);
        f
    }

    /// Re-designs a band-pass in place, keeping the filter state (for gliding formants).
    pub(crate) fn retune_bandpass(&mut self, sr: f64, freq: f64, q: f64) {
        let (c, alpha) = Self::terms(sr, freq, q);
        self.set([alpha, 0.0, -alpha], 1.0 + alpha, [-2.0 * c, 1.0 - alpha]);
    }

    /// Peaking equaliser: `gain_db` at `freq`, unity far from it.
    pub(crate) fn peaking(sr: f64, freq: f64, q: f64, gain_db: f64) -> Self {
        let (c, alpha) = Self::terms(sr, freq, q);
        let a = 10f64.powf(gain_db / 40.0);
        Self::with([1.0 + alpha * a, -2.0 * c, 1.0 - alpha * a], 1.0 + alpha / a, [-2.0 * c, 1.0 - alpha / a])
    }

    pub(crate) fn lowpass(sr: f64, freq: f64, q: f64) -> Self {
        let (c, alpha) = Self::terms(sr, freq, q);
        let b = (1.0 - c) / 2.0;
        Self::with([b, 1.0 - c, b], 1.0 + alpha, [-2.0 * c, 1.0 - alpha])
    }

    pub(crate) fn highpass(sr: f64, freq: f64, q: f64) -> Self {
        let (c, alpha) = Self::terms(sr, freq, q);
        let b = (1.0 + c) / 2.0;
        Self::with([b, -(1.0 + c), b], 1.0 + alpha, [-2.0 * c, 1.0 - alpha])
    }

    pub(crate) fn process(&mut self, x: f64) -> f64 {
        let y = self.b[0] * x + self.b[1] * self.x[0] + self.b[2] * self.x[1]
            - self.a[0] * self.y[0]
            - self.a[1] * self.y[1];
        self.x = [x, self.x[0]];
        self.y = [y, self.y[0]];
        y
    }
}

/// Attack–decay–sustain–release envelope of a note held for `hold` seconds, at time `t`
/// since its start; zero before the start and after the release.
pub(crate) fn adsr(t: f64, hold: f64, attack: f64, decay: f64, sustain: f64, release: f64) -> f64 {
    let held = |t: f64| {
        if t < attack {
            t / attack
        } else if t < attack + decay {
            1.0 - (1.0 - sustain) * (t - attack) / decay
        } else {
            sustain
        }
    };
    if t < 0.0 {
        0.0
    } else if t < hold {
        held(t)
    } else if t < hold + release {
        held(hold) * (1.0 - (t - hold) / release)
    } else {
        0.0
    }
}

/// Smooth gate: one inside [on, off], zero outside, with raised-cosine ramps of `ramp`
/// seconds at both edges (inside the interval).
pub(crate) fn gate(t: f64, on: f64, off: f64, ramp: f64) -> f64 {
    if t <= on || t >= off {
        return 0.0;
    }
    let edge = (t - on).min(off - t);
    if edge >= ramp {
        1.0
    } else {
        0.5 - 0.5 * (PI * edge / ramp).cos()
    }
}

/// Harmonic amplitude tables of common waveforms, `n` harmonics long.
pub(crate) fn saw(n: usize) -> Vec<f64> {
    (1..=n).map(|k| 1.0 / k as f64).collect()
}

/// Odd harmonics at `1/k`: a band-limited square wave.
pub(crate) fn square(n: usize) -> Vec<f64> {
    (1..=n).map(|k| if k % 2 == 1 { 1.0 / k as f64 } else { 0.0 }).collect()
}

/// Harmonics falling as `k^-tilt`.
pub(crate) fn tilted(n: usize, tilt: f64) -> Vec<f64> {
    (1..=n).map(|k| (k as f64).powf(-tilt)).collect()
}

/// MIDI note number to frequency in Hz (A4 = 69 = 440 Hz).
pub(crate) fn midi_hz(note: f64) -> f64 {
    440.0 * 2f64.powf((note - 69.0) / 12.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The sounds' choices are `next_u64() % len`: their bits depend on it.
    #[test]
    fn pick_draws_by_modulo() {
        let items = [10, 20, 30, 40, 50];
        let (mut a, mut b) = (Rng::new(7), Rng::new(7));
        for _ in 0..100 {
            assert_eq!(pick(&mut a, &items), items[(b.next_u64() % 5) as usize]);
        }
    }

    #[test]
    fn bandpass_has_unit_gain_at_centre() {
        let sr = 16_000.0;
        let mut f = Biquad::bandpass(sr, 1000.0, 5.0);
        let mut peak: f64 = 0.0;
        for i in 0..16_000 {
            let y = f.process((TAU * 1000.0 * i as f64 / sr).sin());
            if i > 8_000 {
                peak = peak.max(y.abs());
            }
        }
        assert!((peak - 1.0).abs() < 0.01, "peak {peak}");
    }

    #[test]
    fn harmonics_stop_at_the_band_limit() {
        let c = Ctx { sr: 16_000.0, n: 0, top: 1000.0, variant: 0, rng: Rng::new(0) };
        // f0 = 600: only the fundamental is below 1000 Hz, and it sits below the fade knee.
        let phase = 0.3;
        assert!((c.harmonics(phase, 600.0, &[1.0, 1.0, 1.0]) - phase.sin()).abs() < 1e-12);
        // The recurrence reproduces sin(kθ) for several harmonics.
        let direct: f64 = (1..=5).map(|k| (k as f64 * phase).sin() / k as f64).sum();
        assert!((c.harmonics(phase, 100.0, &saw(5)) - direct).abs() < 1e-12);
    }

    #[test]
    fn peaking_filter_has_its_gain_at_centre_and_unity_far_away() {
        let sr = 16_000.0;
        let gain_at = |f: f64| {
            let mut eq = Biquad::peaking(sr, 1000.0, 1.0, 6.0);
            let mut peak: f64 = 0.0;
            for i in 0..16_000 {
                let y = eq.process((TAU * f * i as f64 / sr).sin());
                if i > 8_000 {
                    peak = peak.max(y.abs());
                }
            }
            peak
        };
        assert!((gain_at(1000.0) - 10f64.powf(6.0 / 20.0)).abs() < 0.01);
        assert!((gain_at(40.0) - 1.0).abs() < 0.02);
    }

    #[test]
    fn adsr_shape() {
        assert_eq!(adsr(-0.1, 1.0, 0.1, 0.1, 0.5, 0.2), 0.0);
        assert!((adsr(0.05, 1.0, 0.1, 0.1, 0.5, 0.2) - 0.5).abs() < 1e-12);
        assert!((adsr(0.5, 1.0, 0.1, 0.1, 0.5, 0.2) - 0.5).abs() < 1e-12);
        assert!((adsr(1.1, 1.0, 0.1, 0.1, 0.5, 0.2) - 0.25).abs() < 1e-12);
        assert_eq!(adsr(1.3, 1.0, 0.1, 0.1, 0.5, 0.2), 0.0);
    }
}
