//! Surface materials: absorption per octave band and a display colour.
//!
//! Absorption coefficients α are random-incidence values per octave band
//! (125 Hz – 4 kHz). The room surfaces' values are typical textbook ones;
//! those of what furnishes a room (rugs, textiles, upholstery, bedding,
//! furniture wood) are from M. Vorländer, *Auralization* (Springer 2008),
//! Appendix A, as tabulated in pyroomacoustics' `data/materials.json` (the
//! entry each one takes is named at its row). Seating and bedding
//! coefficients there are per m² of floor the seats stand on. The
//! acoustics uses them for image-source reflection gains β = √(1−α) and for
//! Sabine/Eyring RT60; the renderer and the map use the colour.

use serde::{Deserialize, Serialize};

/// Centre frequencies (Hz) of the octave bands that absorption is given for.
pub const OCTAVE_BANDS_HZ: [f32; 6] = [125.0, 250.0, 500.0, 1000.0, 2000.0, 4000.0];

/// A surface material.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Material {
    /// Painted plaster on masonry.
    Plaster,
    /// Painted concrete block.
    Concrete,
    /// Gypsum board on studs.
    Drywall,
    /// Wood panelling.
    WoodPanel,
    /// Glass windows/partitions.
    Glass,
    /// Fabric-covered acoustic panels.
    AcousticPanel,
    /// Ceramic tiles (bathrooms, kitchens).
    Tile,
    /// Thin carpet (tiles) cemented to concrete.
    Carpet,
    /// Wooden floor.
    WoodFloor,
    /// Suspended acoustic ceiling tiles.
    CeilingTile,
    /// Heavy curtains.
    Curtain,
    /// A pile rug on the floor.
    Rug,
    /// Loose cotton textiles (cushions, throws, towels, clothes).
    Textile,
    /// Cloth upholstery of sofas and armchairs (per m² of floor covered).
    Upholstery,
    /// A mattress with bedding (per m² of floor covered).
    Bedding,
    /// Wooden furniture boards.
    FurnitureWood,
}

impl Material {
    /// Materials walls are drawn from.
    pub const WALLS: [Material; 7] = [
        Material::Plaster,
        Material::Concrete,
        Material::Drywall,
        Material::WoodPanel,
        Material::Glass,
        Material::AcousticPanel,
        Material::Curtain,
    ];
    /// Materials floors are drawn from.
    pub const FLOORS: [Material; 4] =
        [Material::Carpet, Material::WoodFloor, Material::Tile, Material::Concrete];
    /// Materials ceilings are drawn from.
    pub const CEILINGS: [Material; 3] = [Material::Plaster, Material::CeilingTile, Material::Drywall];

    /// Absorption coefficient α per octave band ([`OCTAVE_BANDS_HZ`]).
    pub fn absorption(self) -> [f32; 6] {
        match self {
            Material::Plaster => [0.013, 0.015, 0.02, 0.03, 0.04, 0.05],
            Material::Concrete => [0.10, 0.05, 0.06, 0.07, 0.09, 0.08],
            Material::Drywall => [0.29, 0.10, 0.05, 0.04, 0.07, 0.09],
            Material::WoodPanel => [0.28, 0.22, 0.17, 0.09, 0.10, 0.11],
            Material::Glass => [0.35, 0.25, 0.18, 0.12, 0.07, 0.04],
            Material::AcousticPanel => [0.25, 0.45, 0.80, 0.90, 0.85, 0.80],
            Material::Tile => [0.01, 0.01, 0.01, 0.02, 0.02, 0.02],
            // Vorländer's "Thin carpet, cemented to concrete".
            Material::Carpet => [0.02, 0.04, 0.08, 0.20, 0.35, 0.40],
            Material::WoodFloor => [0.15, 0.11, 0.10, 0.07, 0.06, 0.07],
            Material::CeilingTile => [0.50, 0.70, 0.60, 0.70, 0.70, 0.50],
            Material::Curtain => [0.07, 0.31, 0.49, 0.75, 0.70, 0.60],
            // "9 mm tufted pile carpet on felt underlay".
            Material::Rug => [0.08, 0.08, 0.30, 0.60, 0.75, 0.80],
            // "Cotton curtains (0.5 kg/m2) draped to 3/4 area".
            Material::Textile => [0.30, 0.45, 0.65, 0.56, 0.59, 0.71],
            // "Empty chairs, upholstered with cloth cover".
            Material::Upholstery => [0.44, 0.60, 0.77, 0.89, 0.82, 0.70],
            // "Heavily upholstered seats, unoccupied": the nearest entry to
            // a made bed (a thick, cloth-covered, sprung cushion).
            Material::Bedding => [0.70, 0.76, 0.81, 0.84, 0.84, 0.81],
            // "16 mm wood on 40 mm studs".
            Material::FurnitureWood => [0.18, 0.12, 0.10, 0.09, 0.08, 0.07],
        }
    }

    /// Absorption of a room's walls finished in this material. Curtains
    /// and acoustic panels cover part of a wall in real rooms, not all of
    /// it: a `Curtain` wall is curtained along a third of its area (the rest
    /// plaster), an `AcousticPanel` wall carries panels over a quarter (the
    /// rest drywall). Every other material covers the whole wall.
    pub fn wall_absorption(self) -> [f32; 6] {
        let mix = |part: Material, share: f32, rest: Material| {
            let (a, b) = (part.absorption(), rest.absorption());
            std::array::from_fn(|i| share * a[i] + (1.0 - share) * b[i])
        };
        match self {
            Material::Curtain => mix(Material::Curtain, 1.0 / 3.0, Material::Plaster),
            Material::AcousticPanel => mix(Material::AcousticPanel, 0.2, Material::Drywall),
            m => m.absorption(),
        }
    }

    /// Mean absorption over the octave bands.
    pub fn mean_absorption(self) -> f32 {
        let a = self.absorption();
        a.iter().sum::<f32>() / a.len() as f32
    }

    /// Display colour (sRGB).
    pub fn colour(self) -> [u8; 3] {
        match self {
            Material::Plaster => [222, 214, 196],
            Material::Concrete => [160, 160, 155],
            Material::Drywall => [236, 232, 224],
            Material::WoodPanel => [150, 105, 64],
            Material::Glass => [170, 205, 220],
            Material::AcousticPanel => [90, 110, 140],
            Material::Tile => [200, 210, 215],
            Material::Carpet => [120, 92, 88],
            Material::WoodFloor => [176, 130, 84],
            Material::CeilingTile => [245, 245, 240],
            Material::Curtain => [130, 50, 60],
            Material::Rug => [150, 60, 50],
            Material::Textile => [210, 200, 180],
            Material::Upholstery => [90, 120, 90],
            Material::Bedding => [200, 190, 230],
            Material::FurnitureWood => [140, 100, 60],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FURNISHING: [Material; 5] =
        [Material::Rug, Material::Textile, Material::Upholstery, Material::Bedding, Material::FurnitureWood];

    #[test]
    fn absorption_is_a_fraction() {
        let all =
            Material::WALLS.iter().chain(&Material::FLOORS).chain(&Material::CEILINGS).chain(&FURNISHING);
        for m in all {
            for (a, w) in m.absorption().into_iter().zip(m.wall_absorption()) {
                assert!(a > 0.0 && a < 1.0 && w > 0.0 && w < 1.0, "{m:?}: {a} {w}");
            }
        }
        // A third curtained, the rest plaster: 0.49/3 + 0.02·2/3 at 500 Hz.
        assert!((Material::Curtain.wall_absorption()[2] - (0.49 / 3.0 + 0.02 * 2.0 / 3.0)).abs() < 1e-6);
        assert_eq!(Material::Plaster.wall_absorption(), Material::Plaster.absorption());
    }
}
