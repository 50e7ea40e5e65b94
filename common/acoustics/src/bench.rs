//! Throughput of the observation path on one core (`mastavn bench sim` prints it):
//!
//! - [`cold`]: observations computed from scratch (RIR synthesis, FFT convolution and
//!   spectrogram, no cache consulted) for random (scene, source, listener, heading, sound,
//!   step) of a split;
//! - [`miss`]: spectrogram misses by what the caches below held, timed in turns on random
//!   listeners (each heard with other sounds after a first, untimed one): the RIR's
//!   spectrum (one product and one inverse FFT, then the STFT), the RIR only (a forward FFT
//!   more, with the RIR-spectrum cache off), or nothing (the cold path). In turns, so that
//!   the machine's drift weighs on all three alike.

use std::sync::Arc;
use std::time::Instant;

use serde::Serialize;

use mastavn_sim::episode::SOUND_SPLITS;
use mastavn_sim::hearing::{Emission, Hearing};
use mastavn_sim::rng::{Random, Rng};
use mastavn_sim::set::SceneStore;
use mastavn_sim::{Heading, Pose, Split};

use crate::hearing::{Acoustics, CacheConfig};
use crate::RirConfig;

/// What [`cold`] measured.
#[derive(Clone, Debug, Serialize)]
pub struct ColdBench {
    /// "sim".
    pub bench: &'static str,
    /// "cold".
    pub case: &'static str,
    /// The scene set.
    pub set: &'static str,
    /// Its sample rate, Hz.
    pub sample_rate: u32,
    /// RIR length, seconds.
    pub rir_seconds: f32,
    /// Image-source order.
    pub image_order: u32,
    /// Observations computed.
    pub observations: u64,
    /// Wall time, seconds.
    pub seconds: f64,
    /// Observations per second.
    pub cold_obs_per_s_per_core: f64,
}

/// A random emission of a training sound and a listener on one of `scenes` of `store`.
fn draw<'s>(rng: &mut Rng, store: &'s SceneStore, scenes: &[usize]) -> (Emission<'s>, Pose) {
    let (split, heard) = &SOUND_SPLITS[0];
    debug_assert_eq!(*split, Split::Train);
    let index = *rng.pick(scenes);
    let scene = store.get(index);
    let n = scene.num_nodes();
    let emission = Emission {
        scene_index: index,
        scene,
        source: rng.below(n) as u32,
        sound: heard.start + rng.below(heard.len()) as u32,
        step: rng.below(10) as u32,
    };
    (emission, Pose { node: rng.below(n) as u32, heading: Heading::from_index(rng.below(4)) })
}

/// Computes observations of `engine` from scratch for `seconds`, on the train split of
/// `store`'s set with its sounds.
pub fn cold(engine: &Acoustics, store: &SceneStore, seconds: f64) -> ColdBench {
    let set = store.set();
    let scenes = set.scenes_in(Split::Train);
    let mut out = vec![0.0; engine.len()];
    let mut rng = Rng::new(2);
    let start = Instant::now();
    let mut count = 0u64;
    while start.elapsed().as_secs_f64() < seconds {
        let (emission, pose) = draw(&mut rng, store, &scenes);
        engine.hear_uncached(&emission, pose, &mut out);
        count += 1;
    }
    let elapsed = start.elapsed().as_secs_f64();
    let cfg = engine.config();
    ColdBench {
        bench: "sim",
        case: "cold",
        set: set.name(),
        sample_rate: set.sample_rate(),
        rir_seconds: cfg.seconds,
        image_order: cfg.max_order,
        observations: count,
        seconds: elapsed,
        cold_obs_per_s_per_core: count as f64 / elapsed,
    }
}

/// What [`miss`] measured.
#[derive(Clone, Debug, Serialize)]
pub struct MissBench {
    /// "sim".
    pub bench: &'static str,
    /// "miss".
    pub case: &'static str,
    /// The scene set.
    pub set: &'static str,
    /// Its sample rate, Hz.
    pub sample_rate: u32,
    /// Timed observations per path.
    pub observations_per_path: u64,
    /// Spectrogram misses whose RIR spectrum was cached, per second.
    pub rir_spectrum_hit_obs_per_s_per_core: f64,
    /// Spectrogram misses whose RIR (not its spectrum) was cached, per second.
    pub rir_hit_obs_per_s_per_core: f64,
    /// Observations from scratch, per second.
    pub cold_obs_per_s_per_core: f64,
    /// Spectrogram cache hits among the timed calls (a repeated listener and sound).
    pub spectrogram_hits: u64,
    /// RIR-spectrum cache hits.
    pub rir_spectrum_hits: u64,
    /// RIR cache hits of the engine without RIR spectra.
    pub rir_hits_without_rir_spectra: u64,
}

/// Sounds per listener in [`miss`]: the first untimed, the others timed.
const MISS_SOUNDS: usize = 6;

/// Times the three miss paths in turns for about `3 × seconds` on the train split of
/// `store`'s set, with engines over `sounds` and caches of `cache`'s sizes.
pub fn miss(store: &SceneStore, sounds: Vec<Arc<[f32]>>, cache: CacheConfig, seconds: f64) -> MissBench {
    let set = store.set();
    let cfg = RirConfig::for_rate(set.sample_rate());
    let spectra = Acoustics::new(cfg, set.len(), sounds.clone(), cache);
    let rirs = Acoustics::new(cfg, set.len(), sounds, CacheConfig { rir_spectrum_bytes: 0, ..cache });
    assert!(spectra.sounds() >= MISS_SOUNDS, "the miss case hears each listener with {MISS_SOUNDS} sounds");
    let scenes = set.scenes_in(Split::Train);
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
    let mut timed = [0.0f64; 3];
    let mut count = 0u64;
    let start = Instant::now();
    while start.elapsed().as_secs_f64() < 3.0 * seconds {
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
            for (s, d) in timed.iter_mut().zip([t1 - t, t2 - t1, t3 - t2]) {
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
    MissBench {
        bench: "sim",
        case: "miss",
        set: set.name(),
        sample_rate: set.sample_rate(),
        observations_per_path: count,
        rir_spectrum_hit_obs_per_s_per_core: rate(timed[0]),
        rir_hit_obs_per_s_per_core: rate(timed[1]),
        cold_obs_per_s_per_core: rate(timed[2]),
        spectrogram_hits: spec.hits,
        rir_spectrum_hits: h.hits,
        rir_hits_without_rir_spectra: rir.hits,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mastavn_sim::SceneSet;

    fn engine_parts() -> (SceneStore, Vec<Arc<[f32]>>, CacheConfig) {
        let set = SceneSet::Mp3dLike;
        // Short noise bursts stand in for the library (the case needs six).
        let sounds = (0..MISS_SOUNDS as u32)
            .map(|k| {
                (0..set.sample_rate() as usize)
                    .map(|i| ((i as u32 * (7 + k)) % 13) as f32 / 13.0 - 0.5)
                    .collect()
            })
            .collect();
        let cache = CacheConfig {
            rir_bytes: 64 << 20,
            rir_spectrum_bytes: 64 << 20,
            spectrogram_bytes: 64 << 20,
            source_bytes: 64 << 20,
        };
        (SceneStore::new(set), sounds, cache)
    }

    /// The miss case times every path on the same observations; none of the timed calls
    /// finds its spectrogram cached, and each finds the level below it (as do the sounds
    /// after the first of the untimed warm-up at one pose).
    #[test]
    fn miss_times_the_three_paths_on_the_same_observations() {
        let (store, sounds, cache) = engine_parts();
        let b = miss(&store, sounds, cache, 0.05);
        assert!(b.observations_per_path > 0, "{b:?}");
        for rate in
            [b.rir_spectrum_hit_obs_per_s_per_core, b.rir_hit_obs_per_s_per_core, b.cold_obs_per_s_per_core]
        {
            assert!(rate.is_finite() && rate > 0.0, "{b:?}");
        }
        assert_eq!(b.spectrogram_hits, 0, "{b:?}");
        let warm_up = MISS_SOUNDS as u64 - 1;
        assert_eq!(b.rir_spectrum_hits, b.observations_per_path + warm_up, "{b:?}");
        assert_eq!(b.rir_hits_without_rir_spectra, b.observations_per_path + warm_up, "{b:?}");
    }
}
