//! Surface materials: absorption per octave band and a display colour.
//!
//! Absorption coefficients α are typical textbook values (random-incidence,
//! octave bands 125 Hz – 4 kHz). The acoustics uses them for image-source
//! reflection gains β = √(1−α) and for Sabine/Eyring RT60; the renderer and
//! the map use the colour.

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
    /// Carpet on concrete.
    Carpet,
    /// Wooden floor.
    WoodFloor,
    /// Suspended acoustic ceiling tiles.
    CeilingTile,
    /// Heavy curtains.
    Curtain,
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
            Material::Carpet => [0.02, 0.06, 0.14, 0.37, 0.60, 0.65],
            Material::WoodFloor => [0.15, 0.11, 0.10, 0.07, 0.06, 0.07],
            Material::CeilingTile => [0.50, 0.70, 0.60, 0.70, 0.70, 0.50],
            Material::Curtain => [0.07, 0.31, 0.49, 0.75, 0.70, 0.60],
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
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn absorption_is_a_fraction() {
        let all = Material::WALLS.iter().chain(Material::FLOORS.iter()).chain(Material::CEILINGS.iter());
        for m in all {
            for a in m.absorption() {
                assert!(a > 0.0 && a < 1.0, "{m:?}: {a}");
            }
        }
    }
}
