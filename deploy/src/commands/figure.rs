//! `mastavn figure curve|trajectories`.

use anyhow::{ensure, Result};

use mastavn_learner::checkpoint::load_policy;
use mastavn_learner::eval::NeuralPolicy;
use mastavn_learner::plot::{read_metrics, write_curve};
use mastavn_learner::train::{build_world, training_stream};
use mastavn_sim::baseline::Policy as _;
use mastavn_sim::draw::{draw_map, Overlay};
use mastavn_sim::{Action, Env, EnvConfig, EpisodeSet, EpisodeSpec, Observations};

use crate::cli::{CurveArgs, TrajectoriesArgs};

pub fn curve(a: CurveArgs) -> Result<()> {
    let log = read_metrics(&a.metrics)?;
    write_curve(&a.out, &log)?;
    println!("learning curve of {} updates written to {}", log.len(), a.out.display());
    Ok(())
}

pub fn trajectories(a: TrajectoriesArgs) -> Result<()> {
    let (cfg, policy, _) = load_policy(&a.policy)?;
    let (split, sounds) = if a.training {
        (cfg.env.split, mastavn_sim::Sounds::Heard)
    } else {
        (a.split.into(), a.sounds.into())
    };
    let world = build_world(&cfg, &[(split, sounds)])?;
    let set = if a.training {
        training_stream(&cfg)?.set(world.store(), a.episode + 1)?
    } else {
        let spec = EpisodeSpec { set: cfg.env.set, split, sounds, seed: a.seed, agents: cfg.env.agents };
        EpisodeSet::generate(world.store(), spec, a.episode + 1)?
    };
    ensure!(a.episode < set.episodes.len(), "--episode {}: the set has {}", a.episode, set.episodes.len());
    let ep = &set.episodes[a.episode];
    let env_cfg = EnvConfig { agents: cfg.env.agents, max_steps: cfg.env.max_steps, reward: cfg.env.reward };
    let mut env = Env::new(world.clone(), env_cfg)?;
    let mut obs = Observations::new(&world, cfg.env.agents, false);
    let mut neural = if a.sample {
        NeuralPolicy::sampling(policy.as_ref(), a.seed)
    } else {
        NeuralPolicy::new(policy.as_ref())
    };
    let mut actions = vec![Action::Stop; cfg.env.agents];
    let mut rewards = vec![0.0; cfg.env.agents];
    env.reset(ep, obs.view_mut());
    neural.begin_episode(&env);
    let mut paths: Vec<Vec<u32>> = env.agents().iter().map(|ag| vec![ag.pose.node]).collect();
    while !env.outcome().done() {
        neural.act(&env, &obs, &mut actions);
        env.step(&actions, obs.view_mut(), &mut rewards);
        for (path, ag) in paths.iter_mut().zip(env.agents()) {
            if path.last() != Some(&ag.pose.node) {
                path.push(ag.pose.node);
            }
        }
    }
    let overlay = Overlay { target: Some(ep.target), starts: ep.starts.clone(), paths };
    draw_map(env.scene(), &overlay, a.px_per_cell).save(&a.out)?;
    println!(
        "episode {} in {} ({}): {:?} after {} steps; map written to {}",
        a.episode,
        ep.scene,
        if a.training { "training episodes" } else { "fresh set" },
        env.outcome(),
        env.steps(),
        a.out.display()
    );
    Ok(())
}
