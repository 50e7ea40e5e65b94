//! The distributed runtime end to end (`mastavn bench e2e` prints it).
//!
//! 1. **actor standalone**: one actor's collect loop alone in this process (policy forward
//!    passes + environment steps), agent-steps/s; the K actors' standalone rate is K times
//!    that (each on its own core).
//! 2. **learner standalone**: PPO updates alone on a batch of K actors' segments,
//!    agent-steps consumed per second; with a run to follow, half of it before the run and
//!    half after (both halves are reported, and the single-core GEMM peak before and after,
//!    since this machine's speed moves by tens of percent within minutes).
//! 3. **run** (skipped when standalone): a real run with K actor processes for the window
//!    counted from the learner's first rollout (then the learner stops after its update in
//!    progress, as on SIGTERM; a run that makes no update is an error), agent-steps trained
//!    per second of the learner's loop from the first rollout on; the learner's busy
//!    fraction (time in PPO updates), its rate in those updates, and the share of actor time
//!    spent sending rollouts over iceoryx2.
//!
//! In sync mode actors and learner take turns, and when both use every core (actors =
//! cores, `ppo.threads` = cores) an update lasts the actors' collect time plus the learner's
//! train time: the run's bound is then 1 / (1/actors + 1/learner), reported next to the
//! slower-standalone ratio, once with the actors' standalone rate (warm caches) and once
//! with their rate in the run (`sent` segments per second of collecting, caches warming up
//! from cold).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serde::Serialize;
use serde_json::Value;

use mastavn_learner::train::learn;
use mastavn_model::Policy;
use mastavn_nn::bench::gemm_peak_gflops;
use mastavn_run::build::{actor_collector, build_policy, build_world, obs_spec, Optimiser};
use mastavn_run::config::{ConfigError, Mode, TrainConfig};
use mastavn_run::error::TrainError;
use mastavn_run::segment::Segment;
use mastavn_run::spec::{RunSpec, RuntimeError};
use mastavn_wire::{RolloutDims, RolloutLayout};

use crate::launcher::{launch, LaunchOptions};

/// How long the run may take beyond its window before the launcher stops it: the actors'
/// start-up and the learner's last update.
pub const STARTUP_ALLOWANCE: Duration = Duration::from_secs(300);

/// Seconds the GEMM peak is probed for, before and after the run.
const GEMM_PROBE_SECONDS: f64 = 0.5;

/// Why the bench stopped.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Train(#[from] TrainError),
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    #[error("cannot read {}: {cause}", path.display())]
    Report { path: PathBuf, cause: String },
    #[error("{0}")]
    Refused(String),
}

/// What to measure.
#[derive(Clone, Debug)]
pub struct E2eOptions {
    /// The config's name or path, as reported.
    pub config: String,
    /// Actor processes.
    pub actors: usize,
    /// Seconds of the real run, from the learner's first rollout; each standalone phase
    /// takes a third of it.
    pub seconds: f64,
    pub mode: Mode,
    /// Measure the actor and the learner standalone only.
    pub standalone: bool,
}

/// The two standalone phases.
#[derive(Clone, Debug, Serialize)]
pub struct Standalone {
    /// Environment threads of the actor.
    pub actor_env_threads: usize,
    pub actor_standalone_agent_steps_per_s: f64,
    /// K times one actor's rate.
    pub actors_standalone_agent_steps_per_s: f64,
    pub learner_standalone_agent_steps_per_s: f64,
    /// Share of the batch's agent-steps trained on (the rest: agents already stopped).
    pub learner_standalone_active_fraction: f64,
    /// Minibatches skipped (all of their agents inactive) among those of the phase.
    pub learner_standalone_skipped_minibatch_fraction: f64,
    /// Each acoustics cache's hit rate in the actor's phase.
    pub actor_standalone_cache_hit_rates: BTreeMap<String, f64>,
}

/// What [`e2e`] measured.
#[derive(Clone, Debug, Serialize)]
#[serde(untagged)]
pub enum E2eReport {
    /// Without the run.
    Standalone {
        bench: &'static str,
        config: String,
        actors: usize,
        #[serde(flatten)]
        standalone: Standalone,
        gemm_peak_gflops: f64,
    },
    /// With it.
    Run(Box<RunReport>),
}

/// The report of a bench with the real run.
#[derive(Clone, Debug, Serialize)]
pub struct RunReport {
    pub bench: &'static str,
    pub config: String,
    pub mode: String,
    pub actors: usize,
    pub cores: usize,
    /// Seconds of the learner's loop from its first rollout.
    pub seconds: f64,
    /// The learner ended the window itself (not the launcher's watchdog).
    pub window_reached: Value,
    pub updates: Value,
    pub e2e_agent_steps_per_s: f64,
    #[serde(flatten)]
    pub standalone: Standalone,
    /// The learner's two halves, before and after the run.
    pub learner_standalone_before_after_agent_steps_per_s: [f64; 2],
    /// The single-core GEMM peak just before the learner's first half and just after the
    /// run: how far the machine's speed moved while the bench ran.
    pub gemm_peak_gflops_before_after: [f64; 2],
    pub e2e_fraction_of_slower_standalone: f64,
    /// The actors' collect rate inside the run (sent segments per second of collecting).
    pub actors_in_run_agent_steps_per_s: f64,
    pub time_shared_bound_agent_steps_per_s: f64,
    pub e2e_fraction_of_time_shared_bound: f64,
    pub e2e_fraction_of_time_shared_bound_in_run: f64,
    /// Time in PPO updates over the loop's time.
    pub learner_busy_fraction: f64,
    /// The learner's rate inside the run (agent-steps trained per second of PPO updates):
    /// next to the standalone phase, which moves with the machine, it tells whether a ratio
    /// above is the run's or that phase's.
    pub learner_in_run_agent_steps_per_s: f64,
    /// Share of the actors' busy time spent sending rollouts.
    pub actor_ipc_share: f64,
    /// Each acoustics cache's hit rate over the actors of the run.
    pub actor_cache_hit_rates: BTreeMap<String, f64>,
    pub restarts: Vec<u32>,
    pub leftover_services: Vec<String>,
}

/// Measures `cfg` end to end as `opts` asks (the run's processes are started from
/// `launch_opts.exe`).
pub fn e2e(
    mut cfg: TrainConfig,
    opts: &E2eOptions,
    launch_opts: LaunchOptions,
) -> Result<E2eReport, BenchError> {
    if opts.actors == 0 {
        return Err(BenchError::Refused(format!("--actors {}: must be at least 1", opts.actors)));
    }
    if opts.seconds.is_nan() || opts.seconds <= 0.0 {
        return Err(BenchError::Refused(format!("--seconds {}: must be positive", opts.seconds)));
    }
    cfg.runtime.actors = opts.actors;
    cfg.runtime.mode = opts.mode;
    cfg.total_env_steps = u64::MAX / 4;
    cfg.eval.episodes = 0;
    cfg.validate(&opts.config)?;
    let (k, n) = (opts.actors, cfg.env.agents);
    let part = Duration::from_secs_f64(opts.seconds / 3.0);

    // 1. One actor alone.
    let world = build_world(&cfg, &[]).map_err(TrainError::from)?;
    let mut policy = build_policy(&cfg, obs_spec(&world)).map_err(TrainError::from)?;
    let env_threads = cfg.env_threads(Some(k));
    let mut collector =
        actor_collector(&cfg, &world, (0, k), env_threads, policy.state_len()).map_err(TrainError::from)?;
    collector.collect(policy.as_ref()).map_err(TrainError::from)?; // warm the caches of a first segment
    let per_segment = (cfg.rollout_steps * cfg.env.envs * n) as f64;
    let t = Instant::now();
    let mut segments = 0u64;
    while t.elapsed() < part || segments == 0 {
        collector.collect(policy.as_ref()).map_err(TrainError::from)?;
        segments += 1;
    }
    let actor_rate = segments as f64 * per_segment / t.elapsed().as_secs_f64();
    let standalone_hit_rates = world
        .hearing()
        .map(|h| h.cache_counts())
        .unwrap_or_default()
        .into_iter()
        .map(|c| (c.name.to_string(), c.hit_rate()))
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
    let per_update = per_segment * k as f64;
    let mut learner = LearnerPhase::default();
    let peak_before = gemm_peak_gflops(1024, 256, 256, GEMM_PROBE_SECONDS);
    // With a run to follow, half the phase now and half after it, so that a machine whose
    // speed drifts during the run weighs on both sides of the ratio.
    let half = part / if opts.standalone { 1 } else { 2 };
    learner.measure(&cfg, policy.as_mut(), &mut opt, &batch, half)?;
    let before = learner.clone();
    let standalone = |learner: &LearnerPhase, hit_rates| Standalone {
        actor_env_threads: env_threads,
        actor_standalone_agent_steps_per_s: actor_rate,
        actors_standalone_agent_steps_per_s: actor_rate * k as f64,
        learner_standalone_agent_steps_per_s: learner.rate(per_update),
        learner_standalone_active_fraction: learner.active,
        learner_standalone_skipped_minibatch_fraction: learner.skipped_fraction(),
        actor_standalone_cache_hit_rates: hit_rates,
    };
    if opts.standalone {
        return Ok(E2eReport::Standalone {
            bench: "e2e",
            config: opts.config.clone(),
            actors: k,
            standalone: standalone(&learner, standalone_hit_rates),
            gemm_peak_gflops: peak_before,
        });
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
        // sounds) is not throughput, and on a slow machine it can outlast a short window.
        loop_seconds: Some(opts.seconds),
    };
    // A watchdog only: the learner stops itself `seconds` after the first rollout.
    let watchdog = Duration::from_secs_f64(opts.seconds) + STARTUP_ALLOWANCE;
    let launch_opts = LaunchOptions { deadline: Some(watchdog), ..launch_opts };
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|cause| RuntimeError::Process { what: "cannot start the tokio runtime".into(), cause })?;
    let run = rt
        .block_on(launch(&spec, &launch_opts))
        .map_err(BenchError::from)
        .and_then(|launched| Ok((launched, RunFiles::read(&out, k)?)));
    let _ = std::fs::remove_dir_all(&out);
    let (launched, files) = run?;
    let peak_after = gemm_peak_gflops(1024, 256, 256, GEMM_PROBE_SECONDS);
    let mut after = LearnerPhase::default();
    after.measure(&cfg, policy.as_mut(), &mut opt, &batch, half)?;
    learner.add(&after);
    let learner_rate = learner.rate(per_update);
    let l = &files.learner;
    let f = |v: &Value, key: &str| v[key].as_f64().unwrap_or(0.0);
    if l["updates"].as_u64().unwrap_or(0) == 0 {
        let consumed: f64 = l["consumed"].as_array().into_iter().flatten().filter_map(Value::as_f64).sum();
        let what =
            if consumed == 0.0 { "its actors sent no rollout" } else { "its first update did not finish" };
        return Err(BenchError::Refused(format!(
            "the run made no PPO update: {what} within {:.0} s (`--seconds {}` plus {} s for start-up \
             and the last update); see the learner's and actors' logs, or try a smaller config",
            watchdog.as_secs_f64(),
            opts.seconds,
            STARTUP_ALLOWANCE.as_secs()
        )));
    }
    // From the first rollout on: the actors' start-up (building scenes and sounds) is not
    // throughput.
    let loop_seconds = f(l, "seconds") - f(l, "startup_seconds");
    let trained = f(l, "env_steps") * n as f64;
    let e2e = trained / loop_seconds.max(1e-9);
    let (mut send, mut busy, mut in_run) = (0.0, 0.0, 0.0);
    // Hits and lookups per acoustics cache, summed over the actors.
    let mut caches = BTreeMap::<String, (f64, f64)>::new();
    for r in &files.actors {
        send += f(r, "send_seconds");
        busy += f(r, "collect_seconds") + f(r, "send_seconds") + f(r, "weights_seconds");
        in_run += f(r, "sent") * per_segment / f(r, "collect_seconds").max(1e-9);
        for c in r["caches"].as_array().into_iter().flatten() {
            let e = caches.entry(c["name"].as_str().unwrap_or("?").to_string()).or_default();
            e.0 += f(c, "hits");
            e.1 += f(c, "hits") + f(c, "misses");
        }
    }
    let hit_rates =
        caches.into_iter().map(|(name, (hits, lookups))| (name, hits / lookups.max(1.0))).collect();
    let slower = (actor_rate * k as f64).min(learner_rate);
    // Sync mode on a machine whose cores both sides use in turn: an update takes the actors'
    // collect time plus the learner's train time.
    let time_shared = |actors: f64| 1.0 / (1.0 / actors + 1.0 / learner_rate);
    Ok(E2eReport::Run(Box::new(RunReport {
        bench: "e2e",
        config: opts.config.clone(),
        mode: cfg.runtime.mode.to_string(),
        actors: k,
        cores: std::thread::available_parallelism().map_or(1, |c| c.get()),
        seconds: loop_seconds,
        window_reached: l["timed_out"].clone(),
        updates: l["updates"].clone(),
        e2e_agent_steps_per_s: e2e,
        standalone: standalone(&learner, standalone_hit_rates),
        learner_standalone_before_after_agent_steps_per_s: [before.rate(per_update), after.rate(per_update)],
        gemm_peak_gflops_before_after: [peak_before, peak_after],
        e2e_fraction_of_slower_standalone: e2e / slower,
        actors_in_run_agent_steps_per_s: in_run,
        time_shared_bound_agent_steps_per_s: time_shared(actor_rate * k as f64),
        e2e_fraction_of_time_shared_bound: e2e / time_shared(actor_rate * k as f64),
        e2e_fraction_of_time_shared_bound_in_run: e2e / time_shared(in_run),
        learner_busy_fraction: f(l, "train_seconds") / loop_seconds.max(1e-9),
        learner_in_run_agent_steps_per_s: trained / f(l, "train_seconds").max(1e-9),
        actor_ipc_share: send / busy.max(1e-9),
        actor_cache_hit_rates: hit_rates,
        restarts: launched.restarts,
        leftover_services: launched.leftover_services,
    })))
}

/// The reports the run's daemons wrote.
struct RunFiles {
    learner: Value,
    actors: Vec<Value>,
}

impl RunFiles {
    fn read(out: &Path, actors: usize) -> Result<RunFiles, BenchError> {
        let read = |name: String| -> Result<Value, BenchError> {
            let path = out.join(name);
            let text = std::fs::read_to_string(&path)
                .map_err(|e| BenchError::Report { path: path.clone(), cause: e.to_string() })?;
            serde_json::from_str(&text).map_err(|e| BenchError::Report { path, cause: e.to_string() })
        };
        Ok(RunFiles {
            learner: read("learner.json".into())?,
            actors: (0..actors).map(|i| read(format!("actor-{i}.json"))).collect::<Result<_, _>>()?,
        })
    }
}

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
        policy: &mut dyn Policy,
        opt: &mut Optimiser,
        batch: &Segment,
        spell: Duration,
    ) -> Result<(), TrainError> {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_options_are_refused_before_anything_starts() {
        let cfg = TrainConfig::load("smoke").unwrap();
        let opts = E2eOptions {
            config: "smoke".into(),
            actors: 0,
            seconds: 1.0,
            mode: Mode::Sync,
            standalone: true,
        };
        let launch = || LaunchOptions::current().unwrap();
        let e = e2e(cfg.clone(), &opts, launch()).unwrap_err().to_string();
        assert!(e.contains("--actors 0"), "{e}");
        let opts = E2eOptions { actors: 1, seconds: 0.0, ..opts };
        let e = e2e(cfg, &opts, launch()).unwrap_err().to_string();
        assert!(e.contains("--seconds 0"), "{e}");
    }

    /// The standalone phases on a tiny config: both rates measured, the hit rates reported.
    #[test]
    fn standalone_phases_measure_the_actor_and_the_learner() {
        let mut cfg = TrainConfig::load("smoke").unwrap();
        cfg.env.envs = 2;
        cfg.ppo.minibatches = 1;
        cfg.rollout_steps = 4;
        let opts = E2eOptions {
            config: "smoke".into(),
            actors: 2,
            seconds: 0.3,
            mode: Mode::Sync,
            standalone: true,
        };
        let E2eReport::Standalone { standalone: s, actors, .. } =
            e2e(cfg, &opts, LaunchOptions::current().unwrap()).unwrap()
        else {
            panic!("a standalone bench reported a run");
        };
        assert_eq!(actors, 2);
        assert!(s.actor_standalone_agent_steps_per_s > 0.0, "{s:?}");
        let twice = 2.0 * s.actor_standalone_agent_steps_per_s;
        assert!((s.actors_standalone_agent_steps_per_s - twice).abs() <= 1e-9 * twice, "{s:?}");
        assert!(s.learner_standalone_agent_steps_per_s > 0.0, "{s:?}");
        assert!((0.0..=1.0).contains(&s.learner_standalone_active_fraction), "{s:?}");
        assert!(s.actor_standalone_cache_hit_rates.values().all(|r| (0.0..=1.0).contains(r)), "{s:?}");
    }
}
