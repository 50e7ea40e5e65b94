//! `mastavn train`.

use std::io::Write;

use anyhow::{Context, Result};
use serde_json::json;

use mastavn_deploy::launcher::{launch, LaunchOptions};
use mastavn_learner::train::train_inline;
use mastavn_run::build::{build_policy, Optimiser};
use mastavn_run::checkpoint::{init_policy, obs_spec_for, resume_policy};
use mastavn_run::config::{Algo, Mode, TrainConfig};
use mastavn_run::log::UpdateLog;
use mastavn_run::spec::new_run_id;
use mastavn_run::RunSpec;
use mastavn_sim::metrics::Summary;

use crate::cli::{ModeArg, TrainArgs};

/// The config with the command line's overrides, validated again.
fn configure(a: &TrainArgs) -> Result<TrainConfig> {
    let mut cfg = TrainConfig::load(&a.config)?;
    if let Some(k) = a.actors {
        anyhow::ensure!(k >= 1, "--actors {k}: must be at least 1");
        cfg.runtime.actors = k;
    }
    if let Some(f) = a.actors_per_core {
        anyhow::ensure!(f.is_finite() && f > 0.0, "--actors-per-core {f}: must be positive");
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        cfg.runtime.actors = ((f * cores as f64).round() as usize).max(1);
    }
    if let Some(m) = a.mode {
        cfg.runtime.mode = match m {
            ModeArg::Sync => Mode::Sync,
            ModeArg::Async => Mode::Async,
        };
    }
    cfg.runtime.pin |= a.pin;
    cfg.validate(&a.config)?;
    Ok(cfg)
}

/// Reports updates: a progress bar on an interactive terminal, tracing log
/// lines otherwise.
pub struct Progress {
    bar: Option<indicatif::ProgressBar>,
    /// DAgger: log the imitation statistics.
    imitation: bool,
}

impl Progress {
    /// For a run of `cfg` making `updates` updates.
    pub fn new(cfg: &TrainConfig, updates: u64) -> Progress {
        use std::io::IsTerminal;
        let bar = std::io::stderr().is_terminal().then(|| {
            let bar = indicatif::ProgressBar::new(updates);
            bar.set_style(
                indicatif::ProgressStyle::with_template(
                    "{bar:30} {pos}/{len} updates  {msg}  [{elapsed} < {eta}]",
                )
                .expect("a valid template"),
            );
            bar
        });
        Progress { bar, imitation: cfg.algo == Algo::Dagger }
    }

    /// One update done.
    pub fn update(&self, line: &UpdateLog) {
        match &self.bar {
            Some(bar) => {
                bar.set_position(line.update);
                let tail = if self.imitation {
                    format!("β {:.2}  agreement {:.2}", line.beta, line.ppo.teacher_agreement)
                } else {
                    format!("lag {}  entropy {:.2}", line.max_policy_lag, line.ppo.entropy)
                };
                bar.set_message(format!(
                    "{:.0} env steps/s  SR {:.1}%  SPL {:.1}%  {tail}",
                    line.env_steps_per_s, line.sr, line.spl
                ));
            }
            None => log_update(line, self.imitation),
        }
    }

    /// The run is over.
    pub fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish();
        }
    }
}

/// Logs one update: PPO's statistics, or for an imitation update (β > 0 or
/// a cross-entropy run) its β, cross-entropy and agreement with the teacher.
pub fn log_update(line: &UpdateLog, imitation: bool) {
    if imitation {
        tracing::info!(
            update = line.update,
            env_steps = line.env_steps,
            steps_per_s = format!("{:.0}", line.env_steps_per_s),
            sr = format!("{:.1}", line.sr),
            spl = format!("{:.1}", line.spl),
            beta = format!("{:.3}", line.beta),
            cross_entropy = format!("{:.3}", line.ppo.policy_loss),
            agreement = format!("{:.3}", line.ppo.teacher_agreement),
            entropy = format!("{:.3}", line.ppo.entropy),
            value_loss = format!("{:.4}", line.ppo.value_loss),
            rollout_s = format!("{:.2}", line.rollout_s),
            learn_s = format!("{:.2}", line.learn_s),
            "update"
        );
        return;
    }
    tracing::info!(
        update = line.update,
        env_steps = line.env_steps,
        steps_per_s = format!("{:.0}", line.env_steps_per_s),
        sr = format!("{:.1}", line.sr),
        spl = format!("{:.1}", line.spl),
        entropy = format!("{:.3}", line.ppo.entropy),
        value_loss = format!("{:.4}", line.ppo.value_loss),
        approx_kl = format!("{:.4}", line.ppo.approx_kl),
        clip_frac = format!("{:.3}", line.ppo.clip_fraction),
        explained_var = format!("{:.3}", line.ppo.explained_variance),
        rollout_s = format!("{:.2}", line.rollout_s),
        learn_s = format!("{:.2}", line.learn_s),
        "update"
    );
}

pub fn run(a: TrainArgs) -> Result<()> {
    let cfg = configure(&a)?;
    if let Some(init) = &a.init {
        check_init(&cfg, init)?;
    }
    if a.inline {
        anyhow::ensure!(!a.resume, "--resume needs the distributed runtime (drop --inline)");
        return run_inline(&a, cfg);
    }
    run_distributed(&a, cfg)
}

/// Loads `ckpt` into a fresh policy and optimiser of `cfg`, as the learner will on
/// `--resume`: a file that is not a checkpoint, or one of another model, is refused
/// before any process starts and before the run's `config.toml` is rewritten.
fn check_resumable(cfg: &TrainConfig, ckpt: &std::path::Path) -> Result<()> {
    let mut policy = build_policy(cfg, obs_spec_for(cfg))?;
    let mut opt = Optimiser::new(cfg, policy.params());
    resume_policy(ckpt, policy.as_mut(), &mut opt).context("--resume: cannot continue")?;
    Ok(())
}

/// Loads `--init`'s weights into a fresh policy of `cfg`, as the learner
/// will: a file that is not a checkpoint, or one of another model kind or
/// shape, is refused before anything is written or started.
fn check_init(cfg: &TrainConfig, init: &std::path::Path) -> Result<()> {
    anyhow::ensure!(init.exists(), "--init: no checkpoint at {}", init.display());
    let mut policy = build_policy(cfg, obs_spec_for(cfg))?;
    init_policy(init, cfg, policy.as_mut()).context("--init: cannot start from it")?;
    Ok(())
}

fn run_distributed(a: &TrainArgs, cfg: TrainConfig) -> Result<()> {
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("cannot create output directory {}", a.out.display()))?;
    if a.resume {
        let ckpt = a.out.join("checkpoint.safetensors");
        anyhow::ensure!(ckpt.exists(), "--resume: no checkpoint at {}", ckpt.display());
        check_resumable(&cfg, &ckpt)?;
    }
    std::fs::write(a.out.join("config.toml"), toml_of(&cfg)).context("cannot write config.toml")?;
    let run_id = a.run_id.clone().unwrap_or_else(new_run_id);
    tracing::info!(
        config = %a.config,
        run_id = %run_id,
        actors = cfg.runtime.actors,
        mode = %cfg.runtime.mode,
        updates = cfg.updates_for(cfg.runtime.actors),
        env_steps = cfg.total_env_steps,
        "training"
    );
    let spec = RunSpec {
        run_id,
        config: cfg.clone(),
        out: a.out.clone(),
        resume: a.resume,
        init: a.init.clone(),
        loop_seconds: None,
    };
    if let Some(path) = &a.write_spec {
        std::fs::write(path, spec.encode()).with_context(|| format!("cannot write {}", path.display()))?;
        println!(
            "run spec of run `{}` ({} actors, {} MiB of shared memory) written to {}",
            spec.run_id,
            cfg.runtime.actors,
            mastavn_deploy::launcher::shm_footprint(&spec)? >> 20,
            path.display()
        );
        return Ok(());
    }
    let opts = LaunchOptions::current()?;
    let runtime =
        tokio::runtime::Builder::new_current_thread().enable_all().build().context("tokio runtime")?;
    let started = std::time::Instant::now();
    let launched = runtime.block_on(launch(&spec, &opts))?;
    let seconds = started.elapsed().as_secs_f64();
    let learner_path = a.out.join("learner.json");
    let learner: serde_json::Value = std::fs::read_to_string(&learner_path)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .with_context(|| format!("the learner wrote no report at {}", learner_path.display()))?;
    let env_steps = learner["env_steps"].as_u64().unwrap_or(0);
    // A resumed run's rate counts the env steps of this run only.
    let resumed = learner["resumed_env_steps"].as_u64().unwrap_or(0);
    let rate = env_steps.saturating_sub(resumed) as f64 / seconds;
    let eval: Option<Summary> = serde_json::from_value(learner["eval"].clone()).ok().flatten();
    let checkpoint = a.out.join("checkpoint.safetensors");
    let out = json!({
        "config": a.config,
        "run_id": spec.run_id,
        "actors": cfg.runtime.actors,
        "mode": cfg.runtime.mode.to_string(),
        "env_steps": env_steps,
        "seconds": seconds,
        "resumed_env_steps": resumed,
        "env_steps_per_s": rate,
        "checkpoint": checkpoint,
        "signal": launched.signal,
        "restarts": launched.restarts,
        "leftover_services": launched.leftover_services,
        "learner": learner,
        "eval": eval.as_ref().map(|s| eval_json(&cfg, s)),
    });
    std::fs::write(a.out.join("report.json"), serde_json::to_string_pretty(&out)?)
        .context("cannot write report.json")?;
    if a.json {
        println!("{out}");
        return Ok(());
    }
    let from = if resumed > 0 { format!(" (resumed at {resumed})") } else { String::new() };
    println!(
        "trained {env_steps} env steps{from} in {seconds:.1} s ({rate:.0} env steps/s) with {} actors ({}); metrics in {}, checkpoint {}",
        cfg.runtime.actors,
        cfg.runtime.mode,
        a.out.join("metrics.jsonl").display(),
        checkpoint.display()
    );
    if let Some(sig) = launched.signal {
        println!("stopped by signal {sig}; resume with --resume --out {}", a.out.display());
    }
    if let Some(s) = &eval {
        print_eval(&cfg, s);
    }
    Ok(())
}

fn eval_json(cfg: &TrainConfig, s: &Summary) -> serde_json::Value {
    json!({
        "episodes": s.episodes, "sr": s.sr.mean, "spl": s.spl.mean, "sna": s.sna.mean,
        "sr_ci95": s.sr.ci95, "spl_ci95": s.spl.ci95, "sna_ci95": s.sna.ci95,
        "split": cfg.eval.split, "sounds": cfg.eval.sounds,
        "training_episodes": cfg.eval.training_episodes, "greedy": cfg.eval.greedy,
    })
}

fn print_eval(cfg: &TrainConfig, s: &Summary) {
    println!(
        "{:<8} {:>6} {:<13} {:<5} {:<8} {:>8}  {:>13} {:>13} {:>13}",
        "policy", "agents", "set", "split", "sounds", "episodes", "SR (%)", "SPL (%)", "SNA (%)"
    );
    let pm = |e: mastavn_sim::metrics::Estimate| format!("{:.1} ± {:.1}", e.mean, e.ci95);
    println!(
        "{:<8} {:>6} {:<13} {:<5} {:<8} {:>8}  {:>13} {:>13} {:>13}",
        "trained",
        cfg.env.agents,
        cfg.env.set.name(),
        cfg.eval.split.name(),
        cfg.eval.sounds.name(),
        s.episodes,
        pm(s.sr),
        pm(s.spl),
        pm(s.sna)
    );
}

fn run_inline(a: &TrainArgs, cfg: TrainConfig) -> Result<()> {
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("cannot create output directory {}", a.out.display()))?;
    let metrics_path = a.out.join("metrics.jsonl");
    let mut metrics = std::fs::File::create(&metrics_path)
        .with_context(|| format!("cannot write {}", metrics_path.display()))?;
    std::fs::write(a.out.join("config.toml"), toml_of(&cfg)).context("cannot write config.toml")?;
    tracing::info!(
        config = %a.config,
        updates = cfg.updates_for(1),
        env_steps = cfg.total_env_steps,
        envs = cfg.env.envs,
        agents = cfg.env.agents,
        "training"
    );
    let mut write_err = None;
    let checkpoint = a.out.join("checkpoint.safetensors");
    let progress = Progress::new(&cfg, cfg.updates_for(1));
    let stop = super::stop_flag()?;
    let (policy, report) = train_inline(&cfg, Some(&checkpoint), a.init.as_deref(), &stop, |line| {
        progress.update(line);
        if let Err(e) = serde_json::to_writer(&mut metrics, line)
            .map_err(std::io::Error::other)
            .and_then(|_| metrics.write_all(b"\n"))
        {
            write_err.get_or_insert(e);
        }
    })?;
    progress.finish();
    if let Some(e) = write_err {
        return Err(e).with_context(|| format!("cannot write {}", metrics_path.display()));
    }
    mastavn_learner::plot::write_curve(&a.out.join("curve.png"), &report.log)?;
    let out = json!({
        "config": a.config,
        "env_steps": report.env_steps,
        "seconds": report.seconds,
        "env_steps_per_s": report.env_steps as f64 / report.seconds,
        "checkpoint": checkpoint,
        "init": a.init,
        "interrupted": report.interrupted,
        "weights_hash": mastavn_run::flat::weights_hash(policy.params()),
        "eval": report.eval.as_ref().map(|s| eval_json(&cfg, s)),
    });
    std::fs::write(a.out.join("report.json"), serde_json::to_string_pretty(&out)?)
        .context("cannot write report.json")?;
    if a.json {
        println!("{out}");
        return Ok(());
    }
    println!(
        "trained {} env steps in {:.1} s ({:.0} env steps/s); metrics in {}, checkpoint {}",
        report.env_steps,
        report.seconds,
        report.env_steps as f64 / report.seconds,
        metrics_path.display(),
        checkpoint.display()
    );
    if let Some(s) = &report.eval {
        print_eval(&cfg, s);
    }
    if report.interrupted {
        println!(
            "stopped by a signal; continue with `mastavn train --config {} --out {} --resume \
             --actors 1` (the distributed runtime: one sync actor trains as --inline does)",
            a.out.join("config.toml").display(),
            a.out.display()
        );
    }
    Ok(())
}

fn toml_of(cfg: &TrainConfig) -> String {
    toml::to_string(cfg).unwrap_or_else(|e| format!("# could not serialise the config: {e}\n"))
}
