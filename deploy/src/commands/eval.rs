//! `mastavn eval`.

use anyhow::{bail, Result};
use serde_json::json;

use mastavn_run::build::build_world;
use mastavn_run::checkpoint::load_policy;
use mastavn_run::eval::{evaluate, NeuralPolicy};
use mastavn_sim::baseline::{OraclePolicy, Policy, RandomPolicy};
use mastavn_sim::set::SceneStore;
use mastavn_sim::{Camera, EnvConfig, EpisodeSet, EpisodeSpec, SceneSet, World};

use crate::cli::EvalArgs;

pub fn run(a: EvalArgs) -> Result<()> {
    let eps = match &a.episode_file {
        Some(path) => EpisodeSet::load(path, SceneStore::new)?,
        None => {
            let set: SceneSet = a.set.into();
            let spec = EpisodeSpec {
                set,
                split: a.split.into(),
                sounds: a.sounds.into(),
                seed: a.seed,
                agents: a.agents,
            };
            mastavn_sim::episode::check_agents(a.agents)?;
            if a.episodes == 0 {
                bail!("--episodes must be at least 1");
            }
            EpisodeSet::generate(&SceneStore::new(set), spec, a.episodes)?
        }
    };
    let report = match a.policy.as_str() {
        "random" | "random-walk" | "oracle" => {
            let world = World::new(eps.spec.set, Camera::default())?;
            let mut policy: Box<dyn Policy> = match a.policy.as_str() {
                "random" => Box::new(RandomPolicy::new(a.seed)),
                "random-walk" => Box::new(RandomPolicy::walk(a.seed)),
                _ => Box::new(OraclePolicy),
            };
            evaluate(&world, &eps, policy.as_mut(), EnvConfig::default())?
        }
        path => {
            if !std::path::Path::new(path).exists() {
                bail!("--policy `{path}`: not random, random-walk or oracle, and no such checkpoint file");
            }
            let (cfg, trained, _) = load_policy(std::path::Path::new(path))?;
            if cfg.env.set != eps.spec.set || cfg.env.agents != eps.spec.agents {
                bail!(
                    "checkpoint {path} was trained for {} agents on {}; the episodes have {} agents on {}",
                    cfg.env.agents,
                    cfg.env.set,
                    eps.spec.agents,
                    eps.spec.set
                );
            }
            let world = build_world(&cfg, &[(eps.spec.split, eps.spec.sounds)])?;
            let env_cfg =
                EnvConfig { agents: cfg.env.agents, max_steps: cfg.env.max_steps, reward: cfg.env.reward };
            let mut neural = if a.sample {
                NeuralPolicy::sampling(trained.as_ref(), a.seed)
            } else {
                NeuralPolicy::new(trained.as_ref())
            };
            evaluate(&world, &eps, &mut neural, env_cfg)?
        }
    };
    let name = a.policy.as_str();
    let s = &report.summary;
    let spec = &eps.spec;
    if a.json {
        let out = json!({
            "policy": name,
            "set": spec.set,
            "split": spec.split,
            "sounds": spec.sounds,
            "agents": spec.agents,
            "seed": spec.seed,
            "episodes": s.episodes,
            "sr": s.sr.mean,
            "spl": s.spl.mean,
            "sna": s.sna.mean,
            "sr_ci95": s.sr.ci95,
            "spl_ci95": s.spl.ci95,
            "sna_ci95": s.sna.ci95,
            "distance_to_goal_m": s.distance_to_goal.mean,
            "mean_steps": s.mean_steps,
            "teacher_agreement": report.teacher_agreement,
        });
        println!("{out}");
        return Ok(());
    }
    println!(
        "{:<11} {:>6} {:<13} {:<5} {:<8} {:>8}  {:>13} {:>13} {:>13} {:>8}",
        "policy", "agents", "set", "split", "sounds", "episodes", "SR (%)", "SPL (%)", "SNA (%)", "DTG (m)"
    );
    let pm = |e: mastavn_sim::metrics::Estimate| format!("{:.1} ± {:.1}", e.mean, e.ci95);
    println!(
        "{:<11} {:>6} {:<13} {:<5} {:<8} {:>8}  {:>13} {:>13} {:>13} {:>8.2}",
        name,
        spec.agents,
        spec.set.name(),
        spec.split.name(),
        spec.sounds.name(),
        s.episodes,
        pm(s.sr),
        pm(s.spl),
        pm(s.sna),
        s.distance_to_goal.mean
    );
    Ok(())
}
