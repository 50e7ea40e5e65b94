//! Voice-like families: speech babble and dog barks. Both are source–filter models: a
//! band-limited glottal pulse train (harmonics of the pitch falling at 6 dB per octave,
//! the glottal −12 dB/oct plus lip radiation +6 dB/oct) through parallel formant
//! resonators whose centre frequencies glide between targets.

use std::f64::consts::{PI, TAU};

use super::synth::{pick, tilted, Biquad, Ctx, Phase, Random};

/// Formants F1..F4 in Hz of adult vowels /a i u e o æ ɜ/ (Peterson & Barney averages).
const VOWELS: [[f64; 4]; 7] = [
    [730.0, 1_090.0, 2_440.0, 3_400.0],
    [270.0, 2_290.0, 3_010.0, 3_700.0],
    [300.0, 870.0, 2_240.0, 3_300.0],
    [530.0, 1_840.0, 2_480.0, 3_500.0],
    [570.0, 840.0, 2_410.0, 3_300.0],
    [660.0, 1_720.0, 2_410.0, 3_400.0],
    [490.0, 1_350.0, 1_690.0, 3_300.0],
];
const FORMANT_GAIN: [f64; 4] = [1.0, 0.6, 0.3, 0.15];
/// Formant centre frequency divided by bandwidth.
const FORMANT_Q: [f64; 4] = [6.0, 10.0, 14.0, 16.0];
/// Coefficients of time-varying filters are recomputed every this many samples.
const RETUNE_EVERY: usize = 32;

/// Speech-like babble: phrases of syllables, each a vowel target (formants glide between
/// them) with a syllable-rate envelope, some with a fricative onset; pitch follows a
/// falling phrase contour with accents. Speakers differ in pitch, vocal-tract length
/// (formant scale) and speaking rate.
pub(super) fn speech(c: &mut Ctx) -> Vec<f64> {
    const F0: [f64; 9] = [105.0, 205.0, 130.0, 260.0, 155.0, 175.0, 230.0, 85.0, 290.0];
    let f0_base = F0[c.variant % F0.len()] * c.rng.uniform(0.95, 1.05);
    let tract = (1.0 + (f0_base - 100.0) / 600.0) * c.rng.uniform(0.95, 1.05);
    let syl_len = c.rng.uniform(0.13, 0.26);
    let amps = tilted(80, 1.0);
    // Each speaker's babble leans on a few vowels, as a language or a phrase would.
    let favourite: Vec<usize> = (0..4).map(|_| c.rng.range_mod(0, VOWELS.len() - 1)).collect();
    let mut syllables = Vec::new(); // (start, length, vowel, fricative, accent)
    let mut t = 0.02;
    while t < c.secs() {
        let phrase_end = t + c.rng.uniform(0.9, 2.2);
        while t < phrase_end.min(c.secs()) {
            let len = syl_len * c.rng.uniform(0.7, 1.4);
            syllables.push((t, len, pick(&mut c.rng, &favourite), c.rng.chance(0.35), c.rng.chance(0.3)));
            t += len;
        }
        t += c.rng.uniform(0.15, 0.45);
    }
    let mut formants: Vec<Biquad> =
        (0..4).map(|k| Biquad::bandpass(c.sr, VOWELS[0][k], FORMANT_Q[k])).collect();
    let mut current = VOWELS[syllables[0].2].map(|f| f * tract);
    let glide = (-1.0 / (0.035 * c.sr / RETUNE_EVERY as f64)).exp();
    let mut fric = Biquad::bandpass(c.sr, c.rng.uniform(3_000.0, 5_500.0), 2.0);
    let mut ph = Phase::default();
    let mut out = c.zeros();
    let mut syl = 0;
    let mut phrase_start = 0.0;
    for (i, o) in out.iter_mut().enumerate() {
        let t = i as f64 / c.sr;
        while syl + 1 < syllables.len() && t >= syllables[syl + 1].0 {
            syl += 1;
            if syllables[syl].0 - (syllables[syl - 1].0 + syllables[syl - 1].1) > 0.05 {
                phrase_start = syllables[syl].0;
            }
        }
        let (s0, len, vowel, fricative, accent) = syllables[syl];
        let u = ((t - s0) / len).clamp(0.0, 1.0);
        let voiced = if t < s0 + len { (PI * u).sin().powf(0.7) } else { 0.0 };
        if i % RETUNE_EVERY == 0 {
            let target = VOWELS[vowel];
            for k in 0..4 {
                current[k] = glide * current[k] + (1.0 - glide) * target[k] * tract;
                formants[k].retune_bandpass(c.sr, current[k].min(0.9 * c.top), FORMANT_Q[k]);
            }
        }
        let declination = 1.15 - 0.25 * ((t - phrase_start) / 2.0).min(1.0);
        let bump = if accent { 1.0 + 0.18 * (PI * u).sin() } else { 1.0 };
        let f0 = f0_base * declination * bump * (1.0 + 0.01 * (TAU * 5.0 * t).sin());
        let source = voiced * c.harmonics(ph.step(f0, c.sr), f0, &amps);
        let mut y: f64 = formants.iter_mut().zip(FORMANT_GAIN).map(|(f, g)| g * f.process(source)).sum();
        let noise = c.rng.uniform(-1.0, 1.0);
        let f_env = if fricative && u < 0.25 { (PI * u / 0.25).sin() } else { 0.0 };
        y += 0.4 * f_env * fric.process(noise);
        *o = y;
    }
    out
}

/// Dog-like barks: groups of short harsh bursts whose pitch jumps up and falls, mixing a
/// harmonic source with noise through formants; variants are a small dog (high pitch), a
/// large dog (low pitch), or a growl (low, rough pitch) broken by yelps.
pub(super) fn bark(c: &mut Ctx) -> Vec<f64> {
    let kind = c.variant % 3;
    let peak_f0 = match kind {
        0 => c.rng.uniform(550.0, 950.0),
        1 => c.rng.uniform(220.0, 420.0),
        _ => c.rng.uniform(700.0, 1_100.0),
    };
    let formant_hz =
        [c.rng.uniform(500.0, 1_100.0), c.rng.uniform(1_400.0, 2_300.0), c.rng.uniform(2_800.0, 4_200.0)];
    let breath = c.rng.uniform(0.2, 0.6);
    let bark_len = c.rng.uniform(0.09, 0.28);
    let group = c.rng.range_mod(1, 4);
    let mut events = Vec::new(); // (start, length)
    let mut t = 0.03;
    while t < c.secs() {
        for _ in 0..group {
            let len = bark_len * c.rng.uniform(0.8, 1.2);
            events.push((t, len));
            t += len + c.rng.uniform(0.08, 0.25);
        }
        t += c.rng.uniform(0.2, 0.6);
    }
    let amps = tilted(60, 1.0);
    let mut formants: Vec<Biquad> = formant_hz.iter().map(|f| Biquad::bandpass(c.sr, *f, 4.0)).collect();
    let growl_f0 = c.rng.uniform(80.0, 140.0);
    let mut ph = Phase::default();
    let mut out = c.zeros();
    let mut ev = 0;
    for (i, o) in out.iter_mut().enumerate() {
        let t = i as f64 / c.sr;
        while ev + 1 < events.len() && t >= events[ev + 1].0 {
            ev += 1;
        }
        let (s0, len) = events[ev];
        let u = (t - s0) / len;
        let in_bark = (0.0..1.0).contains(&u);
        let (f0, env) = if in_bark {
            // Fast attack, a pitch that leaps up in the first fifth then sags.
            let contour = if u < 0.2 { 0.7 + 1.5 * u } else { 1.0 - 0.35 * (u - 0.2) / 0.8 };
            (peak_f0 * contour, (u / 0.05).min(1.0) * (1.0 - u).powf(1.5))
        } else if kind == 2 {
            let rough = 0.6 + 0.4 * (TAU * 25.0 * t).sin();
            (growl_f0 * (1.0 + 0.05 * (TAU * 3.0 * t).sin()), 0.35 * rough)
        } else {
            (peak_f0, 0.0)
        };
        let voiced = c.harmonics(ph.step(f0, c.sr), f0, &amps);
        let src = env * ((1.0 - breath) * voiced + breath * 2.0 * c.rng.uniform(-1.0, 1.0));
        *o = formants.iter_mut().map(|f| f.process(src)).sum();
    }
    out
}
