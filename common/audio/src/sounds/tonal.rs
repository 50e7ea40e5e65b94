//! Tonal families: phones, alarms, music, bells and bird-like chirps. Each generator
//! draws its parameters (pitches, cadences, timbres) from the sound's random stream, and
//! picks a sub-type from the variant number so every family holds clearly different kinds.

use std::f64::consts::TAU;

use super::synth::{adsr, gate, midi_hz, pick, saw, square, tilted, Ctx, Phase, Random};

/// Ringing phone: a dual tone, an electronic trill between two tones, or a clapper bell
/// warble, switched by a ring cadence (single or double bursts).
pub(super) fn phone(c: &mut Ctx) -> Vec<f64> {
    let kind = c.variant % 3;
    let f1 = c.rng.uniform(340.0, 520.0) * (1.0 + 0.28 * (c.variant / 3) as f64);
    let f2 = f1 * c.rng.uniform(1.08, 1.5);
    let amps = match kind {
        0 => vec![1.0, 0.25, 0.08],
        1 => square(9),
        _ => saw(12),
    };
    let trill_hz = c.rng.uniform(12.0, 26.0);
    let double = c.rng.chance(0.5);
    // Pauses stay under a second so every second of the sound holds some ringing.
    let on = if double { c.rng.uniform(0.3, 0.45) } else { c.rng.uniform(0.6, 1.3) };
    let period = if double { 2.0 * on + 0.2 + c.rng.uniform(0.5, 0.9) } else { on + c.rng.uniform(0.4, 0.9) };
    let (mut p1, mut p2) = (Phase::default(), Phase::default());
    let mut out = c.zeros();
    for (i, o) in out.iter_mut().enumerate() {
        let t = i as f64 / c.sr;
        let tc = (t - 0.05).rem_euclid(period);
        let mut g = gate(tc, 0.0, on, 0.008);
        if double {
            g += gate(tc, on + 0.2, 2.0 * on + 0.2, 0.008);
        }
        if g == 0.0 {
            continue;
        }
        let (a, b) = (c.harmonics(p1.step(f1, c.sr), f1, &amps), c.harmonics(p2.step(f2, c.sr), f2, &amps));
        *o = g * match kind {
            0 => a + b,
            // A soft square between 0 and 1 alternates the two tones.
            1 => {
                let w = 0.5 + 0.5 * (6.0 * (TAU * trill_hz * t).sin()).tanh();
                w * a + (1.0 - w) * b
            }
            _ => (a + 0.6 * b) * (0.6 + 0.4 * (TAU * trill_hz * t).sin()),
        };
    }
    out
}

/// Siren or alarm: wail (slow sweep), yelp (fast sweep), hi-lo, beeping, or whoop
/// (rising saw sweeps), all with an odd-harmonic square-ish timbre.
pub(super) fn alarm(c: &mut Ctx) -> Vec<f64> {
    let kind = c.variant % 5;
    let lo = c.rng.uniform(450.0, 900.0) * (1.0 + 0.15 * (c.variant / 5) as f64);
    let hi = lo * c.rng.uniform(1.6, 2.4);
    let amps = if kind == 4 { saw(16) } else { square(15) };
    let rate = match kind {
        0 => c.rng.uniform(0.2, 0.35),
        1 => c.rng.uniform(2.5, 5.0),
        2 => c.rng.uniform(0.7, 1.3),
        3 => c.rng.uniform(2.0, 4.0),
        _ => c.rng.uniform(0.6, 1.0),
    };
    let beep_hz = c.rng.uniform(1800.0, 3200.0);
    let mut ph = Phase::default();
    let mut out = c.zeros();
    for (i, o) in out.iter_mut().enumerate() {
        let t = i as f64 / c.sr;
        let cyc = (t * rate).fract();
        let (f, g) = match kind {
            0 | 1 => (lo + (hi - lo) * (0.5 - 0.5 * (TAU * cyc).cos()), 1.0),
            2 => (if cyc < 0.5 { hi } else { lo }, 1.0),
            // Temporal-three pattern: three beeps, then a pause as long as two of them.
            3 => {
                let slot = (t * rate * 2.0) % 8.0;
                let on = slot < 5.0 && (slot as usize).is_multiple_of(2);
                (beep_hz, if on { gate(slot.fract(), 0.0, 0.999, 0.02) } else { 0.0 })
            }
            _ => (lo * (hi / lo).powf(cyc / 0.8), gate(cyc, 0.0, 0.8, 0.02)),
        };
        let p = ph.step(f, c.sr);
        if g > 0.0 {
            *o = g * c.harmonics(p, f, &amps);
        }
    }
    out
}

/// A melody on a major, minor or pentatonic scale, one or two voices, with ADSR notes in
/// a flute, clarinet, string (with vibrato) or organ timbre.
pub(super) fn music(c: &mut Ctx) -> Vec<f64> {
    const SCALES: [&[i32]; 3] = [&[0, 2, 4, 5, 7, 9, 11], &[0, 2, 3, 5, 7, 8, 10], &[0, 2, 4, 7, 9]];
    let timbre = c.variant % 4;
    let amps: Vec<f64> = match timbre {
        0 => vec![1.0, 0.22, 0.06, 0.02],
        1 => square(13),
        2 => saw(24),
        _ => {
            let mut a = vec![0.0; 8];
            for (k, v) in [(0, 1.0), (1, 0.7), (2, 0.5), (3, 0.35), (5, 0.25), (7, 0.2)] {
                a[k] = v;
            }
            a
        }
    };
    let scale = SCALES[(c.variant + c.rng.range_mod(0, 2)) % 3];
    let root = 52.0 + c.rng.range_mod(0, 16) as f64;
    let beat = c.rng.uniform(0.25, 0.55);
    let two_voices = c.variant >= 5;
    let (attack, release) = if timbre == 1 || timbre == 2 { (0.05, 0.15) } else { (0.015, 0.08) };
    let mut out = c.zeros();
    let mut degree = c.rng.range_mod(0, scale.len() - 1) as i32;
    let mut t0 = 0.02;
    while t0 < c.secs() {
        let dur = beat * pick(&mut c.rng, &[0.5, 1.0, 1.0, 1.5, 2.0]);
        degree = (degree + pick(&mut c.rng, &[-2, -1, -1, 1, 1, 2, 3])).clamp(0, 2 * scale.len() as i32 - 1);
        let note = |d: i32| {
            let (oct, step) = (d.div_euclid(scale.len() as i32), d.rem_euclid(scale.len() as i32));
            midi_hz(root + 12.0 * oct as f64 + scale[step as usize] as f64)
        };
        let mut voices = vec![(note(degree), 1.0)];
        if two_voices {
            voices.push((note(degree + 2) * 0.5, 0.6));
        }
        // Rests are short so that no second of the melody is silent.
        if c.rng.chance(0.12) {
            t0 += 0.5 * beat;
            continue;
        }
        for (f, gain) in voices {
            render_note(c, &mut out, t0, 0.9 * dur, f, gain, &amps, (attack, release), timbre == 2);
        }
        t0 += dur;
    }
    out
}

#[allow(clippy::too_many_arguments)]
fn render_note(
    c: &Ctx,
    out: &mut [f64],
    t0: f64,
    hold: f64,
    f: f64,
    gain: f64,
    amps: &[f64],
    (attack, release): (f64, f64),
    vibrato: bool,
) {
    let start = c.at(t0);
    let len = c.at(hold + release).min(out.len().saturating_sub(start));
    let mut ph = Phase::default();
    for i in 0..len {
        let t = i as f64 / c.sr;
        let fi = if vibrato { f * (1.0 + 0.006 * (TAU * 5.5 * t).sin() * (t / 0.3).min(1.0)) } else { f };
        let env = adsr(t, hold, attack, 0.1, 0.65, release);
        out[start + i] += gain * env * c.harmonics(ph.step(fi, c.sr), fi, amps);
    }
}

/// Struck inharmonic partials: a bell (church-bell partial ratios), a piano string (stiff
/// string stretch `k·√(1 + B·k²)`) or a mallet bar (free-bar mode ratios), struck in
/// single notes, chords or arpeggios.
pub(super) fn bell(c: &mut Ctx) -> Vec<f64> {
    const BELL: [(f64, f64); 9] = [
        (0.5, 0.6),
        (1.0, 1.0),
        (1.183, 0.7),
        (1.506, 0.5),
        (2.0, 0.55),
        (2.514, 0.3),
        (2.662, 0.25),
        (3.011, 0.2),
        (4.166, 0.12),
    ];
    const BAR: [(f64, f64); 4] = [(1.0, 1.0), (2.756, 0.4), (5.404, 0.2), (8.933, 0.08)];
    let kind = c.variant % 3;
    let f_base = match kind {
        0 => c.rng.uniform(220.0, 330.0) * 1.55f64.powi((c.variant / 3) as i32),
        1 => midi_hz(40.0 + c.rng.range_mod(0, 24) as f64),
        _ => midi_hz(64.0 + c.rng.range_mod(0, 14) as f64),
    };
    let tau0 = match kind {
        0 => c.rng.uniform(1.2, 2.5),
        1 => c.rng.uniform(0.6, 1.4),
        _ => c.rng.uniform(0.25, 0.8),
    };
    let interval = c.rng.uniform(0.35, 1.4);
    // Every bell is cast a little differently: its partials are detuned and reweighted.
    let bell: Vec<(f64, f64)> =
        BELL.iter().map(|(r, a)| (r * c.rng.uniform(0.98, 1.02), a * c.rng.uniform(0.3, 1.0))).collect();
    let mut out = c.zeros();
    let mut t0 = 0.01;
    let mut step = 0;
    while t0 < c.secs() - 0.1 {
        let f = match kind {
            // A bell rings at one pitch or alternates with its neighbour a fourth apart.
            0 => f_base * if step % 2 == 1 && c.variant >= 3 { 4.0 / 3.0 } else { 1.0 },
            _ => f_base * 2f64.powf(pick(&mut c.rng, &[0.0, 3.0, 4.0, 7.0, 12.0, -5.0]) / 12.0),
        };
        let amp = c.rng.uniform(0.6, 1.0);
        match kind {
            0 => {
                for &(r, a) in &bell {
                    let tau = tau0 / r.powf(0.7);
                    c.add_mode(&mut out, t0, f * r, amp * a, tau);
                }
            }
            1 => {
                let b = 0.0004;
                for k in 1..=24 {
                    let kf = k as f64;
                    let fk = f * kf * (1.0 + b * kf * kf).sqrt();
                    c.add_mode(&mut out, t0, fk, amp * kf.powf(-0.9), tau0 / (1.0 + 0.25 * kf));
                }
            }
            _ => {
                for (r, a) in BAR {
                    c.add_mode(&mut out, t0, f * r, amp * a, tau0 / r.sqrt());
                }
            }
        }
        step += 1;
        t0 += interval * pick(&mut c.rng, &[1.0, 1.0, 0.5, 1.5]);
    }
    out
}

/// Bird-like FM: songs of short syllables (up, down, hump sweeps and fast trills) between
/// 1.5 and 6 kHz, or insect-like trains of short pulses on one carrier.
pub(super) fn chirp(c: &mut Ctx) -> Vec<f64> {
    let insect = c.variant % 3 == 2;
    let carrier = c.rng.uniform(1_800.0, 3_600.0) + 200.0 * c.variant as f64;
    let mut out = c.zeros();
    if insect {
        let pulse = c.rng.uniform(0.008, 0.02);
        let per_chirp = c.rng.range_mod(2, 6);
        let gap = c.rng.uniform(0.015, 0.04);
        let pause = c.rng.uniform(0.15, 0.5);
        let mut t0 = 0.02;
        while t0 < c.secs() {
            for _ in 0..per_chirp {
                add_sweep(c, &mut out, t0, pulse, |_| carrier, 1.0);
                t0 += pulse + gap;
            }
            t0 += pause;
        }
        return out;
    }
    let shapes = [c.rng.range_mod(0, 3), c.rng.range_mod(0, 3), c.rng.range_mod(0, 3)];
    let syl = c.rng.uniform(0.04, 0.16);
    let depth = c.rng.uniform(400.0, 1_600.0);
    let trill_hz = c.rng.uniform(25.0, 60.0);
    let mut t0 = 0.02;
    while t0 < c.secs() {
        let n_syl = c.rng.range_mod(3, 9);
        for s in 0..n_syl {
            let shape = shapes[s % 3];
            let base = carrier * c.rng.uniform(0.9, 1.1);
            let dur = syl * c.rng.uniform(0.7, 1.3);
            let f = move |u: f64| match shape {
                0 => base - depth * 0.5 + depth * u,
                1 => base + depth * 0.5 - depth * u,
                2 => base + depth * (std::f64::consts::PI * u).sin() - depth * 0.4,
                _ => base + 0.3 * depth * (TAU * trill_hz * dur * u).sin(),
            };
            let amp = c.rng.uniform(0.5, 1.0);
            add_sweep(c, &mut out, t0, dur, f, amp);
            t0 += dur + c.rng.uniform(0.02, 0.07);
        }
        t0 += c.rng.uniform(0.25, 0.8);
    }
    out
}

/// Adds one FM syllable: frequency `f(u)` for `u` in [0, 1] over `dur` seconds, a
/// sine-squared envelope, and a weak second harmonic.
fn add_sweep(c: &Ctx, out: &mut [f64], t0: f64, dur: f64, f: impl Fn(f64) -> f64, amp: f64) {
    let start = c.at(t0);
    let len = c.at(dur).min(out.len().saturating_sub(start));
    let mut ph = Phase::default();
    let amps = tilted(2, 3.0);
    for i in 0..len {
        let u = i as f64 / len as f64;
        let fi = f(u);
        let env = (std::f64::consts::PI * u).sin().powi(2);
        out[start + i] += amp * env * c.harmonics(ph.step(fi, c.sr), fi, &amps);
    }
}
