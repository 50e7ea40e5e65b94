//! `mastavn`: the one command users type. It parses flags, sets up logging
//! and hands over to the libraries; see `commands/` for each subcommand.

use std::process::ExitCode;

use clap::Parser;

mod cli;
mod commands;

fn main() -> ExitCode {
    keep_freed_memory();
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

/// Tells glibc's malloc to serve every allocation below 1 GiB from its heaps and never
/// to hand freed memory back to the kernel. Its default serves large blocks (activations
/// and gradients of a training minibatch, a few hundred KiB to MiBs each) with fresh
/// `mmap`s and unmaps them on free, so every tape op paid page faults on zeroed pages,
/// and two learner threads faulting at once serialised on the kernel's page-table lock:
/// `mastavn bench e2e --standalone` measured 2.2 M minor faults and 4.1 s of system time
/// in 18 s, and the two-thread learner at 849 agent-steps/s; with these settings 0.17 M
/// faults, 0.5 s, and 1,385 agent-steps/s. A process keeps its peak heap instead.
fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only changes malloc's tuning parameters; it is called before any
    // other thread exists.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 1 << 30);
        libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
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
