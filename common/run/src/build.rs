//! What a training config builds, for the learner and the actors alike:
//! the world (scenes, views, the acoustics engine), a fresh policy, the
//! training episode stream and the evaluation set, an actor's collector and
//! its environments, and the learner's optimiser state.

use std::sync::Arc;

use crate::collect::{CollectError, Collector};
use crate::shards::{ShardConfig, Shards};
use mastavn_acoustics::hearing::{Acoustics, CacheConfig};
use mastavn_acoustics::RirConfig;
use mastavn_audio::SoundLibrary;
use mastavn_model::avnav::AvNav;
use mastavn_model::mast::Mast;
use mastavn_model::{ModelError, ObsSpec, Policy};
use mastavn_nn::optim::Adam;
use mastavn_nn::{NnError, ParamStore};
use mastavn_ppo::ValueNorm;
use mastavn_sim::episode::EpisodeStream;
use mastavn_sim::set::SceneStore;
use mastavn_sim::{Action, Camera, EnvConfig, EpisodeSet, EpisodeSpec, SimError, Sounds, Split, World};

use crate::config::{ModelKind, TrainConfig};

/// Errors of building what a config describes.
#[derive(Debug, thiserror::Error)]
pub enum BuildError {
    /// Simulator: scenes, episodes, sounds.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// Policy.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// An actor's environments.
    #[error(transparent)]
    Collect(#[from] CollectError),
}

/// Builds the world every environment of the run shares: scenes, views and
/// the acoustics engine with the sounds that training episodes and the
/// `extra` (split, sounds) episode sets can use.
pub fn build_world(cfg: &TrainConfig, extra: &[(Split, Sounds)]) -> Result<Arc<World>, BuildError> {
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
        rir_spectrum_bytes: cfg.audio.rir_spectrum_cache_mb << 20,
        spectrogram_bytes: cfg.audio.spectrogram_cache_mb << 20,
        source_bytes: cfg.audio.source_cache_mb << 20,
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
pub fn build_policy(cfg: &TrainConfig, spec: ObsSpec) -> Result<Box<dyn Policy>, BuildError> {
    let mut policy: Box<dyn Policy> = match cfg.model.kind {
        ModelKind::AvNav => Box::new(AvNav::new(cfg.model.avnav, spec, cfg.env.agents)?),
        _ => Box::new(Mast::new(cfg.model.mast_config(), spec, cfg.env.agents)?),
    };
    let store = policy.params_mut();
    let bias = store.id("head.actor.b").map_err(ModelError::Nn)?;
    store.value_mut(bias).data_mut()[Action::Stop as usize] = cfg.model.stop_bias;
    Ok(policy)
}

/// A policy's error as the tensor error PPO's update passes through (a model
/// error that is not a tensor error keeps its message).
pub fn as_nn(e: ModelError) -> NnError {
    match e {
        ModelError::Nn(e) => e,
        other => NnError::Invalid { op: "policy.evaluate", msg: other.to_string() },
    }
}

/// The training episode stream of `cfg` (every actor's environments draw
/// from it by global environment index).
pub fn training_stream(cfg: &TrainConfig) -> Result<EpisodeStream, BuildError> {
    Ok(EpisodeStream::limited(training_spec(cfg), cfg.env.scenes)?.cycling(cfg.env.episodes))
}

fn training_spec(cfg: &TrainConfig) -> EpisodeSpec {
    EpisodeSpec {
        set: cfg.env.set,
        split: cfg.env.split,
        sounds: Sounds::Heard,
        seed: cfg.env.episode_seed,
        agents: cfg.env.agents,
    }
}

/// The episodes of the final evaluation: the run's training episodes, or a
/// fresh set as the `[eval]` section says.
pub fn eval_episodes(cfg: &TrainConfig, world: &World) -> Result<EpisodeSet, BuildError> {
    if cfg.eval.training_episodes {
        return Ok(training_stream(cfg)?.set(world.store(), cfg.eval.episodes)?);
    }
    let spec = EpisodeSpec {
        set: cfg.env.set,
        split: cfg.eval.split,
        sounds: cfg.eval.sounds,
        seed: cfg.eval.seed,
        agents: cfg.env.agents,
    };
    Ok(EpisodeSet::generate(world.store(), spec, cfg.eval.episodes)?)
}

/// The seed of actor `index`'s action sampling (actor 0 uses the run's seed,
/// so single-process training and a one-actor run draw the same actions).
pub fn actor_seed(seed: u64, index: usize) -> u64 {
    seed ^ (index as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
}

/// The collector of actor `index` of `actors`: `env.envs` environments with
/// global indices `index · envs ..`, drawing training episodes by global
/// index so that the run's episodes do not depend on how they are spread
/// over actors, stepped on `threads` threads.
pub fn actor_collector(
    cfg: &TrainConfig,
    world: &Arc<World>,
    (index, actors): (usize, usize),
    threads: usize,
    state_len: usize,
) -> Result<Collector, BuildError> {
    let shards = Shards::new(world.clone(), actor_shards(cfg, (index, actors), threads))?;
    Ok(Collector::new(shards, cfg.rollout_steps, state_len, actor_seed(cfg.seed, index)))
}

/// The environments of actor `index` of `actors` as [`actor_collector`]
/// steps them: `env.envs` training environments with global indices
/// `index · envs ..` on `threads` threads.
pub fn actor_shards(cfg: &TrainConfig, (index, actors): (usize, usize), threads: usize) -> ShardConfig {
    ShardConfig {
        envs: cfg.env.envs,
        first_env: index * cfg.env.envs,
        total_envs: actors * cfg.env.envs,
        env: EnvConfig { agents: cfg.env.agents, max_steps: cfg.env.max_steps, reward: cfg.env.reward },
        episodes: training_spec(cfg),
        rgb: false,
        scene_limit: cfg.env.scenes,
        episode_limit: cfg.env.episodes,
        threads,
    }
}

/// What a learner carries from one update to the next besides the weights:
/// Adam's moments and the value normalisation's running statistics (used
/// when `ppo.value_norm`). A checkpoint keeps both.
#[derive(Clone, Debug)]
pub struct Optimiser {
    /// Adam's state; its learning rate is set per update.
    pub adam: Adam,
    /// The returns' running mean and variance.
    pub value_norm: ValueNorm,
}

impl Optimiser {
    /// Fresh state for the parameters in `params`.
    pub fn new(cfg: &TrainConfig, params: &ParamStore) -> Self {
        Optimiser { adam: Adam::new(cfg.ppo.adam_config(), params), value_norm: ValueNorm::default() }
    }
}
