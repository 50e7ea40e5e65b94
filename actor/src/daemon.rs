//! The actor daemon: environments in, rollout samples out.
//!
//! Actor `i` of K runs `env.envs` environments (global indices `i·E ..`),
//! waits for the learner's first weight version, then loops: loan a rollout
//! sample, collect one segment with the current weights straight into it
//! (each step's observations written into their place in shared memory,
//! the PPO buffers at the end) and send it; take the newest weight version
//! — in `sync`
//! mode it waits for the version after the one it acted with, in `async`
//! mode it takes whatever is newest without waiting. It stops when `stop`
//! is set (SIGTERM from the launcher) and reports what it sent; a send
//! blocked on a full learner queue gives up when `stop` is set.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use serde::Serialize;

use mastavn_run::build::{actor_collector, build_policy, build_world};
use mastavn_run::checkpoint::obs_spec_for;
use mastavn_run::config::Mode;
use mastavn_run::flat::{flat_len, read_flat};
use mastavn_run::spec::{actor_dims, port_limits, write_json, RunSpec, RuntimeError};
use mastavn_sim::hearing::CacheCounts;
use mastavn_wire::weights::{WeightsError, WeightsSubscriber};
use mastavn_wire::{RolloutSender, SegmentStats, TransportError};

/// What an actor did, written to `actor-<i>.json` when it stops.
#[derive(Clone, Debug, Default, Serialize)]
pub struct ActorReport {
    /// Actor index.
    pub actor: usize,
    /// Rollouts delivered to the learner.
    pub sent: u64,
    /// Rollouts collected but not delivered: no learner was attached when
    /// they were sent (the learner had exited), or the actor was stopping
    /// while the learner's queue was full.
    pub undelivered: u64,
    /// The newest weight version it loaded.
    pub weight_version: u64,
    /// Seconds spent collecting (acting, stepping environments and writing
    /// the segment into the loaned sample as it is collected).
    pub collect_seconds: f64,
    /// Seconds spent loaning samples (zeroed on the actor's environment
    /// threads) and sending them, including waiting for room in the
    /// learner's queue.
    pub send_seconds: f64,
    /// Seconds spent waiting for and loading weights.
    pub weights_seconds: f64,
    /// Hits and misses of the acoustics caches so far (a miss computes an
    /// observation's RIR, convolution or spectrogram: the bulk of the
    /// collect time until the caches are warm).
    pub caches: Vec<CacheCounts>,
    /// Set in the report written when the actor stops on its own (its
    /// counts are final); a report without it is from an actor that was
    /// killed.
    pub stopped: bool,
}

const WAIT_SLICE: Duration = Duration::from_millis(100);

/// Runs actor `index` of `spec` until `stop` is set.
pub fn run_actor(spec: &RunSpec, index: usize, stop: &Arc<AtomicBool>) -> Result<ActorReport, RuntimeError> {
    let cfg = &spec.config;
    let k = cfg.runtime.actors;
    let world = build_world(cfg, &[])?;
    let mut policy = build_policy(cfg, obs_spec_for(cfg))?;
    let env_threads = cfg.env_threads(Some(k));
    let mut collector = actor_collector(cfg, &world, (index, k), env_threads, policy.state_len())?;
    let dims = actor_dims(spec, policy.state_len());
    // A predecessor killed with SIGKILL leaves its ports registered.
    mastavn_wire::admin::cleanup_dead_nodes()?;
    let (senders, _, queue) = port_limits(k);
    let mut sender =
        RolloutSender::create_stoppable(&spec.run_id, index as u32, dims, senders, queue, stop.clone())?;
    let mut flat = vec![0.0f32; flat_len(policy.params())];
    let mut report = ActorReport { actor: index, ..ActorReport::default() };
    let path = spec.out.join(format!("actor-{index}.json"));

    // The learner creates the weights service; until it has, wait.
    let mut subscriber = loop {
        if stop.load(Ordering::Relaxed) {
            report.stopped = true;
            write_json(&path, &report)?;
            return Ok(report);
        }
        match WeightsSubscriber::create(&spec.run_id, flat_len(policy.params())) {
            Ok(s) => break s,
            Err(WeightsError::NotPublished { .. }) => std::thread::sleep(WAIT_SLICE),
            Err(e) => return Err(e.into()),
        }
    };
    // The first weights: whatever version the learner has published.
    let mut version = loop {
        if stop.load(Ordering::Relaxed) {
            report.stopped = true;
            write_json(&path, &report)?;
            return Ok(report);
        }
        if let Some(w) = subscriber.wait_newer_than(0, WAIT_SLICE, &mut flat)? {
            break w.version;
        }
    };
    read_flat(policy.params_mut(), &flat);
    report.weight_version = version;
    tracing::info!(actor = index, version, "first weights");

    while !stop.load(Ordering::Relaxed) {
        let layout = *sender.layout();
        let t0 = std::time::Instant::now();
        // `collect_into` writes every float of the sample.
        let mut loan = sender.loan_overwrite_on(env_threads)?;
        let t1 = std::time::Instant::now();
        // Version v is the policy after v − 1 updates.
        collector.set_teacher_share(cfg.teacher_share(version - 1, k));
        collector.collect_into(policy.as_ref(), &layout, loan.payload_mut())?;
        let t2 = std::time::Instant::now();
        let finished = collector.finished();
        let stats = SegmentStats {
            episodes: finished.len() as u32,
            successes: finished.iter().filter(|m| m.success).count() as u32,
            spl_sum: finished.iter().map(|m| m.spl).sum::<f64>() as f32,
        };
        match loan.send(version, stats) {
            Ok(Some(_)) => report.sent += 1,
            Ok(None) => {
                report.undelivered += 1;
                tracing::warn!(actor = index, "rollout not delivered: no learner attached");
            }
            Err(TransportError::Stopped) => {
                report.undelivered += 1;
                break;
            }
            Err(e) => return Err(e.into()),
        }
        let t3 = std::time::Instant::now();
        report.collect_seconds += (t2 - t1).as_secs_f64();
        report.send_seconds += (t1 - t0 + (t3 - t2)).as_secs_f64();
        match cfg.runtime.mode {
            Mode::Sync => loop {
                if stop.load(Ordering::Relaxed) {
                    break;
                }
                if let Some(w) = subscriber.wait_newer_than(version, WAIT_SLICE, &mut flat)? {
                    version = w.version;
                    read_flat(policy.params_mut(), &flat);
                    break;
                }
            },
            Mode::Async => {
                if let Some(w) = subscriber.latest(&mut flat)? {
                    if w.version > version {
                        version = w.version;
                        read_flat(policy.params_mut(), &flat);
                    }
                }
            }
        }
        report.weight_version = version;
        report.weights_seconds += t3.elapsed().as_secs_f64();
        report.caches = world.hearing().map(|h| h.cache_counts()).unwrap_or_default();
        // Kept current, so that an actor killed mid-run leaves its counts.
        write_json(&path, &report)?;
    }
    report.stopped = true;
    write_json(&path, &report)?;
    Ok(report)
}
