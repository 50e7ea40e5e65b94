//! `mastavn`: the one command users type. It parses flags, sets up logging
//! and hands over to the libraries; see `commands/` for each subcommand.

use std::process::ExitCode;

use clap::Parser;

mod cli;
mod commands;

fn main() -> ExitCode {
    mastavn_run::malloc::keep_freed_memory();
    let args = cli::Cli::parse();
    if !matches!(args.command, cli::Command::Learner(_) | cli::Command::Actor(_)) {
        quiet_on_closed_pipe();
    }
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,iceoryx2_bb_loggers=error")),
        )
        .init();
    match commands::run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {}", describe(&err));
            ExitCode::FAILURE
        }
    }
}

/// Restores the default action of SIGPIPE, which Rust's runtime ignores: a
/// command whose output goes to a reader that has stopped reading (`mastavn
/// scenes list ... | head -5`) then ends quietly, as Unix tools do, instead
/// of panicking in `println!` on the broken pipe. The daemons keep ignoring
/// it: they report a closed pipe as an error of their own.
fn quiet_on_closed_pipe() {
    #[cfg(unix)]
    // SAFETY: setting a signal's disposition to its default is async-signal
    // safe and is done before any other thread exists.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

/// The error and its causes on one line, skipping a cause whose text the
/// message already carries (library errors often include their cause).
fn describe(err: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in err.chain() {
        let part = cause.to_string();
        if text.contains(&part) {
            continue;
        }
        if !text.is_empty() {
            text.push_str(": ");
        }
        text.push_str(&part);
    }
    text
}
