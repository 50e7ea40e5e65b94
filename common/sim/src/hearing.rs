//! The seam between the simulator and the acoustics: what an environment
//! asks of whatever makes its agents hear. The simulator knows scenes and
//! poses; an implementation (the acoustics crate's engine) turns a source
//! node, a sound and a listener pose into one observation per step.

use crate::nav::Pose;
use crate::scene::Scene;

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

    /// Writes what a listener at `listener` hears at episode step `step`
    /// from `sound` playing on node `source` of scene `scene_index`.
    fn hear(
        &self,
        scene_index: usize,
        scene: &Scene,
        source: u32,
        sound: u32,
        step: u32,
        listener: Pose,
        out: &mut [f32],
    );
}
