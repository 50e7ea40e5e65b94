//! The audio observation of every agent and step, with its caches: the
//! engine behind the simulator's [`Hearing`] seam.
//!
//! An observation is keyed by (scene, source node, listener node, heading,
//! sound, second): the **second** is the step index modulo the sound's
//! length in whole seconds, since the source loops one second per step.
//! Four bounded LRU caches, shared by every environment of the process,
//! hold finished spectrograms, the spectra of RIRs and the RIRs themselves
//! (both by scene, source, listener node and heading), and the spectra of
//! the source windows the convolution reads (by sound and second: they do
//! not depend on the listener); all report hit rates. A spectrogram miss
//! whose RIR spectrum is cached (the listener heard this RIR at another
//! second) costs one product and one inverse FFT before the STFT, instead
//! of a forward FFT more; the RIR cache is consulted on RIR-spectrum misses
//! only, where it saves the synthesis. Per-scene acoustics (room RT60s,
//! door jambs) are computed once per scene.

use std::sync::{Arc, Mutex, OnceLock};

use rustfft::num_complex::Complex;

use mastavn_sim::hearing::{CacheCounts, Emission, Hearing};
use mastavn_sim::nav::Pose;
use mastavn_sim::scene::Scene;

use crate::cache::{ByteLru, CacheStats};
use crate::convolve::Convolver;
use crate::paths::Propagation;
use crate::rir::{render, render_onto, tables, Rir, Tables};
use crate::scene::{propagate, SceneAcoustics};
use crate::spectrogram::{shape, Spectrogram};
use crate::synth::ears_for;
use crate::RirConfig;

/// Cache bounds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CacheConfig {
    /// Bytes of RIRs kept.
    pub rir_bytes: usize,
    /// Bytes of RIR spectra kept (8 bytes per FFT point: 560 KB at 44.1 kHz
    /// with 0.5 s RIRs, 3.2 times the RIR; 0 disables it).
    pub rir_spectrum_bytes: usize,
    /// Bytes of spectrograms kept.
    pub spectrogram_bytes: usize,
    /// Bytes of source-window spectra kept (one is 8 bytes per FFT point:
    /// 560 KB at 44.1 kHz, 197 KB at 16 kHz with 0.5 s RIRs).
    pub source_bytes: usize,
}

impl Default for CacheConfig {
    fn default() -> Self {
        CacheConfig {
            rir_bytes: 256 << 20,
            rir_spectrum_bytes: 256 << 20,
            spectrogram_bytes: 512 << 20,
            source_bytes: 128 << 20,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
struct RirKey {
    scene: u32,
    source: u32,
    node: u32,
    heading: u8,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
struct SpecKey {
    rir: RirKey,
    sound: u32,
    second: u32,
}

/// Reusable buffers of one observation computation.
struct Workspace {
    conv: Convolver,
    spec: Spectrogram,
    left: Vec<f32>,
    right: Vec<f32>,
    rir: Rir,
}

/// The acoustics engine: sounds, per-scene acoustics and caches.
pub struct Acoustics {
    cfg: RirConfig,
    sounds: Vec<Arc<[f32]>>,
    scenes: Vec<OnceLock<SceneAcoustics>>,
    tables: Arc<Tables>,
    rirs: ByteLru<RirKey, Rir>,
    /// RIR spectra (packed `left + j·right`) by RIR key.
    rir_spectra: ByteLru<RirKey, Vec<Complex<f32>>>,
    spectrograms: ByteLru<SpecKey, Vec<f32>>,
    /// Source-window spectra by (sound, second).
    sources: ByteLru<(u32, u32), Vec<Complex<f32>>>,
    pool: Mutex<Vec<Workspace>>,
    shape: [usize; 3],
}

impl Acoustics {
    /// An engine for `scenes` scenes playing `sounds` (mono, at the RIR
    /// sample rate, indexed by sound id).
    pub fn new(cfg: RirConfig, scenes: usize, sounds: Vec<Arc<[f32]>>, cache: CacheConfig) -> Acoustics {
        assert!(sounds.iter().all(|s| !s.is_empty()), "empty sound");
        let fs = cfg.sample_rate as usize;
        Acoustics {
            cfg,
            sounds,
            scenes: (0..scenes).map(|_| OnceLock::new()).collect(),
            tables: tables(cfg.sample_rate),
            rirs: ByteLru::new(cache.rir_bytes),
            rir_spectra: ByteLru::new(cache.rir_spectrum_bytes),
            spectrograms: ByteLru::new(cache.spectrogram_bytes),
            sources: ByteLru::new(cache.source_bytes),
            pool: Mutex::new(Vec::new()),
            shape: shape(fs, 2),
        }
    }

    /// The RIR settings.
    pub fn config(&self) -> &RirConfig {
        &self.cfg
    }

    /// Number of sounds.
    pub fn sounds(&self) -> usize {
        self.sounds.len()
    }

    /// Per-scene acoustics of scene `index`.
    pub fn scene_acoustics(&self, index: usize, scene: &Scene) -> &SceneAcoustics {
        self.scenes[index].get_or_init(|| SceneAcoustics::new(scene))
    }

    /// RIR and spectrogram cache counters.
    pub fn cache_stats(&self) -> (CacheStats, CacheStats) {
        (self.rirs.stats(), self.spectrograms.stats())
    }

    /// Source-window spectrum cache counters.
    pub fn source_cache_stats(&self) -> CacheStats {
        self.sources.stats()
    }

    /// RIR-spectrum cache counters.
    pub fn rir_spectrum_cache_stats(&self) -> CacheStats {
        self.rir_spectra.stats()
    }

    fn workspace(&self) -> Workspace {
        self.pool.lock().expect("pool lock").pop().unwrap_or_else(|| {
            let fs = self.cfg.sample_rate as usize;
            Workspace {
                conv: Convolver::new(fs, self.cfg.len()),
                spec: Spectrogram::new(),
                left: vec![0.0; fs],
                right: vec![0.0; fs],
                rir: Rir::zeros(self.cfg.sample_rate, 2, self.cfg.len()),
            }
        })
    }

    fn synthesise(&self, scene_index: usize, scene: &Scene, source: u32, listener: Pose, out: &mut Rir) {
        let prop = self.propagation(scene_index, scene, source, listener);
        render(&prop, ears_for(listener), &self.tables, out);
    }

    /// The paths and tail from `source` to `listener`.
    fn propagation(&self, scene_index: usize, scene: &Scene, source: u32, listener: Pose) -> Propagation {
        let sa = self.scene_acoustics(scene_index, scene);
        propagate(scene, sa, scene.node_position(source), scene.node_position(listener.node), &self.cfg)
    }

    /// The observation computed from scratch: RIR synthesis, convolution
    /// and spectrogram, no cache consulted or filled (the "cold" path).
    pub fn hear_uncached(&self, e: &Emission<'_>, listener: Pose, out: &mut [f32]) {
        let mut ws = self.workspace();
        self.synthesise(e.scene_index, e.scene, e.source, listener, &mut ws.rir);
        let second = self.second_of(e.sound, e.step);
        let Workspace { conv, spec, left, right, rir } = &mut ws;
        conv.second(&self.sounds[e.sound as usize], second as u64, rir, &mut [left, right]);
        spec.compute(&[left, right], out);
        self.pool.lock().expect("pool lock").push(ws);
    }

    fn second_of(&self, sound: u32, step: u32) -> u32 {
        let fs = self.cfg.sample_rate as usize;
        let secs = self.sounds[sound as usize].len().div_ceil(fs).max(1);
        step % secs as u32
    }

    /// The observation of `sound` at `step` through `rir`, the source window's spectrum
    /// from (and to) the cache.
    fn spectrogram_of(&self, ws: &mut Workspace, rir: RirSide<'_>, sound: u32, step: u32, out: &mut [f32]) {
        let second = self.second_of(sound, step);
        let Workspace { conv, spec, .. } = ws;
        let key = (sound, second);
        let x = self.sources.get(&key).unwrap_or_else(|| {
            let mut x = Vec::new();
            conv.source_spectrum(&self.sounds[sound as usize], second as u64, &mut x);
            let x = Arc::new(x);
            self.sources.insert(key, x.clone(), x.len() * std::mem::size_of::<Complex<f32>>());
            x
        });
        // The second read where the inverse FFT left it: the same bits as unpacking it
        // into two channels first (`hear_uncached`).
        let (y, scale) = match rir {
            RirSide::Rir(rir) => conv.packed_from_spectrum(&x, rir),
            RirSide::Spectrum(h) => conv.packed_from_spectra(&x, h),
        };
        spec.compute_packed(y, scale, out);
    }

    /// The RIR of `key` (heard by `listener`), from the cache or synthesised into it.
    fn rir(&self, key: RirKey, e: &Emission<'_>, listener: Pose) -> Arc<Rir> {
        self.rirs.get(&key).unwrap_or_else(|| {
            // Zeroed once, by the allocation.
            let mut r = Rir::zeros(self.cfg.sample_rate, 2, self.cfg.len());
            let prop = self.propagation(e.scene_index, e.scene, e.source, listener);
            render_onto(&prop, ears_for(listener), &self.tables, &mut r);
            let r = Arc::new(r);
            self.rirs.insert(key, r.clone(), r.bytes());
            r
        })
    }
}

/// What the convolution multiplies the source window's spectrum with.
enum RirSide<'a> {
    /// A two-channel RIR, transformed on the way.
    Rir(&'a Rir),
    /// A two-channel RIR's spectrum (see [`Convolver::rir_spectrum`]).
    Spectrum(&'a [Complex<f32>]),
}

impl Hearing for Acoustics {
    fn shape(&self) -> [usize; 3] {
        self.shape
    }

    fn hear(&self, e: &Emission<'_>, listener: Pose, out: &mut [f32]) {
        let (scene_index, source, sound, step) = (e.scene_index, e.source, e.sound, e.step);
        let rir_key = RirKey {
            scene: scene_index as u32,
            source,
            node: listener.node,
            heading: listener.heading.index() as u8,
        };
        let key = SpecKey { rir: rir_key, sound, second: self.second_of(sound, step) };
        if let Some(s) = self.spectrograms.get(&key) {
            out.copy_from_slice(&s);
            return;
        }
        let mut ws = self.workspace();
        if self.rir_spectra.capacity() == 0 {
            let rir = self.rir(rir_key, e, listener);
            self.spectrogram_of(&mut ws, RirSide::Rir(&rir), sound, step, out);
        } else {
            let h = self.rir_spectra.get(&rir_key).unwrap_or_else(|| {
                let rir = self.rir(rir_key, e, listener);
                let mut h = Vec::new();
                ws.conv.rir_spectrum(&rir, &mut h);
                let h = Arc::new(h);
                self.rir_spectra.insert(rir_key, h.clone(), h.len() * std::mem::size_of::<Complex<f32>>());
                h
            });
            self.spectrogram_of(&mut ws, RirSide::Spectrum(&h), sound, step, out);
        }
        self.pool.lock().expect("pool lock").push(ws);
        self.spectrograms.insert(key, Arc::new(out.to_vec()), out.len() * 4);
    }

    fn cache_counts(&self) -> Vec<CacheCounts> {
        let (rir, spec) = self.cache_stats();
        let (rir_spectrum, source) = (self.rir_spectrum_cache_stats(), self.source_cache_stats());
        [("spectrogram", spec), ("rir_spectrum", rir_spectrum), ("rir", rir), ("source_spectrum", source)]
            .map(|(name, s)| CacheCounts { name, hits: s.hits, misses: s.misses })
            .to_vec()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mastavn_sim::nav::Heading;
    use mastavn_sim::SceneSet;

    fn at(scene: &Scene, source: u32, step: u32) -> Emission<'_> {
        Emission { scene_index: 0, scene, source, sound: 0, step }
    }

    fn tone(fs: usize, f: f32, secs: usize) -> Arc<[f32]> {
        (0..fs * secs).map(|n| (2.0 * std::f32::consts::PI * f * n as f32 / fs as f32).sin() * 0.5).collect()
    }

    #[test]
    fn cached_and_uncached_observations_agree_and_are_deterministic() {
        let scene = SceneSet::Mp3dLike.generate(5);
        let cfg = RirConfig::for_rate(16_000);
        let eng = Acoustics::new(cfg, 1, vec![tone(16_000, 440.0, 3)], CacheConfig::default());
        assert_eq!(eng.shape(), [65, 26, 2]);
        let pose = Pose { node: 3, heading: Heading::from_index(1) };
        let n = eng.len();
        let (mut a, mut b, mut c) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        eng.hear(&at(&scene, 40, 4), pose, &mut a); // second 1 (4 mod 3)
        eng.hear(&at(&scene, 40, 1), pose, &mut b); // cached: same second
        eng.hear_uncached(&at(&scene, 40, 1), pose, &mut c);
        assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
        assert!(a.iter().zip(&c).all(|(x, y)| x.to_bits() == y.to_bits()));
        assert!(a.iter().all(|v| v.is_finite()) && a.iter().any(|&v| v > 0.0));
        let (rir, spec) = eng.cache_stats();
        assert_eq!((spec.hits, spec.misses, rir.misses), (1, 1, 1));
        // Another second of the same source reuses the RIR's spectrum (and so never
        // asks for the RIR), and still gets exactly the uncached observation.
        eng.hear(&at(&scene, 40, 2), pose, &mut a);
        eng.hear_uncached(&at(&scene, 40, 2), pose, &mut c);
        assert!(a.iter().zip(&c).all(|(x, y)| x.to_bits() == y.to_bits()));
        let (rir, _) = eng.cache_stats();
        let h = eng.rir_spectrum_cache_stats();
        assert_eq!((h.hits, h.misses, rir.hits, rir.misses), (1, 1, 0, 1));
        // Another listener hearing second 1 reuses its source spectrum, and
        // still gets exactly the uncached observation.
        let other = Pose { node: 9, heading: Heading::from_index(2) };
        let before = eng.source_cache_stats();
        eng.hear(&at(&scene, 40, 1), other, &mut a);
        eng.hear_uncached(&at(&scene, 40, 1), other, &mut c);
        assert!(a.iter().zip(&c).all(|(x, y)| x.to_bits() == y.to_bits()));
        let after = eng.source_cache_stats();
        assert_eq!((after.hits - before.hits, after.misses - before.misses), (1, 0));
        assert_eq!(after.entries, 2, "seconds 1 and 2 of the one sound");
    }

    #[test]
    fn without_a_rir_spectrum_cache_the_rir_cache_serves_and_the_bits_are_the_same() {
        let scene = SceneSet::ReplicaLike.generate(0);
        let cfg = RirConfig::for_rate(16_000);
        let sounds = vec![tone(16_000, 440.0, 3), tone(16_000, 1250.0, 2)];
        let with = Acoustics::new(cfg, 1, sounds.clone(), CacheConfig::default());
        let cache = CacheConfig { rir_spectrum_bytes: 0, ..CacheConfig::default() };
        let without = Acoustics::new(cfg, 1, sounds, cache);
        let n = with.len();
        let (mut a, mut b, mut c) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        // Two listeners, two sounds, seconds that wrap: every path of `hear` (spectrogram,
        // RIR-spectrum, RIR and source-spectrum hits and misses) against the uncached one.
        let poses = [
            Pose { node: 2, heading: Heading::from_index(0) },
            Pose { node: 7, heading: Heading::from_index(3) },
        ];
        for step in 0..5u32 {
            for (i, &pose) in poses.iter().enumerate() {
                let e = Emission {
                    scene_index: 0,
                    scene: &scene,
                    source: 30,
                    sound: (step + i as u32) % 2,
                    step,
                };
                with.hear(&e, pose, &mut a);
                without.hear(&e, pose, &mut b);
                with.hear_uncached(&e, pose, &mut c);
                assert!(a.iter().zip(&c).all(|(x, y)| x.to_bits() == y.to_bits()), "step {step} pose {i}");
                assert!(b.iter().zip(&c).all(|(x, y)| x.to_bits() == y.to_bits()), "step {step} pose {i}");
            }
        }
        let (rir, spec) = without.cache_stats();
        let h = without.rir_spectrum_cache_stats();
        assert_eq!((h.hits, h.misses, h.entries), (0, 0, 0), "a disabled cache is never asked");
        assert_eq!((rir.misses, rir.hits + rir.misses), (2, spec.misses));
        let (rir, spec_with) = with.cache_stats();
        let h = with.rir_spectrum_cache_stats();
        assert_eq!((h.misses, h.hits + h.misses, rir.hits, rir.misses), (2, spec_with.misses, 0, 2));
        assert_eq!(spec_with, spec, "the spectrogram cache sees the same lookups");
    }

    #[test]
    fn a_closer_source_sounds_louder() {
        let scene = SceneSet::ReplicaLike.generate(15); // room_0: one room
        let cfg = RirConfig::for_rate(44_100);
        let eng = Acoustics::new(cfg, 1, vec![tone(44_100, 1000.0, 2)], CacheConfig::default());
        let listener = Pose { node: 0, heading: Heading::from_index(0) };
        let n = eng.len();
        let (mut near, mut far) = (vec![0.0; n], vec![0.0; n]);
        let by_distance = {
            let mut v: Vec<u32> = (1..scene.num_nodes() as u32).collect();
            v.sort_by(|&a, &b| scene.euclidean_steps(0, a).total_cmp(&scene.euclidean_steps(0, b)));
            v
        };
        eng.hear(&at(&scene, by_distance[0], 0), listener, &mut near);
        eng.hear(&at(&scene, *by_distance.last().unwrap(), 0), listener, &mut far);
        let sum = |x: &[f32]| x.iter().sum::<f32>();
        assert!(sum(&near) > sum(&far), "{} vs {}", sum(&near), sum(&far));
    }
}
