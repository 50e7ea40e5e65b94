//! `mastavn learner` and `mastavn actor --index I`: the daemons the
//! launcher starts. Each reads the run spec from stdin, turns SIGTERM and
//! SIGINT into a stop flag, optionally pins itself to a core, and runs the
//! library loop.

use anyhow::{Context, Result};

use mastavn_actor::daemon::run_actor;
use mastavn_learner::daemon::run_learner;
use mastavn_run::RunSpec;

use super::stop_flag;
use crate::cli::{ActorArgs, LearnerArgs};

/// Pins this process to `core` mod the number of cores.
/// Pins this process (and the threads it starts later) to cores `first ..
/// first + count`, modulo the machine's cores.
fn pin(first: usize, count: usize) {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    // SAFETY: a zeroed cpu_set_t is a valid empty set; CPU_SET writes inside it.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        for core in first..first + count.max(1) {
            libc::CPU_SET(core % cores, &mut set);
        }
        if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
            tracing::warn!(first, count, "could not pin to the cores: {}", std::io::Error::last_os_error());
        }
    }
}

fn read_spec(file: Option<&std::path::Path>) -> Result<RunSpec> {
    Ok(match file {
        Some(path) => RunSpec::read_from(
            std::fs::File::open(path).with_context(|| format!("cannot open run spec {}", path.display()))?,
        )?,
        None => RunSpec::read_from(std::io::stdin().lock())?,
    })
}

pub fn learner(a: LearnerArgs) -> Result<()> {
    let stop = stop_flag()?;
    let spec = read_spec(a.spec.as_deref())?;
    if spec.config.runtime.pin {
        // One core per PPO thread.
        pin(0, spec.config.ppo.threads);
    }
    let progress =
        super::train::Progress::new(&spec.config, spec.config.updates_for(spec.config.runtime.actors));
    let report = run_learner(&spec, &stop, |line| progress.update(line))?;
    progress.finish();
    tracing::info!(
        updates = report.updates,
        env_steps = report.env_steps,
        interrupted = report.interrupted,
        timed_out = report.timed_out,
        "learner done"
    );
    Ok(())
}

pub fn actor(a: ActorArgs) -> Result<()> {
    let stop = stop_flag()?;
    let spec = read_spec(a.spec.as_deref())?;
    anyhow::ensure!(
        a.index < spec.config.runtime.actors,
        "--index {}: the run has {} actors",
        a.index,
        spec.config.runtime.actors
    );
    if spec.config.runtime.pin {
        pin(spec.config.ppo.threads + a.index, 1);
    }
    let report = run_actor(&spec, a.index, &stop)?;
    tracing::info!(actor = a.index, sent = report.sent, version = report.weight_version, "actor done");
    Ok(())
}
