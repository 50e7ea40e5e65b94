//! Rollout collection: the actor loop. The policy acts for every agent of
//! every environment shard, actions are sampled from its logits, and each
//! step's observations, actions, behaviour log-probabilities, values,
//! rewards, done flags and active masks are written into preallocated
//! buffers: the PPO [`Rollout`] plus the observations the learner
//! re-evaluates. The temporal state at the segment start is kept for BPTT.

use mastavn_model::{ActOut, Policy, SeqObs, StepObs, ACTIONS};
use mastavn_ppo::{AgentStep, Rollout};
use mastavn_sim::metrics::EpisodeMetrics;
use mastavn_sim::rng::Rng;
use mastavn_sim::{Action, SimError};

use crate::shards::Shards;

/// Errors of the actor loop.
#[derive(Debug, thiserror::Error)]
pub enum CollectError {
    /// From the simulator.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// From the policy.
    #[error(transparent)]
    Model(#[from] mastavn_model::ModelError),
}

/// Samples an action from one row of logits; returns it with its log-prob.
pub fn sample(logits: &[f32], rng: &mut Rng) -> (usize, f32) {
    let max = logits.iter().fold(f32::NEG_INFINITY, |m, &v| m.max(v));
    let z: f32 = logits.iter().map(|&v| (v - max).exp()).sum();
    let log_z = max + z.ln();
    let u = rng.unit() as f32 * z;
    let mut acc = 0.0;
    let mut pick = logits.len() - 1;
    for (i, &v) in logits.iter().enumerate() {
        acc += (v - max).exp();
        if u < acc {
            pick = i;
            break;
        }
    }
    (pick, logits[pick] - log_z)
}

/// The index of the largest logit (greedy action).
pub fn greedy(logits: &[f32]) -> usize {
    (0..logits.len()).max_by(|&a, &b| logits[a].total_cmp(&logits[b]).then(b.cmp(&a))).unwrap_or(0)
}

/// One actor: shards, their rollout buffers and the policy's temporal state.
pub struct Collector {
    shards: Shards,
    rollout: Rollout,
    depth: Vec<f32>,
    audio: Vec<f32>,
    state: Vec<f32>,
    state_start: Vec<f32>,
    out: ActOut,
    actions: Vec<Action>,
    indices: Vec<usize>,
    log_probs: Vec<f32>,
    rng: Rng,
    finished: Vec<EpisodeMetrics>,
    state_len: usize,
}

/// Observations and state of some environments over a segment, owned.
pub struct SeqBuffers {
    steps: usize,
    envs: usize,
    depth: Vec<f32>,
    audio: Vec<f32>,
    state: Vec<f32>,
    dones: Vec<u8>,
}

impl SeqBuffers {
    /// As the policy reads it.
    pub fn view(&self) -> SeqObs<'_> {
        SeqObs {
            steps: self.steps,
            envs: self.envs,
            depth: &self.depth,
            audio: &self.audio,
            state: &self.state,
            dones: &self.dones,
        }
    }
}

impl Collector {
    /// A collector of `steps`-step segments over `shards` for a policy with
    /// `state_len` floats of temporal state per agent.
    pub fn new(shards: Shards, steps: usize, state_len: usize, seed: u64) -> Collector {
        let (e, n) = (shards.config().envs, shards.config().env.agents);
        let b = shards.batch();
        let (dl, al) = (b.depth.len(), b.audio.len());
        Collector {
            rollout: Rollout::new(steps, e, n),
            depth: vec![0.0; steps * dl],
            audio: vec![0.0; steps * al],
            state: vec![0.0; e * n * state_len],
            state_start: vec![0.0; e * n * state_len],
            out: ActOut::default(),
            actions: vec![Action::Stop; e * n],
            indices: vec![0; e * n],
            log_probs: vec![0.0; e * n],
            rng: Rng::new(seed),
            finished: Vec::new(),
            state_len,
            shards,
        }
    }

    /// Runs one segment with `policy` (sampling actions).
    pub fn collect(&mut self, policy: &dyn Policy) -> Result<(), CollectError> {
        let (e, n) = (self.shards.config().envs, self.shards.config().env.agents);
        let steps = self.rollout.steps();
        self.state_start.copy_from_slice(&self.state);
        self.finished.clear();
        let (dl, al) = (self.depth.len() / steps, self.audio.len() / steps);
        for t in 0..steps {
            let b = self.shards.batch();
            self.depth[t * dl..(t + 1) * dl].copy_from_slice(&b.depth);
            self.audio[t * al..(t + 1) * al].copy_from_slice(&b.audio);
            let obs = StepObs { envs: e, depth: &b.depth, audio: &b.audio };
            policy.act(&obs, &mut self.state, &mut self.out)?;
            for i in 0..e * n {
                let (a, lp) = sample(&self.out.logits[i * ACTIONS..(i + 1) * ACTIONS], &mut self.rng);
                self.indices[i] = a;
                self.log_probs[i] = lp;
                self.actions[i] = Action::from_index(a);
            }
            let b = self.shards.step(&self.actions)?;
            for env in 0..e {
                for agent in 0..n {
                    let i = env * n + agent;
                    self.rollout.record(
                        t,
                        env,
                        agent,
                        AgentStep {
                            action: self.indices[i],
                            log_prob: self.log_probs[i],
                            value: self.out.values[i],
                            reward: b.rewards[i],
                            active: b.active[i] != 0,
                        },
                    );
                }
                let done = b.dones[env] != 0;
                self.rollout.set_done(t, env, done);
                if done {
                    self.state[env * n * self.state_len..(env + 1) * n * self.state_len].fill(0.0);
                }
            }
            self.finished.extend(b.finished.iter().cloned());
        }
        // Bootstrap values of the step after the segment (the state is not
        // advanced: the next segment starts from it).
        let b = self.shards.batch();
        let mut probe = self.state.clone();
        policy.act(&StepObs { envs: e, depth: &b.depth, audio: &b.audio }, &mut probe, &mut self.out)?;
        for (env, shard) in self.shards.envs().iter().enumerate() {
            for (agent, a) in shard.agents().iter().enumerate() {
                self.rollout.set_bootstrap(env, agent, self.out.values[env * n + agent], !a.frozen);
            }
        }
        Ok(())
    }

    /// The PPO buffers of the last segment.
    pub fn rollout(&self) -> &Rollout {
        &self.rollout
    }

    /// Episodes that ended during the last segment.
    pub fn finished(&self) -> &[EpisodeMetrics] {
        &self.finished
    }

    /// The observations, start state and dones of environments `envs`
    /// (in that order) over the last segment.
    pub fn seq(&self, envs: &[usize]) -> SeqBuffers {
        let (e, n) = (self.shards.config().envs, self.shards.config().env.agents);
        let steps = self.rollout.steps();
        let (dl, al) = (self.depth.len() / steps / e, self.audio.len() / steps / e);
        let s = n * self.state_len;
        let mut out = SeqBuffers {
            steps,
            envs: envs.len(),
            depth: Vec::with_capacity(steps * envs.len() * dl),
            audio: Vec::with_capacity(steps * envs.len() * al),
            state: Vec::with_capacity(envs.len() * s),
            dones: Vec::with_capacity(steps * envs.len()),
        };
        for t in 0..steps {
            for &env in envs {
                let k = t * e + env;
                out.depth.extend_from_slice(&self.depth[k * dl..(k + 1) * dl]);
                out.audio.extend_from_slice(&self.audio[k * al..(k + 1) * al]);
                out.dones.push(u8::from(self.rollout.done(t, env)));
            }
        }
        for &env in envs {
            out.state.extend_from_slice(&self.state_start[env * s..(env + 1) * s]);
        }
        out
    }

    /// The shards.
    pub fn shards(&self) -> &Shards {
        &self.shards
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sampling_follows_the_softmax_and_reports_log_probs() {
        let logits = [0.0f32, (3.0f32).ln(), f32::NEG_INFINITY, 0.0];
        let mut rng = Rng::new(4);
        let mut counts = [0usize; 4];
        for _ in 0..50_000 {
            let (a, lp) = sample(&logits, &mut rng);
            counts[a] += 1;
            let p = [0.2f32, 0.6, 0.0, 0.2][a];
            assert!((lp - p.ln()).abs() < 1e-5);
        }
        assert_eq!(counts[2], 0);
        assert!((counts[1] as f64 / 50_000.0 - 0.6).abs() < 0.01, "{counts:?}");
        assert_eq!(greedy(&logits), 1);
    }
}
