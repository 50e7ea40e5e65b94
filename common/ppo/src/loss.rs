//! The PPO loss on the tape (paper eq. 2–3, cleanrl's loss block), per agent-step i:
//!
//! ```text
//! r_i      = exp(log π_θ(a_i|s_i) − log π_behaviour(a_i|s_i))
//! L_actor  = −min(r_i A_i, clip(r_i, 1 − ε, 1 + ε) A_i)
//! v_clip   = v_old + clip(v_i − v_old, −ε_v, ε_v)
//! L_critic = ½ max((v_i − R_i)², (v_clip − R_i)²)       (Huber's ρ_δ for ½ e² if huber_delta > 0)
//! ℓ_i      = L_actor + c_v L_critic − c_e H(π_θ(·|s_i))
//! loss     = Σ_i m_i ℓ_i / max(1, Σ_i m_i)            (m_i = 1 for active rows, else 0)
//! ```
//!
//! **Convention: the mean over active agent-steps** of the minibatch. The paper's "mean
//! over agents of the per-agent loss" equals this when every agent has the same number of
//! active steps, which holds unless agents freeze. When they do, the per-agent form would
//! give a frozen agent's few remaining steps more weight each than a live agent's steps (and
//! divide by zero for an agent frozen for a whole minibatch); the pooled mean weights every
//! decision equally and is what cleanrl/MAPPO-style implementations compute.
//!
//! **Imitation** ([`Objective::Imitation`], DAgger's update) replaces the actor term by the
//! cross-entropy of the logits against the teacher's action, `L_actor = −log π_θ(a*_i|s_i)`,
//! and keeps the critic and entropy terms and the masked mean as they are: the critic
//! regresses the environment's returns under the behaviour policy, so that it is ready
//! when PPO takes over from the imitated weights.
//!
//! Inactive rows are neutralised before the mask multiply (their behaviour log-prob is
//! replaced by the current one, their advantage by 0, their return and old value by the
//! current value), so that garbage recorded for a frozen agent (a log-prob far from the
//! current one makes exp overflow) cannot produce inf · 0 = NaN in the loss or gradient.

use mastavn_nn::{Tape, Tensor, Var};
use serde::Serialize;

use crate::config::{Objective, PpoConfig};
use crate::error::PpoError;
use crate::gae::explained_variance;
use crate::minibatch::Batch;

/// Diagnostics of one minibatch loss, each a mean over its active rows (as cleanrl logs).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct LossStats {
    /// The total loss, the value [`PpoLoss::loss`] holds.
    pub loss: f32,
    /// Mean L_actor.
    pub policy_loss: f32,
    /// Mean L_critic (with the ½).
    pub value_loss: f32,
    /// Mean entropy H of the current policy, in nats.
    pub entropy: f32,
    /// KL(behaviour ‖ current) estimated by mean((r − 1) − log r) (Schulman's k3: unbiased,
    /// never negative).
    pub approx_kl: f32,
    /// Fraction of rows with |r − 1| > ε, where the clip is active.
    pub clip_fraction: f32,
    /// Explained variance of the returns by the current values (NaN if undefined).
    pub explained_variance: f32,
    /// Fraction of active rows whose largest logit is the teacher's action.
    pub teacher_agreement: f32,
    /// Number of active rows the means are over.
    pub active: usize,
}

/// The loss node and its statistics.
#[derive(Clone, Copy, Debug)]
pub struct PpoLoss {
    /// The scalar to call [`Tape::backward`] on.
    pub loss: Var,
    /// Diagnostics from the same forward pass.
    pub stats: LossStats,
}

fn shape_err(what: &'static str, expected: String, got: Vec<usize>) -> PpoError {
    PpoError::Shape { what, expected, got }
}

/// Builds the PPO loss of `batch` on `tape` from the model's `logits` `[B, A]` and `values`
/// `[B]` or `[B, 1]`, rows in the batch's order; uses `cfg`'s clip, value_clip, value_coef and
/// entropy_coef. The advantages are used as given (normalise the batch first if wanted).
pub fn ppo_loss(
    tape: &mut Tape<'_>,
    logits: Var,
    values: Var,
    batch: &Batch,
    cfg: &PpoConfig,
) -> Result<PpoLoss, PpoError> {
    ppo_loss_part(tape, logits, values, batch, cfg, batch.active_count())
}

/// [`ppo_loss`] of one part of a minibatch whose active rows number `minibatch_active`:
/// the masked sum over this part's rows divided by that count, so that the parts' losses
/// (and gradients) sum to the whole minibatch's. `stats.loss` is this part's share; the
/// other statistics are means over the part's own active rows.
pub fn ppo_loss_part(
    tape: &mut Tape<'_>,
    logits: Var,
    values: Var,
    batch: &Batch,
    cfg: &PpoConfig,
    minibatch_active: usize,
) -> Result<PpoLoss, PpoError> {
    loss_part(tape, (logits, values), batch, cfg, minibatch_active, Objective::Ppo)
}

/// The imitation loss of `batch` (see the module docs): [`ppo_loss`] with the actor term
/// the cross-entropy against `batch.teacher`.
pub fn imitation_loss(
    tape: &mut Tape<'_>,
    logits: Var,
    values: Var,
    batch: &Batch,
    cfg: &PpoConfig,
) -> Result<PpoLoss, PpoError> {
    loss_part(tape, (logits, values), batch, cfg, batch.active_count(), Objective::Imitation)
}

/// The loss of `objective` on one part of a minibatch whose active rows number
/// `minibatch_active` (see [`ppo_loss_part`]).
pub fn loss_part(
    tape: &mut Tape<'_>,
    (logits, values): (Var, Var),
    batch: &Batch,
    cfg: &PpoConfig,
    minibatch_active: usize,
    objective: Objective,
) -> Result<PpoLoss, PpoError> {
    let b = batch.len();
    let ls = tape.shape(logits);
    if ls.rank() != 2 || ls.dims()[0] != b {
        return Err(shape_err("logits", format!("[{b}, actions]"), ls.to_vec()));
    }
    let vs = tape.shape(values);
    let values = match vs.dims() {
        [n] if *n == b => values,
        [n, 1] if *n == b => tape.reshape(values, &[b])?,
        _ => return Err(shape_err("values", format!("[{b}] or [{b}, 1]"), vs.to_vec())),
    };
    for (what, len) in [
        ("batch.old_log_probs", batch.old_log_probs.len()),
        ("batch.advantages", batch.advantages.len()),
        ("batch.returns", batch.returns.len()),
        ("batch.old_values", batch.old_values.len()),
        ("batch.active", batch.active.len()),
        ("batch.teacher", batch.teacher.len()),
    ] {
        if len != b {
            return Err(shape_err(what, format!("{b} rows (one per action)"), vec![len]));
        }
    }

    // Current log-probabilities; then the batch's constants, inactive rows neutralised.
    let logp = tape.categorical_log_prob(logits, &batch.actions)?;
    let (mut old_logp, mut adv) = (batch.old_log_probs.clone(), batch.advantages.clone());
    let (mut ret, mut old_v) = (batch.returns.clone(), batch.old_values.clone());
    for i in (0..b).filter(|&i| !batch.active[i]) {
        let (lp, v) = (tape.value(logp).data()[i], tape.value(values).data()[i]);
        (old_logp[i], adv[i], ret[i], old_v[i]) = (lp, 0.0, v, v);
    }
    let mut constant =
        |data: Vec<f32>| -> Result<Var, PpoError> { Ok(tape.constant(Tensor::from_vec(&[b], data)?)) };
    let old_logp = constant(old_logp)?;
    let adv = constant(adv)?;
    let ret = constant(ret)?;
    let old_v = constant(old_v)?;
    let mask = constant(batch.active.iter().map(|&a| if a { 1.0 } else { 0.0 }).collect())?;

    let policy_loss = match objective {
        Objective::Ppo => {
            // Clipped surrogate. `minimum` routes the gradient to the unclipped term on ties,
            // so inside the clip range the ratio's gradient flows and outside it is cut by
            // the clamp.
            let log_ratio = tape.sub(logp, old_logp)?;
            let ratio = tape.exp(log_ratio);
            let surr = tape.mul(ratio, adv)?;
            let clipped_ratio = tape.clamp(ratio, 1.0 - cfg.clip, 1.0 + cfg.clip);
            let surr_clipped = tape.mul(clipped_ratio, adv)?;
            let surr_min = tape.minimum(surr, surr_clipped)?;
            tape.neg(surr_min)
        }
        Objective::Imitation => {
            let teacher_logp = tape.categorical_log_prob(logits, &batch.teacher)?;
            tape.neg(teacher_logp)
        }
    };

    // Clipped value loss: max(ρ(v − R), ρ(v_clip − R)), ρ(e) = ½ e² or Huber's.
    let dv = tape.sub(values, old_v)?;
    let dv = tape.clamp(dv, -cfg.value_clip, cfg.value_clip);
    let v_clipped = tape.add(dv, old_v)?;
    let err = tape.sub(values, ret)?;
    let err_clipped = tape.sub(v_clipped, ret)?;
    let value_loss = if cfg.huber_delta > 0.0 {
        let (a, b) = (huber(tape, err, cfg.huber_delta)?, huber(tape, err_clipped, cfg.huber_delta)?);
        tape.maximum(a, b)?
    } else {
        let sq = tape.mul(err, err)?;
        let sq_clipped = tape.mul(err_clipped, err_clipped)?;
        let sq_max = tape.maximum(sq, sq_clipped)?;
        tape.scale(sq_max, 0.5)
    };

    let entropy = tape.categorical_entropy(logits)?;

    // ℓ = L_actor + c_v L_critic − c_e H, masked, mean over active rows.
    let weighted_v = tape.scale(value_loss, cfg.value_coef);
    let weighted_h = tape.scale(entropy, cfg.entropy_coef);
    let per_row = tape.add(policy_loss, weighted_v)?;
    let per_row = tape.sub(per_row, weighted_h)?;
    let masked = tape.mul(per_row, mask)?;
    let total = tape.sum(masked);
    let loss = tape.scale(total, 1.0 / minibatch_active.max(1) as f32);

    let rows = Rows { loss, logits, logp, values, policy_loss, value_loss, entropy };
    let stats = stats(tape, &rows, batch, cfg.clip);
    Ok(PpoLoss { loss, stats })
}

/// Huber's loss of `e` with threshold δ, written as c · (e − c/2) with c = clamp(e, −δ, δ):
/// ½ e² for |e| ≤ δ, δ (|e| − δ/2) beyond, its gradient e or ±δ.
fn huber(tape: &mut Tape<'_>, e: Var, delta: f32) -> Result<Var, PpoError> {
    let c = tape.clamp(e, -delta, delta);
    let half_c = tape.scale(c, 0.5);
    let rest = tape.sub(e, half_c)?;
    Ok(tape.mul(c, rest)?)
}

/// The nodes the statistics read.
struct Rows {
    loss: Var,
    logits: Var,
    logp: Var,
    values: Var,
    policy_loss: Var,
    value_loss: Var,
    entropy: Var,
}

fn stats(tape: &Tape<'_>, rows: &Rows, batch: &Batch, clip: f32) -> LossStats {
    let active = batch.active_count();
    let inv = 1.0 / active.max(1) as f64;
    let mean = |v: Var| {
        let d = tape.value(v).data();
        (d.iter().zip(&batch.active).filter(|(_, &m)| m).map(|(&x, _)| x as f64).sum::<f64>() * inv) as f32
    };
    let (mut kl, mut clipped) = (0.0f64, 0usize);
    for (i, &lp) in tape.value(rows.logp).data().iter().enumerate().filter(|&(i, _)| batch.active[i]) {
        let log_r = lp as f64 - batch.old_log_probs[i] as f64;
        let r = log_r.exp();
        kl += (r - 1.0) - log_r;
        clipped += usize::from((r - 1.0).abs() > clip as f64);
    }
    let logits = tape.value(rows.logits);
    let width = logits.dims()[1];
    let agreed = (0..batch.len())
        .filter(|&i| {
            batch.active[i] && greedy(&logits.data()[i * width..(i + 1) * width]) == batch.teacher[i]
        })
        .count();
    LossStats {
        loss: tape.value(rows.loss).data()[0],
        policy_loss: mean(rows.policy_loss),
        value_loss: mean(rows.value_loss),
        entropy: mean(rows.entropy),
        approx_kl: (kl * inv) as f32,
        clip_fraction: (clipped as f64 * inv) as f32,
        explained_variance: explained_variance(tape.value(rows.values).data(), &batch.returns, &batch.active),
        teacher_agreement: (agreed as f64 * inv) as f32,
        active,
    }
}

/// The index of the largest logit, the first on ties: the greedy action.
pub fn greedy(logits: &[f32]) -> usize {
    (0..logits.len()).max_by(|&a, &b| logits[a].total_cmp(&logits[b]).then(b.cmp(&a))).unwrap_or(0)
}

#[cfg(test)]
#[path = "loss_tests.rs"]
mod tests;
