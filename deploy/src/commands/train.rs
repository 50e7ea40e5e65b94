//! `mastavn train`.

use std::io::Write;

use anyhow::{Context, Result};
use serde_json::json;

use mastavn_learner::config::TrainConfig;
use mastavn_learner::train::train_inline;

use crate::cli::TrainArgs;

pub fn run(a: TrainArgs) -> Result<()> {
    let cfg = TrainConfig::load(&a.config)?;
    if !a.inline {
        tracing::info!("the distributed runtime is not available yet; training in one process (--inline)");
    }
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("cannot create output directory {}", a.out.display()))?;
    let metrics_path = a.out.join("metrics.jsonl");
    let mut metrics = std::fs::File::create(&metrics_path)
        .with_context(|| format!("cannot write {}", metrics_path.display()))?;
    std::fs::write(a.out.join("config.toml"), toml_of(&cfg)).context("cannot write config.toml")?;
    tracing::info!(
        config = %a.config,
        updates = cfg.updates(),
        env_steps = cfg.total_env_steps,
        envs = cfg.env.envs,
        agents = cfg.env.agents,
        "training"
    );
    let mut write_err = None;
    let checkpoint = a.out.join("checkpoint.safetensors");
    let (_policy, report) = train_inline(&cfg, Some(&checkpoint), |line| {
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
            "update"
        );
        if let Err(e) = serde_json::to_writer(&mut metrics, line)
            .map_err(std::io::Error::other)
            .and_then(|_| metrics.write_all(b"\n"))
        {
            write_err.get_or_insert(e);
        }
    })?;
    if let Some(e) = write_err {
        return Err(e).with_context(|| format!("cannot write {}", metrics_path.display()));
    }
    let out = json!({
        "config": a.config,
        "env_steps": report.env_steps,
        "seconds": report.seconds,
        "env_steps_per_s": report.env_steps as f64 / report.seconds,
        "checkpoint": checkpoint,
        "eval": report.eval.as_ref().map(|s| json!({
            "episodes": s.episodes, "sr": s.sr.mean, "spl": s.spl.mean, "sna": s.sna.mean,
            "sr_ci95": s.sr.ci95, "spl_ci95": s.spl.ci95, "sna_ci95": s.sna.ci95,
            "split": cfg.eval.split, "sounds": cfg.eval.sounds,
        })),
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
    Ok(())
}

fn toml_of(cfg: &TrainConfig) -> String {
    toml::to_string(cfg).unwrap_or_else(|e| format!("# could not serialise the config: {e}\n"))
}
