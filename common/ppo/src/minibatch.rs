//! Minibatches, split by environment, and the flattening of one minibatch into a [`Batch`].
//!
//! A recurrent model is trained by back-propagation through time over the whole segment of
//! an environment, so a minibatch is a set of *environments*, each with all T steps and all
//! N agents; splitting by agent-step (as cleanrl does for feed-forward policies) would cut
//! the sequences. Agents of one environment also stay together because the decoder attends
//! across them.

use mastavn_nn::{Random, Rng};

use crate::gae::Advantages;
use crate::rollout::Rollout;

/// The environments of each minibatch of one epoch: a seeded shuffle of `0..envs` cut into
/// `min(num_minibatches, envs)` parts whose sizes differ by at most one (the larger first),
/// each sorted ascending (the shuffle decides membership and order of the minibatches; sorted
/// ids let the model read its observation store in order). The same (`seed`, `epoch`) always
/// gives the same split; the parts partition `0..envs`. `num_minibatches` 0 is read as 1.
pub fn minibatch_envs(envs: usize, num_minibatches: usize, epoch: usize, seed: u64) -> Vec<Vec<usize>> {
    if envs == 0 {
        return Vec::new();
    }
    let parts = num_minibatches.clamp(1, envs);
    // Distinct epochs get unrelated streams: SplitMix64's output function mixes the state.
    let mut rng = Rng::new(seed ^ (epoch as u64).wrapping_add(1).wrapping_mul(0xD1B5_4A32_D192_ED03));
    let mut order: Vec<usize> = (0..envs).collect();
    for i in (1..envs).rev() {
        order.swap(i, rng.below(i + 1));
    }
    let (base, extra) = (envs / parts, envs % parts);
    let mut out = Vec::with_capacity(parts);
    let mut start = 0;
    for p in 0..parts {
        let len = base + usize::from(p < extra);
        let mut mb = order[start..start + len].to_vec();
        mb.sort_unstable();
        out.push(mb);
        start += len;
    }
    out
}

/// One minibatch, flattened: every agent-step of the environments `envs`, in the layout
/// `[t][j][n]` where j indexes `envs` (see [`Batch::row`]). This is the row order the model
/// must produce its logits and values in.
#[derive(Clone, Debug, PartialEq)]
pub struct Batch {
    /// The rollout environments in this minibatch, in the order of j.
    pub envs: Vec<usize>,
    /// T.
    pub steps: usize,
    /// N.
    pub agents: usize,
    /// Actions taken.
    pub actions: Vec<usize>,
    /// The teacher's actions (imitation's labels).
    pub teacher: Vec<usize>,
    /// Behaviour log-probabilities of the actions.
    pub old_log_probs: Vec<f32>,
    /// Advantages (normalised or not, see [`Batch::normalize_advantages`]).
    pub advantages: Vec<f32>,
    /// Returns, the critic's targets.
    pub returns: Vec<f32>,
    /// Behaviour values, the centre of the value clip.
    pub old_values: Vec<f32>,
    /// Active masks: inactive rows are excluded from the loss.
    pub active: Vec<bool>,
}

impl Batch {
    /// Copies the agent-steps of `envs` out of `rollout` and its advantages `adv`.
    pub fn gather(rollout: &Rollout, adv: &Advantages, envs: &[usize]) -> Self {
        let (steps, agents) = (rollout.steps(), rollout.agents());
        let n = steps * envs.len() * agents;
        let mut b = Batch {
            envs: envs.to_vec(),
            steps,
            agents,
            actions: Vec::with_capacity(n),
            teacher: Vec::with_capacity(n),
            old_log_probs: Vec::with_capacity(n),
            advantages: Vec::with_capacity(n),
            returns: Vec::with_capacity(n),
            old_values: Vec::with_capacity(n),
            active: Vec::with_capacity(n),
        };
        for t in 0..steps {
            for &e in envs {
                // Agents of one (t, e) are contiguous in both layouts.
                let s = rollout.idx(t, e, 0)..rollout.idx(t, e, 0) + agents;
                b.actions.extend_from_slice(&rollout.actions()[s.clone()]);
                b.teacher.extend_from_slice(&rollout.teacher()[s.clone()]);
                b.old_log_probs.extend_from_slice(&rollout.log_probs()[s.clone()]);
                b.old_values.extend_from_slice(&rollout.values()[s.clone()]);
                b.active.extend_from_slice(&rollout.active()[s.clone()]);
                b.advantages.extend_from_slice(&adv.advantages[s.clone()]);
                b.returns.extend_from_slice(&adv.returns[s]);
            }
        }
        b
    }

    /// The rows of the environments `envs[js]` (a range of j), in the same `[t][j][n]`
    /// layout: one data-parallel part of this minibatch. Advantages are copied as they
    /// are (normalise the whole minibatch first).
    pub fn select(&self, js: std::ops::Range<usize>) -> Batch {
        let (k, n) = (self.envs.len(), self.agents);
        let w = js.len() * n;
        let mut b = Batch {
            envs: self.envs[js.clone()].to_vec(),
            steps: self.steps,
            agents: n,
            actions: Vec::with_capacity(self.steps * w),
            teacher: Vec::with_capacity(self.steps * w),
            old_log_probs: Vec::with_capacity(self.steps * w),
            advantages: Vec::with_capacity(self.steps * w),
            returns: Vec::with_capacity(self.steps * w),
            old_values: Vec::with_capacity(self.steps * w),
            active: Vec::with_capacity(self.steps * w),
        };
        for t in 0..self.steps {
            let s = (t * k + js.start) * n..(t * k + js.end) * n;
            b.actions.extend_from_slice(&self.actions[s.clone()]);
            b.teacher.extend_from_slice(&self.teacher[s.clone()]);
            b.old_log_probs.extend_from_slice(&self.old_log_probs[s.clone()]);
            b.advantages.extend_from_slice(&self.advantages[s.clone()]);
            b.returns.extend_from_slice(&self.returns[s.clone()]);
            b.old_values.extend_from_slice(&self.old_values[s.clone()]);
            b.active.extend_from_slice(&self.active[s]);
        }
        b
    }

    /// Number of rows (agent-steps, active or not).
    pub fn len(&self) -> usize {
        self.actions.len()
    }

    /// Whether the batch has no row.
    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }

    /// Row of agent `n` of the j-th environment of the minibatch at step `t`:
    /// `(t · envs.len() + j) · N + n`.
    pub fn row(&self, t: usize, j: usize, n: usize) -> usize {
        (t * self.envs.len() + j) * self.agents + n
    }

    /// Number of active rows.
    pub fn active_count(&self) -> usize {
        self.active.iter().filter(|&&a| a).count()
    }

    /// (A − mean) / (std + 1e-8) over the active rows, std with Bessel's correction as
    /// cleanrl's `torch.std`; inactive rows are set to 0. With a single active row its
    /// advantage becomes 0.
    pub fn normalize_advantages(&mut self) {
        let active = || self.advantages.iter().zip(&self.active).filter(|(_, &m)| m).map(|(&a, _)| a as f64);
        let n = active().count();
        if n == 0 {
            self.advantages.fill(0.0);
            return;
        }
        let mean = active().sum::<f64>() / n as f64;
        let var =
            if n > 1 { active().map(|a| (a - mean).powi(2)).sum::<f64>() / (n - 1) as f64 } else { 0.0 };
        let inv = 1.0 / (var.sqrt() + 1e-8);
        for (a, &m) in self.advantages.iter_mut().zip(&self.active) {
            *a = if m { ((*a as f64 - mean) * inv) as f32 } else { 0.0 };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rollout::AgentStep;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(crate::prop_config(64))]
        #[test]
        fn prop_minibatches_partition_the_envs_and_are_deterministic(
            envs in 0usize..40, mbs in 0usize..10, epoch in 0usize..5, seed in 0u64..1000,
        ) {
            let split = minibatch_envs(envs, mbs, epoch, seed);
            prop_assert_eq!(&split, &minibatch_envs(envs, mbs, epoch, seed));
            prop_assert_eq!(split.len(), if envs == 0 { 0 } else { mbs.clamp(1, envs) });
            let mut all: Vec<usize> = split.iter().flatten().copied().collect();
            all.sort_unstable();
            prop_assert_eq!(all, (0..envs).collect::<Vec<_>>());
            let (lo, hi) = split.iter().fold((usize::MAX, 0), |(lo, hi), m| (lo.min(m.len()), hi.max(m.len())));
            prop_assert!(split.is_empty() || hi - lo <= 1);
            prop_assert!(split.iter().all(|m| m.windows(2).all(|w| w[0] < w[1])));
        }
    }

    #[test]
    fn the_shuffle_depends_on_seed_and_epoch() {
        let a = minibatch_envs(16, 4, 0, 1);
        assert_ne!(a, minibatch_envs(16, 4, 1, 1), "epoch must reshuffle");
        assert_ne!(a, minibatch_envs(16, 4, 0, 2), "seed must reshuffle");
        assert_ne!(a[0], vec![0, 1, 2, 3], "not shuffled at all");
        assert_eq!(minibatch_envs(5, 1, 3, 9), vec![vec![0, 1, 2, 3, 4]]);
    }

    #[test]
    fn gather_keeps_sequences_whole_in_t_j_n_order() {
        let mut r = Rollout::new(2, 3, 2);
        for t in 0..2 {
            for e in 0..3 {
                for n in 0..2 {
                    let code = (100 * t + 10 * e + n) as f32;
                    let s = AgentStep {
                        action: n,
                        teacher: e,
                        log_prob: code,
                        value: -code,
                        reward: 0.0,
                        active: n == 0,
                    };
                    r.record(t, e, n, s);
                }
            }
        }
        let adv = Advantages { advantages: (0..12).map(|i| i as f32).collect(), returns: vec![1.0; 12] };
        let b = Batch::gather(&r, &adv, &[2, 0]);
        assert_eq!(b.len(), 8);
        assert_eq!(b.old_log_probs, vec![20., 21., 0., 1., 120., 121., 100., 101.]);
        assert_eq!(b.old_values[b.row(1, 0, 1)], -121.0);
        assert_eq!(b.advantages[b.row(1, 1, 0)], r.idx(1, 0, 0) as f32);
        assert_eq!(b.actions, vec![0, 1, 0, 1, 0, 1, 0, 1]);
        assert_eq!(b.teacher, vec![2, 2, 0, 0, 2, 2, 0, 0]);
        assert_eq!(b.active_count(), 4);
    }

    #[test]
    fn select_takes_a_range_of_environments_as_gather_would() {
        let mut r = Rollout::new(3, 4, 2);
        for i in 0..r.len() {
            r.actions_mut()[i] = i % 4;
            r.teacher_mut()[i] = (i / 2) % 4;
            r.log_probs_mut()[i] = i as f32;
            r.active_mut()[i] = i % 3 != 0;
        }
        let adv = Advantages {
            advantages: (0..r.len()).map(|i| i as f32 * 0.5).collect(),
            returns: (0..r.len()).map(|i| -(i as f32)).collect(),
        };
        let full = Batch::gather(&r, &adv, &[0, 2, 3]);
        for js in [0..1, 1..3, 0..3, 2..3] {
            let want = Batch::gather(&r, &adv, &full.envs[js.clone()]);
            assert_eq!(full.select(js), want);
        }
    }

    #[test]
    fn normalisation_uses_active_rows_only() {
        let mut b =
            Batch::gather(&Rollout::new(0, 0, 0), &Advantages { advantages: vec![], returns: vec![] }, &[]);
        b.advantages = vec![1.0, 2.0, 3.0, 1000.0];
        b.active = vec![true, true, true, false];
        b.normalize_advantages();
        // mean 2, std (n − 1) = 1 → [−1, 0, 1], the inactive row zeroed.
        assert!(b.advantages.iter().zip([-1.0, 0.0, 1.0, 0.0]).all(|(a, w)| (a - w).abs() < 1e-6), "{:?}", b);
    }
}
