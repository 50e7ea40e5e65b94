//! Single-process training (`mastavn train --inline`): the actor loop
//! ([`mastavn_run::collect::Collector`]) and the PPO learner step run in
//! one process, one after the other, with no IPC. The distributed runtime
//! runs the same two pieces in separate processes.
//!
//! Per update: collect one segment (T steps × E envs × N agents) with the
//! current weights → PPO on it (epochs × minibatches split by environment,
//! BPTT over the segment) → log. At the end: the final evaluation on the
//! configured episode set, greedy actions.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

use mastavn_model::{Policy, SegmentInputs};
use mastavn_ppo::{update_with, PpoConfig, Rollout, UpdateStats};
use mastavn_run::build::{
    actor_collector, as_nn, build_policy, build_world, eval_episodes, obs_spec, Optimiser,
};
use mastavn_run::checkpoint::{init_policy, save_policy, Schedule};
use mastavn_run::config::TrainConfig;
use mastavn_run::error::TrainError;
use mastavn_run::eval::{evaluate, NeuralPolicy};
use mastavn_run::log::{TrainReport, UpdateLog};
use mastavn_run::segment::Segment;
use mastavn_sim::metrics::{EpisodeMetrics, Summary};
use mastavn_sim::{EnvConfig, World};

use crate::validate::Validator;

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

/// One update as a training loop saw it, before the bookkeeping.
pub struct UpdateFacts {
    /// Updates done, this one included.
    pub update: u64,
    /// Environment steps trained on, this update's included.
    pub env_steps: u64,
    /// Episodes that finished in this update's rollouts.
    pub episodes: u32,
    /// Of which successful.
    pub successes: u32,
    /// Their SPL, summed.
    pub spl_sum: f64,
    /// Largest policy lag among the rollouts (0 inline and in sync mode).
    pub max_policy_lag: u64,
    /// DAgger's teacher share of the rollouts.
    pub beta: f64,
    /// Wall seconds spent getting the rollouts.
    pub rollout_s: f64,
    /// Wall seconds of the update.
    pub learn_s: f64,
    /// The update's statistics.
    pub stats: UpdateStats,
}

/// What both training loops (single-process and the learner daemon) do
/// around every update: the log line (SR and SPL over the recent episodes,
/// the rate since the loop started), validation on the config's schedule
/// (the best policy to `best.safetensors` beside the checkpoint), and the
/// checkpoint on the config's schedule ([`Schedule`]).
pub struct Bookkeeper {
    recent: RecentEpisodes,
    validator: Option<Validator>,
    schedule: Schedule,
    checkpoint: Option<PathBuf>,
    start: Instant,
    env_steps_at_start: u64,
}

impl Bookkeeper {
    /// For a loop that starts now at `env_steps_at_start` (a resumed run's
    /// count, else 0), validating with `validator` and checkpointing to
    /// `checkpoint` if given.
    pub fn new(
        cfg: &TrainConfig,
        validator: Option<Validator>,
        checkpoint: Option<&Path>,
        env_steps_at_start: u64,
    ) -> Self {
        Bookkeeper {
            recent: RecentEpisodes::default(),
            validator,
            schedule: Schedule::checkpoints(cfg),
            checkpoint: checkpoint.map(Path::to_path_buf),
            start: Instant::now(),
            env_steps_at_start,
        }
    }

    /// The log line of update `f.update`, with the validation run after it if
    /// one is due.
    pub fn line(
        &mut self,
        cfg: &TrainConfig,
        f: UpdateFacts,
        policy: &dyn Policy,
    ) -> Result<UpdateLog, TrainError> {
        self.recent.push(f.episodes, f.successes, f.spl_sum);
        let (sr, spl) = self.recent.rates();
        let mut line = UpdateLog {
            update: f.update,
            env_steps: f.env_steps,
            env_steps_per_s: (f.env_steps - self.env_steps_at_start) as f64
                / self.start.elapsed().as_secs_f64(),
            episodes: f.episodes as usize,
            sr,
            spl,
            max_policy_lag: f.max_policy_lag,
            beta: f.beta,
            rollout_s: f.rollout_s,
            learn_s: f.learn_s,
            ppo: f.stats,
            val: None,
        };
        if let Some(v) = self.validator.as_mut() {
            let best = self.checkpoint.as_deref().map(best_path);
            line.val = v.maybe_run(f.update, f.env_steps, cfg, policy, best.as_deref())?;
        }
        Ok(line)
    }

    /// Writes the checkpoint after update `done` if the schedule says so, or
    /// if `force`.
    pub fn checkpoint(
        &mut self,
        cfg: &TrainConfig,
        policy: &dyn Policy,
        opt: &Optimiser,
        done: u64,
        env_steps: u64,
        force: bool,
    ) -> Result<(), TrainError> {
        let due = self.schedule.due(done);
        if let Some(path) = &self.checkpoint {
            if due || force {
                save_policy(path, cfg, policy, Some(opt), done, env_steps)?;
            }
        }
        Ok(())
    }
}

/// (episodes, successes, SPL sum) of finished episodes.
pub fn episode_counts(finished: &[EpisodeMetrics]) -> (u32, u32, f64) {
    let successes = finished.iter().filter(|m| m.success).count() as u32;
    (finished.len() as u32, successes, finished.iter().map(|m| m.spl).sum())
}

/// Trains as configured, starting from the weights of checkpoint `init`
/// if given, calling `on_update` after every update; writes a checkpoint
/// to `checkpoint` on the config's schedule ([`Schedule`]) and at the end,
/// and validates on the config's schedule ([`Validator`]; the best policy
/// goes to `best.safetensors` beside the checkpoint); returns the trained
/// policy and the report. When `stop` is set it stops before the next
/// update, checkpoints the updates done (a distributed `--resume` with one
/// sync actor continues them: it trains as this loop does) and skips the
/// final evaluation.
pub fn train_inline(
    cfg: &TrainConfig,
    checkpoint: Option<&Path>,
    init: Option<&Path>,
    stop: &AtomicBool,
    mut on_update: impl FnMut(&UpdateLog),
) -> Result<(Box<dyn Policy>, TrainReport), TrainError> {
    let world = build_world(cfg, &[(cfg.eval.split, cfg.eval.sounds), Validator::sounds(cfg)])?;
    let validator = Validator::new(cfg, Some(world.clone()))?;
    let mut policy = build_policy(cfg, obs_spec(&world))?;
    if let Some(path) = init {
        init_policy(path, cfg, policy.as_mut())?;
    }
    let mut collector = actor_collector(cfg, &world, (0, 1), cfg.env_threads(None), policy.state_len())?;
    let mut opt = Optimiser::new(cfg, policy.params());
    let updates = cfg.updates_for(1);
    let start = Instant::now();
    let mut book = Bookkeeper::new(cfg, validator, checkpoint, 0);
    let mut log = Vec::new();
    let mut env_steps = 0u64;
    let mut interrupted = false;
    for u in 0..updates {
        if stop.load(Ordering::Relaxed) {
            interrupted = true;
            if u > 0 {
                book.checkpoint(cfg, policy.as_ref(), &opt, u, env_steps, true)?;
            }
            break;
        }
        collector.set_teacher_share(cfg.teacher_share(u, 1));
        let t = Instant::now();
        collector.collect(policy.as_ref())?;
        let rollout_s = t.elapsed().as_secs_f64();
        env_steps += (cfg.rollout_steps * cfg.env.envs) as u64;
        let t = Instant::now();
        let stats = learn(cfg, policy.as_mut(), &mut opt, collector.segment(), u, updates)?;
        let learn_s = t.elapsed().as_secs_f64();
        let (episodes, successes, spl_sum) = episode_counts(collector.finished());
        let facts = UpdateFacts {
            update: u + 1,
            env_steps,
            episodes,
            successes,
            spl_sum,
            max_policy_lag: 0,
            beta: cfg.teacher_share(u, 1),
            rollout_s,
            learn_s,
            stats,
        };
        let line = book.line(cfg, facts, policy.as_ref())?;
        on_update(&line);
        log.push(line);
        book.checkpoint(cfg, policy.as_ref(), &opt, u + 1, env_steps, u + 1 == updates)?;
    }
    let seconds = start.elapsed().as_secs_f64();
    let eval = if interrupted { None } else { final_eval(cfg, &world, policy.as_ref())? };
    Ok((policy, TrainReport { log, seconds, env_steps, interrupted, eval }))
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
