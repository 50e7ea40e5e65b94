//! Single-process training (`mastavn train --inline`): the actor loop
//! ([`mastavn_actor::collect::Collector`]) and the PPO learner step run in
//! one process, one after the other, with no IPC. The distributed runtime
//! runs the same two pieces in separate processes.
//!
//! Per update: collect one segment (T steps × E envs × N agents) with the
//! current weights → PPO on it (epochs × minibatches split by environment,
//! BPTT over the segment) → log. At the end: the final evaluation on the
//! configured episode set, greedy actions.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use serde::Serialize;

use mastavn_acoustics::hearing::{Acoustics, CacheConfig};
use mastavn_acoustics::RirConfig;
use mastavn_actor::collect::{CollectError, Collector};
use mastavn_actor::shards::{ShardConfig, Shards};
use mastavn_audio::SoundLibrary;
use mastavn_model::avnav::AvNav;
use mastavn_model::mast::Mast;
use mastavn_model::{ModelError, ObsSpec, Policy};
use mastavn_nn::optim::Adam;
use mastavn_nn::NnError;
use mastavn_ppo::{update, PpoError, UpdateStats};
use mastavn_sim::metrics::{EpisodeMetrics, Summary};
use mastavn_sim::set::SceneStore;
use mastavn_sim::{Camera, EnvConfig, EpisodeSet, EpisodeSpec, SimError, Sounds, Split, World};

use crate::checkpoint::{save_policy, PolicyCheckpointError};
use crate::config::{ModelKind, TrainConfig};
use crate::eval::{evaluate, NeuralPolicy};

/// Errors of a training run.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// Simulator.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// Policy.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// Actor loop.
    #[error(transparent)]
    Collect(#[from] CollectError),
    /// PPO.
    #[error(transparent)]
    Ppo(#[from] PpoError),
    /// Writing a checkpoint.
    #[error(transparent)]
    Checkpoint(Box<PolicyCheckpointError>),
}

impl From<PolicyCheckpointError> for TrainError {
    fn from(e: PolicyCheckpointError) -> Self {
        TrainError::Checkpoint(Box::new(e))
    }
}

/// One line of the training log.
#[derive(Clone, Debug, Serialize)]
pub struct UpdateLog {
    /// Updates done.
    pub update: u64,
    /// Environment steps so far.
    pub env_steps: u64,
    /// Environment steps per second of wall time so far.
    pub env_steps_per_s: f64,
    /// Episodes finished during this segment.
    pub episodes: usize,
    /// Success rate over the last 100 finished episodes, %.
    pub sr: f64,
    /// SPL over the last 100 finished episodes, %.
    pub spl: f64,
    /// PPO statistics of this update.
    pub ppo: UpdateStats,
}

/// What a run produced.
#[derive(Clone, Debug, Serialize)]
pub struct TrainReport {
    /// Every update's log line.
    pub log: Vec<UpdateLog>,
    /// Wall time, seconds.
    pub seconds: f64,
    /// Environment steps taken.
    pub env_steps: u64,
    /// The final evaluation, if configured.
    pub eval: Option<Summary>,
}

/// Builds the world every environment of the run shares: scenes, views and
/// the acoustics engine with the sounds that training episodes and the
/// `extra` (split, sounds) episode sets can use.
pub fn build_world(cfg: &TrainConfig, extra: &[(Split, Sounds)]) -> Result<Arc<World>, TrainError> {
    let set = cfg.env.set;
    let fs = cfg.sample_rate();
    let lib = SoundLibrary::procedural();
    // Only sounds some episode can draw are generated; the rest are
    // one-sample silences that are never played.
    let mut wanted = vec![false; lib.len()];
    for &(split, sounds) in [(cfg.env.split, Sounds::Heard)].iter().chain(extra) {
        for id in sounds.pool(split)? {
            wanted[id as usize] = true;
        }
    }
    let sounds: Vec<Arc<[f32]>> = (0..lib.len())
        .map(|id| if wanted[id] { lib.samples(id, fs).into() } else { vec![0.0f32].into() })
        .collect();
    let rir = RirConfig {
        seconds: cfg.audio.rir_seconds,
        max_order: cfg.audio.image_order,
        ..RirConfig::for_rate(fs)
    };
    let cache = CacheConfig {
        rir_bytes: cfg.audio.rir_cache_mb << 20,
        spectrogram_bytes: cfg.audio.spectrogram_cache_mb << 20,
    };
    let engine = Arc::new(Acoustics::new(rir, set.len(), sounds, cache));
    let camera = Camera { width: cfg.env.image_size, height: cfg.env.image_size, ..Camera::default() };
    Ok(World::with_hearing(SceneStore::new(set), camera, engine)?)
}

/// The observation spec of `world`.
pub fn obs_spec(world: &World) -> ObsSpec {
    let c = world.camera();
    let audio = world.hearing().map_or([0, 0, 0], |h| h.shape());
    ObsSpec { depth_rows: c.height as usize, depth_cols: c.width as usize, audio }
}

/// A freshly initialised policy as configured.
pub fn build_policy(cfg: &TrainConfig, spec: ObsSpec) -> Result<Box<dyn Policy>, TrainError> {
    Ok(match cfg.model.kind {
        ModelKind::AvNav => Box::new(AvNav::new(cfg.model.avnav, spec, cfg.env.agents)?),
        _ => Box::new(Mast::new(cfg.model.mast_config(), spec, cfg.env.agents)?),
    })
}

fn as_nn(e: ModelError) -> NnError {
    match e {
        ModelError::Nn(e) => e,
        other => NnError::Invalid { op: "policy.evaluate", msg: other.to_string() },
    }
}

/// Trains as configured, calling `on_update` after every update; writes a
/// checkpoint to `checkpoint` every `checkpoint_every` updates and at the
/// end; returns the trained policy and the report.
pub fn train_inline(
    cfg: &TrainConfig,
    checkpoint: Option<&Path>,
    mut on_update: impl FnMut(&UpdateLog),
) -> Result<(Box<dyn Policy>, TrainReport), TrainError> {
    let world = build_world(cfg, &[(cfg.eval.split, cfg.eval.sounds)])?;
    let mut policy = build_policy(cfg, obs_spec(&world))?;
    let shard_cfg = ShardConfig {
        envs: cfg.env.envs,
        first_env: 0,
        total_envs: cfg.env.envs,
        env: EnvConfig { agents: cfg.env.agents, max_steps: cfg.env.max_steps, reward: cfg.env.reward },
        episodes: EpisodeSpec {
            set: cfg.env.set,
            split: cfg.env.split,
            sounds: Sounds::Heard,
            seed: cfg.env.episode_seed,
            agents: cfg.env.agents,
        },
        rgb: false,
        scene_limit: cfg.env.scenes,
    };
    let shards = Shards::new(world.clone(), shard_cfg)?;
    let mut collector = Collector::new(shards, cfg.rollout_steps, policy.state_len(), cfg.seed);
    let mut adam = Adam::new(cfg.ppo.adam_config(), policy.params());
    let updates = cfg.updates();
    let start = Instant::now();
    let mut recent: Vec<EpisodeMetrics> = Vec::new();
    let mut log = Vec::new();
    let mut env_steps = 0u64;
    for u in 0..updates {
        collector.collect(policy.as_ref())?;
        env_steps += (cfg.rollout_steps * cfg.env.envs) as u64;
        adam.config.lr = cfg.ppo.lr_at(u, updates);
        let mut store = std::mem::take(policy.params_mut());
        let result = {
            let p: &dyn Policy = policy.as_ref();
            let c = &collector;
            update(
                &cfg.ppo,
                &mut store,
                &mut adam,
                c.rollout(),
                cfg.seed ^ u.wrapping_mul(0x9E37_79B9),
                |t, s, envs| {
                    let seq = c.seq(envs);
                    p.evaluate(t, s, &seq.view()).map_err(as_nn)
                },
            )
        };
        *policy.params_mut() = store;
        let stats = result?;
        recent.extend(collector.finished().iter().cloned());
        if recent.len() > 100 {
            recent.drain(..recent.len() - 100);
        }
        let summary = Summary::of(&recent);
        let line = UpdateLog {
            update: u + 1,
            env_steps,
            env_steps_per_s: env_steps as f64 / start.elapsed().as_secs_f64(),
            episodes: collector.finished().len(),
            sr: summary.sr.mean,
            spl: summary.spl.mean,
            ppo: stats,
        };
        on_update(&line);
        log.push(line);
        let last = u + 1 == updates;
        if let Some(path) = checkpoint {
            if last || (cfg.checkpoint_every > 0 && (u + 1) % cfg.checkpoint_every == 0) {
                save_policy(path, cfg, policy.as_ref(), Some(&adam), u + 1, env_steps)?;
            }
        }
    }
    let seconds = start.elapsed().as_secs_f64();
    let eval = if cfg.eval.episodes > 0 {
        let spec = EpisodeSpec {
            set: cfg.env.set,
            split: cfg.eval.split,
            sounds: cfg.eval.sounds,
            seed: cfg.eval.seed,
            agents: cfg.env.agents,
        };
        let eps = EpisodeSet::generate(world.store(), spec, cfg.eval.episodes)?;
        let env_cfg =
            EnvConfig { agents: cfg.env.agents, max_steps: cfg.env.max_steps, reward: cfg.env.reward };
        let mut neural = NeuralPolicy::new(policy.as_ref());
        Some(evaluate(&world, &eps, &mut neural, env_cfg)?.summary)
    } else {
        None
    };
    Ok((policy, TrainReport { log, seconds, env_steps, eval }))
}
