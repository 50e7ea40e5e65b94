//! The spherical-head model used to render each path binaurally.
//!
//! - **lateral angle**: the angle between an arrival direction and the
//!   median plane, positive to the left; `sin(lateral) = dir · left_axis`.
//! - **ITD** (Woodworth): a path from lateral angle θ reaches the far ear
//!   `(a / c)(θ + sin θ)` later than the near ear, with head radius a.
//! - **head shadow** (Brown & Duda 1998): each ear filters with the
//!   one-pole/one-zero shelf `H(ω) = (1 + jαω/2ω₀) / (1 + jω/2ω₀)`,
//!   `ω₀ = c/a`, where α depends on the angle θ between the arrival
//!   direction and that ear's axis:
//!   `α(θ) = (1 + α_min/2) + (1 − α_min/2) cos(θ/θ_min · 180°)`,
//!   α_min = 0.1, θ_min = 150°: +6 dB at high frequencies facing the ear,
//!   about −11 dB from the far side. Its magnitude is taken at each octave
//!   band centre.

use crate::bands::{BandGains, BAND_CENTRES, MAX_BANDS};
use crate::SPEED_OF_SOUND;

/// Head radius in metres.
pub const HEAD_RADIUS: f32 = 0.0875;

/// Interaural time difference in seconds for a lateral angle (radians,
/// positive left): positive when the left ear leads.
pub fn woodworth_itd(lateral: f32) -> f32 {
    let t = lateral.clamp(-std::f32::consts::FRAC_PI_2, std::f32::consts::FRAC_PI_2);
    HEAD_RADIUS / SPEED_OF_SOUND * (t + t.sin())
}

/// Brown–Duda shelf magnitude at frequency `f` for an arrival at angle
/// `theta` (radians) from the ear's axis.
pub fn head_shadow(theta: f32, f: f32) -> f32 {
    const ALPHA_MIN: f32 = 0.1;
    const THETA_MIN: f32 = 150.0 * std::f32::consts::PI / 180.0;
    let alpha =
        (1.0 + ALPHA_MIN / 2.0) + (1.0 - ALPHA_MIN / 2.0) * (theta / THETA_MIN * std::f32::consts::PI).cos();
    let w0 = SPEED_OF_SOUND / HEAD_RADIUS;
    let x = 2.0 * std::f32::consts::PI * f / (2.0 * w0);
    ((1.0 + (alpha * x).powi(2)) / (1.0 + x * x)).sqrt()
}

/// Per-ear delay offsets (seconds, relative to arrival at the head centre)
/// and band gains for a path arriving from unit direction `dir` (pointing
/// from the listener towards where the sound comes from), for a listener
/// whose left ear points along `left` (unit, horizontal).
pub fn ears(dir: [f32; 3], left: [f32; 3]) -> [(f32, BandGains); 2] {
    let cos_left = (dir[0] * left[0] + dir[1] * left[1] + dir[2] * left[2]).clamp(-1.0, 1.0);
    let lateral = cos_left.asin();
    let itd = woodworth_itd(lateral);
    let theta_left = cos_left.acos();
    let theta_right = (-cos_left).acos();
    let gains = |theta: f32| {
        let mut g = [0.0; MAX_BANDS];
        for (b, gb) in g.iter_mut().enumerate() {
            *gb = head_shadow(theta, BAND_CENTRES[b]);
        }
        g
    };
    [(-itd / 2.0, gains(theta_left)), (itd / 2.0, gains(theta_right))]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn woodworth_at_ninety_degrees() {
        // (a/c)(π/2 + 1) = 0.0875/343 · 2.5708 = 655.8 µs.
        assert!((woodworth_itd(std::f32::consts::FRAC_PI_2) - 655.8e-6).abs() < 1e-6);
        assert_eq!(woodworth_itd(0.0), 0.0);
    }

    #[test]
    fn shadow_boosts_the_near_ear_and_cuts_the_far_one() {
        assert!((head_shadow(0.0, 16000.0) - 2.0).abs() < 0.1);
        assert!(head_shadow(std::f32::consts::PI, 16000.0) < 0.35);
        // Low frequencies pass unchanged.
        assert!((head_shadow(std::f32::consts::PI, 125.0) - 1.0).abs() < 0.02);
        // From straight ahead both ears see the same.
        let [(dl, gl), (dr, gr)] = ears([0.0, -1.0, 0.0], [-1.0, 0.0, 0.0]);
        assert_eq!((dl, gl), (dr, gr));
    }
}
