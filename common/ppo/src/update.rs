//! The update driver: one PPO update from one rollout, in cleanrl's order. The caller has
//! already annealed the learning rate ([`crate::PpoConfig::lr_at`] into `adam.config.lr`)
//! and filled the rollout; `update` then runs
//!
//! 1. bootstrap + GAE backwards ([`Advantages::compute`]) and the rollout's explained
//!    variance;
//! 2. for each epoch, for each minibatch of environments ([`minibatch_envs`]):
//!    flatten ([`Batch::gather`]) → normalise advantages → zero grads → the model's forward
//!    pass over all T steps of those environments (BPTT) → [`crate::ppo_loss`] → backward →
//!    accumulate into the store → clip the global gradient norm → Adam step.
//!
//! The forward and backward passes of a minibatch are data-parallel over
//! [`PpoConfig::threads`]: its environments are cut into that many parts, each on its own
//! thread with its own tape, the loss of a part normalised by the whole minibatch's active
//! rows ([`ppo_loss_part`]), and the parts' gradients summed in part order.
//!
//! The model is a closure `(tape, store, env_ids) -> (logits, values)`, called from several
//! threads at once (so `Fn + Sync`): it reads its
//! parameters from `store` onto `tape`, runs from the recurrent state it had at the
//! segment's start for environments `env_ids` (rollout indices), and returns logits
//! `[T·k·N, A]` and values `[T·k·N]` or `[T·k·N, 1]` for k = `env_ids.len()`, rows in
//! the `[t][j][n]` order of [`Batch`] (j indexes `env_ids`). The observations and initial
//! states are the closure's own.

use std::ops::Range;

use mastavn_nn::optim::{clip_grad_norm, Adam};
use mastavn_nn::{Gradients, ParamStore, Tape, Var};
use serde::Serialize;

use crate::config::{Objective, PpoConfig};
use crate::error::PpoError;
use crate::gae::{explained_variance, Advantages};
use crate::loss::{loss_part, LossStats};
use crate::minibatch::{minibatch_envs, Batch};
use crate::rollout::Rollout;
use crate::value_norm::ValueNorm;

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
    /// Mean share of active agent-steps whose greedy action (the largest logit, before
    /// each optimiser step) was the teacher's, in [0, 1].
    #[serde(default)]
    pub teacher_agreement: f32,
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
    model: F,
) -> Result<UpdateStats, PpoError>
where
    F: for<'a> Fn(&mut Tape<'a>, &'a ParamStore, &[usize]) -> mastavn_nn::Result<(Var, Var)> + Sync,
{
    update_with(Objective::Ppo, cfg, store, adam, None, rollout, seed, model)
}

/// [`update`] minimising `objective`: with [`Objective::Imitation`] each minibatch's loss is
/// [`crate::imitation_loss`]'s (the rollout's teacher labels; the advantages go unused,
/// the returns still train the critic); everything else is the same. With
/// `cfg.value_norm` the rollout's values are normalised ones: `value_norm` (the learner's
/// running statistics, required then) maps them to returns for GAE, is updated with the
/// rollout's returns, and normalises them as the critic's targets.
#[allow(clippy::too_many_arguments)]
pub fn update_with<F>(
    objective: Objective,
    cfg: &PpoConfig,
    store: &mut ParamStore,
    adam: &mut Adam,
    value_norm: Option<&mut ValueNorm>,
    rollout: &Rollout,
    seed: u64,
    model: F,
) -> Result<UpdateStats, PpoError>
where
    F: for<'a> Fn(&mut Tape<'a>, &'a ParamStore, &[usize]) -> mastavn_nn::Result<(Var, Var)> + Sync,
{
    cfg.validate()?;
    if cfg.minibatches > rollout.envs() {
        return Err(PpoError::TooManyMinibatches { minibatches: cfg.minibatches, envs: rollout.envs() });
    }

    // Bootstrap + GAE, and how well the behaviour critic predicted the returns.
    let adv = match (cfg.value_norm, value_norm) {
        (false, _) => Advantages::compute(rollout, cfg.gamma, cfg.gae_lambda),
        (true, None) => {
            return Err(PpoError::Config {
                key: "value_norm",
                value: "true".into(),
                reason: "needs the learner's running statistics (a ValueNorm)",
            })
        }
        (true, Some(norm)) => {
            let mut adv =
                Advantages::compute_mapped(rollout, cfg.gamma, cfg.gae_lambda, |v| norm.denormalize(v));
            norm.update(&adv.returns, rollout.active(), cfg.value_norm_beta);
            for (r, &a) in adv.returns.iter_mut().zip(rollout.active()) {
                *r = if a { norm.normalize(*r) } else { 0.0 };
            }
            adv
        }
    };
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
            let s = minibatch_gradients(objective, cfg, store, &batch, &model)?;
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
            sums.teacher_agreement += s.teacher_agreement;
        }
    }

    let inv = 1.0 / stats.optimizer_steps.max(1) as f32;
    stats.loss = sums.loss * inv;
    stats.policy_loss = sums.policy_loss * inv;
    stats.value_loss = sums.value_loss * inv;
    stats.entropy = sums.entropy * inv;
    stats.approx_kl = sums.approx_kl * inv;
    stats.clip_fraction = sums.clip_fraction * inv;
    stats.teacher_agreement = sums.teacher_agreement * inv;
    stats.grad_norm = (grad_norm_sum * inv as f64) as f32;
    Ok(stats)
}

/// The environments `0..envs` of a minibatch cut into `min(threads, envs)` consecutive
/// ranges whose sizes differ by at most one (the larger first).
pub fn part_ranges(envs: usize, threads: usize) -> Vec<Range<usize>> {
    let parts = threads.clamp(1, envs.max(1));
    let (base, extra) = (envs / parts, envs % parts);
    let mut start = 0;
    (0..parts)
        .map(|p| {
            let len = base + usize::from(p < extra);
            start += len;
            start - len..start
        })
        .collect()
}

/// Accumulates the gradient of `batch`'s loss into `store`'s (zeroed) gradient buffers:
/// the minibatch is cut by environment into [`part_ranges`], each part's forward and
/// backward pass runs on its own thread (the first on this one), and the parts'
/// gradients are added in part order, so the sum does not depend on which thread
/// finishes first. Returns the minibatch's loss statistics.
fn minibatch_gradients<F>(
    objective: Objective,
    cfg: &PpoConfig,
    store: &mut ParamStore,
    batch: &Batch,
    model: &F,
) -> Result<LossStats, PpoError>
where
    F: for<'a> Fn(&mut Tape<'a>, &'a ParamStore, &[usize]) -> mastavn_nn::Result<(Var, Var)> + Sync,
{
    let parts = part_ranges(batch.envs.len(), cfg.threads);
    let active = batch.active_count();
    let shared: &ParamStore = store;
    let work = |js: &Range<usize>| -> Result<(Gradients, LossStats), PpoError> {
        let owned;
        let part = if parts.len() == 1 {
            batch
        } else {
            owned = batch.select(js.clone());
            &owned
        };
        let mut tape = Tape::new();
        let (logits, values) = model(&mut tape, shared, &part.envs)?;
        let out = loss_part(&mut tape, (logits, values), part, cfg, active, objective)?;
        Ok((tape.backward(out.loss)?, out.stats))
    };
    let results: Vec<Result<(Gradients, LossStats), PpoError>> = std::thread::scope(|scope| {
        let handles: Vec<_> = parts[1..].iter().map(|js| scope.spawn(|| work(js))).collect();
        let first = work(&parts[0]);
        std::iter::once(first)
            .chain(handles.into_iter().map(|h| h.join().unwrap_or_else(|p| std::panic::resume_unwind(p))))
            .collect()
    });
    let mut sum = LossStats::default();
    let inv = 1.0 / active.max(1) as f32;
    for r in results {
        let (grads, s) = r?;
        grads.accumulate_into(store);
        // The part's loss is its share already; the means are weighted by active rows.
        let w = s.active as f32 * inv;
        sum.loss += s.loss;
        sum.policy_loss += s.policy_loss * w;
        sum.value_loss += s.value_loss * w;
        sum.entropy += s.entropy * w;
        sum.approx_kl += s.approx_kl * w;
        sum.clip_fraction += s.clip_fraction * w;
        sum.teacher_agreement += s.teacher_agreement * w;
        sum.active += s.active;
    }
    Ok(sum)
}

#[cfg(test)]
mod tests {
    use super::*;
    use mastavn_nn::Tensor;

    /// A context-free model: one row of logits and one value shared by every row.
    fn shared_model(
        store: &mut ParamStore,
    ) -> impl for<'a> Fn(&mut Tape<'a>, &'a ParamStore, &[usize]) -> mastavn_nn::Result<(Var, Var)> + Sync
    {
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
    fn imitation_moves_the_policy_to_the_teacher_whatever_was_rewarded() {
        // Rewards favour action 3 (PPO's pick, above); the teacher says 1 everywhere.
        let cfg = PpoConfig { minibatches: 2, epochs: 3, lr: 1e-2, ..PpoConfig::default() };
        let mut r = rollout(4);
        r.teacher_mut().fill(1);
        let mut store = ParamStore::new();
        let model = shared_model(&mut store);
        let mut adam = Adam::new(cfg.adam_config(), &store);
        let first =
            update_with(Objective::Imitation, &cfg, &mut store, &mut adam, None, &r, 5, &model).unwrap();
        // Its first optimiser step saw uniform logits, whose tie goes to action 0.
        assert!(first.teacher_agreement < 1.0, "{first:?}");
        let stats =
            update_with(Objective::Imitation, &cfg, &mut store, &mut adam, None, &r, 6, &model).unwrap();
        let w = store.value(store.id("logits").unwrap()).data().to_vec();
        assert_eq!(crate::greedy(&w), 1, "{w:?}");
        assert_eq!(stats.teacher_agreement, 1.0, "{stats:?}");
        assert!(stats.policy_loss < first.policy_loss && stats.policy_loss < 4f32.ln(), "{stats:?}");
    }

    #[test]
    fn value_norm_fits_the_returns_and_trains_the_critic_in_unit_scale() {
        let cfg = PpoConfig { value_norm: true, lr: 1e-2, ..PpoConfig::default() };
        let mut big = rollout(4);
        big.rewards_mut().iter_mut().for_each(|r| *r *= 1000.0);
        let mut store = ParamStore::new();
        let model = shared_model(&mut store);
        let mut adam = Adam::new(cfg.adam_config(), &store);
        let err = update(&cfg, &mut store, &mut adam, &big, 5, &model).unwrap_err();
        assert!(err.to_string().contains("value_norm"), "{err}");
        let mut norm = ValueNorm::default();
        let s = update_with(Objective::Ppo, &cfg, &mut store, &mut adam, Some(&mut norm), &big, 5, &model)
            .unwrap();
        // Unfitted before, so the first update's returns are those of the raw values.
        let want = Advantages::compute(&big, cfg.gamma, cfg.gae_lambda).returns;
        let n = want.len() as f64;
        let mean = want.iter().map(|&r| r as f64).sum::<f64>() / n;
        let var = want.iter().map(|&r| (r as f64 - mean).powi(2)).sum::<f64>() / n;
        let (m, sd) = norm.mean_std();
        assert!((m - mean).abs() < 1e-3 * mean.abs() && (sd - var.sqrt()).abs() < 1e-3 * sd, "{m} {sd}");
        assert!(sd > 100.0, "the rewards' scale: {sd}");
        // The critic regresses normalised targets: a loss of order 1, where the raw
        // returns' squared error would be of order sd².
        assert!(s.value_loss > 0.1 && s.value_loss < 10.0, "{s:?}");
        let mut raw = ParamStore::new();
        let model_raw = shared_model(&mut raw);
        let mut adam_raw = Adam::new(cfg.adam_config(), &raw);
        let off = PpoConfig { value_norm: false, ..cfg };
        let r = update(&off, &mut raw, &mut adam_raw, &big, 5, &model_raw).unwrap();
        assert!(r.value_loss > 1e4, "{r:?}");
    }

    #[test]
    fn each_epoch_hands_the_model_every_env_once_as_whole_sequences() {
        let cfg = PpoConfig { minibatches: 3, epochs: 2, threads: 1, ..PpoConfig::default() };
        let mut store = ParamStore::new();
        let inner = shared_model(&mut store);
        let mut adam = Adam::new(cfg.adam_config(), &store);
        let calls = std::sync::Mutex::new(Vec::<Vec<usize>>::new());
        update(&cfg, &mut store, &mut adam, &rollout(7), 11, |tape, store, envs| {
            calls.lock().unwrap().push(envs.to_vec());
            inner(tape, store, envs)
        })
        .unwrap();
        let calls = calls.into_inner().unwrap();
        assert_eq!(calls.len(), 6);
        for epoch in calls.chunks(3) {
            let mut all: Vec<usize> = epoch.concat();
            all.sort_unstable();
            assert_eq!(all, (0..7).collect::<Vec<_>>());
        }
        assert_ne!(calls[..3], calls[3..], "the second epoch reshuffles");
    }

    /// Logits and values linear in per-row features that depend on the environment id, the
    /// step and the agent, so that every part of a minibatch sees different rows.
    fn feature_model(
        store: &mut ParamStore,
        steps: usize,
    ) -> impl for<'a> Fn(&mut Tape<'a>, &'a ParamStore, &[usize]) -> mastavn_nn::Result<(Var, Var)> + Sync
    {
        let init = |n: usize| Tensor::from_vec(&[3, n], (0..3 * n).map(|i| 0.1 * i as f32 - 0.3).collect());
        let w = store.insert("w", init(4).unwrap()).unwrap();
        let v = store.insert("v", init(1).unwrap()).unwrap();
        move |tape, store, envs| {
            let mut x = Vec::new();
            for t in 0..steps {
                for &e in envs {
                    for n in 0..2 {
                        x.extend([1.0, 0.3 * e as f32 - 0.1 * t as f32, n as f32]);
                    }
                }
            }
            let x = tape.constant(Tensor::from_vec(&[x.len() / 3, 3], x)?);
            let (w, v) = (tape.param(store, w), tape.param(store, v));
            Ok((tape.matmul(x, w)?, tape.matmul(x, v)?))
        }
    }

    fn varied_rollout(steps: usize, envs: usize) -> Rollout {
        let mut r = Rollout::new(steps, envs, 2);
        for i in 0..r.len() {
            r.actions_mut()[i] = (i * 7) % 4;
            r.log_probs_mut()[i] = -(4f32.ln()) + 0.01 * (i % 5) as f32;
            r.rewards_mut()[i] = ((i * 13) % 7) as f32 - 3.0;
            r.active_mut()[i] = i % 5 != 0;
        }
        r
    }

    #[test]
    fn data_parallel_parts_give_the_single_thread_update_and_are_deterministic() {
        let (steps, envs) = (3, 8);
        let run = |threads: usize| {
            let cfg = PpoConfig { minibatches: 2, epochs: 2, threads, ..PpoConfig::default() };
            let mut store = ParamStore::new();
            let model = feature_model(&mut store, steps);
            let calls = std::sync::Mutex::new(Vec::<Vec<usize>>::new());
            let mut adam = Adam::new(cfg.adam_config(), &store);
            let stats = update(&cfg, &mut store, &mut adam, &varied_rollout(steps, envs), 3, |t, s, e| {
                calls.lock().unwrap().push(e.to_vec());
                model(t, s, e)
            })
            .unwrap();
            let w =
                [store.value(store.id("w").unwrap()).clone(), store.value(store.id("v").unwrap()).clone()];
            (stats, w, calls.into_inner().unwrap())
        };
        let (s1, w1, c1) = run(1);
        let (s3, w3, c3) = run(3);
        // 2 epochs × 2 minibatches of 4 envs; with 3 threads each minibatch is cut 2 + 1 + 1.
        assert_eq!(c1.len(), 4);
        assert_eq!(c3.len(), 12);
        let mut sizes: Vec<usize> = c3.iter().map(Vec::len).collect();
        sizes.sort_unstable();
        assert_eq!(sizes, [1, 1, 1, 1, 1, 1, 1, 1, 2, 2, 2, 2]);
        for (mb, parts) in c1.iter().zip(c3.chunks(3)) {
            let mut joined: Vec<usize> = parts.concat();
            joined.sort_unstable();
            assert_eq!(&joined, mb, "the parts of a minibatch are its environments");
        }
        for (a, b) in w1.iter().zip(&w3) {
            for (x, y) in a.data().iter().zip(b.data()) {
                assert!((x - y).abs() < 1e-5, "threads 1 vs 3: {x} vs {y}");
            }
        }
        assert!(w1[0].data().iter().zip(init_w()).any(|(x, y)| (x - y).abs() > 1e-4), "weights moved");
        for (a, b) in [
            (s1.loss, s3.loss),
            (s1.entropy, s3.entropy),
            (s1.approx_kl, s3.approx_kl),
            (s1.grad_norm, s3.grad_norm),
        ] {
            assert!((a - b).abs() < 1e-4, "{s1:?} vs {s3:?}");
        }
        let (s3b, w3b, _) = run(3);
        assert_eq!((s3, w3), (s3b, w3b), "the same split gives the same bits");
    }

    fn init_w() -> Vec<f32> {
        (0..12).map(|i| 0.1 * i as f32 - 0.3).collect()
    }

    #[test]
    fn part_ranges_cover_the_minibatch_in_order() {
        assert_eq!(part_ranges(5, 2), vec![0..3, 3..5]);
        assert_eq!(part_ranges(2, 4), vec![0..1, 1..2]);
        assert_eq!(part_ranges(4, 1), vec![0..4]);
        for envs in 1..12 {
            for threads in 1..6 {
                let p = part_ranges(envs, threads);
                assert_eq!(p.len(), threads.min(envs));
                assert_eq!((p[0].start, p[p.len() - 1].end), (0, envs));
                assert!(p.windows(2).all(|w| w[0].end == w[1].start && w[0].len() >= w[1].len()));
                assert!(p.iter().all(|r| r.len() >= p[0].len() - 1));
            }
        }
    }

    #[test]
    fn fully_inactive_minibatches_are_skipped_and_bad_configs_refused() {
        let cfg = PpoConfig { minibatches: 2, epochs: 1, ..PpoConfig::default() };
        let mut store = ParamStore::new();
        let model = shared_model(&mut store);
        let mut adam = Adam::new(cfg.adam_config(), &store);
        let mut r = rollout(2);
        r.active_mut().fill(false);
        let before = store.clone();
        let s = update(&cfg, &mut store, &mut adam, &r, 0, &model).unwrap();
        assert_eq!((s.optimizer_steps, s.skipped_minibatches), (0, 2));
        assert_eq!(store.value(store.id("logits").unwrap()), before.value(before.id("logits").unwrap()));
        let too_many = PpoConfig { minibatches: 3, ..cfg.clone() };
        let err = update(&too_many, &mut store, &mut adam, &r, 0, &model).unwrap_err();
        assert_eq!(err, PpoError::TooManyMinibatches { minibatches: 3, envs: 2 });
        let bad = PpoConfig { lr: 0.0, ..cfg };
        assert!(matches!(
            update(&bad, &mut store, &mut adam, &r, 0, &model),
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
