//! Noisy and mechanical families: engines, water, clicks, hums and knocks. Noise is white
//! noise from the sound's random stream shaped by biquads; impacts are short noise bursts
//! or decaying modes (see [`Ctx::add_mode`]).

use std::f64::consts::TAU;

use super::synth::{gate, tilted, Biquad, Ctx, Phase, Random};

/// Engine or motor: an idling engine, a revving engine (firing rate ramps up and back) or
/// an electric motor whine; each is low harmonics of the firing or rotation rate plus
/// noise whose amplitude is modulated at that rate.
pub(super) fn engine(c: &mut Ctx) -> Vec<f64> {
    let kind = c.variant % 3;
    let base = match kind {
        0 | 1 => c.rng.uniform(22.0, 70.0),
        _ => c.rng.uniform(180.0, 700.0),
    };
    let n_harm = if kind == 2 { 10 } else { 40 };
    let tilt = c.rng.uniform(0.4, 1.2);
    let amps: Vec<f64> = tilted(n_harm, tilt).iter().map(|a| a * c.rng.uniform(0.3, 1.0)).collect();
    let noise_cut = c.rng.uniform(200.0, 3_000.0);
    let noise_mix = c.rng.uniform(0.3, 0.9);
    let wobble_hz = c.rng.uniform(0.3, 1.5);
    let rev_peak = c.rng.uniform(1.8, 3.0);
    let secs = c.secs();
    let mut lp = Biquad::lowpass(c.sr, noise_cut, 0.7);
    let mut hp = Biquad::highpass(c.sr, 2_500.0, 0.7);
    // The exhaust or housing resonance that gives each machine its colour.
    let mut body = Biquad::bandpass(c.sr, c.rng.uniform(120.0, 1_500.0), c.rng.uniform(1.5, 4.0));
    let body_gain = c.rng.uniform(1.5, 4.0);
    let mut ph = Phase::default();
    let mut out = c.zeros();
    for (i, o) in out.iter_mut().enumerate() {
        let t = i as f64 / c.sr;
        let rev = if kind == 1 { 1.0 + (rev_peak - 1.0) * (TAU * t / secs / 2.0).sin().powi(2) } else { 1.0 };
        let f = base * rev * (1.0 + 0.03 * (TAU * wobble_hz * t).sin());
        let p = ph.step(f, c.sr);
        let tone = c.harmonics(p, f, &amps);
        let am = 0.5 + 0.5 * p.sin();
        let w = c.rng.uniform(-1.0, 1.0);
        let noise = if kind == 2 { 0.3 * hp.process(w) + lp.process(w) } else { lp.process(w) };
        let y = tone + noise_mix * 2.0 * am * noise;
        *o = y + body_gain * body.process(y);
    }
    out
}

/// Water or broadband noise: a stream (noise through wandering band-passes plus
/// bubbles), rain (soft noise plus many droplets), bubbling (rising-pitch bubbles), or
/// surf (low noise swelling in waves).
pub(super) fn water(c: &mut Ctx) -> Vec<f64> {
    let kind = c.variant % 4;
    let mut out = c.zeros();
    let centres: Vec<f64> = (0..3).map(|_| c.rng.uniform(300.0, 3_500.0)).collect();
    let wander: Vec<f64> = (0..3).map(|_| c.rng.uniform(0.1, 0.9)).collect();
    let bed = match kind {
        0 => 1.0,
        1 => 0.35,
        2 => 0.05,
        _ => 1.0,
    };
    let mut bands: Vec<Biquad> = centres.iter().map(|f| Biquad::bandpass(c.sr, *f, 1.5)).collect();
    let mut low = Biquad::lowpass(c.sr, c.rng.uniform(250.0, 2_000.0), c.rng.uniform(0.7, 2.0));
    let wave_period = c.rng.uniform(2.5, 5.0);
    for (i, o) in out.iter_mut().enumerate() {
        let t = i as f64 / c.sr;
        let w = c.rng.uniform(-1.0, 1.0);
        *o = bed
            * match kind {
                3 => {
                    let swell = (0.5 - 0.5 * (TAU * t / wave_period).cos()).powf(1.5);
                    (0.15 + swell) * (low.process(w) + 0.15 * bands[0].process(w))
                }
                _ => {
                    if i % 64 == 0 {
                        for ((b, f), r) in bands.iter_mut().zip(&centres).zip(&wander) {
                            b.retune_bandpass(c.sr, f * (1.0 + 0.3 * (TAU * r * t).sin()), 1.5);
                        }
                    }
                    bands.iter_mut().map(|b| b.process(w)).sum::<f64>()
                }
            };
    }
    // Droplets (rain) and bubbles (stream, bubbling): Poisson events.
    let (rate, f_lo, f_hi, rise) = match kind {
        0 => (c.rng.uniform(8.0, 20.0), 400.0, 1_500.0, c.rng.uniform(1.0, 3.0)),
        1 => (c.rng.uniform(30.0, 80.0), 1_500.0, 5_000.0, 0.0),
        2 => {
            let centre = c.rng.uniform(300.0, 2_200.0);
            (c.rng.uniform(6.0, 18.0), 0.85 * centre, 1.15 * centre, c.rng.uniform(2.0, 6.0))
        }
        _ => (0.0, 0.0, 0.0, 0.0),
    };
    if rate > 0.0 {
        let mut t0 = c.rng.exponential(1.0 / rate);
        while t0 < c.secs() {
            let f0 = c.rng.uniform(f_lo, f_hi);
            let tau = c.rng.uniform(0.006, 0.03) * (800.0 / f0).sqrt();
            let amp = c.rng.uniform(0.3, 1.0) * if kind == 1 { 0.6 } else { 1.4 };
            add_bubble(c, &mut out, t0, f0, rise, tau, amp);
            t0 += c.rng.exponential(1.0 / rate);
        }
    }
    out
}

/// A Minnaert-like bubble: a decaying sinusoid whose pitch rises as `f0·(1 + rise·t/τ)`.
fn add_bubble(c: &Ctx, out: &mut [f64], t0: f64, f0: f64, rise: f64, tau: f64, amp: f64) {
    let start = c.at(t0);
    let len = c.at(6.0 * tau).min(out.len().saturating_sub(start));
    let mut ph = Phase::default();
    for i in 0..len {
        let t = i as f64 / c.sr;
        let f = f0 * (1.0 + rise * t / tau * 0.1);
        let onset = (t / 0.0008).min(1.0);
        out[start + i] += amp * onset * (-t / tau).exp() * c.band_gain(f) * ph.step(f, c.sr).sin();
    }
}

/// Clicks and ticks: a tick-tock clock, keyboard typing, a wood-block metronome with an
/// accented first beat, or a Geiger counter's random clicks.
pub(super) fn clicks(c: &mut Ctx) -> Vec<f64> {
    let kind = c.variant % 4;
    let mut out = c.zeros();
    let modes: Vec<(f64, f64)> = (0..3)
        .map(|k| (c.rng.uniform(900.0, 2_400.0) * (1.0 + 0.8 * k as f64), c.rng.uniform(0.3, 1.0)))
        .collect();
    let mut t = 0.03;
    let mut beat = 0usize;
    let period = c.rng.uniform(0.25, 0.6);
    let beats_per_bar = c.rng.range_mod(2, 4);
    let mut body = Biquad::bandpass(c.sr, c.rng.uniform(800.0, 5_000.0), c.rng.uniform(0.7, 3.0));
    while t < c.secs() {
        match kind {
            0 => {
                // Tick and tock differ in pitch.
                let shift = if beat.is_multiple_of(2) { 1.0 } else { 0.78 };
                for (f, a) in &modes {
                    c.add_mode(&mut out, t, f * shift, *a, 0.004);
                }
                t += period;
            }
            1 => {
                let key = c.rng.uniform(0.8, 1.25);
                for (f, a) in &modes {
                    c.add_mode(&mut out, t, f * key, a * 0.7, 0.003);
                }
                let thump = c.rng.uniform(150.0, 300.0);
                c.add_mode(&mut out, t + 0.004, thump, 0.8, 0.012);
                burst(c, &mut body, &mut out, t, 0.004, 1.0);
                t += if c.rng.chance(0.15) { c.rng.uniform(0.3, 0.7) } else { c.rng.uniform(0.07, 0.2) };
            }
            2 => {
                let accent = if beat.is_multiple_of(beats_per_bar) { 1.5 } else { 1.0 };
                c.add_mode(&mut out, t, modes[0].0 * 0.5 * accent, 1.0, 0.025);
                c.add_mode(&mut out, t, modes[1].0 * 0.5 * accent, 0.4, 0.015);
                t += period * 1.2;
            }
            _ => {
                burst(c, &mut body, &mut out, t, 0.0015, 2.0);
                c.add_mode(&mut out, t, modes[2].0, 0.3, 0.002);
                t += c.rng.exponential(1.0 / (8.0 + 5.0 * c.variant as f64));
            }
        }
        beat += 1;
    }
    out
}

/// Adds a white-noise burst of `dur` seconds with an exponential decay, through `body`.
fn burst(c: &mut Ctx, body: &mut Biquad, out: &mut [f64], t0: f64, dur: f64, amp: f64) {
    let start = c.at(t0);
    let len = c.at(4.0 * dur).min(out.len().saturating_sub(start));
    for i in 0..len {
        let t = i as f64 / c.sr;
        out[start + i] += amp * body.process((-t / dur).exp() * c.rng.uniform(-1.0, 1.0));
    }
}

/// Steady hum: mains hum (50 or 60 Hz, strong even harmonics, a little buzz), a fan
/// (broadband noise plus the blade-pass tone), a fridge compressor, or ventilation
/// (band-passed rush plus a whine).
pub(super) fn hum(c: &mut Ctx) -> Vec<f64> {
    let kind = c.variant % 4;
    let f0 = match kind {
        0 => [50.0, 60.0][(c.variant / 4) % 2] * c.rng.uniform(0.995, 1.005),
        1 => c.rng.uniform(60.0, 240.0),
        2 => c.rng.uniform(95.0, 125.0),
        _ => c.rng.uniform(380.0, 1_200.0),
    };
    let mut amps: Vec<f64> = match kind {
        0 => (1..=30).map(|k| if k % 2 == 0 { 1.0 } else { 0.35 } / (k as f64).powf(0.6)).collect(),
        1 => vec![1.0, 0.5, 0.25, 0.12],
        2 => tilted(12, 1.0),
        _ => vec![1.0, 0.15],
    };
    // Each transformer, fan or compressor has its own balance of harmonics.
    amps.iter_mut().for_each(|a| *a *= c.rng.uniform(0.15, 1.0));
    let noise_mix = match kind {
        0 => 0.05,
        1 => 1.2,
        2 => 0.3,
        _ => 1.0,
    };
    let centre = c.rng.uniform(300.0, 1_500.0) * if kind == 1 { 2.0 } else { 1.0 };
    let mut band = Biquad::bandpass(c.sr, centre, 0.6);
    let mut low = Biquad::lowpass(c.sr, centre * 1.5, 0.7);
    let am_hz = c.rng.uniform(0.2, 1.2);
    let tone_mix = if kind == 3 { 0.25 } else { 1.0 };
    let mut ph = Phase::default();
    let mut out = c.zeros();
    for (i, o) in out.iter_mut().enumerate() {
        let t = i as f64 / c.sr;
        let w = c.rng.uniform(-1.0, 1.0);
        let noise = band.process(w) + 0.5 * low.process(w);
        let swell = 1.0 + 0.15 * (TAU * am_hz * t).sin();
        *o = swell * (tone_mix * c.harmonics(ph.step(f0, c.sr), f0, &amps) + noise_mix * noise);
    }
    out
}

/// Knocks and steps: groups of door knocks (wood modes), footsteps (heel then toe, hard
/// or soft floor), or hammering on metal (long ringing modes).
pub(super) fn knock(c: &mut Ctx) -> Vec<f64> {
    let kind = c.variant % 3;
    let modes: Vec<(f64, f64)> = match kind {
        0 => vec![
            (c.rng.uniform(90.0, 200.0), 1.0),
            (c.rng.uniform(380.0, 700.0), 0.6),
            (c.rng.uniform(1_100.0, 2_000.0), 0.25),
        ],
        1 => vec![(c.rng.uniform(60.0, 140.0), 1.0), (c.rng.uniform(250.0, 500.0), 0.5)],
        _ => vec![
            (c.rng.uniform(700.0, 1_400.0), 1.0),
            (c.rng.uniform(1_900.0, 2_900.0), 0.6),
            (c.rng.uniform(3_300.0, 5_000.0), 0.35),
        ],
    };
    let damping = match kind {
        0 => c.rng.uniform(0.015, 0.04),
        1 => c.rng.uniform(0.01, 0.03),
        _ => c.rng.uniform(0.15, 0.4),
    };
    let hard_floor = c.rng.chance(0.5);
    let mut noise_lp = Biquad::lowpass(c.sr, if hard_floor { 4_000.0 } else { 900.0 }, 0.7);
    let group = c.rng.range_mod(2, 5);
    let spacing = c.rng.uniform(0.13, 0.3);
    let step = c.rng.uniform(0.42, 0.7);
    let mut out = c.zeros();
    let mut hits: Vec<(f64, f64)> = Vec::new();
    let mut t = 0.03;
    while t < c.secs() {
        match kind {
            0 | 2 => {
                for k in 0..group {
                    hits.push((t + k as f64 * spacing * c.rng.uniform(0.9, 1.1), c.rng.uniform(0.7, 1.0)));
                }
                t += group as f64 * spacing + c.rng.uniform(0.3, 0.7);
            }
            _ => {
                hits.push((t, 1.0));
                hits.push((t + c.rng.uniform(0.05, 0.1), 0.5));
                t += step * c.rng.uniform(0.95, 1.05);
            }
        }
    }
    for (t0, amp) in hits {
        for (f, a) in &modes {
            let detune = c.rng.uniform(0.97, 1.03);
            c.add_mode(&mut out, t0, f * detune, amp * a, damping);
        }
        let start = c.at(t0);
        let len = c.at(0.012).min(out.len().saturating_sub(start));
        for i in 0..len {
            let e = gate(i as f64 / c.sr, 0.0, 0.012, 0.002);
            out[start + i] += 0.5 * amp * e * noise_lp.process(c.rng.uniform(-1.0, 1.0));
        }
    }
    out
}
