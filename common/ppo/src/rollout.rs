//! The rollout buffers: everything PPO (and imitation of a teacher) needs about one segment of T steps × E environments ×
//! N agents, except the observations (the caller keeps those in whatever layout its model
//! reads, and re-evaluates the model on them during the update).
//!
//! Buffers are allocated once by [`Rollout::new`] and overwritten in place every segment;
//! their lengths never change. Per-agent-step buffers are flat in the layout `[t][e][n]`
//! (agent fastest, see [`Rollout::idx`]); `dones` is `[t][e]`; the bootstrap buffers are
//! `[e][n]`.

/// What an actor records for one agent-step (see [`Rollout::record`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AgentStep {
    /// The action taken.
    pub action: usize,
    /// The teacher's action from the same pose (the oracle's: the first action of a
    /// shortest path with the fewest actions), the label imitation trains on.
    pub teacher: usize,
    /// log π_behaviour(action | observation) under the weights that chose it.
    pub log_prob: f32,
    /// V(observation) under the same weights.
    pub value: f32,
    /// The reward received for the action.
    pub reward: f32,
    /// False when the agent is frozen (after a wrong STOP): the step is masked out.
    pub active: bool,
}

/// Preallocated buffers of one segment.
#[derive(Clone, Debug, PartialEq)]
pub struct Rollout {
    steps: usize,
    envs: usize,
    agents: usize,
    actions: Vec<usize>,
    teacher: Vec<usize>,
    log_probs: Vec<f32>,
    values: Vec<f32>,
    rewards: Vec<f32>,
    active: Vec<bool>,
    dones: Vec<bool>,
    bootstrap_values: Vec<f32>,
    bootstrap_active: Vec<bool>,
}

impl Rollout {
    /// Buffers for `steps` × `envs` × `agents` agent-steps, in the state of
    /// [`Rollout::clear`].
    pub fn new(steps: usize, envs: usize, agents: usize) -> Self {
        let n = steps * envs * agents;
        Rollout {
            steps,
            envs,
            agents,
            actions: vec![0; n],
            teacher: vec![0; n],
            log_probs: vec![0.0; n],
            values: vec![0.0; n],
            rewards: vec![0.0; n],
            active: vec![true; n],
            dones: vec![false; steps * envs],
            bootstrap_values: vec![0.0; envs * agents],
            bootstrap_active: vec![true; envs * agents],
        }
    }

    /// Resets every buffer to zero / false, with every agent active, keeping allocations.
    pub fn clear(&mut self) {
        self.actions.fill(0);
        self.teacher.fill(0);
        self.log_probs.fill(0.0);
        self.values.fill(0.0);
        self.rewards.fill(0.0);
        self.active.fill(true);
        self.dones.fill(false);
        self.bootstrap_values.fill(0.0);
        self.bootstrap_active.fill(true);
    }

    /// T, the steps per segment.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// E, the environments.
    pub fn envs(&self) -> usize {
        self.envs
    }

    /// N, the agents per environment.
    pub fn agents(&self) -> usize {
        self.agents
    }

    /// T · E · N, the number of agent-steps.
    pub fn len(&self) -> usize {
        self.actions.len()
    }

    /// Whether the segment holds no agent-step.
    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }

    /// Flat index of agent `n` of environment `e` at step `t`: `(t · E + e) · N + n`, the
    /// layout `[t][e][n]` of every per-agent-step buffer.
    #[inline]
    pub fn idx(&self, t: usize, e: usize, n: usize) -> usize {
        debug_assert!(t < self.steps && e < self.envs && n < self.agents, "({t}, {e}, {n}) out of range");
        (t * self.envs + e) * self.agents + n
    }

    /// Flat index `e · N + n` into the bootstrap buffers.
    #[inline]
    pub fn agent_idx(&self, e: usize, n: usize) -> usize {
        debug_assert!(e < self.envs && n < self.agents, "({e}, {n}) out of range");
        e * self.agents + n
    }

    /// Writes one agent-step.
    pub fn record(&mut self, t: usize, e: usize, n: usize, s: AgentStep) {
        let i = self.idx(t, e, n);
        self.actions[i] = s.action;
        self.teacher[i] = s.teacher;
        self.log_probs[i] = s.log_prob;
        self.values[i] = s.value;
        self.rewards[i] = s.reward;
        self.active[i] = s.active;
    }

    /// Marks whether environment `e`'s episode ended after step `t`.
    pub fn set_done(&mut self, t: usize, e: usize, done: bool) {
        self.dones[t * self.envs + e] = done;
    }

    /// Whether environment `e`'s episode ended after step `t`.
    pub fn done(&self, t: usize, e: usize) -> bool {
        self.dones[t * self.envs + e]
    }

    /// Sets V of the step after the segment for agent `n` of env `e`, and whether the agent
    /// is active there (false when it froze at the segment's last step, which ends its
    /// episode and cuts the bootstrap).
    pub fn set_bootstrap(&mut self, e: usize, n: usize, value: f32, active: bool) {
        let i = self.agent_idx(e, n);
        self.bootstrap_values[i] = value;
        self.bootstrap_active[i] = active;
    }

    /// Actions, `[t][e][n]`.
    pub fn actions(&self) -> &[usize] {
        &self.actions
    }

    /// Actions, `[t][e][n]`, for writing.
    pub fn actions_mut(&mut self) -> &mut [usize] {
        &mut self.actions
    }

    /// The teacher's actions, `[t][e][n]`.
    pub fn teacher(&self) -> &[usize] {
        &self.teacher
    }

    /// The teacher's actions, for writing.
    pub fn teacher_mut(&mut self) -> &mut [usize] {
        &mut self.teacher
    }

    /// Behaviour log-probabilities of the actions, `[t][e][n]`.
    pub fn log_probs(&self) -> &[f32] {
        &self.log_probs
    }

    /// Behaviour log-probabilities, for writing.
    pub fn log_probs_mut(&mut self) -> &mut [f32] {
        &mut self.log_probs
    }

    /// Behaviour values V(s), `[t][e][n]`.
    pub fn values(&self) -> &[f32] {
        &self.values
    }

    /// Behaviour values, for writing.
    pub fn values_mut(&mut self) -> &mut [f32] {
        &mut self.values
    }

    /// Rewards, `[t][e][n]`.
    pub fn rewards(&self) -> &[f32] {
        &self.rewards
    }

    /// Rewards, for writing.
    pub fn rewards_mut(&mut self) -> &mut [f32] {
        &mut self.rewards
    }

    /// Active masks, `[t][e][n]`.
    pub fn active(&self) -> &[bool] {
        &self.active
    }

    /// Active masks, for writing.
    pub fn active_mut(&mut self) -> &mut [bool] {
        &mut self.active
    }

    /// Episode-ended-after-this-step flags, `[t][e]`.
    pub fn dones(&self) -> &[bool] {
        &self.dones
    }

    /// Done flags, for writing.
    pub fn dones_mut(&mut self) -> &mut [bool] {
        &mut self.dones
    }

    /// Bootstrap values, `[e][n]`.
    pub fn bootstrap_values(&self) -> &[f32] {
        &self.bootstrap_values
    }

    /// Bootstrap values, for writing.
    pub fn bootstrap_values_mut(&mut self) -> &mut [f32] {
        &mut self.bootstrap_values
    }

    /// Whether each agent is active at the step after the segment, `[e][n]`.
    pub fn bootstrap_active(&self) -> &[bool] {
        &self.bootstrap_active
    }

    /// Bootstrap active flags, for writing.
    pub fn bootstrap_active_mut(&mut self) -> &mut [bool] {
        &mut self.bootstrap_active
    }

    /// Number of active agent-steps.
    pub fn active_count(&self) -> usize {
        self.active.iter().filter(|&&a| a).count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_is_t_e_n_with_agent_fastest() {
        let r = Rollout::new(3, 4, 2);
        assert_eq!(r.len(), 24);
        assert_eq!(r.idx(0, 0, 1), 1);
        assert_eq!(r.idx(0, 1, 0), 2);
        assert_eq!(r.idx(1, 0, 0), 8);
        assert_eq!(r.idx(2, 3, 1), 23);
        assert_eq!(r.agent_idx(3, 1), 7);
        // Every (t, e, n) maps to a distinct index.
        let mut seen = vec![false; r.len()];
        for t in 0..3 {
            for e in 0..4 {
                for n in 0..2 {
                    assert!(!std::mem::replace(&mut seen[r.idx(t, e, n)], true));
                }
            }
        }
    }

    #[test]
    fn record_and_clear_write_in_place() {
        let mut r = Rollout::new(2, 2, 2);
        let s = AgentStep { action: 3, teacher: 1, log_prob: -0.5, value: 1.5, reward: 2.0, active: false };
        r.record(1, 0, 1, s);
        r.set_done(1, 1, true);
        r.set_bootstrap(1, 0, 4.0, false);
        let i = r.idx(1, 0, 1);
        assert_eq!((r.actions()[i], r.log_probs()[i], r.values()[i], r.rewards()[i]), (3, -0.5, 1.5, 2.0));
        assert_eq!(r.teacher()[i], 1);
        assert!(!r.active()[i] && r.active_count() == 7);
        assert!(r.done(1, 1) && !r.done(1, 0) && r.dones()[3]);
        assert_eq!((r.bootstrap_values()[2], r.bootstrap_active()[2]), (4.0, false));
        r.clear();
        assert_eq!(r, Rollout::new(2, 2, 2));
    }
}
