//! The audio observation of every agent and step, with its caches: the
//! engine behind the simulator's [`Hearing`] seam.
//!
//! An observation is keyed by (scene, source node, listener node, heading,
//! sound, second): the **second** is the step index modulo the sound's
//! length in whole seconds, since the source loops one second per step.
//! Three bounded LRU caches, shared by every environment of the process,
//! hold RIRs (by scene, source, listener node and heading), finished
//! spectrograms, and the spectra of the source windows the convolution
//! reads (by sound and second: they do not depend on the listener); all
//! report hit rates. Per-scene acoustics (room RT60s,
//! door jambs) are computed once per scene.

use std::sync::{Arc, Mutex, OnceLock};

use rustfft::num_complex::Complex;

use mastavn_sim::hearing::{CacheCounts, Emission, Hearing};
use mastavn_sim::nav::Pose;
use mastavn_sim::scene::Scene;

use crate::cache::{ByteLru, CacheStats};
use crate::convolve::Convolver;
use crate::rir::{render, tables, Rir, Tables};
use crate::scene::{propagate, SceneAcoustics};
use crate::spectrogram::{shape, Spectrogram};
use crate::synth::ears_for;
use crate::RirConfig;

/// Cache bounds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CacheConfig {
    /// Bytes of RIRs kept.
    pub rir_bytes: usize,
    /// Bytes of spectrograms kept.
    pub spectrogram_bytes: usize,
    /// Bytes of source-window spectra kept (one is 8 bytes per FFT point:
    /// 560 KB at 44.1 kHz, 197 KB at 16 kHz with 0.5 s RIRs).
    pub source_bytes: usize,
}

impl Default for CacheConfig {
    fn default() -> Self {
        CacheConfig { rir_bytes: 256 << 20, spectrogram_bytes: 512 << 20, source_bytes: 128 << 20 }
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
        let sa = self.scene_acoustics(scene_index, scene);
        let prop =
            propagate(scene, sa, scene.node_position(source), scene.node_position(listener.node), &self.cfg);
        render(&prop, ears_for(listener), &self.tables, out);
    }

    /// The observation computed from scratch: RIR synthesis, convolution
    /// and spectrogram, no cache consulted or filled (the "cold" path).
    pub fn hear_uncached(&self, e: &Emission<'_>, listener: Pose, out: &mut [f32]) {
        let mut ws = self.workspace();
        let mut rir = std::mem::replace(&mut ws.rir, Rir::zeros(self.cfg.sample_rate, 2, 0));
        self.synthesise(e.scene_index, e.scene, e.source, listener, &mut rir);
        self.spectrogram_of(&mut ws, &rir, e.sound, e.step, false, out);
        ws.rir = rir;
        self.pool.lock().expect("pool lock").push(ws);
    }

    fn second_of(&self, sound: u32, step: u32) -> u32 {
        let fs = self.cfg.sample_rate as usize;
        let secs = self.sounds[sound as usize].len().div_ceil(fs).max(1);
        step % secs as u32
    }

    /// The observation of `sound` at `step` through `rir`; with `cached`,
    /// the source window's spectrum comes from (and goes to) the cache.
    fn spectrogram_of(
        &self,
        ws: &mut Workspace,
        rir: &Rir,
        sound: u32,
        step: u32,
        cached: bool,
        out: &mut [f32],
    ) {
        let second = self.second_of(sound, step);
        let src = &self.sounds[sound as usize];
        let Workspace { conv, spec, left, right, .. } = ws;
        let outs = &mut [left.as_mut_slice(), right.as_mut_slice()];
        if cached {
            let key = (sound, second);
            let x = self.sources.get(&key).unwrap_or_else(|| {
                let mut x = Vec::new();
                conv.source_spectrum(src, second as u64, &mut x);
                let x = Arc::new(x);
                self.sources.insert(key, x.clone(), x.len() * std::mem::size_of::<Complex<f32>>());
                x
            });
            conv.second_from_spectrum(&x, rir, outs);
        } else {
            conv.second(src, second as u64, rir, outs);
        }
        spec.compute(&[left, right], out);
    }
}

impl Hearing for Acoustics {
    fn shape(&self) -> [usize; 3] {
        self.shape
    }

    fn hear(&self, e: &Emission<'_>, listener: Pose, out: &mut [f32]) {
        let (scene_index, scene, source, sound, step) = (e.scene_index, e.scene, e.source, e.sound, e.step);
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
        let rir = match self.rirs.get(&rir_key) {
            Some(r) => r,
            None => {
                let mut r = Rir::zeros(self.cfg.sample_rate, 2, self.cfg.len());
                self.synthesise(scene_index, scene, source, listener, &mut r);
                let r = Arc::new(r);
                self.rirs.insert(rir_key, r.clone(), r.bytes());
                r
            }
        };
        let mut ws = self.workspace();
        self.spectrogram_of(&mut ws, &rir, sound, step, true, out);
        self.pool.lock().expect("pool lock").push(ws);
        self.spectrograms.insert(key, Arc::new(out.to_vec()), out.len() * 4);
    }

    fn cache_counts(&self) -> Vec<CacheCounts> {
        let (rir, spec) = self.cache_stats();
        let source = self.source_cache_stats();
        [("spectrogram", spec), ("rir", rir), ("source_spectrum", source)]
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
        // Another second of the same source reuses the RIR.
        eng.hear(&at(&scene, 40, 2), pose, &mut a);
        let (rir, _) = eng.cache_stats();
        assert_eq!((rir.hits, rir.misses), (1, 1));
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
