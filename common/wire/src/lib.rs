//! The wire between actors and the learner.
//!
//! - **rollout sample**: one actor's segment (T steps × E envs × N agents)
//!   in one shared-memory sample: a `#[repr(C)]` [`RolloutHeader`] and a
//!   flat `f32` payload whose sections [`RolloutLayout`] places (observations,
//!   start state, actions, behaviour log-probs, values, rewards, active
//!   masks, dones, bootstrap values). The actor writes it straight into the
//!   loaned sample; the learner validates it ([`validate`]) and reads it in
//!   place. Nothing is serialised on this path.
//! - **run id**: every service name starts with `mastavn/<run id>/`, so runs
//!   on one machine do not see each other; the header repeats a hash of it.
//!
//! - **weight version**: the number of a parameter vector the learner
//!   publishes, from 1 and strictly increasing; [`weights`] broadcasts each
//!   version once to every actor.
//!
//! [`transport`] moves samples over iceoryx2 publish–subscribe, with an event
//! service next to it so the learner sleeps until a sample is ready.

pub mod admin;
pub mod bench;
pub mod layout;
pub mod transport;
pub mod weights;

pub use layout::{validate, validate_on, Reject, RolloutDims, RolloutHeader, RolloutLayout, ACTIONS, MAGIC};
pub use transport::{
    now_ns, ReceivedRollout, RolloutLoan, RolloutReceiver, RolloutSender, SegmentStats, TransportError,
};
pub use weights::{
    validate_weights, WeightsCounters, WeightsError, WeightsHeader, WeightsPublisher, WeightsSubscriber,
    WeightsUpdate, WEIGHTS_MAGIC,
};

/// A stable 64-bit hash of a run id (FNV-1a), carried in every header.
pub fn run_hash(run_id: &str) -> u64 {
    mastavn_mix::fnv1a(run_id.as_bytes())
}
