//! A fixed amount of learner work for profiling and A/B timing: one segment of the
//! config's actor (collected once, with the initial weights), then `N` PPO updates on it
//! after one warm-up update. Prints the wall time and the agent-steps trained per second.
//!
//! ```bash
//! cargo build --release -p mastavn-learner --example learn_fixed
//! target/release/examples/learn_fixed 20 smoke
//! ```
//!
//! It tunes malloc as `mastavn` does ([`keep_freed_memory`]), so that its profile is the
//! binary's. Only interleaved runs compare two builds; the machine's speed drifts.

use std::time::Instant;

use mastavn_learner::train::learn;
use mastavn_run::build::{actor_collector, build_policy, build_world, obs_spec, Optimiser};
use mastavn_run::config::TrainConfig;
use mastavn_run::malloc::keep_freed_memory;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    keep_freed_memory();
    let mut args = std::env::args().skip(1);
    let updates: u64 = args.next().map(|s| s.parse()).transpose()?.unwrap_or(20);
    let config = args.next().unwrap_or_else(|| "smoke".into());
    let cfg = TrainConfig::load(&config)?;
    let world = build_world(&cfg, &[])?;
    let mut policy = build_policy(&cfg, obs_spec(&world))?;
    let mut collector = actor_collector(&cfg, &world, (0, 1), 1, policy.state_len())?;
    collector.collect(policy.as_ref())?;
    let segment = collector.segment();
    let mut opt = Optimiser::new(&cfg, policy.params());
    learn(&cfg, policy.as_mut(), &mut opt, segment, 0, u64::MAX)?; // warm-up
    let t = Instant::now();
    for u in 0..updates {
        learn(&cfg, policy.as_mut(), &mut opt, segment, u + 1, u64::MAX)?;
    }
    let s = t.elapsed().as_secs_f64();
    let steps = updates as f64 * (cfg.rollout_steps * cfg.env.envs * cfg.env.agents) as f64;
    println!("{updates} updates in {s:.3} s: {:.0} agent-steps/s", steps / s);
    Ok(())
}
