//! What the launcher hands each daemon: the run spec (bincode on the
//! child's stdin); what the daemons agree on about the transport (an
//! actor's rollout sizes, the port limits); and the runtime's error type.

use std::io::Read;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use mastavn_wire::RolloutDims;

use crate::checkpoint::obs_spec_for;

use crate::config::TrainConfig;

/// Errors of the runtime, each naming what failed.
#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    /// Training pieces (simulator, policy, PPO, checkpoint).
    #[error(transparent)]
    Train(#[from] crate::error::TrainError),
    /// The iceoryx2 transport.
    #[error(transparent)]
    Transport(#[from] mastavn_wire::TransportError),
    /// The weights service.
    #[error(transparent)]
    Weights(#[from] mastavn_wire::weights::WeightsError),
    /// The actor loop.
    #[error(transparent)]
    Collect(#[from] crate::collect::CollectError),
    /// Writing an output file.
    #[error("cannot write {path}: {cause}")]
    Write {
        /// File.
        path: PathBuf,
        /// Cause.
        cause: std::io::Error,
    },
    /// The run spec could not be read.
    #[error("cannot read the run spec from stdin: {0}")]
    Spec(String),
    /// Starting or supervising a process failed.
    #[error("{what}: {cause}")]
    Process {
        /// What was being done.
        what: String,
        /// Cause.
        cause: std::io::Error,
    },
    /// A daemon ended in failure.
    #[error("{0}")]
    Failed(String),
}

impl From<crate::build::BuildError> for RuntimeError {
    fn from(e: crate::build::BuildError) -> Self {
        RuntimeError::Train(e.into())
    }
}

/// One run as every process of it sees it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunSpec {
    /// Prefix of every service name of the run.
    pub run_id: String,
    /// The training config (CLI overrides applied).
    pub config: TrainConfig,
    /// Directory of metrics, checkpoints and reports.
    pub out: PathBuf,
    /// Continue from `out/checkpoint.safetensors`.
    pub resume: bool,
    /// Start from the weights of this checkpoint (fresh optimiser and
    /// counters; `train --init`).
    pub init: Option<PathBuf>,
    /// Seconds of training from the first rollout after which the learner
    /// stops as on SIGTERM (checkpoint, no evaluation): `bench e2e --seconds`,
    /// whose window must not include the actors' start-up. `None`: the
    /// env-step budget alone ends the run.
    pub loop_seconds: Option<f64>,
}

impl RunSpec {
    /// bincode bytes.
    pub fn encode(&self) -> Vec<u8> {
        bincode::serialize(self).expect("a run spec serialises")
    }

    /// Reads a spec written by [`RunSpec::encode`] (to the end of `r`).
    pub fn read_from(mut r: impl Read) -> Result<RunSpec, RuntimeError> {
        let mut bytes = Vec::new();
        r.read_to_end(&mut bytes).map_err(|e| RuntimeError::Spec(e.to_string()))?;
        bincode::deserialize(&bytes).map_err(|e| RuntimeError::Spec(e.to_string()))
    }

    /// Path of the run's checkpoint.
    pub fn checkpoint(&self) -> PathBuf {
        self.out.join("checkpoint.safetensors")
    }
}

/// A fresh run id: `r` + seconds since the epoch and the process id, in hex
/// (unique on one machine, short enough for iceoryx2 service names).
pub fn new_run_id() -> String {
    let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
    format!("r{secs:x}-{:x}", std::process::id())
}

/// The rollout sizes of one actor of `spec`.
pub fn actor_dims(spec: &RunSpec, state_len: usize) -> RolloutDims {
    let cfg = &spec.config;
    let obs = obs_spec_for(cfg);
    RolloutDims {
        steps: cfg.rollout_steps as u32,
        envs: cfg.env.envs as u32,
        agents: cfg.env.agents as u32,
        depth_len: obs.depth_len() as u32,
        audio_len: obs.audio_len() as u32,
        state_len: state_len as u32,
    }
}

/// Maps an I/O error on `path` to [`RuntimeError::Write`].
pub fn write_err(path: &Path) -> impl FnOnce(std::io::Error) -> RuntimeError + '_ {
    move |cause| RuntimeError::Write { path: path.to_path_buf(), cause }
}

/// (rollout senders, weight subscribers, rollout queue) of a run of `k`
/// actors: room for a restarted actor while its killed predecessor's ports
/// are still registered and for one more (a test injecting rollouts, a
/// monitor); the learner's queue holds 2 unread rollouts per sender (each
/// actor has at most one in flight in sync mode; async actors block on a
/// full queue).
pub fn port_limits(k: usize) -> (usize, usize, usize) {
    (2 * k + 1, 2 * k + 1, 2)
}

/// Writes `value` as pretty JSON to `path` atomically (temp file + rename).
pub fn write_json(path: &Path, value: &impl Serialize) -> Result<(), RuntimeError> {
    let tmp = path.with_extension("json.tmp");
    let text = serde_json::to_string_pretty(value).expect("reports serialise");
    std::fs::write(&tmp, text).map_err(write_err(&tmp))?;
    std::fs::rename(&tmp, path).map_err(write_err(path))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spec_round_trips_through_bincode() {
        let mut config = TrainConfig::load("smoke").unwrap();
        config.runtime.actors = 3;
        config.env.reward.time_penalty = 0.25;
        let spec = RunSpec {
            run_id: new_run_id(),
            config,
            out: "runs/x".into(),
            resume: true,
            init: Some("runs/y/checkpoint.safetensors".into()),
            loop_seconds: Some(2.5),
        };
        let back = RunSpec::read_from(&spec.encode()[..]).unwrap();
        assert_eq!(back, spec);
        let err = RunSpec::read_from(&spec.encode()[..10]).unwrap_err();
        assert!(err.to_string().contains("run spec"), "{err}");
    }
}
