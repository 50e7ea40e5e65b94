//! The seam between the simulator and the acoustics: what an environment
//! asks of whatever makes its agents hear. The simulator knows scenes and
//! poses; an implementation (the acoustics crate's engine) turns a source
//! node, a sound and a listener pose into one observation per step.

use crate::nav::Pose;
use crate::scene::Scene;

/// What is sounding: a sound on a node of a scene, at an episode step.
#[derive(Clone, Copy, Debug)]
pub struct Emission<'a> {
    /// Index of the scene in its set (cache key).
    pub scene_index: usize,
    /// The scene.
    pub scene: &'a Scene,
    /// Node the source stands on.
    pub source: u32,
    /// Sound id.
    pub sound: u32,
    /// Episode step (0 at reset).
    pub step: u32,
}

/// Lookups of one cache of a [`Hearing`] implementation since it was made.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct CacheCounts {
    /// Which cache.
    pub name: &'static str,
    /// Lookups that found their value.
    pub hits: u64,
    /// Lookups that did not (each one computed what it asked for).
    pub misses: u64,
}

impl CacheCounts {
    /// Hits over lookups (0 when none).
    pub fn hit_rate(&self) -> f64 {
        self.hits as f64 / (self.hits + self.misses).max(1) as f64
    }
}

/// Produces the per-step audio observation of one agent.
pub trait Hearing: Send + Sync {
    /// Shape of one agent's observation, e.g. `[65, 26, 2]`.
    fn shape(&self) -> [usize; 3];

    /// Floats in one agent's observation.
    fn len(&self) -> usize {
        self.shape().iter().product()
    }

    /// Never true for a real observation; for clippy.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Writes what a listener at `listener` hears of `emission`.
    fn hear(&self, emission: &Emission<'_>, listener: Pose, out: &mut [f32]);

    /// The counters of the caches behind [`Hearing::hear`] (none by default).
    fn cache_counts(&self) -> Vec<CacheCounts> {
        Vec::new()
    }
}
