//! The learner daemon: rollouts in, PPO, weight versions out.
//!
//! Weight versions count from 1 (the initial weights): version `u + 1` is
//! the policy after `u` updates. Per update `u` (actors act with version
//! `u + 1`):
//! gather one rollout per actor — in `sync` mode exactly one from each actor
//! made with version `u`, in `async` mode the first K rollouts whose
//! version is at most `max_policy_lag` behind (older ones are dropped and
//! counted) — copying each sample once into its environment slots of the
//! batch (the scan for NaN and the copy both on `ppo.threads` threads; one
//! sync actor's sample is the whole batch, and its observations are trained
//! on in shared memory, the sample held until the update is done); PPO on
//! the batch; publish version `u + 1`. Invalid samples (wrong run,
//! sizes, length, NaN) are rejected by the receiver and counted, never
//! trained on. Exactly-once is checked per actor by sequence numbers: a
//! sequence number at or below the last one consumed from that actor
//! (without a restart, which starts again at 0) is counted as a duplicate.

use std::collections::BTreeMap;
use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use serde::Serialize;

use mastavn_run::build::{build_policy, build_world, Optimiser};
use mastavn_run::checkpoint::{init_policy, obs_spec_for, resume_policy};
use mastavn_run::config::Mode;
use mastavn_run::flat::{flat_len, weights_hash, write_flat};
use mastavn_run::log::UpdateLog;
use mastavn_run::segment::Segment;
use mastavn_run::spec::{actor_dims, port_limits, write_err, write_json, RunSpec, RuntimeError};
use mastavn_sim::metrics::Summary;
use mastavn_wire::weights::{WeightsCounters, WeightsPublisher};
use mastavn_wire::{RolloutDims, RolloutLayout, RolloutReceiver};

use crate::train::{final_eval, learn, learn_on, Bookkeeper, UpdateFacts};
use crate::validate::Validator;

/// What the learner did, written to `learner.json` at the end.
#[derive(Clone, Debug, Default, Serialize)]
pub struct LearnerReport {
    /// The run.
    pub run_id: String,
    /// "sync" or "async".
    pub mode: String,
    /// Actors the run was configured with.
    pub actors: usize,
    /// Updates made (including those before a resume).
    pub updates: u64,
    /// Environment steps trained on (including those before a resume).
    pub env_steps: u64,
    /// Of which the checkpoint a `--resume` started from held (0 for a
    /// fresh run): `env_steps - resumed_env_steps` were trained in this run's
    /// `seconds`.
    pub resumed_env_steps: u64,
    /// The last weight version published (1 + updates).
    pub weight_version: u64,
    /// Rollouts trained on, per actor.
    pub consumed: Vec<u64>,
    /// Sequence numbers trained on, per actor, in order.
    pub consumed_seqs: Vec<Vec<u64>>,
    /// Rollouts dropped for being too old (async) or of another version
    /// (sync).
    pub stale_dropped: u64,
    /// Rollouts whose sequence number repeated one already consumed.
    pub duplicates: u64,
    /// Largest policy lag among the rollouts trained on.
    pub max_lag: u64,
    /// Samples the receiver rejected, by reason.
    pub rejected: BTreeMap<String, u64>,
    /// [`mastavn_run::flat::weights_hash`] of the final weights.
    pub weights_hash: u64,
    /// Wall time of the training loop, seconds.
    pub seconds: f64,
    /// Of which spent waiting for the first rollout (actors starting up).
    pub startup_seconds: f64,
    /// Of which spent in PPO updates (the rest: waiting for rollouts,
    /// copying them, publishing weights, logging).
    pub train_seconds: f64,
    /// Stopped by a signal before the budget was reached.
    pub interrupted: bool,
    /// Stopped by the spec's `loop_seconds` before the budget was reached.
    pub timed_out: bool,
    /// The final evaluation, if configured and neither interrupted nor timed out.
    pub eval: Option<Summary>,
}

/// Runs the learner of `spec` until the env-step budget is trained on or
/// `stop` is set (then it checkpoints and returns early); `on_update` sees
/// every update's log line. Writes `metrics.jsonl`, the checkpoint and
/// `learner.json` into `spec.out`.
pub fn run_learner(
    spec: &RunSpec,
    stop: &AtomicBool,
    mut on_update: impl FnMut(&UpdateLog),
) -> Result<LearnerReport, RuntimeError> {
    let cfg = &spec.config;
    let k = cfg.runtime.actors;
    let e = cfg.env.envs;
    std::fs::create_dir_all(&spec.out).map_err(write_err(&spec.out))?;
    let mut policy = build_policy(cfg, obs_spec_for(cfg))?;
    let mut opt = Optimiser::new(cfg, policy.params());
    let ckpt = spec.checkpoint();
    let (mut done_updates, mut env_steps) = (0u64, 0u64);
    if spec.resume {
        (done_updates, env_steps) =
            resume_policy(&ckpt, policy.as_mut(), &mut opt).map_err(mastavn_run::error::TrainError::from)?;
        tracing::info!(updates = done_updates, env_steps, "resumed from {}", ckpt.display());
    } else if let Some(init) = &spec.init {
        init_policy(init, cfg, policy.as_mut()).map_err(mastavn_run::error::TrainError::from)?;
        tracing::info!("initial weights from {}", init.display());
    }
    let mut validator = Validator::new(cfg, None)?;
    let dims = actor_dims(spec, policy.state_len());
    let layout = RolloutLayout::new(dims);
    let mut batch = Segment::new(RolloutDims { envs: (k * e) as u32, ..dims });
    // Under systemd there is no launcher to clean up after a killed run.
    mastavn_wire::admin::cleanup_dead_nodes()?;
    let (senders, subscribers, queue) = port_limits(k);
    // The learner's threads are idle while it waits for rollouts: they scan
    // and copy each one.
    let threads = cfg.ppo.threads;
    let mut receiver = RolloutReceiver::create(&spec.run_id, dims, senders, queue)?.with_threads(threads);
    let params = flat_len(policy.params());
    let mut weights = WeightsPublisher::create(&spec.run_id, params, subscribers)?;
    let metrics_path = spec.out.join("metrics.jsonl");
    if spec.resume {
        // `best.safetensors` holds the best validation recorded so far: only a better
        // one replaces it.
        if let Some(v) = validator.as_mut() {
            v.continue_from(crate::validate::best_recorded(&metrics_path));
        }
        // The updates after the checkpoint are trained again: their old lines go.
        crate::plot::keep_metrics_through(&metrics_path, done_updates)
            .map_err(mastavn_run::error::TrainError::from)?;
    }
    let mut metrics = std::fs::OpenOptions::new()
        .create(true)
        .append(spec.resume)
        .write(true)
        .truncate(!spec.resume)
        .open(&metrics_path)
        .map_err(write_err(&metrics_path))?;

    let updates = cfg.updates_for(k);
    let mut version = done_updates + 1;
    let counters = |u: u64, steps: u64| WeightsCounters { updates: u, env_steps: steps };
    weights.publish(version, counters(done_updates, env_steps), |out| write_flat(policy.params(), out))?;
    tracing::info!(version, params, actors = k, mode = %cfg.runtime.mode, "published initial weights");

    let mut report = LearnerReport {
        run_id: spec.run_id.clone(),
        mode: cfg.runtime.mode.to_string(),
        actors: k,
        consumed: vec![0; k],
        consumed_seqs: vec![Vec::new(); k],
        resumed_env_steps: env_steps,
        ..LearnerReport::default()
    };
    let mut last_seq: Vec<Option<u64>> = vec![None; k];
    let start = Instant::now();
    let mut book = Bookkeeper::new(cfg, validator, Some(&ckpt), env_steps);
    let steps_per_update = (cfg.rollout_steps * e * k) as u64;
    'updates: for u in done_updates..updates {
        let waiting = Instant::now();
        // Gather K rollouts.
        let mut filled = vec![false; k];
        // One sync actor's rollout is the whole batch in the batch's layout: it is
        // trained on in shared memory (held until the update is done), not copied.
        let in_place = k == 1 && cfg.runtime.mode == Mode::Sync;
        let mut held = None;
        let mut count = 0;
        let mut lag = 0u64;
        let (mut episodes, mut successes, mut spl_sum) = (0u32, 0u32, 0f64);
        while count < k {
            if stop.load(Ordering::Relaxed) {
                report.interrupted = true;
                break 'updates;
            }
            weights.serve_new_subscribers()?;
            let Some(got) = receiver.receive_held(Duration::from_millis(100))? else { continue };
            let h = *got.header();
            let actor = h.actor as usize;
            let fresh = actor < k
                && match cfg.runtime.mode {
                    Mode::Sync => h.weight_version == version && !filled[actor],
                    Mode::Async => {
                        version.saturating_sub(h.weight_version) <= cfg.runtime.max_policy_lag
                            && h.weight_version <= version
                    }
                };
            if !fresh {
                report.stale_dropped += 1;
                continue;
            }
            let slot = match cfg.runtime.mode {
                Mode::Sync => actor,
                Mode::Async => count,
            };
            if in_place {
                // The batch is this one rollout: train on its observations where they are.
                batch.read_payload_except_observations(&layout, got.payload(), 0);
                held = Some(got);
            } else {
                batch.read_payload_on(&layout, got.payload(), slot * e, threads);
            }
            if let Some(prev) = last_seq[actor] {
                if h.seq <= prev && h.seq != 0 {
                    report.duplicates += 1;
                }
            }
            last_seq[actor] = Some(h.seq);
            if report.consumed.iter().all(|&c| c == 0) {
                report.startup_seconds = start.elapsed().as_secs_f64();
            }
            report.consumed[actor] += 1;
            report.consumed_seqs[actor].push(h.seq);
            lag = lag.max(version - h.weight_version);
            report.max_lag = report.max_lag.max(lag);
            filled[actor] = true;
            count += 1;
            episodes += h.episodes;
            successes += h.successes;
            spl_sum += f64::from(h.spl_sum);
        }
        let rollout_s = waiting.elapsed().as_secs_f64();
        let t = Instant::now();
        let stats = match held.take() {
            Some(got) => {
                let p = got.payload();
                let (depth, audio) =
                    (&p[layout.depth..][..batch.depth.len()], &p[layout.audio..][..batch.audio.len()]);
                let inputs = batch.inputs_over(depth, audio).map_err(mastavn_run::error::TrainError::from)?;
                learn_on(cfg, policy.as_mut(), &mut opt, &batch.rollout, &inputs, u, updates)?
            }
            None => learn(cfg, policy.as_mut(), &mut opt, &batch, u, updates)?,
        };
        let learn_s = t.elapsed().as_secs_f64();
        report.train_seconds += learn_s;
        env_steps += steps_per_update;
        report.updates = u + 1;
        version = u + 2;
        weights.publish(version, counters(u + 1, env_steps), |out| write_flat(policy.params(), out))?;
        let facts = UpdateFacts {
            update: u + 1,
            env_steps,
            episodes,
            successes,
            spl_sum,
            max_policy_lag: lag,
            beta: cfg.teacher_share(u, k),
            rollout_s,
            learn_s,
            stats,
        };
        let line = book.line(cfg, facts, policy.as_ref())?;
        // One write per line, so a killed learner leaves whole lines.
        let mut text = serde_json::to_string(&line).expect("log lines serialise");
        text.push('\n');
        metrics.write_all(text.as_bytes()).map_err(write_err(&metrics_path))?;
        on_update(&line);
        book.checkpoint(cfg, policy.as_ref(), &opt, u + 1, env_steps, false)?;
        if let Some(limit) = spec.loop_seconds {
            let trained_for = start.elapsed().as_secs_f64() - report.startup_seconds;
            if trained_for >= limit && u + 1 < updates {
                tracing::info!(seconds = trained_for, updates = u + 1, "loop time limit reached; stopping");
                report.timed_out = true;
                break;
            }
        }
    }
    report.seconds = start.elapsed().as_secs_f64();
    report.updates = report.updates.max(done_updates);
    report.env_steps = env_steps;
    report.weight_version = version;
    report.weights_hash = weights_hash(policy.params());
    report.rejected = receiver.rejected().iter().map(|(why, n)| (format!("{why:?}"), *n)).collect();
    book.checkpoint(cfg, policy.as_ref(), &opt, report.updates, env_steps, true)?;
    if !report.interrupted && !report.timed_out {
        let world = build_world(cfg, &[(cfg.eval.split, cfg.eval.sounds)])?;
        report.eval = final_eval(cfg, &world, policy.as_ref())?;
    }
    drop(metrics);
    let log = crate::plot::read_metrics(&metrics_path).map_err(mastavn_run::error::TrainError::from)?;
    crate::plot::write_curve(&spec.out.join("curve.png"), &log)
        .map_err(mastavn_run::error::TrainError::from)?;
    write_json(&spec.out.join("learner.json"), &report)?;
    Ok(report)
}
