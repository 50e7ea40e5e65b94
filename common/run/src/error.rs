//! The errors of a training run.

use crate::collect::CollectError;
use mastavn_model::ModelError;
use mastavn_ppo::PpoError;
use mastavn_sim::SimError;

use crate::build::BuildError;
use crate::checkpoint::PolicyCheckpointError;

/// Errors of a training run.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// Simulator.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// Policy.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// Actor loop.
    #[error(transparent)]
    Collect(#[from] CollectError),
    /// PPO.
    #[error(transparent)]
    Ppo(#[from] PpoError),
    /// Building the world, the policy or the actor's environments.
    #[error(transparent)]
    Build(#[from] BuildError),
    /// Writing a checkpoint.
    #[error(transparent)]
    Checkpoint(Box<PolicyCheckpointError>),
}

impl From<PolicyCheckpointError> for TrainError {
    fn from(e: PolicyCheckpointError) -> Self {
        TrainError::Checkpoint(Box::new(e))
    }
}
