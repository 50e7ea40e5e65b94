//! The MASTAVN simulator: procedurally generated indoor scenes on a grid,
//! teams of agents that move on the navigation graph, depth views by ray
//! casting, deterministic episode sets, navigation metrics and baseline
//! policies.
//!
//! Layers, bottom up: [`rng`], [`material`] and [`heading`] → [`scene`] → [`nav`] →
//! [`generate`] and [`set`] → [`vision`] and [`world`] → [`episode`] →
//! [`env`] → [`metrics`] and [`baseline`]; [`draw`] writes PNGs.

pub mod baseline;
pub mod draw;
pub mod env;
pub mod episode;
pub mod error;
pub mod generate;
pub mod heading;
pub mod hearing;
pub mod material;
pub mod metrics;
pub mod nav;
pub mod rng;
pub mod scene;
pub mod set;
pub mod stats;
pub mod vision;
pub mod walk;
pub mod world;

pub use env::{Env, EnvConfig, ObsMut, Observations, Outcome, RewardConfig};
pub use episode::{Episode, EpisodeSet, EpisodeSpec, Sounds};
pub use error::SimError;
pub use nav::{Action, Heading, Pose};
pub use scene::Scene;
pub use set::{SceneSet, Split};
pub use vision::Camera;
pub use world::World;

#[cfg(any(test, feature = "fixtures"))]
pub mod fixtures;
