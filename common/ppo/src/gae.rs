//! Generalised advantage estimation (Schulman et al. 2016), computed backwards over the
//! segment, independently for every (environment, agent) stream: each agent has its own
//! rewards and values; episode boundaries (`done`) are per environment.
//!
//! For agent-step t of one stream, with *terminal* meaning that nothing after t belongs to
//! this agent's episode:
//!
//! ```text
//! terminal_t = done[t]  or  not active[t+1]          (active[T] = bootstrap_active)
//! V_{t+1}    = values[t+1]                            (V_T = bootstrap value)
//! δ_t        = r_t + γ · V_{t+1} · (1 − terminal_t) − V_t
//! A_t        = δ_t + γλ · (1 − terminal_t) · A_{t+1}
//! R_t        = A_t + V_t
//! ```
//!
//! The `not active[t+1]` cut treats an agent that froze after a wrong STOP as having ended
//! its own episode there: the frozen state's value is never trained (it is masked out), so
//! bootstrapping from it would feed the critic's noise into the STOP's advantage. Rewards
//! at inactive steps are ignored, and inactive steps get A = R = 0.

use crate::rollout::Rollout;

/// Advantages and returns of a rollout, in its `[t][e][n]` layout.
#[derive(Clone, Debug, PartialEq)]
pub struct Advantages {
    /// A_t per agent-step (0 where inactive). Not normalised: normalisation is per
    /// minibatch ([`crate::Batch::normalize_advantages`]).
    pub advantages: Vec<f32>,
    /// R_t = A_t + V_t per agent-step, the critic's target (0 where inactive).
    pub returns: Vec<f32>,
}

impl Advantages {
    /// GAE(γ = `gamma`, λ = `lambda`) of `rollout`, bootstrapped from its final values.
    pub fn compute(rollout: &Rollout, gamma: f32, lambda: f32) -> Self {
        Self::compute_mapped(rollout, gamma, lambda, |v| v)
    }

    /// [`Advantages::compute`] with every recorded value (and bootstrap value) read
    /// through `value`: a critic that predicts normalised returns
    /// ([`crate::ValueNorm::denormalize`]) meets the rewards in their own units.
    pub fn compute_mapped(rollout: &Rollout, gamma: f32, lambda: f32, value: impl Fn(f32) -> f32) -> Self {
        let (steps, envs, agents) = (rollout.steps(), rollout.envs(), rollout.agents());
        let mut advantages = vec![0.0; rollout.len()];
        let mut returns = vec![0.0; rollout.len()];
        let (values, rewards, active) = (rollout.values(), rollout.rewards(), rollout.active());
        for e in 0..envs {
            for n in 0..agents {
                let b = rollout.agent_idx(e, n);
                let (mut next_value, mut next_active) =
                    (value(rollout.bootstrap_values()[b]), rollout.bootstrap_active()[b]);
                // A_{t+1}; its value is irrelevant whenever step t is terminal.
                let mut next_adv = 0.0f32;
                for t in (0..steps).rev() {
                    let i = rollout.idx(t, e, n);
                    let v = value(values[i]);
                    if active[i] {
                        let continues = if rollout.done(t, e) || !next_active { 0.0 } else { 1.0 };
                        let delta = rewards[i] + gamma * next_value * continues - v;
                        next_adv = delta + gamma * lambda * continues * next_adv;
                        advantages[i] = next_adv;
                        returns[i] = next_adv + v;
                    } else {
                        next_adv = 0.0;
                    }
                    (next_value, next_active) = (v, active[i]);
                }
            }
        }
        Advantages { advantages, returns }
    }
}

/// 1 − Var(target − pred) / Var(target) over the samples where `mask` holds (population
/// variances, as cleanrl's `np.var`): 1 is a perfect critic, 0 one that predicts the mean,
/// negative worse than that. NaN when no sample is selected or the targets are constant.
pub fn explained_variance(pred: &[f32], target: &[f32], mask: &[bool]) -> f32 {
    let mut n = 0usize;
    let (mut sy, mut syy, mut sd, mut sdd) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for ((&p, &y), &m) in pred.iter().zip(target).zip(mask) {
        if m {
            let (y, d) = (y as f64, y as f64 - p as f64);
            n += 1;
            (sy, syy, sd, sdd) = (sy + y, syy + y * y, sd + d, sdd + d * d);
        }
    }
    if n == 0 {
        return f32::NAN;
    }
    let n = n as f64;
    let var_y = syy / n - (sy / n).powi(2);
    let var_d = sdd / n - (sd / n).powi(2);
    if var_y <= 0.0 {
        return f32::NAN;
    }
    (1.0 - var_d / var_y) as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rollout::AgentStep;
    use proptest::prelude::*;

    fn close(a: &[f32], b: &[f32]) -> bool {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-5)
    }

    #[test]
    fn gae_matches_a_hand_computation_with_a_boundary_a_freeze_and_a_bootstrap() {
        // T = 4, one env, two agents, γ = 0.9, λ = 0.8 (γλ = 0.72); the episode ends after
        // t = 1; bootstrap values 3.0 (agent 0) and 10.0 (agent 1, frozen after t = 3).
        let mut r = Rollout::new(4, 1, 2);
        let a0 = [(1.0, 0.5), (0.0, 1.0), (2.0, 0.5), (1.0, 2.0)]; // (reward, value)
                                                                   // Agent 1: wrong STOP at t = 0, frozen at t = 1 (garbage reward and value there),
                                                                   // active again in the new episode, wrong STOP at t = 3.
        let a1 = [(-1.0, 2.0, true), (5.0, 7.0, false), (0.5, 1.0, true), (-0.5, 0.0, true)];
        for t in 0..4 {
            let (reward, value) = a0[t];
            r.record(
                t,
                0,
                0,
                AgentStep { action: 0, teacher: 0, log_prob: 0.0, value, reward, active: true },
            );
            let (reward, value, active) = a1[t];
            r.record(t, 0, 1, AgentStep { action: 0, teacher: 0, log_prob: 0.0, value, reward, active });
        }
        r.set_done(1, 0, true);
        r.set_bootstrap(0, 0, 3.0, true);
        r.set_bootstrap(0, 1, 10.0, false);
        let g = Advantages::compute(&r, 0.9, 0.8);
        let agent = |buf: &[f32], n: usize| (0..4).map(|t| buf[r.idx(t, 0, n)]).collect::<Vec<_>>();
        // Agent 0, δ_t = r_t + γ V_{t+1} (1 − done_t) − V_t:
        //   t=3: δ = 1 + 0.9·3.0 − 2.0 = 1.7              A = 1.7
        //   t=2: δ = 2 + 0.9·2.0 − 0.5 = 3.3              A = 3.3 + 0.72·1.7 = 4.524
        //   t=1: done, δ = 0 − 1.0 = −1.0                 A = −1.0
        //   t=0: δ = 1 + 0.9·1.0 − 0.5 = 1.4              A = 1.4 + 0.72·(−1.0) = 0.68
        // R = A + V = [1.18, 0.0, 5.024, 3.7].
        assert!(close(&agent(&g.advantages, 0), &[0.68, -1.0, 4.524, 1.7]), "{:?}", g.advantages);
        assert!(close(&agent(&g.returns, 0), &[1.18, 0.0, 5.024, 3.7]), "{:?}", g.returns);
        // Agent 1:
        //   t=3: bootstrap inactive, δ = −0.5 − 0.0 = −0.5  A = −0.5
        //   t=2: δ = 0.5 + 0.9·0.0 − 1.0 = −0.5             A = −0.5 + 0.72·(−0.5) = −0.86
        //   t=1: inactive                                   A = 0
        //   t=0: next step inactive, δ = −1 − 2.0 = −3.0    A = −3.0
        // R = [−1.0, 0, 0.14, −0.5].
        assert!(close(&agent(&g.advantages, 1), &[-3.0, 0.0, -0.86, -0.5]), "{:?}", g.advantages);
        assert!(close(&agent(&g.returns, 1), &[-1.0, 0.0, 0.14, -0.5]), "{:?}", g.returns);
    }

    #[test]
    fn explained_variance_of_perfect_mean_and_masked_predictions() {
        let y = [1.0, 2.0, 3.0, 4.0];
        let all = [true; 4];
        assert!((explained_variance(&y, &y, &all) - 1.0).abs() < 1e-6);
        assert!(explained_variance(&[2.5; 4], &y, &all).abs() < 1e-6);
        // Var(y − p) = Var([1, 0, −1, −2]) = 1.25, Var(y) = 1.25 → 0.
        assert!(explained_variance(&[0.0, 2.0, 4.0, 6.0], &y, &all).abs() < 1e-6);
        // The masked-out sample's terrible prediction does not count.
        let m = [true, true, true, false];
        assert!((explained_variance(&[1.0, 2.0, 3.0, -100.0], &y, &m) - 1.0).abs() < 1e-6);
        assert!(explained_variance(&y, &[5.0; 4], &all).is_nan());
        assert!(explained_variance(&y, &y, &[false; 4]).is_nan());
    }

    /// A_t = Σ_k (γλ)^k δ_{t+k} over the steps up to and including the first terminal one,
    /// straight from the definition (O(T²)).
    fn gae_by_definition(r: &Rollout, gamma: f32, lambda: f32) -> Vec<f32> {
        let mut out = vec![0.0; r.len()];
        for e in 0..r.envs() {
            for n in 0..r.agents() {
                for t in 0..r.steps() {
                    let i = r.idx(t, e, n);
                    if !r.active()[i] {
                        continue;
                    }
                    let (mut acc, mut w) = (0.0f64, 1.0f64);
                    for k in t..r.steps() {
                        let j = r.idx(k, e, n);
                        let (next_v, next_act) = if k + 1 < r.steps() {
                            let j1 = r.idx(k + 1, e, n);
                            (r.values()[j1], r.active()[j1])
                        } else {
                            let b = r.agent_idx(e, n);
                            (r.bootstrap_values()[b], r.bootstrap_active()[b])
                        };
                        let terminal = r.done(k, e) || !next_act;
                        let boot = if terminal { 0.0 } else { next_v as f64 };
                        let delta = r.rewards()[j] as f64 + gamma as f64 * boot - r.values()[j] as f64;
                        acc += w * delta;
                        if terminal {
                            break;
                        }
                        w *= gamma as f64 * lambda as f64;
                    }
                    out[i] = acc as f32;
                }
            }
        }
        out
    }

    proptest! {
        #![proptest_config(crate::prop_config(64))]
        #[test]
        fn prop_recursion_matches_the_definition(
            steps in 1usize..7, envs in 1usize..3, agents in 1usize..3,
            seed in 0u64..10_000, gamma in 0.0f32..=1.0, lambda in 0.0f32..=1.0,
        ) {
            use mastavn_nn::Random;
            let mut rng = mastavn_nn::Rng::new(seed);
            let mut r = Rollout::new(steps, envs, agents);
            for i in 0..r.len() {
                r.rewards_mut()[i] = rng.normal() as f32;
                r.values_mut()[i] = rng.normal() as f32;
                r.active_mut()[i] = rng.unit() < 0.8;
            }
            for d in r.dones_mut() {
                *d = rng.unit() < 0.25;
            }
            for i in 0..envs * agents {
                r.bootstrap_values_mut()[i] = rng.normal() as f32;
                r.bootstrap_active_mut()[i] = rng.unit() < 0.8;
            }
            let g = Advantages::compute(&r, gamma, lambda);
            let want = gae_by_definition(&r, gamma, lambda);
            for (i, &w) in want.iter().enumerate() {
                prop_assert!((g.advantages[i] - w).abs() < 1e-4, "{i}: {} vs {w}", g.advantages[i]);
                let ret = if r.active()[i] { w + r.values()[i] } else { 0.0 };
                prop_assert!((g.returns[i] - ret).abs() < 1e-4);
            }
        }
    }
}
