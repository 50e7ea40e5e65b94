//! Room acoustics from geometry and materials: volume, surface, mean
//! absorption per band and the reverberation time (Eyring, with air
//! absorption), plus the diffuse-field reverberant energy.
//!
//! What stands in a room absorbs too. Furniture and loose textiles enter as
//! an equivalent absorption area `A_obj` (m² per band) added to the
//! surfaces' `Σ Sᵢαᵢ`, and so do the room's openings (`A_open`, see
//! [`opening_absorption`]): the mean absorption is
//! `ᾱ = (Σ Sᵢαᵢ + A_obj + A_open) / S`, and the furniture's volume is taken
//! out of the room's air. Rugs and curtains line the floor and walls and are
//! mixed into those surfaces' absorption by the area they cover (so the
//! image sources' reflections see them too).
//!
//! With impulse responses normalised so the direct path at distance r has
//! amplitude 1/r (energy 1/r²), the classical diffuse-field ratio
//! `p²_rev / p²_dir = 16π r² (1 − ᾱ) / (S ᾱ)` gives the reverberant energy of
//! a unit source as `16π (1 − ᾱ) / (S ᾱ)`, independent of position; the
//! critical distance, where the two are equal, is `√(S ᾱ / (16π (1 − ᾱ)))`.

use crate::bands::{BandGains, MAX_BANDS};
use mastavn_sim::material::Material;
use mastavn_sim::scene::FurnitureKind;

/// Air attenuation in nepers per metre at the band centres (20 °C, 50% RH).
pub const AIR_NEPER_PER_M: BandGains = [0.00005, 0.0001, 0.0003, 0.0006, 0.0011, 0.0029, 0.0093, 0.029];

/// Octave-band values (125 Hz – 4 kHz) extended to all bands (above 4 kHz
/// the 4 kHz value is kept).
pub fn extend(a: [f32; 6]) -> BandGains {
    let mut out = [a[5]; MAX_BANDS];
    out[..6].copy_from_slice(&a);
    out
}

/// Absorption of a material extended to all bands.
pub fn absorption(m: Material) -> BandGains {
    extend(m.absorption())
}

/// Reflection amplitude β = √(1 − α) per band of absorption `alpha`.
pub fn reflection(alpha: &BandGains) -> BandGains {
    alpha.map(|a| (1.0 - a).sqrt())
}

/// Absorption of a surface of `area` m² in material `base`, `covered` m² of
/// it lined with `lining` (capped at the whole surface).
pub fn lined(base: BandGains, area: f32, lining: Material, covered: f32) -> BandGains {
    let share = if area > 0.0 { (covered / area).clamp(0.0, 1.0) } else { 0.0 };
    let l = absorption(lining);
    std::array::from_fn(|b| (1.0 - share) * base[b] + share * l[b])
}

/// What an open doorway of `area` m² absorbs for the room on one side of it
/// (m² per band) when the room on the other side has absorption area
/// `beyond`: sound through the doorway is lost to the first room except
/// what the second sends back, `area · A₂ / (A₂ + area)` (the coupled-room
/// energy balance, e.g. Kuttruff, *Room Acoustics*, 5th ed., §5.8). A
/// doorway into a dead room is nearly an open window; into a live one it
/// absorbs little.
pub fn opening_absorption(area: f32, beyond: &BandGains) -> BandGains {
    beyond.map(|a2| area * a2 / (a2 + area).max(1e-9))
}

/// Equivalent absorption area (m² per band) of a furniture box of `size`
/// (along, across, height in metres) by what it is. Which faces count:
/// - bed, sofa: the floor area they cover, at the bedding's or upholstery's
///   per-m²-of-floor coefficients;
/// - table, desk: both faces of the top, wood;
/// - cabinet: top and four sides, wood;
/// - shelf: its long front (the books) as wood panelling, top and the other
///   sides wood;
/// - counter: a tiled top and wooden sides; sink: ceramic all over;
/// - plant: nothing worth counting.
pub fn furniture_absorption(kind: FurnitureKind, size: [f32; 3]) -> BandGains {
    let [w, d, h] = size;
    let (foot, sides) = (w * d, 2.0 * (w + d) * h);
    let front = w.max(d) * h;
    let parts: &[(Material, f32)] = match kind {
        FurnitureKind::Bed => &[(Material::Bedding, foot)],
        FurnitureKind::Sofa => &[(Material::Upholstery, foot)],
        FurnitureKind::Table | FurnitureKind::Desk => &[(Material::FurnitureWood, 2.0 * foot)],
        FurnitureKind::Cabinet => &[(Material::FurnitureWood, foot + sides)],
        FurnitureKind::Shelf => {
            &[(Material::WoodPanel, front), (Material::FurnitureWood, foot + sides - front)]
        }
        FurnitureKind::Counter => &[(Material::Tile, foot), (Material::FurnitureWood, sides)],
        FurnitureKind::Sink => &[(Material::Tile, foot + sides)],
        FurnitureKind::Plant => &[],
    };
    let mut a = [0.0; MAX_BANDS];
    for &(m, area) in parts {
        for (ab, mb) in a.iter_mut().zip(absorption(m)) {
            *ab += area * mb;
        }
    }
    a
}

/// What absorbs in a room besides its surfaces.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Absorbers {
    /// Absorption area of furniture and loose textiles per band, m².
    pub objects: BandGains,
    /// Absorption area of the openings per band, m².
    pub openings: BandGains,
    /// Volume the furniture takes from the air, m³.
    pub volume: f32,
}

/// Acoustic summary of a rectangular room.
#[derive(Clone, Debug, PartialEq)]
pub struct RoomAcoustics {
    /// Air volume (the box less its furniture), m³.
    pub volume: f32,
    /// Total surface of the box, m².
    pub surface: f32,
    /// Absorption area of the surfaces per band, `Σ Sᵢαᵢ`, m².
    pub surface_absorption: BandGains,
    /// Absorption area of what stands in the room per band, m².
    pub objects: BandGains,
    /// Absorption area of the room's openings per band, m².
    pub openings: BandGains,
    /// Mean absorption per band, `(Σ Sᵢαᵢ + A_obj + A_open) / S`.
    pub mean_absorption: BandGains,
    /// Reverberation time per band (Eyring), seconds.
    pub rt60: BandGains,
    /// Reverberant energy of a unit source per band.
    pub reverb_energy: BandGains,
    /// Critical distance per band, metres.
    pub critical_distance: BandGains,
}

impl RoomAcoustics {
    /// An empty box of `lx × ly × lz` metres with wall, floor and ceiling
    /// absorption.
    pub fn shoebox(size: [f32; 3], wall: BandGains, floor: BandGains, ceiling: BandGains) -> Self {
        Self::furnished(size, wall, floor, ceiling, &Absorbers::default())
    }

    /// A box with `absorbers` in it.
    pub fn furnished(
        size: [f32; 3],
        wall: BandGains,
        floor: BandGains,
        ceiling: BandGains,
        absorbers: &Absorbers,
    ) -> Self {
        let [lx, ly, lz] = size;
        let volume = (lx * ly * lz - absorbers.volume).max(0.5 * lx * ly * lz);
        let walls = 2.0 * (lx + ly) * lz;
        let flat = lx * ly;
        let surface = walls + 2.0 * flat;
        let mut out = RoomAcoustics {
            volume,
            surface,
            surface_absorption: [0.0; MAX_BANDS],
            objects: absorbers.objects,
            openings: absorbers.openings,
            mean_absorption: [0.0; MAX_BANDS],
            rt60: [0.0; MAX_BANDS],
            reverb_energy: [0.0; MAX_BANDS],
            critical_distance: [0.0; MAX_BANDS],
        };
        for b in 0..MAX_BANDS {
            let sa = walls * wall[b] + flat * floor[b] + flat * ceiling[b];
            let a = ((sa + absorbers.objects[b] + absorbers.openings[b]) / surface).clamp(1e-4, 0.9999);
            out.surface_absorption[b] = sa;
            out.mean_absorption[b] = a;
            // Eyring: T = 0.161 V / (−S ln(1 − ᾱ) + 4 m V).
            out.rt60[b] = 0.161 * volume / (-surface * (1.0 - a).ln() + 4.0 * AIR_NEPER_PER_M[b] * volume);
            out.reverb_energy[b] = 16.0 * std::f32::consts::PI * (1.0 - a) / (surface * a);
            out.critical_distance[b] = out.reverb_energy[b].recip().sqrt();
        }
        out
    }

    /// Sabine's reverberation time per band, for comparison.
    pub fn sabine_rt60(&self) -> BandGains {
        self.mean_absorption.map(|a| 0.161 * self.volume / (self.surface * a))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eyring_approaches_sabine_for_low_absorption() {
        let a = [0.05; MAX_BANDS];
        let r = RoomAcoustics::shoebox([6.0, 4.0, 3.0], a, a, a);
        // V = 72, S = 108: Sabine 0.161·72/(108·0.05) = 2.147 s.
        assert!((r.sabine_rt60()[0] - 2.147).abs() < 0.01);
        let ratio = r.rt60[0] / r.sabine_rt60()[0];
        assert!(ratio < 1.0 && ratio > 0.95, "{ratio}");
    }

    #[test]
    fn furniture_adds_its_absorption_area_and_takes_its_volume() {
        let a = [0.05; MAX_BANDS];
        let bare = RoomAcoustics::shoebox([6.0, 4.0, 3.0], a, a, a);
        let absorbers = Absorbers { objects: [3.4; MAX_BANDS], openings: [2.0; MAX_BANDS], volume: 2.0 };
        let full = RoomAcoustics::furnished([6.0, 4.0, 3.0], a, a, a, &absorbers);
        // S ᾱ goes from 5.4 to 10.8 m²: Sabine halves, less the volume taken.
        assert!((full.mean_absorption[3] - 2.0 * bare.mean_absorption[3]).abs() < 1e-6);
        assert_eq!(full.volume, 70.0);
        let sabine = 0.161 * 70.0 / 10.8;
        assert!((full.sabine_rt60()[3] - sabine).abs() < 1e-4);
        assert!(full.rt60[3] < sabine && full.rt60[3] > 0.9 * sabine);
        // Critical distance: direct energy 1/r² equals the reverberant energy.
        let r = full.critical_distance[3];
        assert!((r * r * full.reverb_energy[3] - 1.0).abs() < 1e-5);
    }

    #[test]
    fn a_doorway_absorbs_what_the_room_beyond_does_not_send_back() {
        let door = opening_absorption(2.0, &[0.0, 2.0, 1e6, 0.0, 0.0, 0.0, 0.0, 0.0]);
        assert_eq!(door[0], 0.0);
        assert!((door[1] - 1.0).abs() < 1e-6 && (door[2] - 2.0).abs() < 1e-4);
    }

    #[test]
    fn a_sofa_absorbs_more_than_a_table() {
        let sofa = furniture_absorption(FurnitureKind::Sofa, [2.0, 0.9, 0.8]);
        let table = furniture_absorption(FurnitureKind::Table, [1.2, 0.8, 0.75]);
        // 1.8 m² of floor at 0.77 (500 Hz); two 0.96 m² faces at 0.10.
        assert!((sofa[2] - 1.8 * 0.77).abs() < 1e-5 && (table[2] - 2.0 * 0.96 * 0.10).abs() < 1e-5);
        assert_eq!(furniture_absorption(FurnitureKind::Plant, [0.5, 0.5, 1.2]), [0.0; MAX_BANDS]);
    }
}
