//! What one step of observation tells about the teacher's action: a
//! memory-less linear probe from a single observation (depth and
//! spectrogram, as a policy sees them) to the oracle's next action, fitted
//! on the training scenes and scored on the validation scenes, against the
//! majority class.
//!
//! Samples are uniform over (scene, target node, listener node, heading,
//! training sound, second); the teacher's action is
//! [`GoalField::best_action`] from the listener's pose (STOP on the target,
//! else the first action of a shortest path with the fewest turns). The
//! features are pooled from the observation:
//! - depth: the image's mean over an 8 × 8 grid of blocks (64);
//! - audio: per ear and octave band (125 Hz up to the Nyquist frequency),
//!   the mean of the spectrogram's log1p magnitudes over the second, and per
//!   band the interaural level difference in dB (from the magnitudes,
//!   `expm1` of the observation), which a linear map of log1p values cannot
//!   form for quiet sounds.
//!
//! The probe is a ridge regression per action on the standardised features
//! (one against the rest), predicting the action of largest score; it is
//! scored with both feature groups and with each alone.

use std::sync::Arc;

use serde::Serialize;

use mastavn_acoustics::spectrogram::{N_FFT, POOL, ROWS};
use mastavn_sim::hearing::Emission;
use mastavn_sim::nav::{GoalField, Heading, Pose};
use mastavn_sim::rng::{Random, Rng};
use mastavn_sim::stats::{predict, ridge};
use mastavn_sim::{Action, Split, World};

/// Blocks per side of the pooled depth image.
pub const DEPTH_GRID: usize = 8;

/// One sample: its features and the teacher's action.
#[derive(Clone, Debug, PartialEq)]
pub struct ProbeSample {
    /// Pooled depth, then per-ear octave-band audio levels.
    pub features: Vec<f32>,
    /// How many of the features are depth.
    pub depth_features: usize,
    /// The teacher's action (index into [`Action::ALL`]).
    pub teacher: usize,
}

/// Accuracy of one probe.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ProbeScore {
    /// Held-out accuracy, %.
    pub accuracy: f64,
    /// Held-out accuracy per teacher action (STOP, FORWARD, LEFT, RIGHT), %.
    pub per_action: [f64; 4],
}

/// What the probe found.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ProbeReport {
    /// Training samples (train scenes).
    pub train_samples: usize,
    /// Held-out samples (val scenes).
    pub val_samples: usize,
    /// Share of each teacher action among the held-out samples, %.
    pub val_actions: [f64; 4],
    /// Accuracy of always answering the most common training action, %.
    pub majority: f64,
    /// Depth and audio features.
    pub both: ProbeScore,
    /// Depth features only.
    pub depth: ProbeScore,
    /// Audio features only.
    pub audio: ProbeScore,
}

fn index_of(a: Action) -> usize {
    Action::ALL.iter().position(|&b| b == a).expect("an action")
}

/// Draws `count` samples from the scenes of `split` of `world` (which must
/// hear, at `sample_rate`), playing the sounds `sounds`.
pub fn sample(
    world: &Arc<World>,
    sample_rate: u32,
    split: Split,
    sounds: &[u32],
    count: usize,
    seed: u64,
) -> Vec<ProbeSample> {
    let hearing = world.hearing().expect("the probe's world hears").clone();
    let [rows, frames, _] = hearing.shape();
    let set = world.set();
    let scenes = set.scenes_in(split);
    let cam = world.camera();
    let (w, h) = (cam.width as usize, cam.height as usize);
    // Octave bands of the pooled rows: row r covers STFT bins [r·POOL, (r+1)·POOL).
    let fs = sample_rate as f32;
    let hz_per_row = fs / N_FFT as f32 * POOL as f32;
    let mut bands = Vec::new();
    let mut lo = 0usize;
    let mut edge = 125.0 * std::f32::consts::SQRT_2;
    while lo < rows {
        let hi =
            if edge >= fs / 2.0 { rows } else { ((edge / hz_per_row).round() as usize).clamp(lo + 1, ROWS) };
        bands.push(lo..hi);
        lo = hi;
        edge *= 2.0;
    }
    let mut rng = Rng::new(seed);
    let mut depth = vec![0.0f32; w * h];
    let mut audio = vec![0.0f32; hearing.len()];
    let mut goal = GoalField::default();
    let mut out = Vec::with_capacity(count);
    for i in 0..count {
        let scene_index = scenes[i % scenes.len()];
        let scene = world.scene(scene_index);
        let n = scene.num_nodes();
        let target = rng.below(n) as u32;
        let node = rng.below(n) as u32;
        let pose = Pose { node, heading: Heading::from_index(rng.below(4)) };
        let sound = *rng.pick(sounds);
        let step = rng.below(8) as u32;
        goal.compute(scene, target);
        let teacher = index_of(goal.best_action(scene, pose));
        world.views(scene_index).depth_into(scene, pose, &mut depth);
        hearing.hear(&Emission { scene_index, scene, source: target, sound, step }, pose, &mut audio);

        let mut features = Vec::with_capacity(DEPTH_GRID * DEPTH_GRID + 3 * bands.len());
        for by in 0..DEPTH_GRID {
            for bx in 0..DEPTH_GRID {
                let (y0, y1) = (by * h / DEPTH_GRID, (by + 1) * h / DEPTH_GRID);
                let (x0, x1) = (bx * w / DEPTH_GRID, (bx + 1) * w / DEPTH_GRID);
                let sum: f32 = (y0..y1).flat_map(|y| depth[y * w + x0..y * w + x1].iter()).sum();
                features.push(sum / ((y1 - y0) * (x1 - x0)).max(1) as f32);
            }
        }
        let depth_features = features.len();
        let cells = |band: &std::ops::Range<usize>, ear: usize| {
            band.clone().flat_map(move |r| (0..frames).map(move |t| (r * frames + t) * 2 + ear))
        };
        for ear in 0..2 {
            for band in &bands {
                let sum: f32 = cells(band, ear).map(|k| audio[k]).sum();
                features.push(sum / (band.len() * frames) as f32);
            }
        }
        for band in &bands {
            let level = |ear| cells(band, ear).map(|k| f64::from(audio[k]).exp_m1()).sum::<f64>() + 1e-12;
            features.push((20.0 * (level(0) / level(1)).log10()) as f32);
        }
        out.push(ProbeSample { features, depth_features, teacher });
    }
    out
}

/// Fits the probe on `train` over the features `keep` selects and scores it on `val`.
fn score(train: &[ProbeSample], val: &[ProbeSample], keep: &dyn Fn(usize, usize) -> bool) -> ProbeScore {
    let pick = |s: &ProbeSample| -> Vec<f32> {
        s.features.iter().enumerate().filter(|&(i, _)| keep(i, s.depth_features)).map(|(_, &v)| v).collect()
    };
    let xs: Vec<Vec<f32>> = train.iter().map(pick).collect();
    let d = xs[0].len();
    // Standardise by the training samples' mean and spread.
    let mean: Vec<f64> =
        (0..d).map(|j| xs.iter().map(|x| f64::from(x[j])).sum::<f64>() / xs.len() as f64).collect();
    let sd: Vec<f64> = (0..d)
        .map(|j| {
            let v = xs.iter().map(|x| (f64::from(x[j]) - mean[j]).powi(2)).sum::<f64>() / xs.len() as f64;
            v.sqrt().max(1e-6)
        })
        .collect();
    let z = |x: &[f32]| -> Vec<f32> {
        x.iter().enumerate().map(|(j, &v)| ((f64::from(v) - mean[j]) / sd[j]) as f32).collect()
    };
    let zs: Vec<Vec<f32>> = xs.iter().map(|x| z(x)).collect();
    let rows: Vec<&[f32]> = zs.iter().map(Vec::as_slice).collect();
    let onehot: Vec<Vec<f64>> =
        (0..4).map(|a| train.iter().map(|s| if s.teacher == a { 1.0 } else { 0.0 }).collect()).collect();
    let targets: Vec<&[f64]> = onehot.iter().map(Vec::as_slice).collect();
    let w = ridge(&rows, &targets, 1.0);
    let (mut hits, mut per_hits, mut per_n) = (0usize, [0usize; 4], [0usize; 4]);
    for s in val {
        let x = z(&pick(s));
        let guess =
            (0..4).max_by(|&a, &b| predict(&w[a], &x).total_cmp(&predict(&w[b], &x))).expect("4 actions");
        per_n[s.teacher] += 1;
        if guess == s.teacher {
            hits += 1;
            per_hits[s.teacher] += 1;
        }
    }
    let pct = |h: usize, n: usize| 100.0 * h as f64 / n.max(1) as f64;
    ProbeScore {
        accuracy: pct(hits, val.len()),
        per_action: std::array::from_fn(|a| pct(per_hits[a], per_n[a])),
    }
}

/// Fits and scores the probe with each feature group.
pub fn report(train: &[ProbeSample], val: &[ProbeSample]) -> ProbeReport {
    assert!(!train.is_empty() && !val.is_empty(), "the probe needs training and held-out samples");
    let count = |set: &[ProbeSample], a: usize| set.iter().filter(|s| s.teacher == a).count();
    let majority_action = (0..4).max_by_key(|&a| (count(train, a), std::cmp::Reverse(a))).expect("4 actions");
    let pct = |n: usize| 100.0 * n as f64 / val.len() as f64;
    ProbeReport {
        train_samples: train.len(),
        val_samples: val.len(),
        val_actions: std::array::from_fn(|a| pct(count(val, a))),
        majority: pct(count(val, majority_action)),
        both: score(train, val, &|_, _| true),
        depth: score(train, val, &|i, d| i < d),
        audio: score(train, val, &|i, d| i >= d),
    }
}
