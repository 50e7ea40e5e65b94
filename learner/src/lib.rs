//! The learner side of MASTAVN. For now: evaluation of a policy over an
//! episode set. PPO training and the learner daemon build on this crate.

pub mod eval;
