//! Throughput of environment shards on one core (`mastavn bench sim` prints it):
//!
//! - [`warm`]: shards stepped with random-walk actions, full observations (depth +
//!   binaural spectrogram) for every agent. A first pass fills the caches; the measured
//!   passes replay the same episodes and actions, so every observation is a cache hit
//!   (the hit rate is reported to show it).
//! - [`stream`]: the training stream of a config from cold caches sized as the config
//!   sizes them: its environments on one core, fresh episodes from its split, the actions
//!   of a random-walk team (STOP on the target: an untrained team's stream) or of the
//!   oracle (shortest paths: a trained team's). The agent-steps/s and each cache level's
//!   hit rate, over the whole window and over its second half (the caches fill within the
//!   first minutes: 120 s or more reads the steady state).

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Instant;

use serde::Serialize;

use mastavn_acoustics::hearing::Acoustics;
use mastavn_sim::hearing::{CacheCounts, Hearing};
use mastavn_sim::rng::{Random, Rng};
use mastavn_sim::{Action, World};

use crate::build::{actor_shards, build_world};
use crate::config::TrainConfig;
use crate::error::TrainError;
use crate::shards::{ShardConfig, Shards};

/// The actions of a random-walk team into `out`: a random move or turn, STOP on the target.
pub fn random_walk(shards: &Shards, rng: &mut Rng, out: &mut Vec<Action>) {
    out.clear();
    for env in shards.envs() {
        for a in env.agents() {
            out.push(if a.pose.node == env.goal().target() {
                Action::Stop
            } else {
                Action::from_index(1 + rng.below(3))
            });
        }
    }
}

/// What [`warm`] measured.
#[derive(Clone, Debug, Serialize)]
pub struct WarmBench {
    /// "sim".
    pub bench: &'static str,
    /// "warm".
    pub case: &'static str,
    /// The scene set.
    pub set: &'static str,
    /// Its sample rate, Hz.
    pub sample_rate: u32,
    /// Environments.
    pub envs: usize,
    /// Agents per environment.
    pub agents: usize,
    /// What an agent observes.
    pub observation: String,
    /// Agent-steps measured.
    pub agent_steps: u64,
    /// Wall time, seconds.
    pub seconds: f64,
    /// Agent-steps per second.
    pub agent_steps_per_s_per_core: f64,
    /// Spectrogram cache hit rate over the measured passes.
    pub spectrogram_hit_rate: f64,
    /// The spectrogram cache's size at the end, MB.
    pub spectrogram_cache_mb: f64,
}

/// Steps shards of `shard_cfg` on `world` (hearing through `engine`) along 200 random-walk
/// steps once, then replays them for `seconds`.
pub fn warm(
    world: &Arc<World>,
    engine: &Acoustics,
    shard_cfg: ShardConfig,
    seconds: f64,
) -> Result<WarmBench, TrainError> {
    let set = world.set();
    let fill_steps = 200usize;
    let mut rng = Rng::new(1);
    let mut actions = Vec::new();
    let mut script = Vec::with_capacity(fill_steps);
    let mut shards = Shards::new(world.clone(), shard_cfg)?;
    for _ in 0..fill_steps {
        random_walk(&shards, &mut rng, &mut actions);
        script.push(actions.clone());
        shards.step(&actions)?;
    }
    let before = engine.cache_stats().1;
    let start = Instant::now();
    let mut agent_steps = 0u64;
    while start.elapsed().as_secs_f64() < seconds {
        let mut shards = Shards::new(world.clone(), shard_cfg)?;
        for acts in &script {
            shards.step(acts)?;
        }
        agent_steps += (script.len() * shard_cfg.envs * shard_cfg.env.agents) as u64;
    }
    let elapsed = start.elapsed().as_secs_f64();
    let after = engine.cache_stats().1;
    let lookups = (after.hits + after.misses) - (before.hits + before.misses);
    Ok(WarmBench {
        bench: "sim",
        case: "warm",
        set: set.name(),
        sample_rate: set.sample_rate(),
        envs: shard_cfg.envs,
        agents: shard_cfg.env.agents,
        observation: format!(
            "depth {}x{} + spectrogram {:?}",
            world.camera().width,
            world.camera().height,
            engine.shape()
        ),
        agent_steps,
        seconds: elapsed,
        agent_steps_per_s_per_core: agent_steps as f64 / elapsed,
        spectrogram_hit_rate: (after.hits - before.hits) as f64 / lookups.max(1) as f64,
        spectrogram_cache_mb: after.bytes as f64 / 1e6,
    })
}

/// Whose actions drive the [`stream`] case.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StreamPolicy {
    /// A random-walk team (an untrained team's stream).
    RandomWalk,
    /// The oracle (a trained team's stream).
    Oracle,
}

impl StreamPolicy {
    /// The name reports use.
    pub fn name(self) -> &'static str {
        match self {
            StreamPolicy::RandomWalk => "random-walk",
            StreamPolicy::Oracle => "oracle",
        }
    }
}

/// Cache sizes of a [`stream`] run, MB.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct CacheMb {
    /// RIRs.
    pub rir: usize,
    /// RIR spectra.
    pub rir_spectrum: usize,
    /// Spectrograms.
    pub spectrogram: usize,
    /// Source-window spectra.
    pub source_spectrum: usize,
}

/// What [`stream`] measured.
#[derive(Clone, Debug, Serialize)]
pub struct StreamBench {
    /// "sim".
    pub bench: &'static str,
    /// "stream".
    pub case: &'static str,
    /// The config, as named.
    pub config: String,
    /// Whose actions.
    pub policy: &'static str,
    /// The scene set.
    pub set: &'static str,
    /// Its sample rate, Hz.
    pub sample_rate: u32,
    /// Environments.
    pub envs: usize,
    /// Agents per environment.
    pub agents: usize,
    /// The caches' sizes.
    pub cache_mb: CacheMb,
    /// Wall time, seconds.
    pub seconds: f64,
    /// Agent-steps taken (every agent slot, as an actor's segment counts them).
    pub agent_steps: u64,
    /// Episodes that ended.
    pub episodes_ended: u64,
    /// Agent-steps per second.
    pub agent_steps_per_s_per_core: f64,
    /// Each cache level's hit rate over the window.
    pub hit_rates: BTreeMap<String, f64>,
    /// Agent-steps per second over the second half.
    pub second_half_agent_steps_per_s_per_core: f64,
    /// Each cache level's hit rate over the second half.
    pub second_half_hit_rates: BTreeMap<String, f64>,
}

/// Each cache level's hit rate between two snapshots of its counters.
fn hit_rates_between(before: &[CacheCounts], after: &[CacheCounts]) -> BTreeMap<String, f64> {
    before
        .iter()
        .zip(after)
        .map(|(b, a)| {
            let d = CacheCounts { name: a.name, hits: a.hits - b.hits, misses: a.misses - b.misses };
            (a.name.to_string(), d.hit_rate())
        })
        .collect()
}

/// Steps the training stream of `cfg` (named `name`) as actor 0 of one on one thread, with
/// `policy`'s actions, for `seconds`.
pub fn stream(
    cfg: &TrainConfig,
    name: &str,
    policy: StreamPolicy,
    seconds: f64,
) -> Result<StreamBench, TrainError> {
    let world = build_world(cfg, &[])?;
    let hearing = world.hearing().cloned().expect("build_world gives the world its hearing");
    let mut shards = Shards::new(world.clone(), actor_shards(cfg, (0, 1), 1))?;
    let mut rng = Rng::new(4);
    let mut actions = Vec::new();
    let counts = || hearing.cache_counts();
    let (start_counts, start) = (counts(), Instant::now());
    let mut half: Option<(Vec<CacheCounts>, Instant, u64)> = None;
    let (mut agent_steps, mut episodes) = (0u64, 0u64);
    while start.elapsed().as_secs_f64() < seconds {
        if half.is_none() && start.elapsed().as_secs_f64() >= seconds / 2.0 {
            half = Some((counts(), Instant::now(), agent_steps));
        }
        match policy {
            StreamPolicy::RandomWalk => random_walk(&shards, &mut rng, &mut actions),
            StreamPolicy::Oracle => {
                actions.clear();
                for env in shards.envs() {
                    actions
                        .extend(env.agents().iter().map(|ag| env.goal().best_action(env.scene(), ag.pose)));
                }
            }
        }
        agent_steps += actions.len() as u64;
        episodes += shards.step(&actions)?.finished.len() as u64;
    }
    let (end_counts, end) = (counts(), Instant::now());
    let elapsed = (end - start).as_secs_f64();
    let (half_counts, half_start, half_steps) = half.unwrap_or_else(|| (start_counts.clone(), start, 0));
    let half_seconds = (end - half_start).as_secs_f64();
    Ok(StreamBench {
        bench: "sim",
        case: "stream",
        config: name.to_string(),
        policy: policy.name(),
        set: world.set().name(),
        sample_rate: world.set().sample_rate(),
        envs: cfg.env.envs,
        agents: cfg.env.agents,
        cache_mb: CacheMb {
            rir: cfg.audio.rir_cache_mb,
            rir_spectrum: cfg.audio.rir_spectrum_cache_mb,
            spectrogram: cfg.audio.spectrogram_cache_mb,
            source_spectrum: cfg.audio.source_cache_mb,
        },
        seconds: elapsed,
        agent_steps,
        episodes_ended: episodes,
        agent_steps_per_s_per_core: agent_steps as f64 / elapsed,
        hit_rates: hit_rates_between(&start_counts, &end_counts),
        second_half_agent_steps_per_s_per_core: (agent_steps - half_steps) as f64 / half_seconds.max(1e-9),
        second_half_hit_rates: hit_rates_between(&half_counts, &end_counts),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A tiny config's stream: agent-steps counted per agent slot, every cache level
    /// reported, the oracle ending episodes.
    #[test]
    fn stream_counts_agent_steps_and_every_cache_level() {
        let text = "[env]\nset = \"mp3d-like\"\nscenes = 1\nenvs = 2\nimage_size = 16\nmax_steps = 20\n";
        let cfg = TrainConfig::parse(text, "test").unwrap();
        let b = stream(&cfg, "test", StreamPolicy::Oracle, 0.3).unwrap();
        assert!(b.agent_steps > 0 && b.agent_steps.is_multiple_of(4), "{b:?}");
        assert!(b.episodes_ended > 0, "the oracle finishes episodes: {b:?}");
        assert_eq!(b.hit_rates.len(), b.second_half_hit_rates.len());
        assert!(b.hit_rates.contains_key("spectrogram"), "{:?}", b.hit_rates.keys());
        assert!(b.hit_rates.values().all(|r| (0.0..=1.0).contains(r)));
    }
}
