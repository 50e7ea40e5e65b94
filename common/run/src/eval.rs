//! Evaluation: run a policy over every episode of a set and summarise the
//! metrics of the first agent to finish. Deterministic for a given
//! policy, episode set and seed.

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use mastavn_sim::baseline::Policy;
use mastavn_sim::metrics::{EpisodeMetrics, Summary};
use mastavn_sim::{Action, Env, EnvConfig, EpisodeSet, Observations, SimError, World};

/// Per-episode metrics and their summary.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct EvalReport {
    /// Metrics of each episode, in set order.
    pub episodes: Vec<EpisodeMetrics>,
    /// Means with 95% intervals.
    pub summary: Summary,
    /// Share of the decisions of agents still acting that were the
    /// teacher's (the oracle's action from the same pose), %.
    #[serde(default)]
    pub teacher_agreement: f64,
}

/// Runs `policy` on every episode of `set` in `world`.
pub fn evaluate(
    world: &Arc<World>,
    set: &EpisodeSet,
    policy: &mut dyn Policy,
    cfg: EnvConfig,
) -> Result<EvalReport, SimError> {
    let cfg = EnvConfig { agents: set.spec.agents, ..cfg };
    let mut env = Env::new(world.clone(), cfg)?;
    let mut obs = if policy.needs_observations() {
        Observations::new(world, cfg.agents, false)
    } else {
        Observations::none()
    };
    let mut actions = vec![Action::Stop; cfg.agents];
    let mut rewards = vec![0.0; cfg.agents];
    let mut episodes = Vec::with_capacity(set.episodes.len());
    let (mut decisions, mut agreed) = (0u64, 0u64);
    for ep in &set.episodes {
        env.reset(ep, obs.view_mut());
        policy.begin_episode(&env);
        while !env.outcome().done() {
            policy.act(&env, &obs, &mut actions);
            for (agent, &a) in env.agents().iter().zip(&actions) {
                if !agent.frozen {
                    decisions += 1;
                    agreed += u64::from(env.goal().best_action(env.scene(), agent.pose) == a);
                }
            }
            env.step(&actions, obs.view_mut(), &mut rewards);
        }
        episodes.push(EpisodeMetrics::of(&env));
    }
    let summary = Summary::of(&episodes);
    let teacher_agreement = 100.0 * agreed as f64 / decisions.max(1) as f64;
    Ok(EvalReport { episodes, summary, teacher_agreement })
}

/// A trained policy acting for one environment's agents in evaluation:
/// greedy actions, temporal state zeroed at every episode start.
pub struct NeuralPolicy<'p> {
    policy: &'p dyn mastavn_model::Policy,
    state: Vec<f32>,
    out: mastavn_model::ActOut,
    /// `None`: greedy; else actions are sampled with this generator.
    rng: Option<mastavn_sim::rng::Rng>,
}

impl<'p> NeuralPolicy<'p> {
    /// Wraps `policy`.
    pub fn new(policy: &'p dyn mastavn_model::Policy) -> Self {
        NeuralPolicy {
            policy,
            state: vec![0.0; policy.agents() * policy.state_len()],
            out: Default::default(),
            rng: None,
        }
    }

    /// Samples actions from the policy's distribution instead of taking the
    /// most likely one (deterministic for a `seed`).
    pub fn sampling(policy: &'p dyn mastavn_model::Policy, seed: u64) -> Self {
        NeuralPolicy { rng: Some(mastavn_sim::rng::Rng::new(seed)), ..NeuralPolicy::new(policy) }
    }
}

impl Policy for NeuralPolicy<'_> {
    fn needs_observations(&self) -> bool {
        true
    }

    fn begin_episode(&mut self, _env: &Env) {
        self.state.fill(0.0);
    }

    fn act(&mut self, _env: &Env, obs: &Observations, actions: &mut [Action]) {
        let step = mastavn_model::StepObs { envs: 1, depth: &obs.depth, audio: &obs.audio };
        self.policy.act(&step, &mut self.state, &mut self.out).expect("observation sizes match the policy");
        for (i, a) in actions.iter_mut().enumerate() {
            let row = &self.out.logits[i * mastavn_model::ACTIONS..(i + 1) * mastavn_model::ACTIONS];
            let pick = match &mut self.rng {
                None => crate::collect::greedy(row),
                Some(rng) => crate::collect::sample(row, rng).0,
            };
            *a = Action::from_index(pick);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mastavn_sim::baseline::{OraclePolicy, RandomPolicy};
    use mastavn_sim::{Camera, EpisodeSpec, SceneSet, Sounds, Split};

    /// The oracle is the upper bound: 100% on every set and split, for one
    /// and for two agents.
    #[test]
    fn oracle_scores_one_hundred_everywhere() {
        for set in SceneSet::ALL {
            let world = World::new(set, Camera::default()).unwrap();
            for split in Split::ALL {
                for agents in [1, 2] {
                    let spec = EpisodeSpec { set, split, sounds: Sounds::Heard, seed: 3, agents };
                    let eps = EpisodeSet::generate(world.store(), spec, 60).unwrap();
                    let r = evaluate(&world, &eps, &mut OraclePolicy, EnvConfig::default()).unwrap();
                    let s = &r.summary;
                    assert_eq!(
                        (s.sr.mean, s.spl.mean, s.sna.mean),
                        (100.0, 100.0, 100.0),
                        "{set} {split} {agents}"
                    );
                    assert!(r.episodes.iter().all(|m| m.distance_to_goal == 0.0));
                    assert_eq!(r.teacher_agreement, 100.0, "the oracle is the teacher");
                }
            }
        }
    }

    #[test]
    fn random_is_far_below_and_deterministic() {
        let world = World::new(SceneSet::ReplicaLike, Camera::default()).unwrap();
        let spec = EpisodeSpec {
            set: SceneSet::ReplicaLike,
            split: Split::Test,
            sounds: Sounds::Heard,
            seed: 0,
            agents: 2,
        };
        let eps = EpisodeSet::generate(world.store(), spec, 100).unwrap();
        let a = evaluate(&world, &eps, &mut RandomPolicy::new(1), EnvConfig::default()).unwrap();
        let b = evaluate(&world, &eps, &mut RandomPolicy::new(1), EnvConfig::default()).unwrap();
        assert_eq!(a.episodes, b.episodes);
        assert!(a.summary.sr.mean < 20.0, "random SR {}", a.summary.sr.mean);
        assert!(a.summary.spl.mean < 10.0, "random SPL {}", a.summary.spl.mean);
        // One action in four, give or take the poses where several are right.
        assert!((15.0..40.0).contains(&a.teacher_agreement), "random agreement {}", a.teacher_agreement);
    }
}
