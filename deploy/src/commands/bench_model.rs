//! `mastavn bench model`: single-core model throughput.
//!
//! - **peak**: faer f32 GEMM 1024×256×256 through the nn crate's wrapper,
//!   measured in the same run.
//! - **act**: the model of `--config` (MAST, its ablations or AV-Nav) as it
//!   builds it (smoke: MAST d 64, 4 heads, 1 encoder and 1 decoder block,
//!   64×64 depth in 16×16 patches, the replica-like set's 44.1 kHz
//!   spectrogram 65×69×2 in 13×13 patches), one batched step for `envs` × 2
//!   agents.
//! - **train**: forward over a BPTT sequence (`--train-steps` × `--train-envs`
//!   × 2 agents, 8 × 16 by default), backward, gradient clipping and an Adam
//!   step; samples are agent-steps. FLOPs count forward ×3 (backward ≈ 2
//!   forward). The replica learner's share of one minibatch per thread is
//!   `--train-steps 64 --train-envs 8`.
//!
//! The measuring is `mastavn_model::bench::measure`; this command builds the
//! policy from the config and prints.

use anyhow::Result;
use serde_json::json;

use mastavn_model::avnav::AvNav;
use mastavn_model::bench::{measure, ModelBench, TrainShape};
use mastavn_model::mast::Mast;
use mastavn_model::ObsSpec;
use mastavn_nn::bench::gemm_peak_gflops;
use mastavn_run::config::{ModelKind, TrainConfig};

use crate::cli::BenchModelArgs;

pub fn run(a: BenchModelArgs) -> Result<()> {
    let peak = gemm_peak_gflops(1024, 256, 256, a.seconds);
    let cfg = TrainConfig::load(&a.config)?;
    let train = TrainShape { steps: a.train_steps, envs: a.train_envs };
    let side = cfg.env.image_size as usize;
    let audio_shape = mastavn_acoustics::spectrogram::shape(cfg.sample_rate() as usize, 2);
    let spec = ObsSpec { depth_rows: side, depth_cols: side, audio: audio_shape };
    let sizes = format!("depth {side}x{side}, spectrogram {audio_shape:?}");
    let (model, bench): (String, ModelBench) = match cfg.model.kind {
        ModelKind::AvNav => {
            let policy = AvNav::new(cfg.model.avnav, spec, 2)?;
            let model = format!("av-nav hidden {}, {sizes}", cfg.model.avnav.hidden);
            (model, measure(policy, a.envs, train, a.seconds, peak, AvNav::flops_per_step)?)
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
            (model, measure(policy, a.envs, train, a.seconds, peak, Mast::flops_per_step)?)
        }
    };
    let mut report = serde_json::to_value(&bench)?;
    let fields = report.as_object_mut().expect("a struct serialises to a JSON object");
    for (key, value) in [
        ("bench", json!("model")),
        ("config", json!(a.config)),
        ("model", json!(model)),
        ("gemm_peak_gflops", json!(peak)),
    ] {
        fields.insert(key.into(), value);
    }
    if a.json {
        println!("{report}");
    } else {
        println!("{}", serde_json::to_string_pretty(&report)?);
    }
    Ok(())
}
