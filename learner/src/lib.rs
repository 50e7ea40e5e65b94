//! The learner side of MASTAVN: the training configuration, the PPO learner
//! step with single-process training, and evaluation of policies over
//! episode sets.

pub mod build;
pub mod checkpoint;
pub mod config;
pub mod error;
pub mod eval;
pub mod log;
pub mod malloc;
pub mod plot;
pub mod probe;
pub mod train;
pub mod validate;
