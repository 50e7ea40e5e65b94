//! The bit mixers and random streams behind every deterministic stream and hash of the
//! project, written once here: scenes, episodes, sounds, initial weights and sampling are
//! reproducible across machines and dependency upgrades because their bits come from these
//! lines.
//!
//! - [`splitmix64`]: one step of SplitMix64 (Steele, Lea and Flood 2014); [`SplitMix`] is
//!   the generator made of it (initial weights, action sampling, minibatches, the procedural
//!   sounds) and it seeds [`Xoshiro256`].
//! - [`Xoshiro256`]: xoshiro256** (Blackman and Vigna 2018), the simulator's generator
//!   (scenes, episodes, baseline policies).
//! - [`Random`]: the draws both generators share (uniform floats and integers, normals,
//!   choices), each defined once on top of `next_u64`, so that a draw means the same bits
//!   whichever generator makes it.
//! - [`Fnv1a`]: the 64-bit FNV-1a hash (Fowler, Noll, Vo) of labelled seeds, run ids and
//!   weights.

#![warn(missing_docs)]

/// Advances `state` by one SplitMix64 step and returns its output.
#[inline]
pub fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Draws made of a stream of 64-bit words. Every method is defined here once, from
/// [`Random::next_u64`] alone.
pub trait Random {
    /// The next 64 random bits.
    fn next_u64(&mut self) -> u64;

    /// Uniform in `[0, 1)` with 53 random bits.
    #[inline]
    fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in `[lo, hi)`.
    #[inline]
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }

    /// `true` with probability `p`.
    #[inline]
    fn chance(&mut self, p: f64) -> bool {
        self.unit() < p
    }

    /// Standard normal by Box–Muller (one of the pair is discarded: simplicity over speed).
    fn normal(&mut self) -> f64 {
        // 1 - u lies in (0, 1], so the logarithm is finite.
        let u1 = 1.0 - self.unit();
        let u2 = self.unit();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    /// Exponentially distributed with mean `mean` (the waiting time between Poisson events).
    fn exponential(&mut self, mean: f64) -> f64 {
        -mean * (1.0 - self.unit()).ln()
    }

    /// Uniform integer in `0..n` (Lemire's multiply-shift with rejection); `n` must be
    /// positive.
    fn below(&mut self, n: usize) -> usize {
        assert!(n > 0, "Random::below(0)");
        let n = n as u64;
        loop {
            let m = u128::from(self.next_u64()) * u128::from(n);
            if m as u64 >= n.wrapping_neg() % n {
                return (m >> 64) as usize;
            }
        }
    }

    /// Uniform integer in `lo..=hi`.
    fn range(&mut self, lo: usize, hi: usize) -> usize {
        assert!(lo <= hi, "Random::range({lo}, {hi})");
        lo + self.below(hi - lo + 1)
    }

    /// Uniform `u32` in `lo..=hi`.
    fn range_u32(&mut self, lo: u32, hi: u32) -> u32 {
        self.range(lo as usize, hi as usize) as u32
    }

    /// Integer in `lo..=hi` as `lo + next_u64() % (hi - lo + 1)`: biased by at most
    /// (hi − lo + 1) / 2⁶⁴, and the draw the procedural sounds were made with (their bits
    /// depend on it, so it stays beside [`Random::range`]).
    fn range_mod(&mut self, lo: usize, hi: usize) -> usize {
        assert!(lo <= hi, "Random::range_mod({lo}, {hi})");
        lo + (self.next_u64() % (hi - lo + 1) as u64) as usize
    }

    /// A uniformly chosen element; `items` must not be empty.
    fn pick<'a, T>(&mut self, items: &'a [T]) -> &'a T {
        &items[self.below(items.len())]
    }

    /// Fisher–Yates shuffle.
    fn shuffle<T>(&mut self, items: &mut [T]) {
        for i in (1..items.len()).rev() {
            let j = self.below(i + 1);
            items.swap(i, j);
        }
    }
}

/// SplitMix64 as a generator: 64-bit state, passes BigCrush, trivially seedable.
#[derive(Clone, Debug)]
pub struct SplitMix {
    state: u64,
}

impl SplitMix {
    /// A generator whose stream depends only on `seed`.
    pub fn new(seed: u64) -> Self {
        SplitMix { state: seed }
    }
}

impl Random for SplitMix {
    #[inline]
    fn next_u64(&mut self) -> u64 {
        splitmix64(&mut self.state)
    }
}

/// A xoshiro256** generator, its state seeded by four SplitMix64 steps.
#[derive(Clone, Debug)]
pub struct Xoshiro256 {
    s: [u64; 4],
}

impl Xoshiro256 {
    /// A generator whose whole stream is fixed by `seed`.
    pub fn new(seed: u64) -> Self {
        let mut sm = seed;
        let s = [splitmix64(&mut sm), splitmix64(&mut sm), splitmix64(&mut sm), splitmix64(&mut sm)];
        Xoshiro256 { s }
    }
}

impl Random for Xoshiro256 {
    #[inline]
    fn next_u64(&mut self) -> u64 {
        let result = self.s[1].wrapping_mul(5).rotate_left(7).wrapping_mul(9);
        let t = self.s[1] << 17;
        self.s[2] ^= self.s[0];
        self.s[3] ^= self.s[1];
        self.s[1] ^= self.s[2];
        self.s[0] ^= self.s[3];
        self.s[2] ^= t;
        self.s[3] = self.s[3].rotate_left(45);
        result
    }
}

/// A 64-bit FNV-1a hash, fed bytes in order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Fnv1a(u64);

impl Default for Fnv1a {
    fn default() -> Self {
        Fnv1a::new()
    }
}

impl Fnv1a {
    /// The offset basis: the hash of no bytes.
    pub const fn new() -> Self {
        Fnv1a(0xcbf2_9ce4_8422_2325)
    }

    /// Hashes `bytes` in.
    #[inline]
    pub fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 ^= u64::from(b);
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01B3);
        }
    }

    /// The hash of everything written so far.
    pub fn finish(self) -> u64 {
        self.0
    }
}

/// FNV-1a of `bytes`.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h = Fnv1a::new();
    h.write(bytes);
    h.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splitmix64_is_the_published_stream() {
        // SplitMix64 seeded with 1234567, from the published C code.
        let mut s = 1234567;
        assert_eq!(splitmix64(&mut s), 6457827717110365317);
        assert_eq!(splitmix64(&mut s), 3203168211198807973);
    }

    #[test]
    fn generators_are_the_published_streams() {
        let mut r = SplitMix::new(1234567);
        assert_eq!(r.next_u64(), 6457827717110365317);
        // xoshiro256** from the state [1, 2, 3, 4] (the reference C code's first outputs).
        let mut x = Xoshiro256 { s: [1, 2, 3, 4] };
        assert_eq!([x.next_u64(), x.next_u64(), x.next_u64()], [11520, 0, 1509978240]);
    }

    #[test]
    fn draws_are_in_range_and_roughly_uniform() {
        let mut r = Xoshiro256::new(1);
        let mut counts = [0usize; 5];
        for _ in 0..50_000 {
            counts[r.below(5)] += 1;
        }
        for c in counts {
            assert!((9_000..11_000).contains(&c), "{counts:?}");
        }
        let mut s = SplitMix::new(2);
        for _ in 0..1000 {
            assert!((0.0..1.0).contains(&s.unit()));
            assert!((-1.0..1.0).contains(&s.uniform(-1.0, 1.0)));
            assert!((3..=5).contains(&s.range(3, 5)) && (3..=5).contains(&s.range_mod(3, 5)));
            assert!(s.exponential(2.0) >= 0.0);
        }
        let mut v: Vec<usize> = (0..20).collect();
        s.shuffle(&mut v);
        let mut sorted = v.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..20).collect::<Vec<_>>(), "a shuffle is a permutation");
        assert_ne!(v, sorted, "20 elements shuffled into their own order: 1 in 20!");
    }

    #[test]
    fn normal_has_unit_moments() {
        let mut r = SplitMix::new(7);
        let n = 20_000;
        let xs: Vec<f64> = (0..n).map(|_| r.normal()).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.03, "mean {mean}");
        assert!((var - 1.0).abs() < 0.05, "var {var}");
    }

    #[test]
    fn fnv1a_matches_the_reference_vectors() {
        // The FNV-1a 64-bit test vectors of the reference implementation.
        assert_eq!(fnv1a(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a(b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(fnv1a(b"foobar"), 0x8594_4171_f739_67e8);
        let mut h = Fnv1a::new();
        h.write(b"foo");
        h.write(b"bar");
        assert_eq!(h.finish(), fnv1a(b"foobar"), "bytes written in parts hash as one");
    }
}
