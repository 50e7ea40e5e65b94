//! `mastavn bench sim`: simulator throughput on one core.
//!
//! - **warm**: environment shards stepped with random-walk actions, full
//!   observations (depth + binaural spectrogram) for every agent. A first
//!   pass fills the caches; the measured passes replay the same episodes and
//!   actions, so every observation is a cache hit (the hit rate is printed
//!   to show it).
//! - **cold**: observations computed from scratch: RIR synthesis, FFT
//!   convolution and spectrogram, no cache consulted, for random (scene,
//!   source, listener, heading, sound, step).
//! - **miss**: spectrogram misses by what the caches below held, timed in
//!   turns on random listeners (each heard with other sounds after a first,
//!   untimed one): the RIR's spectrum (one product and one inverse FFT, then
//!   the STFT), the RIR only (a forward FFT more, with the RIR-spectrum cache
//!   off), or nothing (the cold path above). In turns, so that the machine's
//!   drift weighs on all three alike.
//! - **stream** (only when named): the training stream of a config (`--config`,
//!   default the `replica` preset) from cold caches sized as the config sizes
//!   them: its environments on one core, fresh episodes from its split, the
//!   actions of a random-walk team (STOP on the target: an untrained team's
//!   stream) and then, on fresh caches, of the oracle (shortest paths: a
//!   trained team's). Per policy the agent-steps/s and each cache level's hit
//!   rate, over the whole window and over its second half (the caches fill
//!   within the first minutes: `--seconds 120` or more reads the steady state).
//!
//! The measuring is in `mastavn_acoustics::bench` (cold, miss) and `mastavn_run::bench`
//! (warm, stream); this command sets the cases up and prints.

use std::sync::Arc;

use anyhow::Result;
use serde::Serialize;

use mastavn_acoustics::bench::{cold, miss};
use mastavn_acoustics::hearing::{Acoustics, CacheConfig};
use mastavn_acoustics::RirConfig;
use mastavn_audio::SoundLibrary;
use mastavn_run::bench::{stream, warm, StreamPolicy};
use mastavn_run::config::TrainConfig;
use mastavn_run::shards::ShardConfig;
use mastavn_sim::set::SceneStore;
use mastavn_sim::{Camera, EnvConfig, EpisodeSpec, SceneSet, Sounds, Split, World};

use crate::cli::{BenchSimArgs, SimCase};

fn print(a: &BenchSimArgs, case: &impl Serialize) -> Result<()> {
    println!("{}", if a.json { serde_json::to_string(case)? } else { serde_json::to_string_pretty(case)? });
    Ok(())
}

pub fn run(a: BenchSimArgs) -> Result<()> {
    if a.case == Some(SimCase::Stream) {
        let cfg = TrainConfig::load(&a.config)?;
        for policy in [StreamPolicy::RandomWalk, StreamPolicy::Oracle] {
            print(&a, &stream(&cfg, &a.config, policy, a.seconds)?)?;
        }
        return Ok(());
    }
    let set: SceneSet = a.set.into();
    mastavn_sim::episode::check_agents(a.agents)?;
    let fs = set.sample_rate();
    let lib = SoundLibrary::procedural();
    let sounds: Vec<Arc<[f32]>> = (0..lib.len()).map(|id| lib.samples(id, fs).into()).collect();
    let cfg = RirConfig::for_rate(fs);
    let cache = CacheConfig {
        rir_bytes: 1 << 30,
        rir_spectrum_bytes: 1 << 30,
        spectrogram_bytes: 2 << 30,
        source_bytes: 1 << 30,
    };
    let engine = Arc::new(Acoustics::new(cfg, set.len(), sounds.clone(), cache));
    let world = World::with_hearing(SceneStore::new(set), Camera::default(), engine.clone())?;
    let shard_cfg = ShardConfig {
        envs: a.envs,
        first_env: 0,
        total_envs: a.envs,
        env: EnvConfig { agents: a.agents, ..EnvConfig::default() },
        episodes: EpisodeSpec { set, split: Split::Train, sounds: Sounds::Heard, seed: 0, agents: a.agents },
        rgb: false,
        scene_limit: 0,
        episode_limit: 0,
        // Per-core figures.
        threads: 1,
    };
    if a.case.is_none() || a.case == Some(SimCase::Warm) {
        print(&a, &warm(&world, &engine, shard_cfg, a.seconds)?)?;
    }
    if a.case.is_none() || a.case == Some(SimCase::Cold) {
        print(&a, &cold(&engine, world.store(), a.seconds))?;
    }
    if a.case.is_none() || a.case == Some(SimCase::Miss) {
        print(&a, &miss(world.store(), sounds, cache, a.seconds))?;
    }
    Ok(())
}
