//! `mastavn bench e2e`: the distributed runtime end to end.
//!
//! 1. **actor standalone**: one actor's collect loop alone in this process
//!    (policy forward passes + environment steps), agent-steps/s; the K
//!    actors' standalone rate is K times that (each on its own core).
//! 2. **learner standalone**: PPO updates alone on a batch of K actors'
//!    segments, agent-steps consumed per second; with a run to follow, half of
//!    it before the run and half after (both halves are reported, and the
//!    single-core GEMM peak before and after, since this machine's speed moves
//!    by tens of percent within minutes).
//! 3. **run** (skipped with `--standalone`): `mastavn train` with K actor processes for `--seconds`
//!    from the learner's first rollout (then the learner stops after its update in progress,
//!    as on SIGTERM; a run that makes no update is an error), agent-steps trained per second of the
//!    learner's loop from the first rollout on; the learner's busy fraction (time in PPO updates),
//!    its rate in those updates, and the share of actor time spent sending rollouts over iceoryx2.
//!
//! In sync mode actors and learner take turns, and when both use every core
//! (actors = cores, `ppo.threads` = cores) an update lasts the actors'
//! collect time plus the learner's train time: the run's bound is then
//! 1 / (1/actors + 1/learner), reported next to the slower-standalone
//! ratio, once with the actors' standalone rate (warm caches) and once with
//! their rate in the run (`sent` segments per second of collecting, caches
//! warming up from cold).

use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use serde_json::json;

use crate::launcher::{launch, LaunchOptions};
use mastavn_learner::train::learn;
use mastavn_nn::bench::gemm_peak_gflops;
use mastavn_run::build::{actor_collector, build_policy, build_world, obs_spec, Optimiser};
use mastavn_run::config::{Mode, TrainConfig};
use mastavn_run::segment::Segment;
use mastavn_run::RunSpec;
use mastavn_wire::{RolloutDims, RolloutLayout};

use crate::cli::{BenchE2eArgs, ModeArg};

pub fn run(a: BenchE2eArgs) -> Result<()> {
    anyhow::ensure!(a.actors >= 1, "--actors {}: must be at least 1", a.actors);
    anyhow::ensure!(a.seconds > 0.0, "--seconds {}: must be positive", a.seconds);
    let mut cfg = TrainConfig::load(&a.config)?;
    cfg.runtime.actors = a.actors;
    cfg.runtime.mode = match a.mode {
        ModeArg::Sync => Mode::Sync,
        ModeArg::Async => Mode::Async,
    };
    cfg.total_env_steps = u64::MAX / 4;
    cfg.eval.episodes = 0;
    cfg.validate(&a.config)?;
    let (k, n) = (a.actors, cfg.env.agents);
    let part = Duration::from_secs_f64(a.seconds / 3.0);

    // 1. One actor alone.
    let world = build_world(&cfg, &[])?;
    let mut policy = build_policy(&cfg, obs_spec(&world))?;
    let env_threads = cfg.env_threads(Some(k));
    let mut collector = actor_collector(&cfg, &world, (0, k), env_threads, policy.state_len())?;
    collector.collect(policy.as_ref())?; // warm the caches of a first segment
    let per_segment = (cfg.rollout_steps * cfg.env.envs * n) as f64;
    let t = Instant::now();
    let mut segments = 0u64;
    while t.elapsed() < part || segments == 0 {
        collector.collect(policy.as_ref())?;
        segments += 1;
    }
    let actor_rate = segments as f64 * per_segment / t.elapsed().as_secs_f64();
    let standalone_hit_rates: serde_json::Map<String, serde_json::Value> = world
        .hearing()
        .map(|h| h.cache_counts())
        .unwrap_or_default()
        .into_iter()
        .map(|c| (c.name.to_string(), json!(c.hit_rate())))
        .collect();

    // 2. The learner alone, on K copies of the last segment.
    let one = collector.segment();
    let dims = one.dims();
    let layout = RolloutLayout::new(dims);
    let mut payload = vec![0.0; layout.len];
    one.write_payload(&layout, &mut payload);
    let mut batch = Segment::new(RolloutDims { envs: dims.envs * k as u32, ..dims });
    for i in 0..k {
        batch.read_payload(&layout, &payload, i * cfg.env.envs);
    }
    let mut opt = Optimiser::new(&cfg, policy.params());
    drop((collector, world));
    let mut learner = LearnerPhase::default();
    let peak_before = gemm_peak_gflops(1024, 256, 256, GEMM_PROBE_SECONDS);
    // With a run to follow, half the phase now and half after it, so that a machine whose
    // speed drifts during the run weighs on both sides of the ratio.
    let halves = if a.standalone { 1 } else { 2 };
    let half = part / halves;
    learner.measure(&cfg, policy.as_mut(), &mut opt, &batch, half)?;
    let before = learner.clone();
    if a.standalone {
        let report = json!({
            "bench": "e2e",
            "config": a.config,
            "actors": k,
            "actor_env_threads": env_threads,
            "actor_standalone_agent_steps_per_s": actor_rate,
            "actors_standalone_agent_steps_per_s": actor_rate * k as f64,
            "learner_standalone_agent_steps_per_s": learner.rate(per_segment * k as f64),
            "learner_standalone_active_fraction": learner.active,
            "learner_standalone_skipped_minibatch_fraction": learner.skipped_fraction(),
            "actor_standalone_cache_hit_rates": standalone_hit_rates,
            "gemm_peak_gflops": peak_before,
        });
        return print(&a, &report);
    }

    // 3. The real run.
    let out = std::env::temp_dir().join(format!("mastavn-bench-e2e-{}", std::process::id()));
    let spec = RunSpec {
        run_id: format!("bench-e2e-{}", std::process::id()),
        config: cfg.clone(),
        out: out.clone(),
        resume: false,
        init: None,
        // The window counts from the first rollout: the actors' start-up (building scenes and
        // sounds) is not throughput, and on a slow machine it can outlast a short `--seconds`.
        loop_seconds: Some(a.seconds),
    };
    // A watchdog only: the learner stops itself `--seconds` after the first rollout.
    let watchdog = Duration::from_secs_f64(a.seconds) + STARTUP_ALLOWANCE;
    let opts = LaunchOptions { deadline: Some(watchdog), ..LaunchOptions::current()? };
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().context("tokio runtime")?;
    let launched = rt.block_on(launch(&spec, &opts))?;
    let read = |name: &str| -> Result<serde_json::Value> {
        let path = out.join(name);
        let text =
            std::fs::read_to_string(&path).with_context(|| format!("cannot read {}", path.display()))?;
        Ok(serde_json::from_str(&text)?)
    };
    let peak_after = gemm_peak_gflops(1024, 256, 256, GEMM_PROBE_SECONDS);
    let mut after = LearnerPhase::default();
    after.measure(&cfg, policy.as_mut(), &mut opt, &batch, half)?;
    learner.add(&after);
    let learner_rate = learner.rate(per_segment * k as f64);
    let (learner_skipped, active) = (learner.skipped_fraction(), learner.active);
    let learner = read("learner.json")?;
    let f = |v: &serde_json::Value, key: &str| v[key].as_f64().unwrap_or(0.0);
    if learner["updates"].as_u64().unwrap_or(0) == 0 {
        let _ = std::fs::remove_dir_all(&out);
        let consumed: f64 =
            learner["consumed"].as_array().into_iter().flatten().filter_map(|c| c.as_f64()).sum();
        let what =
            if consumed == 0.0 { "its actors sent no rollout" } else { "its first update did not finish" };
        anyhow::bail!(
            "the run made no PPO update: {what} within {:.0} s (`--seconds {}` plus {} s for start-up \
             and the last update); see the learner's and actors' logs, or try a smaller config",
            watchdog.as_secs_f64(),
            a.seconds,
            STARTUP_ALLOWANCE.as_secs()
        );
    }
    // From the first rollout on: the actors' start-up (building scenes and
    // sounds) is not throughput.
    let loop_seconds = f(&learner, "seconds") - f(&learner, "startup_seconds");
    let trained = f(&learner, "env_steps") * n as f64;
    let e2e = trained / loop_seconds.max(1e-9);
    let (mut send, mut busy, mut in_run) = (0.0, 0.0, 0.0);
    // Hits and lookups per acoustics cache, summed over the actors.
    let mut caches = std::collections::BTreeMap::<String, (f64, f64)>::new();
    for i in 0..k {
        let r = read(&format!("actor-{i}.json"))?;
        send += f(&r, "send_seconds");
        busy += f(&r, "collect_seconds") + f(&r, "send_seconds") + f(&r, "weights_seconds");
        in_run += f(&r, "sent") * per_segment / f(&r, "collect_seconds").max(1e-9);
        for c in r["caches"].as_array().into_iter().flatten() {
            let e = caches.entry(c["name"].as_str().unwrap_or("?").to_string()).or_default();
            e.0 += f(c, "hits");
            e.1 += f(c, "hits") + f(c, "misses");
        }
    }
    let hit_rates: serde_json::Map<String, serde_json::Value> =
        caches.into_iter().map(|(name, (hits, lookups))| (name, json!(hits / lookups.max(1.0)))).collect();
    let _ = std::fs::remove_dir_all(&out);
    let slower = (actor_rate * k as f64).min(learner_rate);
    // Sync mode on a machine whose cores both sides use in turn: an update
    // takes the actors' collect time plus the learner's train time.
    let time_shared = |actors: f64| 1.0 / (1.0 / actors + 1.0 / learner_rate);
    let report = json!({
        "bench": "e2e",
        "config": a.config,
        "mode": cfg.runtime.mode.to_string(),
        "actors": k,
        "cores": std::thread::available_parallelism().map_or(1, |c| c.get()),
        "actor_env_threads": env_threads,
        "seconds": loop_seconds,
        // The learner ended the window itself (not the launcher's watchdog).
        "window_reached": learner["timed_out"],
        "updates": learner["updates"],
        "e2e_agent_steps_per_s": e2e,
        "actor_standalone_agent_steps_per_s": actor_rate,
        "actors_standalone_agent_steps_per_s": actor_rate * k as f64,
        "learner_standalone_agent_steps_per_s": learner_rate,
        "learner_standalone_before_after_agent_steps_per_s":
            [before.rate(per_segment * k as f64), after.rate(per_segment * k as f64)],
        "learner_standalone_active_fraction": active,
        "learner_standalone_skipped_minibatch_fraction": learner_skipped,
        // The single-core GEMM peak just before the learner's first half and just after the
        // run: how far the machine's speed moved while the bench ran.
        "gemm_peak_gflops_before_after": [peak_before, peak_after],
        "e2e_fraction_of_slower_standalone": e2e / slower,
        "actors_in_run_agent_steps_per_s": in_run,
        "time_shared_bound_agent_steps_per_s": time_shared(actor_rate * k as f64),
        "e2e_fraction_of_time_shared_bound": e2e / time_shared(actor_rate * k as f64),
        "e2e_fraction_of_time_shared_bound_in_run": e2e / time_shared(in_run),
        "learner_busy_fraction": f(&learner, "train_seconds") / loop_seconds.max(1e-9),
        // The learner's rate inside the run (agent-steps trained per second of PPO updates):
        // next to the standalone phase, which moves with the machine, it tells whether a
        // ratio above is the run's or that phase's.
        "learner_in_run_agent_steps_per_s": trained / f(&learner, "train_seconds").max(1e-9),
        "actor_ipc_share": send / busy.max(1e-9),
        "actor_standalone_cache_hit_rates": standalone_hit_rates,
        "actor_cache_hit_rates": hit_rates,
        "restarts": launched.restarts,
        "leftover_services": launched.leftover_services,
    });
    print(&a, &report)
}

fn print(a: &BenchE2eArgs, report: &serde_json::Value) -> Result<()> {
    if a.json {
        println!("{report}");
    } else {
        println!("{}", serde_json::to_string_pretty(report)?);
    }
    Ok(())
}

/// How long the run may take beyond `--seconds` before the launcher stops it: the actors'
/// start-up and the learner's last update.
const STARTUP_ALLOWANCE: Duration = Duration::from_secs(300);

/// Seconds the GEMM peak is probed for, before and after the run.
const GEMM_PROBE_SECONDS: f64 = 0.5;

/// PPO updates timed alone on a fixed batch: one or more spells, summed.
#[derive(Clone, Default)]
struct LearnerPhase {
    updates: u64,
    seconds: f64,
    /// Minibatches skipped (all of their agents frozen by a wrong STOP) and taken.
    skipped: usize,
    minibatches: usize,
    /// Share of the batch's agent-steps trained on, from the last update.
    active: f64,
}

impl LearnerPhase {
    /// Runs updates for at least `spell` (and at least one), adding them to this phase.
    fn measure(
        &mut self,
        cfg: &TrainConfig,
        policy: &mut dyn mastavn_model::Policy,
        opt: &mut Optimiser,
        batch: &Segment,
        spell: Duration,
    ) -> Result<()> {
        let t = Instant::now();
        let mut updates = 0u64;
        while t.elapsed() < spell || updates == 0 {
            let s = learn(cfg, policy, opt, batch, self.updates + updates, u64::MAX)?;
            self.skipped += s.skipped_minibatches;
            self.minibatches += s.optimizer_steps + s.skipped_minibatches;
            self.active = s.active_agent_steps as f64 / s.agent_steps.max(1) as f64;
            updates += 1;
        }
        self.updates += updates;
        self.seconds += t.elapsed().as_secs_f64();
        Ok(())
    }

    /// Adds another spell's counts.
    fn add(&mut self, other: &LearnerPhase) {
        self.updates += other.updates;
        self.seconds += other.seconds;
        self.skipped += other.skipped;
        self.minibatches += other.minibatches;
        self.active = other.active;
    }

    /// Agent-steps per second, at `per_update` agent-steps an update.
    fn rate(&self, per_update: f64) -> f64 {
        self.updates as f64 * per_update / self.seconds.max(1e-9)
    }

    fn skipped_fraction(&self) -> f64 {
        self.skipped as f64 / self.minibatches.max(1) as f64
    }
}
