//! Baseline policies that need no learning: random and oracle.
//!
//! - **random**: each agent picks one of the four actions uniformly, from a
//!   stream seeded by (seed, episode id), so results do not depend on the
//!   order episodes are run in. It calls STOP a quarter of the time, so it
//!   almost never succeeds.
//! - **random walk**: the random baseline of the published tables: moves
//!   uniformly among MOVE_FORWARD / TURN_LEFT / TURN_RIGHT and calls STOP
//!   only when standing on the target (a privileged stop).
//! - **oracle**: each agent follows a shortest path with the fewest turns
//!   among shortest paths and calls STOP on the target; with the metrics of
//!   [`crate::metrics`] it scores SR = SPL = SNA = 100%.

use crate::env::{Env, Observations};
use crate::nav::Action;
use crate::rng::{seed_from, Random, Rng};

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
    stop_at_goal: bool,
}

impl RandomPolicy {
    /// Uniform over all four actions.
    pub fn new(seed: u64) -> Self {
        RandomPolicy { seed, rng: Rng::new(seed), stop_at_goal: false }
    }

    /// Uniform over the three movement actions, STOP exactly on the target.
    pub fn walk(seed: u64) -> Self {
        RandomPolicy { stop_at_goal: true, ..RandomPolicy::new(seed) }
    }
}

impl Policy for RandomPolicy {
    fn needs_observations(&self) -> bool {
        false
    }

    fn begin_episode(&mut self, env: &Env) {
        self.rng = Rng::new(seed_from(&[&"random-policy", &self.seed, &u64::from(env.episode_id())]));
    }

    fn act(&mut self, env: &Env, _obs: &Observations, actions: &mut [Action]) {
        for (a, agent) in actions.iter_mut().zip(env.agents()) {
            *a = if !self.stop_at_goal {
                Action::from_index(self.rng.below(4))
            } else if agent.pose.node == env.goal().target() {
                Action::Stop
            } else {
                Action::from_index(1 + self.rng.below(3))
            };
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
