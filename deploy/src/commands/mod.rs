//! One module per subcommand; each turns flags into library calls and
//! prints the result.

use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use anyhow::{Context, Result};

use crate::cli::{BenchCommand, Cli, Command, FigureCommand, ScenesCommand, SoundsCommand};

mod audio;
mod bench_e2e;
mod bench_ipc;
mod bench_model;
mod bench_sim;
mod daemon;
mod episodes;
mod eval;
mod figure;
mod render;
mod scenes;
mod train;

/// Runs the parsed command line.
pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Scenes(ScenesCommand::List(a)) => scenes::list(a),
        Command::Scenes(ScenesCommand::Draw(a)) => scenes::draw(a),
        Command::Scenes(ScenesCommand::Cue(a)) => scenes::cue(a),
        Command::Scenes(ScenesCommand::Acoustics(a)) => scenes::acoustics(a),
        Command::Scenes(ScenesCommand::Probe(a)) => scenes::probe(a),
        Command::Render(a) => render::run(a),
        Command::Episodes(a) => episodes::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Rir(a) => audio::rir(a),
        Command::Spectrogram(a) => audio::spectrogram(a),
        Command::Sounds(SoundsCommand::List(a)) => audio::sounds_list(a),
        Command::Sounds(SoundsCommand::Export(a)) => audio::sounds_export(a),
        Command::Bench(BenchCommand::Sim(a)) => bench_sim::run(a),
        Command::Bench(BenchCommand::Model(a)) => bench_model::run(a),
        Command::Bench(BenchCommand::Ipc(a)) => bench_ipc::run(a),
        Command::Bench(BenchCommand::E2e(a)) => bench_e2e::run(a),
        Command::Train(a) => train::run(a),
        Command::Figure(FigureCommand::Curve(a)) => figure::curve(a),
        Command::Figure(FigureCommand::Trajectories(a)) => figure::trajectories(a),
        Command::Figure(FigureCommand::Attention(a)) => figure::attention(a),
        Command::Learner(a) => daemon::learner(a),
        Command::Actor(a) => daemon::actor(a),
    }
}

/// A flag SIGTERM and SIGINT set: the training loops stop at the next update boundary and
/// checkpoint.
fn stop_flag() -> Result<Arc<AtomicBool>> {
    let flag = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(sig, flag.clone()).context("cannot install a signal handler")?;
    }
    Ok(flag)
}
