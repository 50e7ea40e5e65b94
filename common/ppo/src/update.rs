//! The update driver: one PPO update from one rollout, in cleanrl's order. The caller has
//! already annealed the learning rate ([`crate::PpoConfig::lr_at`] into `adam.config.lr`)
//! and filled the rollout; `update` then runs
//!
//! 1. bootstrap + GAE backwards ([`Advantages::compute`]) and the rollout's explained
//!    variance;
//! 2. for each epoch, for each minibatch of environments ([`minibatch_envs`]):
//!    flatten ([`Batch::gather`]) → normalise advantages → zero grads → the model's forward
//!    pass over all T steps of those environments (BPTT) → [`ppo_loss`] → backward →
//!    accumulate into the store → clip the global gradient norm → Adam step.
//!
//! The model is a closure `(tape, store, env_ids) -> (logits, values)`: it reads its
//! parameters from `store` onto `tape`, runs from the recurrent state it had at the
//! segment's start for environments `env_ids` (rollout indices), and returns logits
//! `[T·k·N, A]` and values `[T·k·N]` or `[T·k·N, 1]` for k = `env_ids.len()`, rows in
//! the `[t][j][n]` order of [`Batch`] (j indexes `env_ids`). The observations and initial
//! states are the closure's own.

use mastavn_nn::optim::{clip_grad_norm, Adam};
use mastavn_nn::{ParamStore, Tape, Var};
use serde::Serialize;

use crate::config::PpoConfig;
use crate::error::PpoError;
use crate::gae::{explained_variance, Advantages};
use crate::loss::{ppo_loss, LossStats};
use crate::minibatch::{minibatch_envs, Batch};
use crate::rollout::Rollout;

/// What one update did, for the progress line. Loss statistics are means over the
/// optimiser steps taken (each a mean over its minibatch's active rows).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct UpdateStats {
    /// Mean total loss.
    pub loss: f32,
    /// Mean clipped surrogate loss.
    pub policy_loss: f32,
    /// Mean clipped value loss (with the ½, before c_v).
    pub value_loss: f32,
    /// Mean policy entropy, nats.
    pub entropy: f32,
    /// Mean approx KL (behaviour ‖ current), the k3 estimator.
    pub approx_kl: f32,
    /// Mean fraction of clipped ratios.
    pub clip_fraction: f32,
    /// Explained variance of the returns by the rollout's (behaviour) values, over active
    /// agent-steps, as cleanrl logs it; NaN if undefined.
    pub explained_variance: f32,
    /// Mean global gradient norm before clipping.
    pub grad_norm: f32,
    /// Largest global gradient norm before clipping.
    pub max_grad_norm: f32,
    /// The learning rate the steps used.
    pub lr: f32,
    /// Adam steps taken (epochs × minibatches, less skipped ones).
    pub optimizer_steps: usize,
    /// Minibatches skipped because none of their agent-steps was active.
    pub skipped_minibatches: usize,
    /// Environment steps in the rollout, T · E (divide by wall time for env steps/s).
    pub env_steps: usize,
    /// Agent-steps in the rollout, T · E · N.
    pub agent_steps: usize,
    /// Active agent-steps in the rollout: the samples the loss trained on, per epoch.
    pub active_agent_steps: usize,
}

/// One PPO update of the parameters in `store` from `rollout` (see the module docs for the
/// closure's contract), at the learning rate in `adam.config.lr`. `seed` fixes the minibatch shuffle; pass a different one per update
/// (for example `run_seed ^ update_index`) for fresh shuffles.
pub fn update<F>(
    cfg: &PpoConfig,
    store: &mut ParamStore,
    adam: &mut Adam,
    rollout: &Rollout,
    seed: u64,
    mut model: F,
) -> Result<UpdateStats, PpoError>
where
    F: for<'a> FnMut(&mut Tape<'a>, &'a ParamStore, &[usize]) -> mastavn_nn::Result<(Var, Var)>,
{
    cfg.validate()?;
    if cfg.minibatches > rollout.envs() {
        return Err(PpoError::TooManyMinibatches { minibatches: cfg.minibatches, envs: rollout.envs() });
    }

    // Bootstrap + GAE, and how well the behaviour critic predicted the returns.
    let adv = Advantages::compute(rollout, cfg.gamma, cfg.gae_lambda);
    let mut stats = UpdateStats {
        explained_variance: explained_variance(rollout.values(), &adv.returns, rollout.active()),
        lr: adam.config.lr,
        env_steps: rollout.steps() * rollout.envs(),
        agent_steps: rollout.len(),
        active_agent_steps: rollout.active_count(),
        ..UpdateStats::default()
    };

    let mut sums = LossStats::default();
    let mut grad_norm_sum = 0.0f64;
    for epoch in 0..cfg.epochs {
        for envs in minibatch_envs(rollout.envs(), cfg.minibatches, epoch, seed) {
            let mut batch = Batch::gather(rollout, &adv, &envs);
            if batch.active_count() == 0 {
                // Zero gradients would still move the weights through Adam's momentum.
                stats.skipped_minibatches += 1;
                continue;
            }
            if cfg.normalize_advantages {
                batch.normalize_advantages();
            }

            store.zero_grad();
            let (grads, s) = {
                let mut tape = Tape::new();
                let (logits, values) = model(&mut tape, store, &envs)?;
                let out = ppo_loss(&mut tape, logits, values, &batch, cfg)?;
                (tape.backward(out.loss)?, out.stats)
            };
            grads.accumulate_into(store);
            let norm = clip_grad_norm(store, cfg.max_grad_norm);
            adam.step(store)?;

            stats.optimizer_steps += 1;
            grad_norm_sum += norm as f64;
            stats.max_grad_norm = stats.max_grad_norm.max(norm);
            sums.loss += s.loss;
            sums.policy_loss += s.policy_loss;
            sums.value_loss += s.value_loss;
            sums.entropy += s.entropy;
            sums.approx_kl += s.approx_kl;
            sums.clip_fraction += s.clip_fraction;
        }
    }

    let inv = 1.0 / stats.optimizer_steps.max(1) as f32;
    stats.loss = sums.loss * inv;
    stats.policy_loss = sums.policy_loss * inv;
    stats.value_loss = sums.value_loss * inv;
    stats.entropy = sums.entropy * inv;
    stats.approx_kl = sums.approx_kl * inv;
    stats.clip_fraction = sums.clip_fraction * inv;
    stats.grad_norm = (grad_norm_sum * inv as f64) as f32;
    Ok(stats)
}

#[cfg(test)]
mod tests {
    use super::*;
    use mastavn_nn::Tensor;

    /// A context-free model: one row of logits and one value shared by every row.
    fn shared_model(
        store: &mut ParamStore,
    ) -> impl for<'a> FnMut(&mut Tape<'a>, &'a ParamStore, &[usize]) -> mastavn_nn::Result<(Var, Var)> {
        let w = store.insert("logits", Tensor::zeros(&[1, 4]).unwrap()).unwrap();
        let v = store.insert("value", Tensor::zeros(&[1]).unwrap()).unwrap();
        move |tape, store, envs| {
            let rows = 2 * envs.len();
            let ones = tape.constant(Tensor::full(&[rows, 1], 1.0)?);
            let w = tape.param(store, w);
            let logits = tape.matmul(ones, w)?;
            let v = tape.param(store, v);
            let values = tape.mul(ones, v)?;
            Ok((logits, values))
        }
    }

    fn rollout(envs: usize) -> Rollout {
        let mut r = Rollout::new(2, envs, 1);
        for i in 0..r.len() {
            r.actions_mut()[i] = i % 4;
            r.log_probs_mut()[i] = -(4f32.ln());
            r.rewards_mut()[i] = (i % 4) as f32;
        }
        r
    }

    #[test]
    fn update_counts_steps_and_is_deterministic() {
        // Raw advantages (∝ reward) so that the logits' order is the rewards' order; with
        // per-minibatch normalisation only the order within each pair of envs would be fixed.
        let cfg =
            PpoConfig { minibatches: 2, epochs: 3, normalize_advantages: false, ..PpoConfig::default() };
        let run = || {
            let mut store = ParamStore::new();
            let model = shared_model(&mut store);
            let mut adam = Adam::new(cfg.adam_config(), &store);
            let stats = update(&cfg, &mut store, &mut adam, &rollout(4), 5, model).unwrap();
            (stats, store.value(store.id("logits").unwrap()).clone())
        };
        let (a, wa) = run();
        let (b, wb) = run();
        assert_eq!((a, wa.clone()), (b, wb));
        assert_eq!((a.optimizer_steps, a.skipped_minibatches, a.env_steps, a.agent_steps), (6, 0, 8, 8));
        assert!(a.grad_norm > 0.0 && a.max_grad_norm >= a.grad_norm && a.lr == cfg.lr);
        // Action 3 has the highest reward, so its logit grows most.
        let d = wa.data();
        assert!(d[3] > d[2] && d[2] > d[1] && d[1] > d[0], "{wa:?}");
    }

    #[test]
    fn each_epoch_hands_the_model_every_env_once_as_whole_sequences() {
        let cfg = PpoConfig { minibatches: 3, epochs: 2, ..PpoConfig::default() };
        let mut store = ParamStore::new();
        let mut inner = shared_model(&mut store);
        let mut adam = Adam::new(cfg.adam_config(), &store);
        let mut calls: Vec<Vec<usize>> = Vec::new();
        update(&cfg, &mut store, &mut adam, &rollout(7), 11, |tape, store, envs| {
            calls.push(envs.to_vec());
            inner(tape, store, envs)
        })
        .unwrap();
        assert_eq!(calls.len(), 6);
        for epoch in calls.chunks(3) {
            let mut all: Vec<usize> = epoch.concat();
            all.sort_unstable();
            assert_eq!(all, (0..7).collect::<Vec<_>>());
        }
        assert_ne!(calls[..3], calls[3..], "the second epoch reshuffles");
    }

    #[test]
    fn fully_inactive_minibatches_are_skipped_and_bad_configs_refused() {
        let cfg = PpoConfig { minibatches: 2, epochs: 1, ..PpoConfig::default() };
        let mut store = ParamStore::new();
        let mut model = shared_model(&mut store);
        let mut adam = Adam::new(cfg.adam_config(), &store);
        let mut r = rollout(2);
        r.active_mut().fill(false);
        let before = store.clone();
        let s = update(&cfg, &mut store, &mut adam, &r, 0, &mut model).unwrap();
        assert_eq!((s.optimizer_steps, s.skipped_minibatches), (0, 2));
        assert_eq!(store.value(store.id("logits").unwrap()), before.value(before.id("logits").unwrap()));
        let too_many = PpoConfig { minibatches: 3, ..cfg.clone() };
        let err = update(&too_many, &mut store, &mut adam, &r, 0, &mut model).unwrap_err();
        assert_eq!(err, PpoError::TooManyMinibatches { minibatches: 3, envs: 2 });
        let bad = PpoConfig { lr: 0.0, ..cfg };
        assert!(matches!(
            update(&bad, &mut store, &mut adam, &r, 0, &mut model),
            Err(PpoError::Config { key: "lr", .. })
        ));
    }

    #[test]
    fn model_output_of_the_wrong_size_is_an_error() {
        let cfg = PpoConfig::default();
        let mut store = ParamStore::new();
        let mut adam = Adam::new(cfg.adam_config(), &store);
        let err = update(&cfg, &mut store, &mut adam, &rollout(1), 0, |tape, _, _| {
            let l = tape.constant(Tensor::zeros(&[3, 4])?);
            let v = tape.constant(Tensor::zeros(&[3])?);
            Ok((l, v))
        })
        .unwrap_err();
        assert!(matches!(err, PpoError::Shape { what: "logits", .. }), "{err}");
    }
}
