//! A training run as the actor daemon, the learner daemon, single-process
//! training and the command line all see it:
//!
//! - [`config::TrainConfig`] and its presets (`configs/` in this crate);
//! - what is built from it ([`build`]): the world, the policy, the
//!   environment shards ([`shards::Shards`]) and the actor loop that runs
//!   the policy over them ([`collect::Collector`]) into a
//!   [`segment::Segment`], whose rollout-sample form the actor daemon sends
//!   and the learner trains on;
//! - policy checkpoints and their metadata ([`checkpoint`]), the flat
//!   weights vector the weights service carries ([`flat`]);
//! - evaluation of a policy over an episode set ([`eval`]), the update log
//!   ([`log`]), errors ([`error`]), the run spec and what the daemons agree
//!   on about the transport ([`spec`]);
//! - the throughput of environment shards ([`bench`]).

pub mod bench;
pub mod build;
pub mod checkpoint;
pub mod collect;
pub mod config;
pub mod error;
pub mod eval;
pub mod flat;
pub mod log;
pub mod malloc;
pub mod segment;
pub mod shards;
pub mod spec;

pub use spec::{RunSpec, RuntimeError};
