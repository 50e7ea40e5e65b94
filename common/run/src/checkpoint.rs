//! Policy checkpoints: the nn crate's safetensors files (parameters, Adam
//! state) with the run's training config and counters in the metadata, so
//! a checkpoint alone rebuilds its policy (`mastavn eval --policy FILE`).

use std::path::Path;
use std::time::{Duration, Instant};

use mastavn_acoustics::spectrogram::shape;
use mastavn_model::{ObsSpec, Policy};
use mastavn_nn::checkpoint::{self, CheckpointError, Metadata};
use mastavn_ppo::ValueNorm;

use crate::build::{build_policy, BuildError, Optimiser};
use crate::config::TrainConfig;

/// Metadata key holding the training config as TOML.
pub const CONFIG_KEY: &str = "mastavn.config";
/// Metadata key holding the number of updates made.
pub const UPDATES_KEY: &str = "mastavn.updates";
/// Metadata key holding the environment steps taken.
pub const ENV_STEPS_KEY: &str = "mastavn.env_steps";
/// Metadata key holding the value normalisation's statistics as JSON (with the
/// optimiser state only).
pub const VALUE_NORM_KEY: &str = "mastavn.value_norm";

/// Errors of policy checkpoints.
#[derive(Debug, thiserror::Error)]
pub enum PolicyCheckpointError {
    /// The file itself (missing, truncated, wrong shapes, ...).
    #[error(transparent)]
    File(#[from] CheckpointError),
    /// The file has no MASTAVN config, or a bad one.
    #[error("{path}: {reason}")]
    Config {
        /// File.
        path: String,
        /// What is wrong.
        reason: String,
    },
    /// Building the policy the config describes failed.
    #[error(transparent)]
    Build(#[from] BuildError),
}

/// The observation spec a config implies (depth image side, spectrogram of
/// one second at the config's sample rate).
pub fn obs_spec_for(cfg: &TrainConfig) -> ObsSpec {
    let side = cfg.env.image_size as usize;
    ObsSpec { depth_rows: side, depth_cols: side, audio: shape(cfg.sample_rate() as usize, 2) }
}

/// Writes `policy` (and the optimiser state `opt`) with `cfg` and the
/// counters, atomically.
pub fn save_policy(
    path: &Path,
    cfg: &TrainConfig,
    policy: &dyn Policy,
    opt: Option<&Optimiser>,
    updates: u64,
    env_steps: u64,
) -> Result<(), PolicyCheckpointError> {
    let toml = toml::to_string(cfg).map_err(|e| PolicyCheckpointError::Config {
        path: path.display().to_string(),
        reason: format!("cannot serialise the config: {e}"),
    })?;
    let mut meta: Metadata = [
        (CONFIG_KEY.to_string(), toml),
        (UPDATES_KEY.to_string(), updates.to_string()),
        (ENV_STEPS_KEY.to_string(), env_steps.to_string()),
    ]
    .into_iter()
    .collect();
    if let Some(o) = opt.filter(|_| cfg.ppo.value_norm) {
        meta.insert(VALUE_NORM_KEY.to_string(), serde_json::to_string(&o.value_norm).expect("plain numbers"));
    }
    checkpoint::save(path, policy.params(), opt.map(|o| &o.adam), &meta)?;
    Ok(())
}

/// The value normalisation a checkpoint's metadata holds (fresh statistics
/// when it holds none: a run without `ppo.value_norm`).
pub fn value_norm_of(path: &Path, meta: &Metadata) -> Result<ValueNorm, PolicyCheckpointError> {
    meta.get(VALUE_NORM_KEY).map_or(Ok(ValueNorm::default()), |text| {
        serde_json::from_str(text).map_err(|e| PolicyCheckpointError::Config {
            path: path.display().to_string(),
            reason: format!("bad `{VALUE_NORM_KEY}` in its metadata: {e}"),
        })
    })
}

/// Loads the weights stored at `path` into `policy`, a fresh policy of the
/// run configured by `cfg` (`train --init`: the optimiser and counters stay
/// fresh). A file that is not a policy checkpoint, or one of another model
/// kind or shape, is refused with the reason and `policy` is left as it was.
pub fn init_policy(
    path: &Path,
    cfg: &TrainConfig,
    policy: &mut dyn Policy,
) -> Result<(), PolicyCheckpointError> {
    let bad = |reason: String| PolicyCheckpointError::Config { path: path.display().to_string(), reason };
    let info = checkpoint::read_info(path)?;
    let text = info
        .metadata
        .get(CONFIG_KEY)
        .ok_or_else(|| bad(format!("no `{CONFIG_KEY}` in its metadata: not a MASTAVN policy checkpoint")))?;
    let theirs = TrainConfig::parse(text, "embedded config").map_err(|e| bad(e.to_string()))?;
    if theirs.model.kind != cfg.model.kind {
        return Err(bad(format!(
            "it holds a {:?} policy, this run trains {:?}",
            theirs.model.kind, cfg.model.kind
        )));
    }
    // Into a copy first, so a shape mismatch half-way leaves `policy` alone.
    let mut probe = build_policy(cfg, obs_spec_for(cfg))?;
    checkpoint::load(path, probe.params_mut(), None)
        .map_err(|e| bad(format!("its {:?} policy does not fit this run's: {e}", theirs.model.kind)))?;
    checkpoint::load(path, policy.params_mut(), None)?;
    Ok(())
}

/// Continues a run from its checkpoint `path`: loads the parameters into
/// `policy`, the Adam state and the value normaliser into `opt`, and returns
/// the (updates, env steps) it had trained. `mastavn train --resume` checks a
/// checkpoint with this before any process starts, and the learner resumes
/// with it.
pub fn resume_policy(
    path: &Path,
    policy: &mut dyn Policy,
    opt: &mut Optimiser,
) -> Result<(u64, u64), PolicyCheckpointError> {
    let info = checkpoint::load(path, policy.params_mut(), Some(&mut opt.adam))?;
    let counter = |key: &str| info.metadata.get(key).and_then(|v| v.parse::<u64>().ok()).unwrap_or(0);
    opt.value_norm = value_norm_of(path, &info.metadata)?;
    Ok((counter(UPDATES_KEY), counter(ENV_STEPS_KEY)))
}

/// When something recurs in a run: every `every` updates, every `period`
/// of wall time, or both (whichever comes first), the clock counted from
/// the last time.
pub struct Schedule {
    every: u64,
    period: Option<Duration>,
    last: Instant,
}

impl Schedule {
    /// Every `every` updates (0: never by count) and every `minutes` (0:
    /// never by time), the clock starting now.
    pub fn new(every: u64, minutes: f64) -> Self {
        let period = (minutes > 0.0).then(|| Duration::from_secs_f64(minutes * 60.0));
        Schedule { every, period, last: Instant::now() }
    }

    /// When a run writes its checkpoint (besides the end):
    /// `checkpoint_every` updates and `checkpoint_minutes`.
    pub fn checkpoints(cfg: &TrainConfig) -> Self {
        Schedule::new(cfg.checkpoint_every, cfg.checkpoint_minutes)
    }

    /// Whether it is due after update `done` (counted from 1); restarts the
    /// clock when it says yes.
    pub fn due(&mut self, done: u64) -> bool {
        let by_count = self.every > 0 && done.is_multiple_of(self.every);
        let by_time = self.period.is_some_and(|p| self.last.elapsed() >= p);
        if by_count || by_time {
            self.last = Instant::now();
        }
        by_count || by_time
    }
}

/// Rebuilds the policy stored at `path` with its config.
pub fn load_policy(path: &Path) -> Result<(TrainConfig, Box<dyn Policy>, Metadata), PolicyCheckpointError> {
    let info = checkpoint::read_info(path)?;
    let bad = |reason: String| PolicyCheckpointError::Config { path: path.display().to_string(), reason };
    let text = info
        .metadata
        .get(CONFIG_KEY)
        .ok_or_else(|| bad(format!("no `{CONFIG_KEY}` in its metadata: not a MASTAVN policy checkpoint")))?;
    let cfg = TrainConfig::parse(text, "embedded config").map_err(|e| bad(e.to_string()))?;
    let mut policy = build_policy(&cfg, obs_spec_for(&cfg))?;
    let info = checkpoint::load(path, policy.params_mut(), None)?;
    Ok((cfg, policy, info.metadata))
}

#[cfg(test)]
mod tests {
    use super::*;
    use mastavn_model::{ActOut, StepObs};

    fn tiny() -> TrainConfig {
        let text = "[env]\nset = \"mp3d-like\"\nimage_size = 32\n[model.mast]\nd_model = 16\nheads = 2\nmlp_hidden = 16\ndepth_patch = 8\n";
        TrainConfig::parse(text, "test").unwrap()
    }

    #[test]
    fn the_value_normalisation_travels_with_the_optimiser_state() {
        let dir = std::env::temp_dir().join(format!("mastavn-value-norm-ckpt-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("policy.safetensors");
        let mut cfg = tiny();
        cfg.ppo.value_norm = true;
        let policy = build_policy(&cfg, obs_spec_for(&cfg)).unwrap();
        let mut opt = Optimiser::new(&cfg, policy.params());
        opt.value_norm.update(&[1.0, 2.5, -4.0], &[true; 3], 0.9);
        save_policy(&path, &cfg, policy.as_ref(), Some(&opt), 3, 30).unwrap();
        let meta = checkpoint::read_info(&path).unwrap().metadata;
        assert_eq!(value_norm_of(&path, &meta).unwrap(), opt.value_norm);
        // Without the optimiser (a best-policy file), or a run without it: none stored.
        save_policy(&path, &cfg, policy.as_ref(), None, 3, 30).unwrap();
        let meta = checkpoint::read_info(&path).unwrap().metadata;
        assert!(!meta.contains_key(VALUE_NORM_KEY));
        assert_eq!(value_norm_of(&path, &meta).unwrap(), ValueNorm::default());
        let mut bad = meta.clone();
        bad.insert(VALUE_NORM_KEY.into(), "{\"mean\": \"x\"}".into());
        let err = value_norm_of(&path, &bad).unwrap_err().to_string();
        assert!(err.contains(VALUE_NORM_KEY), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn save_load_gives_identical_actions_and_bad_files_are_refused() {
        let dir = std::env::temp_dir().join(format!("mastavn-policy-ckpt-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("policy.safetensors");
        let mut cfg = tiny();
        cfg.model.mast.seed = 9;
        let policy = build_policy(&cfg, obs_spec_for(&cfg)).unwrap();
        save_policy(&path, &cfg, policy.as_ref(), None, 7, 1234).unwrap();
        let (cfg2, loaded, meta) = load_policy(&path).unwrap();
        assert_eq!(cfg2, cfg);
        assert_eq!(meta.get(UPDATES_KEY).map(String::as_str), Some("7"));
        let spec = obs_spec_for(&cfg);
        let n = cfg.env.agents;
        let depth: Vec<f32> = (0..n * spec.depth_len()).map(|i| (i % 17) as f32 / 17.0).collect();
        let audio: Vec<f32> = (0..n * spec.audio_len()).map(|i| (i % 13) as f32 / 5.0).collect();
        let obs = StepObs { envs: 1, depth: &depth, audio: &audio };
        let run = |p: &dyn Policy| {
            let mut state = vec![0.1; n * p.state_len()];
            let mut out = ActOut::default();
            p.act(&obs, &mut state, &mut out).unwrap();
            (out.logits, out.values, state)
        };
        assert_eq!(run(policy.as_ref()), run(loaded.as_ref()));
        // A fresh model with another seed acts differently: the load mattered.
        let other = build_policy(&tiny(), obs_spec_for(&cfg)).unwrap();
        assert_ne!(run(other.as_ref()).0, run(loaded.as_ref()).0);

        // Loading into a model of another width fails naming a parameter.
        let mut wide = tiny();
        wide.model.mast.d_model = 32;
        let mut p = build_policy(&wide, obs_spec_for(&wide)).unwrap();
        let err = mastavn_nn::checkpoint::load(&path, p.params_mut(), None).unwrap_err().to_string();
        assert!(err.contains("shape"), "{err}");
        // Truncated file: clear error, nothing loaded.
        let bytes = std::fs::read(&path).unwrap();
        let cut = dir.join("cut.safetensors");
        std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
        assert!(load_policy(&cut).is_err());

        // `--init`: the weights of a checkpoint of the same model, into a
        // fresh policy of another seed; those of another shape or kind refused,
        // the policy untouched.
        let mut fresh = build_policy(&tiny(), obs_spec_for(&cfg)).unwrap();
        init_policy(&path, &tiny(), fresh.as_mut()).unwrap();
        assert_eq!(run(fresh.as_ref()), run(loaded.as_ref()));
        let mut p = build_policy(&wide, obs_spec_for(&wide)).unwrap();
        let before = run(p.as_ref());
        let err = init_policy(&path, &wide, p.as_mut()).unwrap_err().to_string();
        assert!(err.contains("does not fit") && err.contains("shape"), "{err}");
        assert_eq!(run(p.as_ref()), before);
        let mut avnav = tiny();
        avnav.model.kind = crate::config::ModelKind::AvNav;
        avnav.env.image_size = 64;
        let mut p = build_policy(&avnav, obs_spec_for(&avnav)).unwrap();
        let err = init_policy(&path, &avnav, p.as_mut()).unwrap_err().to_string();
        assert!(err.contains("holds a Mast policy, this run trains AvNav"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_schedule_writes_by_count_and_by_time() {
        let mut cfg = tiny();
        cfg.checkpoint_every = 3;
        let mut s = Schedule::checkpoints(&cfg);
        assert_eq!(
            (1..=7).map(|u| s.due(u)).collect::<Vec<_>>(),
            [false, false, true, false, false, true, false]
        );
        cfg.checkpoint_every = 0;
        cfg.checkpoint_minutes = 0.5 / 60.0;
        let mut s = Schedule::checkpoints(&cfg);
        assert!(!s.due(1), "half a second has not passed");
        std::thread::sleep(Duration::from_millis(600));
        assert!(s.due(2));
        assert!(!s.due(3), "the clock restarted");
        cfg.checkpoint_minutes = 0.0;
        let mut s = Schedule::checkpoints(&cfg);
        assert!((1..100).all(|u| !s.due(u)), "neither: only the final write");
    }
}
