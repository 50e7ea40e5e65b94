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

use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result};
use serde_json::json;

use mastavn_acoustics::hearing::{Acoustics, CacheConfig};
use mastavn_acoustics::RirConfig;
use mastavn_audio::SoundLibrary;
use mastavn_run::build::{actor_shards, build_world};
use mastavn_run::config::TrainConfig;
use mastavn_run::shards::{ShardConfig, Shards};
use mastavn_sim::hearing::{CacheCounts, Emission, Hearing};
use mastavn_sim::rng::Rng;
use mastavn_sim::set::SceneStore;
use mastavn_sim::{Action, Camera, EnvConfig, EpisodeSpec, Heading, Pose, SceneSet, Sounds, Split, World};

use crate::cli::{BenchSimArgs, SimCase};

fn random_walk(shards: &Shards, rng: &mut Rng, out: &mut Vec<Action>) {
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

pub fn run(a: BenchSimArgs) -> Result<()> {
    if a.case == Some(SimCase::Stream) {
        for policy in [StreamPolicy::RandomWalk, StreamPolicy::Oracle] {
            let case = stream(&a, policy)?;
            println!("{}", if a.json { case.to_string() } else { serde_json::to_string_pretty(&case)? });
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

    let mut cases = Vec::new();
    if a.case.is_none() || a.case == Some(SimCase::Warm) {
        cases.push(warm(&a, &world, &engine, shard_cfg)?);
    }
    if a.case.is_none() || a.case == Some(SimCase::Cold) {
        cases.push(cold(&a, &world, &engine));
    }
    if a.case.is_none() || a.case == Some(SimCase::Miss) {
        cases.push(miss(&a, &world, sounds, cache)?);
    }
    for case in cases {
        if a.json {
            println!("{case}");
        } else {
            println!("{}", serde_json::to_string_pretty(&case)?);
        }
    }
    Ok(())
}

fn warm(
    a: &BenchSimArgs,
    world: &Arc<World>,
    engine: &Acoustics,
    shard_cfg: ShardConfig,
) -> Result<serde_json::Value> {
    let set = world.set();
    let fs = set.sample_rate();
    // Fill the caches along one action sequence, then replay it.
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
    while start.elapsed().as_secs_f64() < a.seconds {
        let mut shards = Shards::new(world.clone(), shard_cfg)?;
        for acts in &script {
            shards.step(acts)?;
        }
        agent_steps += (script.len() * a.envs * a.agents) as u64;
    }
    let elapsed = start.elapsed().as_secs_f64();
    let after = engine.cache_stats().1;
    let lookups = (after.hits + after.misses) - (before.hits + before.misses);
    let hit_rate = (after.hits - before.hits) as f64 / lookups.max(1) as f64;
    Ok(json!({
        "bench": "sim",
        "case": "warm",
        "set": set.name(),
        "sample_rate": fs,
        "envs": a.envs,
        "agents": a.agents,
        "observation": format!("depth {}x{} + spectrogram {:?}", world.camera().width, world.camera().height, engine.shape()),
        "agent_steps": agent_steps,
        "seconds": elapsed,
        "agent_steps_per_s_per_core": agent_steps as f64 / elapsed,
        "spectrogram_hit_rate": hit_rate,
        "spectrogram_cache_mb": after.bytes as f64 / 1e6,
    }))
}

fn cold(a: &BenchSimArgs, world: &World, engine: &Acoustics) -> serde_json::Value {
    let set = world.set();
    let fs = set.sample_rate();
    let cfg = engine.config();
    let scenes = set.scenes_in(Split::Train);
    let store = world.store();
    let mut out = vec![0.0; engine.len()];
    let mut rng = Rng::new(2);
    let start = Instant::now();
    let mut count = 0u64;
    while start.elapsed().as_secs_f64() < a.seconds {
        let index = *rng.pick(&scenes);
        let scene = store.get(index);
        let n = scene.num_nodes();
        let emission = Emission {
            scene_index: index,
            scene,
            source: rng.below(n) as u32,
            sound: rng.below(73) as u32,
            step: rng.below(10) as u32,
        };
        let pose = Pose { node: rng.below(n) as u32, heading: Heading::from_index(rng.below(4)) };
        engine.hear_uncached(&emission, pose, &mut out);
        count += 1;
    }
    let elapsed = start.elapsed().as_secs_f64();
    json!({
        "bench": "sim",
        "case": "cold",
        "set": set.name(),
        "sample_rate": fs,
        "rir_seconds": cfg.seconds,
        "image_order": cfg.max_order,
        "observations": count,
        "seconds": elapsed,
        "cold_obs_per_s_per_core": count as f64 / elapsed,
    })
}

/// Sounds per listener in [`miss`]: the first untimed, the others timed.
const MISS_SOUNDS: usize = 6;

fn miss(
    a: &BenchSimArgs,
    world: &World,
    sounds: Vec<Arc<[f32]>>,
    cache: CacheConfig,
) -> Result<serde_json::Value> {
    let set = world.set();
    let fs = set.sample_rate();
    let cfg = RirConfig::for_rate(fs);
    let spectra = Acoustics::new(cfg, set.len(), sounds.clone(), cache);
    let rirs = Acoustics::new(cfg, set.len(), sounds, CacheConfig { rir_spectrum_bytes: 0, ..cache });
    let scenes = set.scenes_in(Split::Train);
    let store = world.store();
    let mut out = vec![0.0; spectra.len()];
    // Every sound's source-window spectrum first, so that no timed call computes one.
    let first = store.get(scenes[0]);
    let anywhere = Pose { node: 0, heading: Heading::from_index(0) };
    for engine in [&spectra, &rirs] {
        for sound in 0..engine.sounds() as u32 {
            engine.hear(
                &Emission { scene_index: scenes[0], scene: first, source: 1, sound, step: 0 },
                anywhere,
                &mut out,
            );
        }
    }
    let mut rng = Rng::new(3);
    let mut seconds = [0.0f64; 3];
    let mut count = 0u64;
    let start = Instant::now();
    while start.elapsed().as_secs_f64() < 3.0 * a.seconds {
        let index = *rng.pick(&scenes);
        let scene = store.get(index);
        let n = scene.num_nodes();
        let source = rng.below(n) as u32;
        let pose = Pose { node: rng.below(n) as u32, heading: Heading::from_index(rng.below(4)) };
        let mut sounds = Vec::with_capacity(MISS_SOUNDS);
        while sounds.len() < MISS_SOUNDS {
            let s = rng.below(spectra.sounds()) as u32;
            if !sounds.contains(&s) {
                sounds.push(s);
            }
        }
        let at = |sound| Emission { scene_index: index, scene, source, sound, step: 0 };
        // The RIR (and its spectrum) of this listener, untimed.
        spectra.hear(&at(sounds[0]), pose, &mut out);
        rirs.hear(&at(sounds[0]), pose, &mut out);
        for &sound in &sounds[1..] {
            let t = Instant::now();
            spectra.hear(&at(sound), pose, &mut out);
            let t1 = Instant::now();
            rirs.hear(&at(sound), pose, &mut out);
            let t2 = Instant::now();
            spectra.hear_uncached(&at(sound), pose, &mut out);
            let t3 = Instant::now();
            for (s, d) in seconds.iter_mut().zip([t1 - t, t2 - t1, t3 - t2]) {
                *s += d.as_secs_f64();
            }
            count += 1;
        }
    }
    // What the caches saw: the timed calls missed the spectrogram cache (a repeated
    // listener and sound would hit it and count here) and hit the level below.
    let (_, spec) = spectra.cache_stats();
    let h = spectra.rir_spectrum_cache_stats();
    let (rir, _) = rirs.cache_stats();
    let rate = |s: f64| count as f64 / s.max(1e-9);
    Ok(json!({
        "bench": "sim",
        "case": "miss",
        "set": set.name(),
        "sample_rate": fs,
        "observations_per_path": count,
        "rir_spectrum_hit_obs_per_s_per_core": rate(seconds[0]),
        "rir_hit_obs_per_s_per_core": rate(seconds[1]),
        "cold_obs_per_s_per_core": rate(seconds[2]),
        "spectrogram_hits": spec.hits,
        "rir_spectrum_hits": h.hits,
        "rir_hits_without_rir_spectra": rir.hits,
    }))
}

/// Whose actions drive the [`stream`] case.
#[derive(Clone, Copy)]
enum StreamPolicy {
    RandomWalk,
    Oracle,
}

impl StreamPolicy {
    fn name(self) -> &'static str {
        match self {
            StreamPolicy::RandomWalk => "random-walk",
            StreamPolicy::Oracle => "oracle",
        }
    }
}

/// Each cache level's hit rate between two snapshots of its counters.
fn hit_rates_between(
    before: &[CacheCounts],
    after: &[CacheCounts],
) -> serde_json::Map<String, serde_json::Value> {
    before
        .iter()
        .zip(after)
        .map(|(b, a)| {
            let d = CacheCounts { name: a.name, hits: a.hits - b.hits, misses: a.misses - b.misses };
            (a.name.to_string(), json!(d.hit_rate()))
        })
        .collect()
}

fn stream(a: &BenchSimArgs, policy: StreamPolicy) -> Result<serde_json::Value> {
    let cfg = TrainConfig::load(&a.config)?;
    let world = build_world(&cfg, &[])?;
    let hearing = world.hearing().context("the stream case needs a world with hearing")?.clone();
    // Actor 0 of one, on one thread: per-core figures.
    let mut shards = Shards::new(world.clone(), actor_shards(&cfg, (0, 1), 1))?;
    let mut rng = Rng::new(4);
    let mut actions = Vec::new();
    let counts = || hearing.cache_counts();
    let (start_counts, start) = (counts(), Instant::now());
    let mut half: Option<(Vec<CacheCounts>, Instant, u64)> = None;
    let (mut agent_steps, mut episodes) = (0u64, 0u64);
    while start.elapsed().as_secs_f64() < a.seconds {
        if half.is_none() && start.elapsed().as_secs_f64() >= a.seconds / 2.0 {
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
        // Every agent slot counts, as an actor's segment counts them.
        agent_steps += actions.len() as u64;
        episodes += shards.step(&actions)?.finished.len() as u64;
    }
    let (end_counts, end) = (counts(), Instant::now());
    let elapsed = (end - start).as_secs_f64();
    let (half_counts, half_start, half_steps) = half.unwrap_or_else(|| (start_counts.clone(), start, 0));
    let half_seconds = (end - half_start).as_secs_f64();
    Ok(json!({
        "bench": "sim",
        "case": "stream",
        "config": a.config,
        "policy": policy.name(),
        "set": world.set().name(),
        "sample_rate": world.set().sample_rate(),
        "envs": cfg.env.envs,
        "agents": cfg.env.agents,
        "cache_mb": {
            "rir": cfg.audio.rir_cache_mb,
            "rir_spectrum": cfg.audio.rir_spectrum_cache_mb,
            "spectrogram": cfg.audio.spectrogram_cache_mb,
            "source_spectrum": cfg.audio.source_cache_mb,
        },
        "seconds": elapsed,
        "agent_steps": agent_steps,
        "episodes_ended": episodes,
        "agent_steps_per_s_per_core": agent_steps as f64 / elapsed,
        "hit_rates": hit_rates_between(&start_counts, &end_counts),
        "second_half_agent_steps_per_s_per_core": (agent_steps - half_steps) as f64 / half_seconds.max(1e-9),
        "second_half_hit_rates": hit_rates_between(&half_counts, &end_counts),
    }))
}
