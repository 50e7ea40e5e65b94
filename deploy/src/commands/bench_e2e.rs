//! `mastavn bench e2e`: the distributed runtime end to end. The measuring is in
//! `mastavn_deploy::bench` (the actor and the learner standalone, then a real run with K
//! actor processes); this command sets it up and prints.

use anyhow::Result;

use mastavn_deploy::bench::{e2e, E2eOptions};
use mastavn_deploy::launcher::LaunchOptions;
use mastavn_run::config::{Mode, TrainConfig};

use crate::cli::{BenchE2eArgs, ModeArg};

pub fn run(a: BenchE2eArgs) -> Result<()> {
    let cfg = TrainConfig::load(&a.config)?;
    let mode = match a.mode {
        ModeArg::Sync => Mode::Sync,
        ModeArg::Async => Mode::Async,
    };
    let opts = E2eOptions {
        config: a.config.clone(),
        actors: a.actors,
        seconds: a.seconds,
        mode,
        standalone: a.standalone,
    };
    let report = e2e(cfg, &opts, LaunchOptions::current()?)?;
    println!(
        "{}",
        if a.json { serde_json::to_string(&report)? } else { serde_json::to_string_pretty(&report)? }
    );
    Ok(())
}
