//! Policy checkpoints: the nn crate's safetensors files (parameters, Adam
//! state) with the run's training config and counters in the metadata, so
//! a checkpoint alone rebuilds its policy (`mastavn eval --policy FILE`).

use std::path::Path;

use mastavn_acoustics::spectrogram::shape;
use mastavn_model::{ObsSpec, Policy};
use mastavn_nn::checkpoint::{self, CheckpointError, Metadata};
use mastavn_nn::optim::Adam;

use crate::config::TrainConfig;
use crate::train::{build_policy, TrainError};

/// Metadata key holding the training config as TOML.
pub const CONFIG_KEY: &str = "mastavn.config";
/// Metadata key holding the number of updates made.
pub const UPDATES_KEY: &str = "mastavn.updates";
/// Metadata key holding the environment steps taken.
pub const ENV_STEPS_KEY: &str = "mastavn.env_steps";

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
    Build(#[from] TrainError),
}

/// The observation spec a config implies (depth image side, spectrogram of
/// one second at the config's sample rate).
pub fn obs_spec_for(cfg: &TrainConfig) -> ObsSpec {
    let side = cfg.env.image_size as usize;
    ObsSpec { depth_rows: side, depth_cols: side, audio: shape(cfg.sample_rate() as usize, 2) }
}

/// Writes `policy` (and `adam`) with `cfg` and the counters, atomically.
pub fn save_policy(
    path: &Path,
    cfg: &TrainConfig,
    policy: &dyn Policy,
    adam: Option<&Adam>,
    updates: u64,
    env_steps: u64,
) -> Result<(), PolicyCheckpointError> {
    let toml = toml::to_string(cfg).map_err(|e| PolicyCheckpointError::Config {
        path: path.display().to_string(),
        reason: format!("cannot serialise the config: {e}"),
    })?;
    let meta: Metadata = [
        (CONFIG_KEY.to_string(), toml),
        (UPDATES_KEY.to_string(), updates.to_string()),
        (ENV_STEPS_KEY.to_string(), env_steps.to_string()),
    ]
    .into_iter()
    .collect();
    checkpoint::save(path, policy.params(), adam, &meta)?;
    Ok(())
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
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
