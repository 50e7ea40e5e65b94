//! Proximal Policy Optimisation (Schulman et al. 2017) for teams of agents, on the
//! `mastavn-nn` tape. The modules follow one PPO iteration in the order of the algorithm
//! (cleanrl's `ppo.py`):
//!
//! 1. [`config`]: hyper-parameters, validation, the linear learning-rate schedule (the first
//!    thing an iteration does is anneal the lr).
//! 2. [`rollout`]: preallocated buffers the actors' data is written into.
//! 3. [`gae`]: bootstrap and generalised advantage estimation, backwards in time.
//! 4. [`minibatch`]: epochs × minibatches, split by environment; flattening into a [`Batch`].
//! 5. [`loss`]: clipped policy loss, clipped value loss, entropy bonus, and the statistics.
//! 6. [`mod@update`]: the driver: zero grads → loss → backward → clip grads → Adam.
//!
//! # Terms
//!
//! - **Agent-step**: one agent at one time step of one environment; the unit of every
//!   buffer and of the loss. Its index is `(t, e, n)`: step, environment, agent.
//! - **Rollout** (or **segment**): T consecutive steps of E environments with N agents each,
//!   collected by one *behaviour policy* (the weights the actor used). A segment may cut
//!   episodes anywhere; episodes continue into the next segment.
//! - **Done**: `done[t][e]` says that environment e's episode ended *after* step t (success,
//!   all agents frozen, or the step limit; the step limit is treated as termination, as
//!   SoundSpaces and cleanrl do). Step t + 1 is then the first step of a new episode.
//! - **Active**: `active[t][e][n]` is false for an agent frozen after a wrong STOP. Inactive
//!   agent-steps are excluded from every loss term and every statistic, and an agent whose
//!   next step is inactive has reached the end of *its* episode (see [`gae`]).
//! - **Value**: the critic's estimate V(s) of the discounted return from an agent-step,
//!   recorded by the behaviour policy (the *old value* of the value clip).
//! - **Bootstrap value**: V of the step just after the segment, per (env, agent); it stands
//!   in for the rewards beyond the segment when that episode has not ended.
//! - **Advantage**: how much better the taken action was than the critic expected,
//!   A_t = Σ_k (γλ)^k δ_{t+k} with δ_t = r_t + γ V_{t+1} − V_t, summed within the episode.
//! - **Return** (the critic's target): R_t = A_t + V_t, the λ-return.
//! - **Ratio**: r = π_θ(a|s) / π_behaviour(a|s) = exp(log π_θ − log π_behaviour).
//!
//! # Example: one iteration
//!
//! ```
//! use mastavn_nn::optim::Adam;
//! use mastavn_nn::{ParamStore, Tensor};
//! use mastavn_ppo::{update, Advantages, PpoConfig, Rollout};
//!
//! // A "model" with one parameter row of 4 logits and a scalar value, shared by all samples.
//! let mut store = ParamStore::new();
//! let w = store.insert("logits", Tensor::zeros(&[1, 4]).unwrap()).unwrap();
//! let v = store.insert("value", Tensor::zeros(&[1]).unwrap()).unwrap();
//! let cfg = PpoConfig::default();
//! cfg.validate().unwrap();
//! let mut adam = Adam::new(cfg.adam_config(), &store);
//!
//! let (steps, envs, agents) = (3, 2, 1);
//! let mut rollout = Rollout::new(steps, envs, agents);
//! for i in 0..rollout.len() {
//!     rollout.actions_mut()[i] = i % 4;
//!     rollout.log_probs_mut()[i] = -(4f32.ln()); // uniform behaviour policy
//!     rollout.rewards_mut()[i] = if i % 4 == 0 { 1.0 } else { 0.0 };
//! }
//! let stats = update(&cfg, &mut store, &mut adam, &rollout, 7, |tape, store, env_ids| {
//!     let rows = steps * env_ids.len() * agents;
//!     let ones = tape.constant(Tensor::full(&[rows, 1], 1.0)?);
//!     let logits = tape.param(store, w);
//!     let logits = tape.matmul(ones, logits)?; // [rows, 4]
//!     let value = tape.param(store, v);
//!     let values = tape.mul(ones, value)?; // [rows, 1]
//!     Ok((logits, values))
//! })
//! .unwrap();
//! assert_eq!(stats.optimizer_steps, cfg.epochs * cfg.minibatches);
//! // Action 0 earned the reward, so its logit went up.
//! assert!(store.value(w).data()[0] > store.value(w).data()[1]);
//! # let _ = Advantages::compute(&rollout, 0.99, 0.95);
//! ```

#![warn(missing_docs)]

pub mod config;
pub mod error;
pub mod gae;
pub mod loss;
pub mod minibatch;
pub mod rollout;
pub mod update;
pub mod value_norm;

pub use config::{linear_lr, Objective, PpoConfig};
pub use error::PpoError;
pub use gae::{explained_variance, Advantages};
pub use loss::{greedy, imitation_loss, ppo_loss, LossStats, PpoLoss};
pub use minibatch::{minibatch_envs, Batch};
pub use rollout::{AgentStep, Rollout};
pub use update::{update, update_with, UpdateStats};
pub use value_norm::ValueNorm;

/// Proptest settings for this crate's tests: a fixed seed so that CI runs the same cases
/// every time, and no regression files written into the source tree.
#[cfg(test)]
pub(crate) fn prop_config(cases: u32) -> proptest::test_runner::Config {
    proptest::test_runner::Config {
        cases,
        rng_seed: proptest::test_runner::RngSeed::Fixed(0x7070_6f21),
        failure_persistence: None,
        ..Default::default()
    }
}
