//! Value normalisation (MAPPO's `ValueNorm`, marlbenchmark/on-policy
//! `onpolicy/utils/valuenorm.py`): running, debiased estimates of the mean and variance of
//! the returns, so that the critic regresses returns of unit scale whatever the reward
//! scale, and its outputs are mapped back to returns wherever they meet rewards.
//!
//! With `beta` the decay per update (MAPPO: 0.99999), after each batch x of returns
//!
//! ```text
//! m  ← β m  + (1 − β) mean(x)
//! s  ← β s  + (1 − β) mean(x²)
//! d  ← β d  + (1 − β)                    (the debiasing term: 1 − βⁿ after n updates)
//! μ  = m / max(d, 1e-5),  σ² = max(s / max(d, 1e-5) − μ², 1e-2)
//! ```
//!
//! so the first update gives the batch's own mean and variance, and later ones weigh every
//! batch alike for as long as βⁿ ≈ 1 (a near-cumulative average with MAPPO's β). The
//! critic's outputs (and the rollout's recorded values) live in normalised units:
//! [`ValueNorm::denormalize`] maps them to returns before GAE, and the loss regresses them
//! on [`ValueNorm::normalize`]d returns.

use serde::{Deserialize, Serialize};

/// Smallest debiasing term divided by (MAPPO's `epsilon`).
const MIN_DEBIAS: f64 = 1e-5;
/// Smallest variance (MAPPO's `var.clamp(min=1e-2)`).
const MIN_VAR: f64 = 1e-2;

/// Running statistics of the returns; all zero until the first [`ValueNorm::update`],
/// when normalising is the identity.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ValueNorm {
    /// The running mean of the returns, not yet debiased.
    pub mean: f64,
    /// The running mean of their squares, not yet debiased.
    pub mean_sq: f64,
    /// The debiasing term, 1 − βⁿ after n updates.
    pub debias: f64,
}

impl ValueNorm {
    /// Folds in the returns `x` where `mask` holds, with decay `beta` in (0, 1); nothing
    /// changes when none is selected.
    pub fn update(&mut self, x: &[f32], mask: &[bool], beta: f64) {
        let (mut n, mut sum, mut sum_sq) = (0usize, 0.0f64, 0.0f64);
        for (&v, _) in x.iter().zip(mask).filter(|(_, &m)| m) {
            n += 1;
            sum += v as f64;
            sum_sq += v as f64 * v as f64;
        }
        if n == 0 {
            return;
        }
        let (batch_mean, batch_sq) = (sum / n as f64, sum_sq / n as f64);
        self.mean = beta * self.mean + (1.0 - beta) * batch_mean;
        self.mean_sq = beta * self.mean_sq + (1.0 - beta) * batch_sq;
        self.debias = beta * self.debias + (1.0 - beta);
    }

    /// Whether any update was made: before, normalising is the identity.
    pub fn is_fitted(&self) -> bool {
        self.debias > 0.0
    }

    /// The debiased mean and standard deviation; (0, 1) before the first update.
    pub fn mean_std(&self) -> (f64, f64) {
        if !self.is_fitted() {
            return (0.0, 1.0);
        }
        let d = self.debias.max(MIN_DEBIAS);
        let mean = self.mean / d;
        let var = (self.mean_sq / d - mean * mean).max(MIN_VAR);
        (mean, var.sqrt())
    }

    /// A return in normalised units.
    pub fn normalize(&self, x: f32) -> f32 {
        let (mean, std) = self.mean_std();
        ((x as f64 - mean) / std) as f32
    }

    /// A critic output (normalised units) as a return.
    pub fn denormalize(&self, v: f32) -> f32 {
        let (mean, std) = self.mean_std();
        (v as f64 * std + mean) as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_update_gives_the_batch_statistics_and_the_maps_invert() {
        let mut n = ValueNorm::default();
        assert_eq!((n.normalize(3.5), n.denormalize(-2.0)), (3.5, -2.0), "identity before any update");
        // Masked-out rows do not count: the mean of 2, 4, 6 is 4, the variance 8/3.
        n.update(&[2.0, 100.0, 4.0, 6.0], &[true, false, true, true], 0.99999);
        let (mean, std) = n.mean_std();
        assert!((mean - 4.0).abs() < 1e-9 && (std * std - 8.0 / 3.0).abs() < 1e-6, "{mean} {std}");
        for x in [-7.0f32, 0.0, 4.0, 12.5] {
            assert!((n.denormalize(n.normalize(x)) - x).abs() < 1e-5);
        }
        assert!((n.normalize(4.0 + std as f32)).abs() - 1.0 < 1e-5);
        // Nothing selected: nothing changes.
        let before = n;
        n.update(&[1.0], &[false], 0.99999);
        assert_eq!(n, before);
    }

    #[test]
    fn a_near_one_beta_averages_the_batches_alike() {
        // Two batches of constant returns 0 and 10: the debiased mean is their average
        // and the variance that of the pooled samples.
        let mut n = ValueNorm::default();
        n.update(&[0.0; 4], &[true; 4], 0.99999);
        n.update(&[10.0; 4], &[true; 4], 0.99999);
        let (mean, std) = n.mean_std();
        assert!((mean - 5.0).abs() < 1e-3 && (std - 5.0).abs() < 1e-3, "{mean} {std}");
        // Constant returns have no spread: the variance floor keeps the maps finite.
        let mut c = ValueNorm::default();
        c.update(&[3.0; 8], &[true; 8], 0.99999);
        assert_eq!(c.mean_std().1, MIN_VAR.sqrt());
    }
}
