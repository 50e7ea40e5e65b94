//! Room acoustics from geometry and materials: volume, surface, mean
//! absorption per band and the reverberation time (Eyring, with air
//! absorption), plus the diffuse-field reverberant energy.
//!
//! With impulse responses normalised so the direct path at distance r has
//! amplitude 1/r (energy 1/r²), the classical diffuse-field ratio
//! `p²_rev / p²_dir = 16π r² (1 − ᾱ) / (S ᾱ)` gives the reverberant energy of
//! a unit source as `16π (1 − ᾱ) / (S ᾱ)`, independent of position.

use crate::bands::{BandGains, MAX_BANDS};
use mastavn_sim::material::Material;

/// Air attenuation in nepers per metre at the band centres (20 °C, 50% RH).
pub const AIR_NEPER_PER_M: BandGains = [0.00005, 0.0001, 0.0003, 0.0006, 0.0011, 0.0029, 0.0093, 0.029];

/// Absorption of a material extended to all bands (above 4 kHz the 4 kHz
/// value is kept).
pub fn absorption(m: Material) -> BandGains {
    let a = m.absorption();
    let mut out = [a[5]; MAX_BANDS];
    out[..6].copy_from_slice(&a);
    out
}

/// Reflection amplitude β = √(1 − α) per band.
pub fn reflection(m: Material) -> BandGains {
    absorption(m).map(|a| (1.0 - a).sqrt())
}

/// Acoustic summary of a rectangular room.
#[derive(Clone, Debug, PartialEq)]
pub struct RoomAcoustics {
    /// Volume, m³.
    pub volume: f32,
    /// Total surface, m².
    pub surface: f32,
    /// Area-weighted mean absorption per band.
    pub mean_absorption: BandGains,
    /// Reverberation time per band (Eyring), seconds.
    pub rt60: BandGains,
    /// Reverberant energy of a unit source per band.
    pub reverb_energy: BandGains,
}

impl RoomAcoustics {
    /// A box of `lx × ly × lz` metres with wall, floor and ceiling absorption.
    pub fn shoebox(size: [f32; 3], wall: BandGains, floor: BandGains, ceiling: BandGains) -> Self {
        let [lx, ly, lz] = size;
        let volume = lx * ly * lz;
        let walls = 2.0 * (lx + ly) * lz;
        let flat = lx * ly;
        let surface = walls + 2.0 * flat;
        let mut mean_absorption = [0.0; MAX_BANDS];
        let mut rt60 = [0.0; MAX_BANDS];
        let mut reverb_energy = [0.0; MAX_BANDS];
        for b in 0..MAX_BANDS {
            let a = ((walls * wall[b] + flat * floor[b] + flat * ceiling[b]) / surface).clamp(1e-4, 0.9999);
            mean_absorption[b] = a;
            // Eyring: T = 0.161 V / (−S ln(1 − ᾱ) + 4 m V).
            rt60[b] = 0.161 * volume / (-surface * (1.0 - a).ln() + 4.0 * AIR_NEPER_PER_M[b] * volume);
            reverb_energy[b] = 16.0 * std::f32::consts::PI * (1.0 - a) / (surface * a);
        }
        RoomAcoustics { volume, surface, mean_absorption, rt60, reverb_energy }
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
}
