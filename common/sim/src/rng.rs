//! Deterministic pseudo-random numbers.
//!
//! Scenes, episodes and baseline policies must be byte-identical on every
//! machine and across dependency upgrades, so the generator is our own:
//! xoshiro256** seeded through SplitMix64 (`mastavn_mix`). Seeds are derived from readable
//! labels (set name, scene index, split, ...) with [`seed_from`], so each
//! stream is independent of how many numbers another stream drew.

use mastavn_mix::{splitmix64 as splitmix, Fnv1a};

/// The simulator's generator: xoshiro256** ([`mastavn_mix::Xoshiro256`]), its draws those
/// of [`Random`].
pub use mastavn_mix::{Random, Xoshiro256 as Rng};

/// Mixes labelled parts into one 64-bit seed (FNV-1a over the parts, then
/// SplitMix64 so nearby inputs give unrelated seeds).
pub fn seed_from(parts: &[&dyn SeedPart]) -> u64 {
    let mut h = Fnv1a::new();
    for part in parts {
        h.write(&part.bytes());
        // Separator so ("ab","c") and ("a","bc") differ.
        h.write(&[0xff]);
    }
    splitmix(&mut h.finish())
}

/// Something that can take part in a seed.
pub trait SeedPart {
    /// The bytes hashed into the seed.
    fn bytes(&self) -> Vec<u8>;
}

impl SeedPart for str {
    fn bytes(&self) -> Vec<u8> {
        self.as_bytes().to_vec()
    }
}

impl SeedPart for &str {
    fn bytes(&self) -> Vec<u8> {
        self.as_bytes().to_vec()
    }
}

impl SeedPart for u64 {
    fn bytes(&self) -> Vec<u8> {
        self.to_le_bytes().to_vec()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_stream_and_labels_separate() {
        let mut a = Rng::new(7);
        let mut b = Rng::new(7);
        for _ in 0..100 {
            assert_eq!(a.next_u64(), b.next_u64());
        }
        assert_ne!(seed_from(&[&"ab", &"c"]), seed_from(&[&"a", &"bc"]));
        assert_ne!(seed_from(&[&1u64]), seed_from(&[&2u64]));
    }
}
