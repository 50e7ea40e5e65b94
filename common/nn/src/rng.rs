//! The seeded generator of initial weights and sampling: SplitMix64
//! ([`mastavn_mix::SplitMix`]), its draws those of [`Random`], so that initialisation and
//! sampling are reproducible across crate upgrades.

pub use mastavn_mix::{Random, SplitMix as Rng};
