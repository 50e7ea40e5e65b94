//! Single-core throughput of a policy (`mastavn bench model` prints it):
//!
//! - **act**: one batched step of `envs` × 2 agents, timed in a loop;
//! - **train**: forward over a BPTT sequence ([`TrainShape`]: 8 steps × 16 envs × 2 agents
//!   unless the caller names another), backward, gradient clipping and an Adam step;
//!   samples are agent-steps. FLOPs count the forward pass ×3 (backward ≈ 2 forward).
//!
//! Rates are reported against the GEMM peak the caller measured
//! ([`mastavn_nn::bench::gemm_peak_gflops`]) in the same run.

use std::time::Instant;

use serde::Serialize;

use mastavn_nn::optim::{clip_grad_norm, Adam, AdamConfig};
use mastavn_nn::{Random, Rng, Tape, Tensor};

use crate::{ActOut, ModelError, Policy, SeqObs, StepObs, ACTIONS};

/// What [`measure`] found.
#[derive(Clone, Debug, Serialize)]
pub struct ModelBench {
    /// The act batch, e.g. "64 envs x 2 agents".
    pub act_batch: String,
    /// Agent-steps per second of batched `act` on one core.
    pub act_agent_steps_per_s_per_core: f64,
    /// GFLOP/s of `act`.
    pub act_gflops: f64,
    /// `act_gflops` over the GEMM peak.
    pub act_fraction_of_peak: f64,
    /// The training batch, e.g. "8 steps x 16 envs x 2 agents".
    pub train_batch: String,
    /// Agent-steps per second of a training step on one core.
    pub train_samples_per_s_per_core: f64,
    /// GFLOP/s of a training step.
    pub train_gflops: f64,
    /// `train_gflops` over the GEMM peak.
    pub train_fraction_of_peak: f64,
    /// FLOPs of one agent's forward step.
    pub flops_per_agent_step: f64,
}

/// The training case's BPTT sequence: `steps` steps of `envs` environments of 2 agents.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TrainShape {
    pub steps: usize,
    pub envs: usize,
}

impl Default for TrainShape {
    /// The shape of BENCHMARKS.md's Model tables: 256 agent-steps.
    fn default() -> Self {
        TrainShape { steps: 8, envs: 16 }
    }
}

fn random(n: usize, rng: &mut Rng) -> Vec<f32> {
    (0..n).map(|_| rng.unit() as f32).collect()
}

/// Times `policy`'s batched `act` over `envs` environments of 2 agents and one training
/// step over `train`, each for `seconds` (after one untimed call), `flops(policy, envs)`
/// being the FLOPs of one forward step of `envs` environments, `peak` the GEMM peak in
/// GFLOP/s.
pub fn measure<P: Policy>(
    mut policy: P,
    envs: usize,
    train: TrainShape,
    seconds: f64,
    peak: f64,
    flops: impl Fn(&P, usize) -> f64,
) -> Result<ModelBench, ModelError> {
    if train.steps == 0 || train.envs == 0 {
        return Err(ModelError::Config(format!(
            "the training case needs at least one step and one environment, not {} x {}",
            train.steps, train.envs
        )));
    }
    let spec = policy.obs_spec();
    let mut rng = Rng::new(0);

    let bn = envs * 2;
    let depth = random(bn * spec.depth_len(), &mut rng);
    let audio = random(bn * spec.audio_len(), &mut rng);
    let mut state = vec![0.0; bn * policy.state_len()];
    let mut out = ActOut::default();
    let obs = StepObs { envs, depth: &depth, audio: &audio };
    policy.act(&obs, &mut state, &mut out)?;
    let start = Instant::now();
    let mut calls = 0u64;
    while start.elapsed().as_secs_f64() < seconds {
        policy.act(&obs, &mut state, &mut out)?;
        calls += 1;
    }
    let act_s = start.elapsed().as_secs_f64();
    let act_rate = calls as f64 * bn as f64 / act_s;
    let act_gflops = calls as f64 * flops(&policy, envs) / act_s / 1e9;

    let TrainShape { steps, envs: train_envs } = train;
    let tbn = steps * train_envs * 2;
    let sdepth = random(tbn * spec.depth_len(), &mut rng);
    let saudio = random(tbn * spec.audio_len(), &mut rng);
    let sstate = vec![0.0; train_envs * 2 * policy.state_len()];
    let dones = vec![0u8; steps * train_envs];
    let weights = Tensor::from_vec(&[tbn, ACTIONS], random(tbn * ACTIONS, &mut rng))?;
    let mut adam = Adam::new(AdamConfig::default(), policy.params());
    let mut train_step = |policy: &mut P| -> Result<(), ModelError> {
        let seq =
            SeqObs { steps, envs: train_envs, depth: &sdepth, audio: &saudio, state: &sstate, dones: &dones };
        let mut store = std::mem::take(policy.params_mut());
        store.zero_grad();
        {
            let mut t = Tape::new();
            let (logits, values) = policy.evaluate(&mut t, &store, &seq)?;
            let w = t.constant(weights.clone());
            let l = t.mul(logits, w)?;
            let (l, v) = (t.sum(l), t.sum(values));
            let loss = t.add(l, v)?;
            let grads = t.backward(loss)?;
            drop(t);
            grads.accumulate_into(&mut store);
        }
        clip_grad_norm(&mut store, 0.5);
        adam.step(&mut store)?;
        *policy.params_mut() = store;
        Ok(())
    };
    train_step(&mut policy)?;
    let start = Instant::now();
    let mut iters = 0u64;
    while start.elapsed().as_secs_f64() < seconds {
        train_step(&mut policy)?;
        iters += 1;
    }
    let train_s = start.elapsed().as_secs_f64();
    let train_rate = iters as f64 * tbn as f64 / train_s;
    let train_gflops = iters as f64 * 3.0 * steps as f64 * flops(&policy, train_envs) / train_s / 1e9;

    Ok(ModelBench {
        act_batch: format!("{envs} envs x 2 agents"),
        act_agent_steps_per_s_per_core: act_rate,
        act_gflops,
        act_fraction_of_peak: act_gflops / peak,
        train_batch: format!("{steps} steps x {train_envs} envs x 2 agents"),
        train_samples_per_s_per_core: train_rate,
        train_gflops,
        train_fraction_of_peak: train_gflops / peak,
        flops_per_agent_step: flops(&policy, 1) / 2.0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mast::{Mast, MastConfig};
    use crate::ObsSpec;

    /// A tiny MAST measured for a moment: every rate is positive and finite, and the FLOP
    /// count is the model's own.
    #[test]
    fn measures_a_tiny_policy() {
        let cfg =
            MastConfig { d_model: 16, heads: 2, mlp_hidden: 16, depth_patch: 8, ..MastConfig::default() };
        let spec = ObsSpec { depth_rows: 16, depth_cols: 16, audio: [13, 23, 2] };
        let policy = Mast::new(cfg, spec, 2).unwrap();
        let per_agent = Mast::flops_per_step(&policy, 1) / 2.0;
        let b = measure(policy, 2, TrainShape::default(), 0.01, 10.0, Mast::flops_per_step).unwrap();
        for rate in
            [b.act_agent_steps_per_s_per_core, b.train_samples_per_s_per_core, b.act_gflops, b.train_gflops]
        {
            assert!(rate.is_finite() && rate > 0.0, "{b:?}");
        }
        assert_eq!(b.flops_per_agent_step, per_agent);
        assert_eq!(b.train_batch, "8 steps x 16 envs x 2 agents");
    }

    /// Another training shape is the one timed and reported; an empty one is refused.
    #[test]
    fn times_the_training_shape_it_is_given() {
        let cfg =
            MastConfig { d_model: 16, heads: 2, mlp_hidden: 16, depth_patch: 8, ..MastConfig::default() };
        let spec = ObsSpec { depth_rows: 16, depth_cols: 16, audio: [13, 23, 2] };
        let shape = TrainShape { steps: 3, envs: 1 };
        let b =
            measure(Mast::new(cfg, spec, 2).unwrap(), 2, shape, 0.01, 10.0, Mast::flops_per_step).unwrap();
        assert_eq!(b.train_batch, "3 steps x 1 envs x 2 agents");
        assert!(b.train_samples_per_s_per_core > 0.0, "{b:?}");
        let empty = TrainShape { steps: 0, envs: 4 };
        let err = measure(Mast::new(cfg, spec, 2).unwrap(), 2, empty, 0.01, 10.0, Mast::flops_per_step);
        assert!(matches!(err, Err(ModelError::Config(m)) if m.contains("0 x 4")));
    }
}
