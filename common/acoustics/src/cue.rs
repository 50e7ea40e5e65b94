//! How much direction one observation carries: the interaural level
//! difference (ILD) of the spectrogram against the source's azimuth, over
//! many random (scene, source, listener, heading, sound, second) samples.
//!
//! For each sample the observation is computed from scratch (no cache) and
//! reduced to its ILD above 1 kHz, where the head shadows the far ear:
//! - `ild_db`: `20·log10(ΣL / ΣR)` over the pooled magnitudes (`expm1` of
//!   the observation) of rows at or above 1 kHz;
//! - the same ratio per octave band from 1 kHz up (1–2, 2–4, 4–8, 8–16 kHz,
//!   those below the Nyquist frequency), for the linear probe.
//!
//! The azimuth enters as its lateral part, `sin(az)` = the component of the
//! unit vector from listener to source along the listener's left ear axis
//! (+1 hard left, −1 hard right, 0 ahead or behind). Summaries:
//! - the correlation of `ild_db` with `sin(az)`;
//! - the left/right accuracy of `sign(ild_db)` on samples clearly to one
//!   side (`|sin az| ≥ 0.5`), with and without line of sight;
//! - a ridge-regression probe from the octave-band ILDs to `sin(az)`, fitted on
//!   the even samples and scored on the odd ones (left/right accuracy on the
//!   clearly lateral held-out samples, and R²).

use mastavn_sim::hearing::{Emission, Hearing};
use mastavn_sim::nav::{Heading, Pose};
use mastavn_sim::rng::{Random, Rng};
use mastavn_sim::set::SceneStore;
use mastavn_sim::stats::{correlation, predict, ridge};
use serde::Serialize;

use crate::hearing::Acoustics;
use crate::paths::PathKind;
use crate::scene::propagate;
use crate::spectrogram::{N_FFT, POOL, ROWS};

/// Frequency from which the level difference is read, Hz.
pub const ILD_FROM_HZ: f32 = 1000.0;

/// |sin az| from which a source counts as clearly to one side.
pub const LATERAL: f32 = 0.5;

/// One sampled observation, reduced.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CueSample {
    /// Scene index in its set.
    pub scene: usize,
    /// Source node.
    pub source: u32,
    /// Listener node.
    pub listener: u32,
    /// Listener heading in degrees.
    pub heading: u32,
    /// Straight-line distance, metres.
    pub distance_m: f32,
    /// Whether the direct path is unobstructed.
    pub line_of_sight: bool,
    /// Lateral part of the source's azimuth (+1 left, −1 right).
    pub sin_azimuth: f32,
    /// Level difference left − right above [`ILD_FROM_HZ`], dB.
    pub ild_db: f32,
    /// Level difference per octave band from [`ILD_FROM_HZ`] up, dB.
    pub band_ild_db: Vec<f32>,
}

/// What the samples say about direction.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CueSummary {
    /// Samples drawn.
    pub samples: usize,
    /// Of which with line of sight.
    pub line_of_sight: usize,
    /// Pearson correlation of `ild_db` with `sin(az)`, all samples.
    pub ild_correlation: f64,
    /// Mean |ILD| of clearly lateral samples, dB.
    pub lateral_mean_abs_ild_db: f64,
    /// Left/right accuracy of `sign(ild_db)`, clearly lateral samples, %.
    pub sign_accuracy: f64,
    /// The same, line of sight only, %.
    pub sign_accuracy_line_of_sight: f64,
    /// The same, no line of sight, %.
    pub sign_accuracy_occluded: f64,
    /// Left/right accuracy of the octave-band linear probe on held-out
    /// clearly lateral samples, %.
    pub probe_accuracy: f64,
    /// R² of the probe's `sin(az)` on all held-out samples.
    pub probe_r2: f64,
}

/// Draws `count` samples from the scenes `scenes` of `store`, playing a
/// sound drawn from `sounds` (ids the engine holds) at a random second.
pub fn sample(
    engine: &Acoustics,
    store: &SceneStore,
    scenes: &[usize],
    sounds: &[u32],
    count: usize,
    seed: u64,
) -> Vec<CueSample> {
    assert!(!scenes.is_empty() && !sounds.is_empty(), "cue survey needs scenes and sounds");
    let fs = engine.config().sample_rate as f32;
    // Pooled row r covers the STFT bins [r·POOL, (r+1)·POOL).
    let hz_per_row = fs / N_FFT as f32 * POOL as f32;
    let mut bands = Vec::new();
    let mut lo = ILD_FROM_HZ;
    while lo < fs / 2.0 {
        let row = |f: f32| ((f / hz_per_row).round() as usize).min(ROWS);
        bands.push(row(lo)..row(2.0 * lo));
        lo *= 2.0;
    }
    let frames = engine.shape()[1];
    let mut rng = Rng::new(seed);
    let mut obs = vec![0.0f32; engine.len()];
    let mut out = Vec::with_capacity(count);
    for i in 0..count {
        let scene_index = scenes[i % scenes.len()];
        let scene = store.get(scene_index);
        let n = scene.num_nodes();
        let source = rng.below(n) as u32;
        let mut node = rng.below(n) as u32;
        while node == source {
            node = rng.below(n) as u32;
        }
        let heading = Heading::from_index(rng.below(4));
        let sound = *rng.pick(sounds);
        let step = rng.below(8) as u32;
        let listener = Pose { node, heading };
        let e = Emission { scene_index, scene, source, sound, step };
        engine.hear_uncached(&e, listener, &mut obs);

        let (s, l) = (scene.node_position(source), scene.node_position(node));
        let v = [s[0] - l[0], s[1] - l[1]];
        let distance_m = (v[0] * v[0] + v[1] * v[1]).sqrt();
        let (lx, ly) = heading.left().step();
        let sin_azimuth = (v[0] * lx as f32 + v[1] * ly as f32) / distance_m;
        let sa = engine.scene_acoustics(scene_index, scene);
        let line_of_sight =
            propagate(scene, sa, s, l, engine.config()).paths.iter().any(|p| p.kind == PathKind::Direct);

        let (mut left, mut right) = (0.0f64, 0.0f64);
        let db = |l: f64, r: f64| (20.0 * ((l + 1e-12) / (r + 1e-12)).log10()) as f32;
        let mut band_ild_db = Vec::with_capacity(bands.len());
        for rows in &bands {
            let (mut band_l, mut band_r) = (0.0f64, 0.0f64);
            for r in rows.clone() {
                for t in 0..frames {
                    band_l += f64::from(obs[(r * frames + t) * 2]).exp_m1();
                    band_r += f64::from(obs[(r * frames + t) * 2 + 1]).exp_m1();
                }
            }
            band_ild_db.push(db(band_l, band_r));
            left += band_l;
            right += band_r;
        }
        let ild_db = db(left, right);
        out.push(CueSample {
            scene: scene_index,
            source,
            listener: node,
            heading: heading.degrees(),
            distance_m,
            line_of_sight,
            sin_azimuth,
            ild_db,
            band_ild_db,
        });
    }
    out
}

fn percent(hits: usize, of: usize) -> f64 {
    100.0 * hits as f64 / of.max(1) as f64
}

/// Summarises samples drawn by [`sample`] (at least 4).
pub fn summarise(samples: &[CueSample]) -> CueSummary {
    assert!(samples.len() >= 4, "cue summary needs at least 4 samples");
    let ild: Vec<f64> = samples.iter().map(|s| f64::from(s.ild_db)).collect();
    let az: Vec<f64> = samples.iter().map(|s| f64::from(s.sin_azimuth)).collect();
    let lateral = |s: &CueSample| s.sin_azimuth.abs() >= LATERAL;
    let right_side = |s: &CueSample, pred: f32| (pred > 0.0) == (s.sin_azimuth > 0.0);
    let sign_acc = |keep: &dyn Fn(&CueSample) -> bool| {
        let picked: Vec<&CueSample> = samples.iter().filter(|s| lateral(s) && keep(s)).collect();
        percent(picked.iter().filter(|s| right_side(s, s.ild_db)).count(), picked.len())
    };
    let lat: Vec<&CueSample> = samples.iter().filter(|s| lateral(s)).collect();

    let (train, test): (Vec<usize>, Vec<usize>) = (0..samples.len()).partition(|i| i % 2 == 0);
    let x: Vec<&[f32]> = train.iter().map(|&i| samples[i].band_ild_db.as_slice()).collect();
    let y: Vec<f64> = train.iter().map(|&i| az[i]).collect();
    let w = ridge(&x, &[&y], 1.0).remove(0);
    let predict = |s: &CueSample| predict(&w, &s.band_ild_db);
    let mean_test = test.iter().map(|&i| az[i]).sum::<f64>() / test.len() as f64;
    let (mut ss_res, mut ss_tot) = (0.0, 0.0);
    let (mut hits, mut lateral_test) = (0, 0);
    for &i in &test {
        let p = predict(&samples[i]);
        ss_res += (az[i] - p) * (az[i] - p);
        ss_tot += (az[i] - mean_test) * (az[i] - mean_test);
        if lateral(&samples[i]) {
            lateral_test += 1;
            hits += usize::from(right_side(&samples[i], p as f32));
        }
    }
    CueSummary {
        samples: samples.len(),
        line_of_sight: samples.iter().filter(|s| s.line_of_sight).count(),
        ild_correlation: correlation(&ild, &az),
        lateral_mean_abs_ild_db: lat.iter().map(|s| f64::from(s.ild_db.abs())).sum::<f64>()
            / lat.len().max(1) as f64,
        sign_accuracy: sign_acc(&|_| true),
        sign_accuracy_line_of_sight: sign_acc(&|s| s.line_of_sight),
        sign_accuracy_occluded: sign_acc(&|s| !s.line_of_sight),
        probe_accuracy: percent(hits, lateral_test),
        probe_r2: 1.0 - ss_res / ss_tot.max(1e-300),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// In one open room, every listener sees the source: the level
    /// difference must tell left from right almost always.
    #[test]
    fn in_an_open_room_the_level_difference_tells_left_from_right() {
        use crate::hearing::CacheConfig;
        use crate::RirConfig;
        use mastavn_sim::material::Material;
        use mastavn_sim::scene::{Rect, Room, RoomKind, Scene};
        use mastavn_sim::SceneSet;
        let room = Room {
            kind: RoomKind::Living,
            rect: Rect { x0: 0, y0: 0, x1: 10, y1: 8 },
            height: 2.6,
            wall: Material::Drywall,
            floor: Material::Carpet,
            ceiling: Material::Plaster,
        };
        let open_room = Scene::build("open".into(), 0.5, 10, 8, vec![room], Vec::new(), Vec::new());
        let fs = 16_000;
        let mut state = 7u64;
        let noise: std::sync::Arc<[f32]> = (0..2 * fs)
            .map(|_| {
                state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((state >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * 0.5
            })
            .collect();
        let engine = Acoustics::new(RirConfig::for_rate(fs as u32), 1, vec![noise], CacheConfig::default());
        let store = SceneStore::with_scenes(SceneSet::ReplicaLike, vec![open_room]);
        let samples = sample(&engine, &store, &[0], &[0], 120, 3);
        assert!(samples.iter().all(|s| s.line_of_sight));
        let again = sample(&engine, &store, &[0], &[0], 120, 3);
        assert_eq!(samples, again, "deterministic for a seed");
        let s = summarise(&samples);
        assert!(s.sign_accuracy > 90.0 && s.ild_correlation > 0.7, "{s:?}");
        assert!(s.probe_accuracy > 90.0, "{s:?}");
    }
}
