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
use mastavn_actor::segment::Segment;
use mastavn_actor::shards::{ShardConfig, Shards};
use mastavn_audio::SoundLibrary;
use mastavn_model::avnav::AvNav;
use mastavn_model::mast::Mast;
use mastavn_model::{ModelError, ObsSpec, Policy, SegmentInputs};
use mastavn_nn::optim::Adam;
use mastavn_nn::{NnError, ParamStore};
use mastavn_ppo::{update_with, PpoConfig, PpoError, Rollout, UpdateStats, ValueNorm};
use mastavn_sim::episode::EpisodeStream;
use mastavn_sim::metrics::{EpisodeMetrics, Summary};
use mastavn_sim::set::SceneStore;
use mastavn_sim::{Action, Camera, EnvConfig, EpisodeSet, EpisodeSpec, SimError, Sounds, Split, World};

use crate::checkpoint::{init_policy, save_policy, PolicyCheckpointError, Schedule};
use crate::config::{ModelKind, TrainConfig};
use crate::eval::{evaluate, NeuralPolicy};
use crate::validate::{ValStats, Validator};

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
#[derive(Clone, Debug, Serialize, serde::Deserialize)]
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
    /// Largest policy lag (versions) among the rollouts of this update (0
    /// in single-process training and in sync mode).
    #[serde(default)]
    pub max_policy_lag: u64,
    /// DAgger's teacher share β of this update's rollouts (0 for PPO); in
    /// async mode, of those acted with the newest weights (older versions'
    /// rollouts had the β of their version, up to `max_policy_lag` updates
    /// earlier in the schedule).
    #[serde(default)]
    pub beta: f64,
    /// Wall seconds this update waited for its rollouts: collecting them in
    /// single-process training; in the distributed runtime, from the end of
    /// the previous update's validation and checkpoint until the last rollout
    /// arrived (in sync mode the rest of the actors' collection, which starts
    /// when the weights are published, before that validation).
    #[serde(default)]
    pub rollout_s: f64,
    /// Wall seconds of the update itself (PPO or imitation, every epoch).
    #[serde(default)]
    pub learn_s: f64,
    /// PPO statistics of this update.
    pub ppo: UpdateStats,
    /// The validation run after this update, if one was.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub val: Option<ValStats>,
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
pub fn build_policy(cfg: &TrainConfig, spec: ObsSpec) -> Result<Box<dyn Policy>, TrainError> {
    let mut policy: Box<dyn Policy> = match cfg.model.kind {
        ModelKind::AvNav => Box::new(AvNav::new(cfg.model.avnav, spec, cfg.env.agents)?),
        _ => Box::new(Mast::new(cfg.model.mast_config(), spec, cfg.env.agents)?),
    };
    let store = policy.params_mut();
    let bias = store.id("head.actor.b").map_err(ModelError::Nn)?;
    store.value_mut(bias).data_mut()[Action::Stop as usize] = cfg.model.stop_bias;
    Ok(policy)
}

fn as_nn(e: ModelError) -> NnError {
    match e {
        ModelError::Nn(e) => e,
        other => NnError::Invalid { op: "policy.evaluate", msg: other.to_string() },
    }
}

/// The training episode stream of `cfg` (every actor's environments draw
/// from it by global environment index).
pub fn training_stream(cfg: &TrainConfig) -> Result<EpisodeStream, TrainError> {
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
pub fn eval_episodes(cfg: &TrainConfig, world: &World) -> Result<EpisodeSet, TrainError> {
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
) -> Result<Collector, TrainError> {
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

/// One update `u` of `updates` on `segment` (a batch of any number of
/// environments), with the learning rate and surrogate clip of that update:
/// PPO, or imitation of the segment's teacher labels when `algo = "dagger"`.
pub fn learn(
    cfg: &TrainConfig,
    policy: &mut dyn Policy,
    opt: &mut Optimiser,
    segment: &Segment,
    u: u64,
    updates: u64,
) -> Result<UpdateStats, TrainError> {
    learn_on(cfg, policy, opt, &segment.rollout, &segment.inputs(), u, updates)
}

/// [`learn`] on a segment given as its PPO buffers and its inputs (which may
/// read the observations elsewhere than in a [`Segment`]: see
/// [`Segment::inputs_over`]); `inputs` should be fresh, its cache empty.
pub fn learn_on(
    cfg: &TrainConfig,
    policy: &mut dyn Policy,
    opt: &mut Optimiser,
    rollout: &Rollout,
    inputs: &SegmentInputs<'_>,
    u: u64,
    updates: u64,
) -> Result<UpdateStats, TrainError> {
    opt.adam.config.lr = cfg.ppo.lr_at(u, updates);
    let ppo = PpoConfig { clip: cfg.ppo.clip_at(u, updates), ..cfg.ppo.clone() };
    let mut store = std::mem::take(policy.params_mut());
    let result = {
        let p: &dyn Policy = policy;
        // One per update: the policy's parameter-free work on each environment
        // (MAST's patches) is done once and shared by every epoch. Its buffers are
        // made here, on this thread (the work is spread over `ppo.threads`): made on
        // the minibatch threads, these MBs that live for the whole update pushed a
        // thread's glibc arena past its 64 MiB heap, which glibc then unmapped and
        // mapped again, and some runs took hundreds of thousands of extra page
        // faults (`/usr/bin/time` on `mastavn bench e2e --standalone`).
        p.prepare(inputs, cfg.ppo.threads)?;
        let seed = cfg.seed ^ u.wrapping_mul(0x9E37_79B9);
        let Optimiser { adam, value_norm } = opt;
        update_with(cfg.objective(), &ppo, &mut store, adam, Some(value_norm), rollout, seed, |t, s, envs| {
            p.evaluate_envs(t, s, inputs, envs).map_err(as_nn)
        })
    };
    *policy.params_mut() = store;
    Ok(result?)
}

/// The final evaluation `[eval]` asks for (greedy or sampled actions), or
/// `None` when it asks for none.
pub fn final_eval(
    cfg: &TrainConfig,
    world: &Arc<World>,
    policy: &dyn Policy,
) -> Result<Option<Summary>, TrainError> {
    if cfg.eval.episodes == 0 {
        return Ok(None);
    }
    let eps = eval_episodes(cfg, world)?;
    let env_cfg = EnvConfig { agents: cfg.env.agents, max_steps: cfg.env.max_steps, reward: cfg.env.reward };
    let mut neural = if cfg.eval.greedy {
        NeuralPolicy::new(policy)
    } else {
        NeuralPolicy::sampling(policy, cfg.eval.seed)
    };
    let report = evaluate(world, &eps, &mut neural, env_cfg)?;
    for (episode, plays, successes, spl) in per_episode(&report.episodes) {
        if plays > 1 {
            tracing::info!(
                episode,
                plays,
                successes,
                spl = format!("{:.1}", 100.0 * spl / plays as f64),
                "evaluation of one episode played repeatedly"
            );
        }
    }
    Ok(Some(report.summary))
}

/// (episode id, plays, successes, SPL sum) per distinct episode, in id
/// order: an evaluation that plays each training episode many times is
/// read per episode (the training curve's SR counts finished episodes, so
/// a quick learned episode outweighs a slow one there).
pub fn per_episode(metrics: &[EpisodeMetrics]) -> Vec<(u32, usize, usize, f64)> {
    let mut by_id: std::collections::BTreeMap<u32, (usize, usize, f64)> = Default::default();
    for m in metrics {
        let e = by_id.entry(m.episode).or_default();
        e.0 += 1;
        e.1 += usize::from(m.success);
        e.2 += m.spl;
    }
    by_id.into_iter().map(|(id, (p, s, spl))| (id, p, s, spl)).collect()
}

/// Success rate and SPL over the most recent finished episodes: the
/// newest segments that together hold at least [`RecentEpisodes::SPAN`].
#[derive(Clone, Debug, Default)]
pub struct RecentEpisodes {
    /// (episodes, successes, SPL sum) of recent segments, oldest first.
    window: std::collections::VecDeque<(u32, u32, f64)>,
}

impl RecentEpisodes {
    /// Episodes the window aims to cover.
    pub const SPAN: u32 = 100;

    /// Adds one segment's finished episodes.
    pub fn push(&mut self, episodes: u32, successes: u32, spl_sum: f64) {
        if episodes == 0 {
            return;
        }
        self.window.push_back((episodes, successes, spl_sum));
        while self.window.len() > 1 && self.window.iter().skip(1).map(|w| w.0).sum::<u32>() >= Self::SPAN {
            self.window.pop_front();
        }
    }

    /// Adds finished episodes' metrics.
    pub fn extend(&mut self, finished: &[EpisodeMetrics]) {
        let successes = finished.iter().filter(|m| m.success).count() as u32;
        let spl: f64 = finished.iter().map(|m| m.spl).sum();
        self.push(finished.len() as u32, successes, spl);
    }

    /// (SR %, SPL %) over the window (0 before any episode ended).
    pub fn rates(&self) -> (f64, f64) {
        let n: u32 = self.window.iter().map(|w| w.0).sum();
        if n == 0 {
            return (0.0, 0.0);
        }
        let s: u32 = self.window.iter().map(|w| w.1).sum();
        let spl: f64 = self.window.iter().map(|w| w.2).sum();
        (100.0 * f64::from(s) / f64::from(n), 100.0 * spl / f64::from(n))
    }
}

/// Where the best validated policy is kept: `best.safetensors` beside the
/// checkpoint at `checkpoint`.
pub fn best_path(checkpoint: &Path) -> std::path::PathBuf {
    checkpoint.with_file_name("best.safetensors")
}

/// Trains as configured, starting from the weights of checkpoint `init`
/// if given, calling `on_update` after every update; writes a checkpoint
/// to `checkpoint` on the config's schedule ([`Schedule`]) and at the end,
/// and validates on the config's schedule ([`Validator`]; the best policy
/// goes to `best.safetensors` beside the checkpoint); returns the trained
/// policy and the report.
pub fn train_inline(
    cfg: &TrainConfig,
    checkpoint: Option<&Path>,
    init: Option<&Path>,
    mut on_update: impl FnMut(&UpdateLog),
) -> Result<(Box<dyn Policy>, TrainReport), TrainError> {
    let world = build_world(cfg, &[(cfg.eval.split, cfg.eval.sounds), Validator::sounds(cfg)])?;
    let mut validator = Validator::new(cfg, Some(world.clone()))?;
    let mut policy = build_policy(cfg, obs_spec(&world))?;
    if let Some(path) = init {
        init_policy(path, cfg, policy.as_mut())?;
    }
    let mut schedule = Schedule::checkpoints(cfg);
    let mut collector = actor_collector(cfg, &world, (0, 1), cfg.env_threads(None), policy.state_len())?;
    let mut opt = Optimiser::new(cfg, policy.params());
    let updates = cfg.updates_for(1);
    let start = Instant::now();
    let mut recent = RecentEpisodes::default();
    let mut log = Vec::new();
    let mut env_steps = 0u64;
    for u in 0..updates {
        collector.set_teacher_share(cfg.teacher_share(u, 1));
        let t = Instant::now();
        collector.collect(policy.as_ref())?;
        let rollout_s = t.elapsed().as_secs_f64();
        env_steps += (cfg.rollout_steps * cfg.env.envs) as u64;
        let t = Instant::now();
        let stats = learn(cfg, policy.as_mut(), &mut opt, collector.segment(), u, updates)?;
        let learn_s = t.elapsed().as_secs_f64();
        recent.extend(collector.finished());
        let (sr, spl) = recent.rates();
        let mut line = UpdateLog {
            update: u + 1,
            env_steps,
            env_steps_per_s: env_steps as f64 / start.elapsed().as_secs_f64(),
            episodes: collector.finished().len(),
            sr,
            spl,
            max_policy_lag: 0,
            beta: cfg.teacher_share(u, 1),
            rollout_s,
            learn_s,
            ppo: stats,
            val: None,
        };
        if let Some(v) = validator.as_mut() {
            let best = checkpoint.map(best_path);
            line.val = v.maybe_run(u + 1, env_steps, cfg, policy.as_ref(), best.as_deref())?;
        }
        on_update(&line);
        log.push(line);
        let last = u + 1 == updates;
        if let Some(path) = checkpoint {
            if schedule.due(u + 1) || last {
                save_policy(path, cfg, policy.as_ref(), Some(&opt), u + 1, env_steps)?;
            }
        }
    }
    let seconds = start.elapsed().as_secs_f64();
    let eval = final_eval(cfg, &world, policy.as_ref())?;
    Ok((policy, TrainReport { log, seconds, env_steps, eval }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn per_episode_groups_repeated_plays_by_id() {
        let m = |episode: u32, success: bool, spl: f64| EpisodeMetrics {
            episode,
            scene: "s".into(),
            agent: 0,
            success,
            spl,
            sna: spl,
            distance_to_goal: 0.0,
            steps: 10,
        };
        let plays = [m(1, false, 0.0), m(0, true, 0.5), m(1, true, 1.0), m(0, true, 0.25), m(1, false, 0.0)];
        assert_eq!(per_episode(&plays), vec![(0, 2, 2, 0.75), (1, 3, 1, 1.0)]);
        assert!(per_episode(&[]).is_empty());
    }

    /// The threads an actor steps its environments and acts on change nothing: the
    /// segments collected on 1 and on 3 threads (observations heard through
    /// caches that start cold, actions, rewards, episode ends and resets) and
    /// the episodes that finished are the same bit for bit.
    #[test]
    fn segments_do_not_depend_on_env_threads() {
        let text = "seed = 3\nrollout_steps = 12\n[env]\nset = \"mp3d-like\"\nscenes = 1\nenvs = 3\n\
                    image_size = 32\nmax_steps = 9\n[model.mast]\nd_model = 16\nheads = 2\n\
                    mlp_hidden = 16\ndepth_patch = 8\n";
        let run = |threads: usize| {
            let cfg = TrainConfig::parse(text, "test").unwrap();
            let world = build_world(&cfg, &[]).unwrap();
            let policy = build_policy(&cfg, obs_spec(&world)).unwrap();
            let mut collector = actor_collector(&cfg, &world, (0, 1), threads, policy.state_len()).unwrap();
            let mut segments = Vec::new();
            let mut finished = Vec::new();
            for _ in 0..2 {
                collector.collect(policy.as_ref()).unwrap();
                let s = collector.segment().clone();
                let bits: Vec<u32> = s.depth.iter().chain(&s.audio).map(|x| x.to_bits()).collect();
                segments.push((s, bits));
                finished.extend(collector.finished().iter().cloned());
            }
            (segments, finished)
        };
        let one = run(1);
        // 24 steps with a 9-step limit: every environment was reset mid-segment.
        assert!(one.1.len() >= 6, "{} episodes ended", one.1.len());
        assert!(one.0[0].0.audio.iter().any(|&x| x != 0.0), "the world hears");
        // Groups of one environment each, then an uneven cut (2 + 1).
        assert!(run(3) == one, "3 threads collected other segments than 1");
        assert!(run(2) == one, "2 threads collected other segments than 1");
    }
}
