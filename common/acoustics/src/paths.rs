//! Propagation paths from a source to a listener, before binaural
//! rendering.
//!
//! - **direct**: line of sight; amplitude 1/d, delay d/c.
//! - **diffracted**: no line of sight; the shortest path through door jambs
//!   ([`crate::geometry::Jambs`]), losing at each corner the Maekawa
//!   barrier attenuation `10 log10(3 + 20 N)` dB (capped at 24 dB), with
//!   Fresnel number `N = 2δf/c` and δ the detour of that corner, so higher
//!   bands lose more. It arrives from the last corner: "the sound comes from
//!   the door".
//! - **transmitted**: no line of sight; the straight line through the
//!   walls, losing [`WALL_TL_DB`] per wall crossed.
//! - **reflections**: image sources of the listener's room (a rectangle with
//!   floor and ceiling) up to `max_order`, each bounce scaling by β = √(1−α)
//!   of that surface. They are imaged from the **apparent source**: the real
//!   source when it is in the room, otherwise the point where the last leg
//!   of the direct or diffracted path enters the room.
//! - **late tail**: the listener room's diffuse reverberation (see
//!   [`crate::room`]), scaled by how much of the source's power enters the
//!   room (1 in the same room, else the door area over 4πL² at the entry
//!   distance L, times the corner losses).
//!
//! Every amplitude also carries air absorption over its length.

use crate::bands::{BandGains, BAND_CENTRES, MAX_BANDS};
use crate::room::{RoomAcoustics, AIR_NEPER_PER_M};
use crate::SPEED_OF_SOUND;

/// Transmission loss per wall crossed, dB per band (a light interior wall;
/// mass law: about +5 dB per octave).
pub const WALL_TL_DB: BandGains = [20.0, 25.0, 30.0, 35.0, 40.0, 45.0, 50.0, 55.0];

/// Opening area assumed for the power a door lets into a room, m².
pub const DOOR_AREA: f32 = 2.0;

/// How a path got to the listener.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PathKind {
    /// Line of sight.
    Direct,
    /// Around `corners` door jambs.
    Diffracted {
        /// Corners bent around.
        corners: u32,
    },
    /// Through `walls` walls.
    Transmitted {
        /// Walls crossed.
        walls: u32,
    },
    /// An image source with `order` bounces.
    Reflection {
        /// Bounces.
        order: u32,
    },
}

/// One propagation path.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Path {
    /// What kind of path.
    pub kind: PathKind,
    /// Arrival time at the head centre, seconds.
    pub delay: f32,
    /// Amplitude per band (spreading, losses and air included).
    pub gains: BandGains,
    /// Unit vector from the listener towards where the sound arrives from
    /// (map frame: x east, y south, z up).
    pub dir: [f32; 3],
}

/// The diffuse late reverberation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tail {
    /// Time the decay is referenced to (first arrival), seconds.
    pub origin: f32,
    /// Time the noise starts (after the early reflections), seconds.
    pub start: f32,
    /// Total reverberant energy per band, from `origin` on.
    pub energy: BandGains,
    /// Reverberation time per band.
    pub rt60: BandGains,
    /// Seed picking the noise (per room), so rooms sound different.
    pub seed: u64,
}

/// Everything needed to render one impulse response.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Propagation {
    /// Discrete paths.
    pub paths: Vec<Path>,
    /// Late tail, if any.
    pub tail: Option<Tail>,
}

/// A rectangular room for image sources: `[x0, x1] × [y0, y1] × [0, height]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImageRoom {
    /// Lower corner in the plane, metres.
    pub min: [f32; 2],
    /// Upper corner in the plane, metres.
    pub max: [f32; 2],
    /// Height, metres.
    pub height: f32,
    /// β per band of the walls, floor and ceiling.
    pub walls: BandGains,
    /// Floor β.
    pub floor: BandGains,
    /// Ceiling β.
    pub ceiling: BandGains,
}

/// Amplitude lost to air over `length` metres, per band.
pub fn air(length: f32) -> BandGains {
    AIR_NEPER_PER_M.map(|m| (-m * length).exp())
}

/// Maekawa attenuation (amplitude) per band for a corner with detour `delta`.
pub fn corner_loss(delta: f32) -> BandGains {
    let mut g = [0.0; MAX_BANDS];
    for (b, gb) in g.iter_mut().enumerate() {
        let n = 2.0 * delta.max(0.0) * BAND_CENTRES[b] / SPEED_OF_SOUND;
        let db = (10.0 * (3.0 + 20.0 * n).log10()).min(24.0);
        *gb = 10f32.powf(-db / 20.0);
    }
    g
}

fn norm3(v: [f32; 3]) -> [f32; 3] {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt().max(1e-9);
    [v[0] / n, v[1] / n, v[2] / n]
}

fn len3(v: [f32; 3]) -> f32 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// Image coordinate and the bounces on the low/high wall for image index
/// `i` along one axis of `[lo, hi]`.
fn image_axis(s: f32, lo: f32, hi: f32, i: i32) -> (f32, u32, u32) {
    let l = hi - lo;
    let rel = s - lo;
    let n = i.unsigned_abs();
    let pos = if i % 2 == 0 { i as f32 * l + rel } else { (i + 1) as f32 * l - rel };
    // Odd images reflect once more off the low wall when i < 0, the high
    // wall when i > 0; even images split their bounces evenly.
    let (low, high) = if i % 2 == 0 {
        (n / 2, n / 2)
    } else if i < 0 {
        (n.div_ceil(2), n / 2)
    } else {
        (n / 2, n.div_ceil(2))
    };
    (lo + pos, low, high)
}

/// Adds the image sources of `source` (order 1..=`max_order`) in `room`
/// heard at `listener`. `base` is the amplitude per band already lost
/// before `source` and `offset` the path length already travelled.
pub fn add_images(
    out: &mut Vec<Path>,
    room: &ImageRoom,
    source: [f32; 3],
    listener: [f32; 3],
    max_order: u32,
    base: &BandGains,
    offset: f32,
) {
    let m = max_order as i32;
    for i in -m..=m {
        let (x, xl, xh) = image_axis(source[0], room.min[0], room.max[0], i);
        for j in -(m - i.abs())..=(m - i.abs()) {
            let (y, yl, yh) = image_axis(source[1], room.min[1], room.max[1], j);
            let rest = m - i.abs() - j.abs();
            for k in -rest..=rest {
                let order = (i.abs() + j.abs() + k.abs()) as u32;
                if order == 0 {
                    continue;
                }
                let (z, floor, ceiling) = image_axis(source[2], 0.0, room.height, k);
                let v = [x - listener[0], y - listener[1], z - listener[2]];
                let r = len3(v);
                let length = offset + r;
                let a = air(length);
                let mut gains = [0.0; MAX_BANDS];
                for b in 0..MAX_BANDS {
                    gains[b] = base[b] / length.max(0.1)
                        * room.walls[b].powi((xl + xh + yl + yh) as i32)
                        * room.floor[b].powi(floor as i32)
                        * room.ceiling[b].powi(ceiling as i32)
                        * a[b];
                }
                out.push(Path {
                    kind: PathKind::Reflection { order },
                    delay: length / SPEED_OF_SOUND,
                    gains,
                    dir: norm3(v),
                });
            }
        }
    }
}

/// The direct path from `source` to `listener` in free space.
pub fn direct(source: [f32; 3], listener: [f32; 3]) -> Path {
    let v = [source[0] - listener[0], source[1] - listener[1], source[2] - listener[2]];
    let d = len3(v);
    let a = air(d);
    Path {
        kind: PathKind::Direct,
        delay: d / SPEED_OF_SOUND,
        gains: a.map(|x| x / d.max(0.1)),
        dir: norm3(v),
    }
}

/// The late tail of `room` for a first arrival at `origin`, excited with
/// power fraction `coupling` per band, after early reflections up to
/// `max_order`.
pub fn tail(room: &RoomAcoustics, origin: f32, coupling: &BandGains, max_order: u32, seed: u64) -> Tail {
    let mean_free_path = 4.0 * room.volume / room.surface;
    let start = origin + max_order.max(1) as f32 * mean_free_path / SPEED_OF_SOUND;
    let mut energy = room.reverb_energy;
    for (e, c) in energy.iter_mut().zip(coupling) {
        *e *= c;
    }
    Tail { origin, start, energy, rt60: room.rt60, seed }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_order_images_are_the_six_mirrors() {
        let room = ImageRoom {
            min: [0.0, 0.0],
            max: [4.0, 3.0],
            height: 2.5,
            walls: [0.9; MAX_BANDS],
            floor: [0.8; MAX_BANDS],
            ceiling: [0.7; MAX_BANDS],
        };
        let mut out = Vec::new();
        add_images(&mut out, &room, [1.0, 1.0, 1.5], [3.0, 2.0, 1.5], 1, &[1.0; MAX_BANDS], 0.0);
        assert_eq!(out.len(), 6);
        // Mirror in the floor: z = −1.5, distance sqrt(4 + 1 + 9); β = 0.8.
        let floor = out.iter().find(|p| p.dir[2] < -0.5).unwrap();
        let d = (4.0f32 + 1.0 + 9.0).sqrt();
        assert!((floor.delay - d / SPEED_OF_SOUND).abs() < 1e-7);
        assert!((floor.gains[0] - 0.8 / d * air(d)[0]).abs() < 1e-6);
        // Order 2 adds 18 more.
        out.clear();
        add_images(&mut out, &room, [1.0, 1.0, 1.5], [3.0, 2.0, 1.5], 2, &[1.0; MAX_BANDS], 0.0);
        assert_eq!(out.len(), 24);
    }

    #[test]
    fn higher_bands_lose_more_around_a_corner() {
        let g = corner_loss(0.5);
        assert!(g.windows(2).all(|w| w[1] <= w[0]));
        // Grazing: about 4.8 dB.
        assert!((corner_loss(0.0)[0] - 10f32.powf(-4.77 / 20.0)).abs() < 1e-3);
    }
}
