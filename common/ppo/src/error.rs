//! The one error type of the crate: bad configuration (naming the key), buffers or model
//! outputs that do not fit the rollout, and errors of the tape underneath.

use mastavn_nn::NnError;
use thiserror::Error;

/// Everything that can go wrong in a PPO update.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum PpoError {
    /// A configuration value outside its valid range.
    #[error("ppo config: `{key}` = {value}: {reason}")]
    Config {
        /// The config key, as spelled in the serde file.
        key: &'static str,
        /// The offending value, printed.
        value: String,
        /// What a valid value looks like.
        reason: &'static str,
    },
    /// More minibatches than environments: a minibatch would hold no sequence.
    #[error("ppo: {minibatches} minibatches requested but the rollout has only {envs} environments")]
    TooManyMinibatches {
        /// `PpoConfig::minibatches`.
        minibatches: usize,
        /// Environments in the rollout.
        envs: usize,
    },
    /// A tensor or slice whose size does not match the batch it belongs to.
    #[error("ppo: {what}: expected {expected}, got {got:?}")]
    Shape {
        /// Which input (for example "logits" or "values").
        what: &'static str,
        /// The expected size, in words.
        expected: String,
        /// The shape or length given.
        got: Vec<usize>,
    },
    /// An error of the autodiff tape (a model's forward pass, backward, Adam).
    #[error(transparent)]
    Nn(#[from] NnError),
}
