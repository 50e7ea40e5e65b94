//! The distributed runtime: the same actor loop and PPO step as
//! `train --inline`, in separate processes that meet over iceoryx2.
//!
//! - **learner** ([`learner::run_learner`]): receives rollout samples from
//!   every actor, validates them, assembles a batch, runs PPO, publishes each
//!   new **weight version** once into shared memory, checkpoints, writes
//!   metrics, stops at the env-step budget.
//! - **actor** ([`actor::run_actor`]): E environment shards × N agents,
//!   batched `act`, each segment written straight into a loaned rollout
//!   sample; picks up the newest weight version between rollouts.
//! - **mode**: `sync` — each actor sends one rollout per version and waits
//!   for the next (on-policy, bit-reproducible); `async` — actors never
//!   wait, and the learner drops rollouts more than `max_policy_lag`
//!   versions behind (counted).
//! - **launcher** ([`launcher::launch`]): starts the learner and the actors
//!   as child processes of the `mastavn` binary, hands them the run spec
//!   (bincode over stdin), restarts crashed actors with back-off, forwards
//!   SIGINT/SIGTERM, and leaves no process and no shared memory behind.
//! - **run id**: prefixes every service name, so runs side by side on one
//!   machine do not meet.

pub mod actor;
pub mod flat;
pub mod launcher;
pub mod learner;
pub mod spec;

pub use spec::{RunSpec, RuntimeError};
