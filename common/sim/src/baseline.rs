//! Baseline policies that need no learning: random and oracle.
//!
//! - **random**: each agent picks one of the four actions uniformly, from a
//!   stream seeded by (seed, episode id), so results do not depend on the
//!   order episodes are run in.
//! - **oracle**: each agent follows a shortest path with the fewest turns
//!   among shortest paths and calls STOP on the target; with the metrics of
//!   [`crate::metrics`] it scores SR = SPL = SNA = 100%.

use crate::env::{Env, Observations};
use crate::nav::Action;
use crate::rng::{seed_from, Rng};

/// A policy acting for every agent of one environment.
pub trait Policy {
    /// Whether it reads observations (blind ones save the rendering).
    fn needs_observations(&self) -> bool;
    /// Called after each reset.
    fn begin_episode(&mut self, env: &Env);
    /// Writes one action per agent.
    fn act(&mut self, env: &Env, obs: &Observations, actions: &mut [Action]);
}

/// Uniformly random actions.
pub struct RandomPolicy {
    seed: u64,
    rng: Rng,
}

impl RandomPolicy {
    /// A random policy with its own seed.
    pub fn new(seed: u64) -> Self {
        RandomPolicy {
            seed,
            rng: Rng::new(seed),
        }
    }
}

impl Policy for RandomPolicy {
    fn needs_observations(&self) -> bool {
        false
    }

    fn begin_episode(&mut self, env: &Env) {
        self.rng = Rng::new(seed_from(&[
            &"random-policy",
            &self.seed,
            &u64::from(env.episode_id()),
        ]));
    }

    fn act(&mut self, _env: &Env, _obs: &Observations, actions: &mut [Action]) {
        for a in actions {
            *a = Action::from_index(self.rng.below(4));
        }
    }
}

/// Shortest paths with the fewest turns, using the privileged goal field.
#[derive(Default)]
pub struct OraclePolicy;

impl Policy for OraclePolicy {
    fn needs_observations(&self) -> bool {
        false
    }

    fn begin_episode(&mut self, _env: &Env) {}

    fn act(&mut self, env: &Env, _obs: &Observations, actions: &mut [Action]) {
        for (a, agent) in actions.iter_mut().zip(env.agents()) {
            *a = env.goal().best_action(env.scene(), agent.pose);
        }
    }
}
