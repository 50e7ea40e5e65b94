//! `mastavn bench model`: single-core model throughput.
//!
//! - **peak**: faer f32 GEMM 1024×256×256 through the nn crate's wrapper,
//!   measured in the same run.
//! - **act**: the model of `--config` (MAST, its ablations or AV-Nav) as it
//!   builds it (smoke: MAST d 64, 4 heads, 1 encoder and 1 decoder block,
//!   64×64 depth in 16×16 patches, the replica-like set's 44.1 kHz
//!   spectrogram 65×69×2 in 13×13 patches), one batched step for `envs` × 2
//!   agents.
//! - **train**: forward over a BPTT sequence (8 steps × 16 envs × 2 agents),
//!   backward, gradient clipping and an Adam step; samples are agent-steps.
//!   FLOPs count forward ×3 (backward ≈ 2 forward).

use std::time::Instant;

use anyhow::Result;
use serde_json::json;

use mastavn_model::avnav::AvNav;
use mastavn_model::mast::Mast;
use mastavn_model::{ActOut, ObsSpec, Policy, SeqObs, StepObs, ACTIONS};
use mastavn_nn::bench::gemm_peak_gflops;
use mastavn_nn::optim::{clip_grad_norm, Adam, AdamConfig};
use mastavn_nn::{Rng, Tape, Tensor};
use mastavn_run::config::{ModelKind, TrainConfig};

use crate::cli::BenchModelArgs;

fn random(n: usize, rng: &mut Rng) -> Vec<f32> {
    (0..n).map(|_| rng.uniform() as f32).collect()
}

pub fn run(a: BenchModelArgs) -> Result<()> {
    let peak = gemm_peak_gflops(1024, 256, 256, a.seconds);
    let cfg = TrainConfig::load(&a.config)?;
    let side = cfg.env.image_size as usize;
    let audio_shape = mastavn_acoustics::spectrogram::shape(cfg.sample_rate() as usize, 2);
    let spec = ObsSpec { depth_rows: side, depth_cols: side, audio: audio_shape };
    let sizes = format!("depth {side}x{side}, spectrogram {audio_shape:?}");
    let report = match cfg.model.kind {
        ModelKind::AvNav => {
            let policy = AvNav::new(cfg.model.avnav, spec, 2)?;
            let model = format!("av-nav hidden {}, {sizes}", cfg.model.avnav.hidden);
            measure(&a, peak, policy, AvNav::flops_per_step, model)?
        }
        _ => {
            let policy = Mast::new(cfg.model.mast_config(), spec, 2)?;
            let m = &cfg.model.mast;
            let model = format!(
                "mast d {} heads {} blocks {}+{}, {sizes}, {} tokens per agent",
                m.d_model,
                m.heads,
                m.encoder_layers,
                m.decoder_layers,
                policy.tokens_per_agent(),
            );
            measure(&a, peak, policy, Mast::flops_per_step, model)?
        }
    };
    if a.json {
        println!("{report}");
    } else {
        println!("{}", serde_json::to_string_pretty(&report)?);
    }
    Ok(())
}

/// Times `policy`'s batched `act` and one training step (forward over a
/// BPTT sequence, backward, clipping, Adam), `flops(policy, envs)` being
/// the FLOPs of one forward step of `envs` environments.
fn measure<P: Policy>(
    a: &BenchModelArgs,
    peak: f64,
    mut policy: P,
    flops: impl Fn(&P, usize) -> f64,
    model: String,
) -> Result<serde_json::Value> {
    let spec = policy.obs_spec();
    let mut rng = Rng::new(0);

    // act
    let bn = a.envs * 2;
    let depth = random(bn * spec.depth_len(), &mut rng);
    let audio = random(bn * spec.audio_len(), &mut rng);
    let mut state = vec![0.0; bn * policy.state_len()];
    let mut out = ActOut::default();
    let obs = StepObs { envs: a.envs, depth: &depth, audio: &audio };
    policy.act(&obs, &mut state, &mut out)?;
    let start = Instant::now();
    let mut calls = 0u64;
    while start.elapsed().as_secs_f64() < a.seconds {
        policy.act(&obs, &mut state, &mut out)?;
        calls += 1;
    }
    let act_s = start.elapsed().as_secs_f64();
    let act_rate = calls as f64 * bn as f64 / act_s;
    let act_gflops = calls as f64 * flops(&policy, a.envs) / act_s / 1e9;

    // train
    let (steps, envs) = (8usize, 16usize);
    let tbn = steps * envs * 2;
    let sdepth = random(tbn * spec.depth_len(), &mut rng);
    let saudio = random(tbn * spec.audio_len(), &mut rng);
    let sstate = vec![0.0; envs * 2 * policy.state_len()];
    let dones = vec![0u8; steps * envs];
    let weights = Tensor::from_vec(&[tbn, ACTIONS], random(tbn * ACTIONS, &mut rng))?;
    let mut adam = Adam::new(AdamConfig::default(), policy.params());
    let mut train_step = |policy: &mut P| -> Result<()> {
        let seq = SeqObs { steps, envs, depth: &sdepth, audio: &saudio, state: &sstate, dones: &dones };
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
    while start.elapsed().as_secs_f64() < a.seconds {
        train_step(&mut policy)?;
        iters += 1;
    }
    let train_s = start.elapsed().as_secs_f64();
    let train_rate = iters as f64 * tbn as f64 / train_s;
    let train_gflops = iters as f64 * 3.0 * steps as f64 * flops(&policy, envs) / train_s / 1e9;

    Ok(json!({
        "bench": "model",
        "config": a.config,
        "model": model,
        "gemm_peak_gflops": peak,
        "act_batch": format!("{} envs x 2 agents", a.envs),
        "act_agent_steps_per_s_per_core": act_rate,
        "act_gflops": act_gflops,
        "act_fraction_of_peak": act_gflops / peak,
        "train_batch": format!("{steps} steps x {envs} envs x 2 agents"),
        "train_samples_per_s_per_core": train_rate,
        "train_gflops": train_gflops,
        "train_fraction_of_peak": train_gflops / peak,
        "flops_per_agent_step": flops(&policy, 1) / 2.0,
    }))
}
