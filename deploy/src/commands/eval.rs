//! `mastavn eval`.

use anyhow::{bail, Result};
use serde_json::json;

use mastavn_learner::eval::evaluate;
use mastavn_sim::baseline::{OraclePolicy, Policy, RandomPolicy};
use mastavn_sim::set::SceneStore;
use mastavn_sim::{Camera, EnvConfig, EpisodeSet, EpisodeSpec, SceneSet, World};

use crate::cli::{EvalArgs, PolicyArg};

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
    let world = World::new(eps.spec.set, Camera::default())?;
    let (name, mut policy): (&str, Box<dyn Policy>) = match a.policy {
        PolicyArg::Random => ("random", Box::new(RandomPolicy::new(a.seed))),
        PolicyArg::RandomWalk => ("random-walk", Box::new(RandomPolicy::walk(a.seed))),
        PolicyArg::Oracle => ("oracle", Box::new(OraclePolicy)),
    };
    let report = evaluate(&world, &eps, policy.as_mut(), EnvConfig::default())?;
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
