//! Impulse responses end to end: geometry → paths → samples.

use mastavn_sim::nav::Pose;
use mastavn_sim::scene::Scene;

use crate::paths::Propagation;
use crate::rir::{render, tables, Ears, Rir};
use crate::scene::{propagate, propagate_shoebox, SceneAcoustics};
use crate::{AcousticsError, RirConfig};

/// The binaural ears of a listener with `pose`'s heading.
pub fn ears_for(pose: Pose) -> Ears {
    let (dx, dy) = pose.heading.left().step();
    Ears::Binaural { left: [dx as f32, dy as f32, 0.0] }
}

/// The binaural RIR from a source on node `source` to a listener at `pose`.
pub fn scene_rir(scene: &Scene, sa: &SceneAcoustics, source: u32, pose: Pose, cfg: &RirConfig) -> Rir {
    let prop = scene_paths(scene, sa, source, pose.node, cfg);
    let mut rir = Rir::zeros(cfg.sample_rate, 2, cfg.len());
    render(&prop, ears_for(pose), &tables(cfg.sample_rate), &mut rir);
    rir
}

/// The propagation paths between two nodes.
pub fn scene_paths(
    scene: &Scene,
    sa: &SceneAcoustics,
    source: u32,
    receiver: u32,
    cfg: &RirConfig,
) -> Propagation {
    propagate(scene, sa, scene.node_position(source), scene.node_position(receiver), cfg)
}

/// Checks a shoebox request: positive size, absorption in (0, 1), both
/// positions inside the box.
pub fn check_shoebox(
    size: [f32; 3],
    alpha: f32,
    source: [f32; 3],
    listener: [f32; 3],
) -> Result<(), AcousticsError> {
    if size.iter().any(|&s| !(s > 0.0 && s.is_finite())) {
        return Err(AcousticsError::RoomSize(size));
    }
    if !(alpha > 0.0 && alpha < 1.0) {
        return Err(AcousticsError::Absorption(alpha));
    }
    for (what, pos) in [("source", source), ("receiver", listener)] {
        if pos.iter().zip(&size).any(|(&p, &s)| !(p > 0.0 && p < s)) {
            return Err(AcousticsError::OutsideRoom { what, pos, size });
        }
    }
    Ok(())
}

/// The RIR of a closed box (`--shoebox`): `size`, one absorption for all
/// surfaces, furniture of `objects_m2` m² absorption area, positions in
/// metres (x east, y south, z up), heard with `ears`.
pub fn shoebox_rir(
    size: [f32; 3],
    alpha: f32,
    objects_m2: f32,
    source: [f32; 3],
    listener: [f32; 3],
    ears: Ears,
    cfg: &RirConfig,
) -> Rir {
    let prop = propagate_shoebox(size, alpha, objects_m2, source, listener, cfg);
    let channels = if matches!(ears, Ears::Omni) { 1 } else { 2 };
    let mut rir = Rir::zeros(cfg.sample_rate, channels, cfg.len());
    render(&prop, ears, &tables(cfg.sample_rate), &mut rir);
    rir
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_shoebox_requests_are_named() {
        let ok = check_shoebox([5.0, 4.0, 3.0], 0.3, [1.0, 1.0, 1.0], [2.0, 2.0, 1.5]);
        assert!(ok.is_ok());
        let e = check_shoebox([5.0, 4.0, 3.0], 1.2, [1.0, 1.0, 1.0], [2.0, 2.0, 1.5]).unwrap_err();
        assert!(matches!(e, AcousticsError::Absorption(_)));
        let e = check_shoebox([5.0, 4.0, 3.0], 0.0, [1.0, 1.0, 1.0], [2.0, 2.0, 1.5]).unwrap_err();
        assert!(matches!(e, AcousticsError::Absorption(_)));
        let e = check_shoebox([5.0, 4.0, 3.0], 0.3, [6.0, 1.0, 1.0], [2.0, 2.0, 1.5]).unwrap_err();
        assert!(e.to_string().starts_with("source [6.0, 1.0, 1.0] is outside"), "{e}");
        let e = check_shoebox([5.0, 4.0, 3.0], 0.3, [1.0, 1.0, 1.0], [2.0, 2.0, 3.5]).unwrap_err();
        assert!(e.to_string().starts_with("receiver"), "{e}");
        assert!(matches!(
            check_shoebox([0.0, 4.0, 3.0], 0.3, [1.0; 3], [1.0; 3]),
            Err(AcousticsError::RoomSize(_))
        ));
    }
}
