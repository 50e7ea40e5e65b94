//! `mastavn bench ipc`: the wire on its own. The measuring is in `mastavn_wire::bench`
//! (rollouts of 1 MB and 16 MB: throughput and latency; the weights broadcast to
//! subscriber processes, this binary re-run with `--weights-child`); this command sets the
//! cases up and prints.

use std::process::{Command, Stdio};

use anyhow::{bail, Result};
use serde::Serialize;

use mastavn_model::mast::{Mast, MastConfig};
use mastavn_model::{ObsSpec, Policy};
use mastavn_wire::bench::{rollouts, weights, weights_subscriber, Subscriber};

use crate::cli::BenchIpcArgs;

pub fn run(a: BenchIpcArgs) -> Result<()> {
    if let Some(spec) = &a.weights_child {
        return Ok(weights_subscriber(spec, &mut std::io::stdout().lock())?);
    }
    if a.samples == 0 {
        bail!("--samples must be at least 1");
    }
    if a.subscribers == 0 || a.versions == 0 {
        bail!("--subscribers and --versions must be at least 1");
    }
    let pid = std::process::id();
    for (label, bytes) in [("1MB", 1usize << 20), ("16MB", 16usize << 20)] {
        print(&a, &rollouts(&format!("bench-ipc-{pid}-{label}"), label, bytes, a.samples)?)?;
    }
    let exe = std::env::current_exe()?;
    let spawn = |spec: &str| {
        let mut child = Command::new(&exe)
            .args(["bench", "ipc", "--weights-child", spec])
            .stdout(Stdio::piped())
            .spawn()?;
        let reports = child.stdout.take().ok_or_else(|| std::io::Error::other("no subscriber stdout"))?;
        Ok(Subscriber { child, reports: Box::new(reports) })
    };
    let params = mast_params()?;
    let report = weights(&format!("bench-ipc-{pid}-weights"), params, a.subscribers, a.versions, spawn)?;
    print(&a, &report)
}

fn print(a: &BenchIpcArgs, case: &impl Serialize) -> Result<()> {
    println!("{}", if a.json { serde_json::to_string(case)? } else { serde_json::to_string_pretty(case)? });
    Ok(())
}

/// Floats of MAST's parameter vector at the default size (the model `bench model`
/// measures: 2 agents, 64×64 depth, 16 kHz spectrogram).
fn mast_params() -> Result<usize> {
    let spec = ObsSpec { depth_rows: 64, depth_cols: 64, audio: [65, 26, 2] };
    Ok(Mast::new(MastConfig::default(), spec, 2)?.params().numel())
}
