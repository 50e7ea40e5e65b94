//! The acoustics of every room of a scene, as a room acoustician would
//! report them: volume, surfaces, what absorbs in the room, the Eyring
//! RT60 per octave band, the critical distance, and the RT60 measured
//! (T30, Schroeder) from an impulse response synthesised in the room.

use serde::Serialize;

use mastavn_sim::material::{Material, OCTAVE_BANDS_HZ};
use mastavn_sim::scene::{RoomKind, Scene};

use crate::decay::band_t30;
use crate::rir::{render, tables, Ears, Rir};
use crate::scene::{propagate, SceneAcoustics};
use crate::RirConfig;

/// Octave bands reported (125 Hz … 4 kHz).
pub const BANDS: usize = OCTAVE_BANDS_HZ.len();

/// Indices of the mid bands (500 Hz and 1 kHz) whose mean is "mid-band".
pub const MID: [usize; 2] = [2, 3];

/// Length of the impulse responses the training observations use, seconds
/// (the reference for [`RoomReport::tail_cut_db`]).
pub const TRAINING_RIR_SECONDS: f32 = 0.5;

/// One room.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RoomReport {
    /// Scene name.
    pub scene: String,
    /// Room index in the scene.
    pub room: usize,
    /// Use of the room.
    pub kind: RoomKind,
    /// Length, width and height, metres.
    pub size_m: [f32; 3],
    /// Air volume (furniture taken out), m³.
    pub volume_m3: f32,
    /// Wall, floor and ceiling materials.
    pub wall: Material,
    /// Floor material.
    pub floor: Material,
    /// Ceiling material.
    pub ceiling: Material,
    /// Furniture boxes in the room.
    pub furniture: usize,
    /// Floor under rugs, m².
    pub rug_m2: f32,
    /// Curtain fabric, m².
    pub curtain_m2: f32,
    /// Loose textiles, m².
    pub textile_m2: f32,
    /// Absorption area of the furniture and loose textiles per band, m².
    pub objects_m2: [f32; BANDS],
    /// Absorption area of the doorways per band, m².
    pub openings_m2: [f32; BANDS],
    /// Absorption area of the surfaces (rugs and curtains included) per band, m².
    pub surfaces_m2: [f32; BANDS],
    /// Eyring RT60 per band, seconds.
    pub rt60_s: [f32; BANDS],
    /// Mean of the 500 Hz and 1 kHz Eyring RT60s.
    pub mid_rt60_s: f32,
    /// T30 per band measured from a synthesised omnidirectional response
    /// (`None` when not measured).
    pub t30_s: Option<[f32; BANDS]>,
    /// Mean of the measured 500 Hz and 1 kHz T30s.
    pub mid_t30_s: Option<f32>,
    /// Distance at which direct and reverberant energy are equal at mid
    /// band, metres.
    pub critical_distance_m: f32,
    /// Level of the mid-band tail where a [`TRAINING_RIR_SECONDS`] response
    /// cuts it, dB below its start.
    pub tail_cut_db: f32,
}

fn mid(x: &[f32; BANDS]) -> f32 {
    MID.iter().map(|&b| x[b]).sum::<f32>() / MID.len() as f32
}

/// Reports every room of `scene`; with `measure`, also synthesises one
/// omnidirectional response per room at `sample_rate` and measures its T30.
pub fn rooms(scene: &Scene, sa: &SceneAcoustics, sample_rate: u32, measure: bool) -> Vec<RoomReport> {
    let g = scene.grid;
    scene
        .rooms
        .iter()
        .enumerate()
        .map(|(i, room)| {
            let ra = &sa.rooms[i];
            let take = |x: &[f32; 8]| -> [f32; BANDS] { std::array::from_fn(|b| x[b]) };
            let rt60_s = take(&ra.rt60);
            let t30_s = measure.then(|| measure_t30(scene, sa, i, sample_rate));
            let size_m = [room.rect.w() as f32 * g, room.rect.h() as f32 * g, room.height];
            let furnishings = scene.furnishings[i];
            let mid_rt = mid(&rt60_s);
            RoomReport {
                scene: scene.name.clone(),
                room: i,
                kind: room.kind,
                size_m,
                volume_m3: ra.volume,
                wall: room.wall,
                floor: room.floor,
                ceiling: room.ceiling,
                furniture: scene
                    .furniture
                    .iter()
                    .filter(|f| scene.room_at(f.rect.x0, f.rect.y0) == Some(i as u16))
                    .count(),
                rug_m2: furnishings.rug_m2,
                curtain_m2: furnishings.curtain_m2,
                textile_m2: furnishings.textile_m2,
                objects_m2: take(&ra.objects),
                openings_m2: take(&ra.openings),
                surfaces_m2: std::array::from_fn(|b| ra.surface_absorption[b]),
                rt60_s,
                mid_rt60_s: mid_rt,
                t30_s: t30_s.map(|t| t.map(|v| v.unwrap_or(f32::NAN))),
                mid_t30_s: t30_s.and_then(|t| Some((t[MID[0]]? + t[MID[1]]?) / 2.0)),
                critical_distance_m: mid(&take(&ra.critical_distance)),
                tail_cut_db: -60.0 * (TRAINING_RIR_SECONDS / mid_rt),
            }
        })
        .collect()
}

/// T30 per band of an omnidirectional response between two points inside
/// room `room`, long enough for its slowest band to fall 90 dB.
fn measure_t30(scene: &Scene, sa: &SceneAcoustics, room: usize, sample_rate: u32) -> [Option<f32>; BANDS] {
    let r = scene.rooms[room].rect;
    let g = scene.grid;
    let at =
        |fx: f32, fy: f32| [(r.x0 as f32 + fx * r.w() as f32) * g, (r.y0 as f32 + fy * r.h() as f32) * g];
    let slowest = sa.rooms[room].rt60[..BANDS].iter().fold(0.0f32, |m, &t| m.max(t));
    let cfg = RirConfig { seconds: (1.6 * slowest).clamp(0.5, 10.0), ..RirConfig::for_rate(sample_rate) };
    let prop = propagate(scene, sa, at(0.3, 0.4), at(0.72, 0.63), &cfg);
    let mut rir = Rir::zeros(sample_rate, 1, cfg.len());
    render(&prop, Ears::Omni, &tables(sample_rate), &mut rir);
    std::array::from_fn(|b| band_t30(rir.channel(0), sample_rate as f32, OCTAVE_BANDS_HZ[b]))
}

/// Median and 10th / 90th percentiles.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Spread {
    /// Values summarised.
    pub count: usize,
    /// 10th percentile.
    pub p10: f32,
    /// Median.
    pub median: f32,
    /// 90th percentile.
    pub p90: f32,
}

impl Spread {
    /// The spread of `values` (NaNs dropped); `None` when none is left.
    pub fn of(values: impl IntoIterator<Item = f32>) -> Option<Spread> {
        let mut v: Vec<f32> = values.into_iter().filter(|x| !x.is_nan()).collect();
        if v.is_empty() {
            return None;
        }
        v.sort_by(f32::total_cmp);
        // Linear interpolation between closest ranks.
        let q = |p: f32| {
            let x = p * (v.len() - 1) as f32;
            let (lo, hi) = (x.floor() as usize, x.ceil() as usize);
            v[lo] + (v[hi] - v[lo]) * (x - lo as f32)
        };
        Some(Spread { count: v.len(), p10: q(0.1), median: q(0.5), p90: q(0.9) })
    }
}

/// Mid-band RT60 over a set of rooms.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    /// Rooms summarised.
    pub rooms: usize,
    /// Eyring mid-band RT60.
    pub eyring_mid_s: Option<Spread>,
    /// Measured mid-band T30 (rooms that were measured).
    pub t30_mid_s: Option<Spread>,
    /// Measured mid-band T30 per room kind (Eyring where not measured).
    pub by_kind: Vec<(RoomKind, Spread)>,
}

/// Summarises room reports.
pub fn summarise(reports: &[RoomReport]) -> Summary {
    let mut kinds: Vec<RoomKind> = Vec::new();
    for r in reports {
        if !kinds.contains(&r.kind) {
            kinds.push(r.kind);
        }
    }
    let best = |r: &RoomReport| r.mid_t30_s.unwrap_or(r.mid_rt60_s);
    Summary {
        rooms: reports.len(),
        eyring_mid_s: Spread::of(reports.iter().map(|r| r.mid_rt60_s)),
        t30_mid_s: Spread::of(reports.iter().filter_map(|r| r.mid_t30_s)),
        by_kind: kinds
            .into_iter()
            .filter_map(|k| Spread::of(reports.iter().filter(|r| r.kind == k).map(best)).map(|s| (k, s)))
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_interpolates_between_ranks() {
        let s = Spread::of((1..=11).map(|i| i as f32)).unwrap();
        assert_eq!((s.count, s.p10, s.median, s.p90), (11, 2.0, 6.0, 10.0));
        let s = Spread::of([4.0, 1.0, f32::NAN]).unwrap();
        assert_eq!((s.count, s.median), (2, 2.5));
        assert_eq!(Spread::of([f32::NAN]), None);
    }
}
