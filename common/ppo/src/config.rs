//! PPO hyper-parameters: one serde struct (unknown keys refused, missing keys take the
//! defaults below), its validation, and the linear learning-rate schedule.
//!
//! Defaults follow the paper and SoundSpaces' AV-Nav PPO (facebookresearch/sound-spaces, `ss_baselines/av_nav/config/default.py`), except the
//! entropy coefficient, for which we start from cleanrl's 0.01.

use mastavn_nn::optim::AdamConfig;
use serde::{Deserialize, Serialize};

use crate::error::PpoError;

/// What an update minimises (see [`crate::loss`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Objective {
    /// PPO's clipped surrogate, value and entropy terms (paper eq. 2–3).
    #[default]
    Ppo,
    /// Imitation of the teacher's actions (DAgger's update): cross-entropy against the
    /// teacher label in place of the surrogate, the same value and entropy terms.
    Imitation,
}

/// Hyper-parameters of one PPO learner.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PpoConfig {
    /// Discount factor γ of future rewards, in [0, 1].
    pub gamma: f32,
    /// GAE's λ, trading bias (0: one-step TD) against variance (1: Monte Carlo), in [0, 1].
    pub gae_lambda: f32,
    /// Surrogate clip ε: the ratio's useful range is [1 − ε, 1 + ε]; > 0.
    pub clip: f32,
    /// Value clip ε_v: the new value may move at most this far from the old one before the
    /// clipped term takes over; > 0 (a huge value disables the clip).
    pub value_clip: f32,
    /// Weight c_v of the value loss; ≥ 0.
    pub value_coef: f32,
    /// Weight c_e of the entropy bonus; ≥ 0. SoundSpaces used 0.20 for AV-Nav; 0.01 is
    /// cleanrl's default and ours until a sweep says otherwise.
    pub entropy_coef: f32,
    /// Passes over each rollout; ≥ 1.
    pub epochs: usize,
    /// Minibatches per epoch, split by environment; ≥ 1 and at most the rollout's env count.
    pub minibatches: usize,
    /// Data-parallel shards of each minibatch, each on its own thread: the minibatch's
    /// environments are cut into this many parts (fewer if it has fewer environments),
    /// each part's forward and backward pass runs on a thread, and the gradients are
    /// summed in part order. Results depend on this number (float sums in another
    /// order), never on the machine or the thread timing; ≥ 1 (1: a single thread).
    pub threads: usize,
    /// Global gradient L2 norm above which gradients are scaled down; > 0.
    pub max_grad_norm: f32,
    /// Adam learning rate (1e-4 replica-like, 5e-5 mp3d-like); > 0.
    pub lr: f32,
    /// Adam's ε in the denominator; > 0.
    pub adam_eps: f32,
    /// Decay the learning rate linearly to 0 over the run (see [`PpoConfig::lr_at`]).
    pub lr_decay: bool,
    /// Normalise advantages to zero mean and unit variance per minibatch, over its active
    /// agent-steps.
    pub normalize_advantages: bool,
    /// Decay the surrogate clip ε linearly to 0 over the run, as the learning rate
    /// (SoundSpaces' `use_linear_clip_decay`; see [`PpoConfig::clip_at`]).
    pub clip_decay: bool,
    /// Value normalisation (MAPPO's `use_valuenorm`, [`crate::ValueNorm`]): the critic
    /// regresses returns normalised by their running mean and variance, and its outputs
    /// are mapped back to returns for GAE.
    pub value_norm: bool,
    /// The running statistics' decay per update, in (0, 1) (MAPPO: 0.99999).
    pub value_norm_beta: f64,
    /// Huber value loss with this δ in place of the squared error (MAPPO: 10, with
    /// `use_huber_loss`); 0 keeps ½ e². The value clip applies to either.
    pub huber_delta: f32,
}

impl Default for PpoConfig {
    fn default() -> Self {
        PpoConfig {
            gamma: 0.99,
            gae_lambda: 0.95,
            clip: 0.1,
            value_clip: 0.1,
            value_coef: 0.5,
            entropy_coef: 0.01,
            epochs: 4,
            minibatches: 1,
            threads: 2,
            max_grad_norm: 0.5,
            lr: 1e-4,
            adam_eps: 1e-5,
            lr_decay: false,
            normalize_advantages: true,
            clip_decay: false,
            value_norm: false,
            value_norm_beta: 0.99999,
            huber_delta: 0.0,
        }
    }
}

fn bad(key: &'static str, value: impl std::fmt::Display, reason: &'static str) -> PpoError {
    PpoError::Config { key, value: value.to_string(), reason }
}

/// `x` in [0, 1] (false for NaN).
fn unit(x: f32) -> bool {
    (0.0..=1.0).contains(&x)
}

/// `x` finite and > 0.
fn positive(x: f32) -> bool {
    x.is_finite() && x > 0.0
}

/// `x` finite and ≥ 0.
fn non_negative(x: f32) -> bool {
    x.is_finite() && x >= 0.0
}

impl PpoConfig {
    /// Checks every field; the error names the first bad key.
    pub fn validate(&self) -> Result<(), PpoError> {
        let real =
            |key, x: f32, ok: fn(f32) -> bool, reason| if ok(x) { Ok(()) } else { Err(bad(key, x, reason)) };
        real("gamma", self.gamma, unit, "must lie in [0, 1]")?;
        real("gae_lambda", self.gae_lambda, unit, "must lie in [0, 1]")?;
        real("clip", self.clip, positive, "must be positive")?;
        real("value_clip", self.value_clip, positive, "must be positive")?;
        real("value_coef", self.value_coef, non_negative, "must be finite and non-negative")?;
        real("entropy_coef", self.entropy_coef, non_negative, "must be finite and non-negative")?;
        if self.epochs == 0 {
            return Err(bad("epochs", self.epochs, "must be at least 1"));
        }
        if self.threads == 0 {
            return Err(bad("threads", self.threads, "must be at least 1"));
        }
        if self.minibatches == 0 {
            return Err(bad("minibatches", self.minibatches, "must be at least 1"));
        }
        real("max_grad_norm", self.max_grad_norm, positive, "must be positive")?;
        real("lr", self.lr, positive, "must be positive")?;
        real("adam_eps", self.adam_eps, positive, "must be positive")?;
        if !(self.value_norm_beta > 0.0 && self.value_norm_beta < 1.0) {
            return Err(bad("value_norm_beta", self.value_norm_beta, "must lie in (0, 1)"));
        }
        real(
            "huber_delta",
            self.huber_delta,
            non_negative,
            "must be finite and non-negative (0: squared error)",
        )?;
        Ok(())
    }

    /// Adam settings for this config (β₁ 0.9, β₂ 0.999, as PyTorch's defaults).
    pub fn adam_config(&self) -> AdamConfig {
        AdamConfig { lr: self.lr, eps: self.adam_eps, ..AdamConfig::default() }
    }

    /// The surrogate clip ε for iteration `iteration` (0-based) of `num_iterations`:
    /// [`linear_lr`]'s schedule of `clip` when `clip_decay` is on, else `clip`. (At the
    /// last iteration ε is `clip / num_iterations`; past the end it stays at a millionth
    /// of `clip`, never 0.)
    pub fn clip_at(&self, iteration: u64, num_iterations: u64) -> f32 {
        if self.clip_decay {
            linear_lr(self.clip, iteration, num_iterations).max(self.clip * 1e-6)
        } else {
            self.clip
        }
    }

    /// Learning rate for iteration `iteration` (0-based) of `num_iterations`:
    /// [`linear_lr`] when `lr_decay` is on, else `lr`.
    pub fn lr_at(&self, iteration: u64, num_iterations: u64) -> f32 {
        if self.lr_decay {
            linear_lr(self.lr, iteration, num_iterations)
        } else {
            self.lr
        }
    }
}

/// cleanrl's annealing: `base · (1 − iteration / num_iterations)`, so iteration 0 uses the
/// full rate and the last one `base / num_iterations`; never negative. `num_iterations` 0
/// gives `base`.
pub fn linear_lr(base: f32, iteration: u64, num_iterations: u64) -> f32 {
    if num_iterations == 0 {
        return base;
    }
    let frac = 1.0 - iteration as f64 / num_iterations as f64;
    (base as f64 * frac.max(0.0)) as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    fn key_of(cfg: PpoConfig) -> &'static str {
        match cfg.validate() {
            Err(PpoError::Config { key, .. }) => key,
            other => panic!("expected a config error, got {other:?}"),
        }
    }

    #[test]
    fn defaults_are_valid_and_match_the_spec() {
        let c = PpoConfig::default();
        c.validate().unwrap();
        assert_eq!((c.gamma, c.gae_lambda, c.clip, c.epochs, c.minibatches), (0.99, 0.95, 0.1, 4, 1));
        assert_eq!((c.value_coef, c.max_grad_norm, c.lr, c.adam_eps), (0.5, 0.5, 1e-4, 1e-5));
    }

    #[test]
    fn validation_errors_name_the_key() {
        let d = PpoConfig::default;
        assert_eq!(key_of(PpoConfig { lr: -1e-4, ..d() }), "lr");
        assert_eq!(key_of(PpoConfig { lr: f32::NAN, ..d() }), "lr");
        assert_eq!(key_of(PpoConfig { clip: 0.0, ..d() }), "clip");
        assert_eq!(key_of(PpoConfig { value_clip: -0.1, ..d() }), "value_clip");
        assert_eq!(key_of(PpoConfig { epochs: 0, ..d() }), "epochs");
        assert_eq!(key_of(PpoConfig { minibatches: 0, ..d() }), "minibatches");
        assert_eq!(key_of(PpoConfig { threads: 0, ..d() }), "threads");
        assert_eq!(key_of(PpoConfig { gamma: 1.01, ..d() }), "gamma");
        assert_eq!(key_of(PpoConfig { gamma: -0.1, ..d() }), "gamma");
        assert_eq!(key_of(PpoConfig { gae_lambda: f32::NAN, ..d() }), "gae_lambda");
        assert_eq!(key_of(PpoConfig { value_coef: -0.5, ..d() }), "value_coef");
        assert_eq!(key_of(PpoConfig { entropy_coef: f32::INFINITY, ..d() }), "entropy_coef");
        assert_eq!(key_of(PpoConfig { max_grad_norm: 0.0, ..d() }), "max_grad_norm");
        assert_eq!(key_of(PpoConfig { adam_eps: 0.0, ..d() }), "adam_eps");
        assert_eq!(key_of(PpoConfig { value_norm_beta: 1.0, ..d() }), "value_norm_beta");
        assert_eq!(key_of(PpoConfig { value_norm_beta: f64::NAN, ..d() }), "value_norm_beta");
        assert_eq!(key_of(PpoConfig { huber_delta: -1.0, ..d() }), "huber_delta");
        // Edges that are valid.
        PpoConfig { gamma: 1.0, gae_lambda: 0.0, entropy_coef: 0.0, ..d() }.validate().unwrap();
        let msg = PpoConfig { lr: -1.0, ..d() }.validate().unwrap_err().to_string();
        assert!(msg.contains("`lr`") && msg.contains("-1"), "{msg}");
    }

    #[test]
    fn serde_fills_defaults_and_refuses_unknown_keys() {
        let c: PpoConfig = serde_json::from_str(r#"{"entropy_coef": 0.2, "lr_decay": true}"#).unwrap();
        assert_eq!(c, PpoConfig { entropy_coef: 0.2, lr_decay: true, ..PpoConfig::default() });
        let err = serde_json::from_str::<PpoConfig>(r#"{"learning_rate": 1e-3}"#).unwrap_err();
        assert!(err.to_string().contains("learning_rate"), "{err}");
        let round: PpoConfig = serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
        assert_eq!(round, c);
    }

    #[test]
    fn linear_schedule_anneals_to_zero() {
        assert_eq!(linear_lr(1e-3, 0, 10), 1e-3);
        assert!((linear_lr(1e-3, 5, 10) - 5e-4).abs() < 1e-9);
        assert!((linear_lr(1e-3, 9, 10) - 1e-4).abs() < 1e-9);
        assert_eq!(linear_lr(1e-3, 10, 10), 0.0);
        assert_eq!(linear_lr(1e-3, 20, 10), 0.0);
        assert_eq!(linear_lr(1e-3, 3, 0), 1e-3);
        let c = PpoConfig { lr: 2e-4, ..PpoConfig::default() };
        assert_eq!(c.lr_at(5, 10), 2e-4);
        let c = PpoConfig { lr_decay: true, ..c };
        assert!((c.lr_at(5, 10) - 1e-4).abs() < 1e-9);
        assert_eq!(c.clip_at(5, 10), 0.1, "the clip stays unless clip_decay");
        let c = PpoConfig { clip_decay: true, ..c };
        assert!((c.clip_at(5, 10) - 0.05).abs() < 1e-7);
        assert!((c.clip_at(9, 10) - 0.01).abs() < 1e-7);
        assert_eq!(c.adam_config().eps, 1e-5);
    }
}
