//! The launcher: one learner and K actor processes of the `mastavn` binary
//! (`mastavn learner`, `mastavn actor --index i`), each handed the run spec
//! as bincode on stdin, supervised on a single-threaded tokio runtime.
//!
//! - Stale iceoryx2 resources of dead processes are removed at start.
//! - A crashed actor is restarted with exponential back-off (0.25 s
//!   doubling to 8 s), at most `max_restarts` times per actor.
//! - When the learner finishes, actors get SIGTERM; SIGINT/SIGTERM to the
//!   launcher go to every child (the learner checkpoints on it). Whatever is
//!   still alive after the grace period gets SIGKILL; every child is reaped.
//! - Children die with the launcher (`PR_SET_PDEATHSIG`), so no orphan
//!   outlives it even if it is killed itself.
//! - At the end, dead nodes are cleaned again and the run's services are
//!   listed: a clean run leaves none.

use std::path::PathBuf;
use std::process::{ExitStatus, Stdio};
use std::sync::Arc;
use std::time::Duration;

use serde::Serialize;
use tokio::io::AsyncWriteExt;
use tokio::process::{Child, Command};
use tokio::signal::unix::{signal, SignalKind};
use tokio::sync::{mpsc, watch};

use mastavn_run::build::build_policy;
use mastavn_run::checkpoint::obs_spec_for;
use mastavn_run::flat::flat_len;
use mastavn_run::spec::{actor_dims, port_limits, RunSpec, RuntimeError};
use mastavn_wire::admin::{cleanup_dead_nodes, run_services};
use mastavn_wire::RolloutLayout;

/// How the launcher runs.
#[derive(Clone, Debug)]
pub struct LaunchOptions {
    /// The `mastavn` binary the daemons are run from.
    pub exe: PathBuf,
    /// Restarts allowed per actor before the run is given up.
    pub max_restarts: u32,
    /// Time actors get between SIGTERM and SIGKILL.
    pub grace: Duration,
    /// Time the learner gets between SIGTERM and SIGKILL: it stops between updates,
    /// so it may first finish the update (and validation) under way, then checkpoints.
    pub learner_grace: Duration,
    /// Stop the run (as on SIGTERM) after this long (benchmarks).
    pub deadline: Option<Duration>,
}

impl LaunchOptions {
    /// This binary, 10 restarts, 4 s grace for actors and 60 s for the
    /// learner (an update of a 150-step, 4-epoch recipe with its validation
    /// takes several seconds on 2 cores; a learner killed in it loses the
    /// checkpoint SIGTERM asks for).
    pub fn current() -> Result<LaunchOptions, RuntimeError> {
        let exe = std::env::current_exe().map_err(|cause| RuntimeError::Process {
            what: "cannot find the mastavn binary".into(),
            cause,
        })?;
        Ok(LaunchOptions {
            exe,
            max_restarts: 10,
            grace: Duration::from_secs(4),
            learner_grace: Duration::from_secs(60),
            deadline: None,
        })
    }
}

/// How a run ended.
#[derive(Clone, Debug, Default, Serialize)]
pub struct LaunchReport {
    /// The run.
    pub run_id: String,
    /// Shared memory the run's pools take, bytes ([`shm_footprint`]).
    pub shm_bytes: u64,
    /// Dead iceoryx2 nodes cleaned at start.
    pub stale_nodes_cleaned: u64,
    /// Restarts per actor.
    pub restarts: Vec<u32>,
    /// The signal that stopped the run, if one did.
    pub signal: Option<i32>,
    /// The learner's exit code (None: killed by a signal).
    pub learner_exit: Option<i32>,
    /// Services of the run still present after the end (should be none).
    pub leftover_services: Vec<String>,
}

fn spawn_daemon(opts: &LaunchOptions, args: &[String], spec_bytes: &[u8]) -> Result<Child, RuntimeError> {
    let mut cmd = Command::new(&opts.exe);
    cmd.args(args).stdin(Stdio::piped()).kill_on_drop(true);
    // SAFETY: prctl is async-signal-safe; it only sets this child's parent
    // death signal.
    unsafe {
        cmd.pre_exec(|| {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    let what = format!("cannot start `{} {}`", opts.exe.display(), args.join(" "));
    let mut child = cmd.spawn().map_err(|cause| RuntimeError::Process { what: what.clone(), cause })?;
    let mut stdin = child.stdin.take().expect("stdin is piped");
    let bytes = spec_bytes.to_vec();
    tokio::spawn(async move {
        // A child that died before reading its spec shows up as its exit.
        let _ = stdin.write_all(&bytes).await;
        let _ = stdin.shutdown().await;
    });
    Ok(child)
}

/// Sends `sig` to `child` unless it has been reaped. The caller owns the
/// child and has not seen its `wait` complete, so its pid is still this
/// child's: tokio reaps a child only inside the `wait` that reports its
/// exit, after which `id()` is `None`.
fn signal_child(child: &Child, sig: libc::c_int) {
    if let Some(pid) = child.id() {
        // SAFETY: kill(2) on the pid of a child this process owns and has
        // not reaped (see above); it touches no memory.
        unsafe {
            libc::kill(pid as libc::pid_t, sig);
        }
    }
}

/// Waits for `child` to exit, forwarding every signal the launcher asks
/// for on `signals` (0: none yet) to it meanwhile, one already asked for
/// first.
async fn wait_forwarding(
    child: &mut Child,
    signals: &mut watch::Receiver<libc::c_int>,
) -> std::io::Result<ExitStatus> {
    let asked = *signals.borrow_and_update();
    if asked != 0 {
        signal_child(child, asked);
    }
    loop {
        tokio::select! {
            status = child.wait() => return status,
            changed = signals.changed() => match changed {
                Ok(()) => {
                    let sig = *signals.borrow_and_update();
                    signal_child(child, sig);
                }
                // The launcher is gone: nothing more to forward.
                Err(_) => return child.wait().await,
            },
        }
    }
}

/// Supervises actor `i`: runs it, restarts it with back-off when it exits
/// while the run goes on (until `stopping` turns true). `signals` carries
/// what the launcher sends every actor at shutdown (SIGTERM, then SIGKILL
/// after the grace period; 0 before): the task that owns an actor's `Child`
/// signals it, so no signal can reach a pid that was reaped and reused.
async fn supervise_actor(
    i: usize,
    opts: LaunchOptions,
    spec_bytes: Arc<Vec<u8>>,
    mut stopping: watch::Receiver<bool>,
    mut signals: watch::Receiver<libc::c_int>,
    failed: mpsc::UnboundedSender<String>,
) -> u32 {
    let args = vec!["actor".to_string(), "--index".to_string(), i.to_string()];
    let mut restarts = 0u32;
    let mut backoff = Duration::from_millis(250);
    loop {
        let mut child = match spawn_daemon(&opts, &args, &spec_bytes) {
            Ok(c) => c,
            Err(e) => {
                let _ = failed.send(e.to_string());
                return restarts;
            }
        };
        let status = wait_forwarding(&mut child, &mut signals).await;
        // The launcher turns `stopping` on before it sends any signal.
        if *stopping.borrow() {
            return restarts;
        }
        let how = match &status {
            Ok(s) => describe(s),
            Err(e) => e.to_string(),
        };
        if restarts >= opts.max_restarts {
            let _ = failed.send(format!("actor {i} exited ({how}) {restarts} times; giving up"));
            return restarts;
        }
        tracing::warn!(actor = i, status = %how, backoff_ms = backoff.as_millis() as u64, "actor exited; restarting");
        tokio::select! {
            _ = tokio::time::sleep(backoff) => {}
            _ = stopping.changed() => return restarts,
        }
        restarts += 1;
        backoff = (backoff * 2).min(Duration::from_secs(8));
    }
}

fn describe(s: &ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (s.code(), s.signal()) {
        (Some(c), _) => format!("exit code {c}"),
        (None, Some(sig)) => format!("killed by signal {sig}"),
        _ => "unknown status".into(),
    }
}

/// Shared memory a run needs, bytes: each actor's rollout segment and the
/// learner's weights segment, sized as iceoryx2 0.10 sizes them (measured:
/// a publisher's data segment holds subscribers × (queue + borrowed) +
/// history + loaned samples: 1 × (2 + 1) + 0 + 1 rollouts per actor, and
/// (2K + 1) × (1 + 1) + 1 + 1 weight vectors).
pub fn shm_footprint(spec: &RunSpec) -> Result<u64, RuntimeError> {
    let cfg = &spec.config;
    let policy = build_policy(cfg, obs_spec_for(cfg))?;
    let k = cfg.runtime.actors as u64;
    let rollout = RolloutLayout::new(actor_dims(spec, policy.state_len())).bytes() as u64;
    let weights = 4 * flat_len(policy.params()) as u64;
    let (_, subscribers, queue) = port_limits(cfg.runtime.actors);
    Ok(k * (queue as u64 + 2) * rollout + (2 * subscribers as u64 + 2) * weights)
}

/// Bytes free in the file system holding `path`.
fn free_bytes(path: &str) -> Option<u64> {
    let c = std::ffi::CString::new(path).ok()?;
    // SAFETY: statvfs fills the zeroed struct for a NUL-terminated path.
    unsafe {
        let mut st: libc::statvfs = std::mem::zeroed();
        if libc::statvfs(c.as_ptr(), &mut st) != 0 {
            return None;
        }
        Some(st.f_bavail as u64 * st.f_frsize as u64)
    }
}

/// The error for a run needing `need` bytes of shared memory with `free`
/// available, if that is too little.
fn shm_room(spec: &RunSpec, need: u64, free: u64) -> Result<(), RuntimeError> {
    if free >= need {
        return Ok(());
    }
    let mib = |b: u64| b as f64 / (1u64 << 20) as f64;
    Err(RuntimeError::Failed(format!(
        "/dev/shm has {:.0} MiB free but this run needs {:.0} MiB of shared memory \
         ({} actors × {} envs × {} steps); enlarge /dev/shm (e.g. `mount -o remount,size={}M /dev/shm`, \
         or `--shm-size` for a container) or use fewer actors, envs or steps",
        mib(free),
        mib(need),
        spec.config.runtime.actors,
        spec.config.env.envs,
        spec.config.rollout_steps,
        (mib(need) * 1.25).ceil() as u64 + 64,
    )))
}

/// Checks that `/dev/shm` has room for the run; returns the footprint.
pub fn check_shm(spec: &RunSpec) -> Result<u64, RuntimeError> {
    let need = shm_footprint(spec)?;
    if let Some(free) = free_bytes("/dev/shm") {
        shm_room(spec, need, free)?;
    }
    Ok(need)
}

/// Runs `spec` to the end: the learner's budget, a signal, or a failure.
pub async fn launch(spec: &RunSpec, opts: &LaunchOptions) -> Result<LaunchReport, RuntimeError> {
    let k = spec.config.runtime.actors;
    let mut report = LaunchReport { run_id: spec.run_id.clone(), ..LaunchReport::default() };
    report.shm_bytes = check_shm(spec)?;
    tracing::info!(
        mib = format!("{:.1}", report.shm_bytes as f64 / (1u64 << 20) as f64),
        "shared memory the run's rollout and weight pools take"
    );
    report.stale_nodes_cleaned = cleanup_dead_nodes()?.removed;
    if report.stale_nodes_cleaned > 0 {
        tracing::info!(
            nodes = report.stale_nodes_cleaned,
            "removed stale iceoryx2 resources of dead processes"
        );
    }
    let spec_bytes = Arc::new(spec.encode());
    let mut sigint = signal(SignalKind::interrupt())
        .map_err(|cause| RuntimeError::Process { what: "SIGINT handler".into(), cause })?;
    let mut sigterm = signal(SignalKind::terminate())
        .map_err(|cause| RuntimeError::Process { what: "SIGTERM handler".into(), cause })?;

    let mut learner = spawn_daemon(opts, &["learner".to_string()], &spec_bytes)?;
    // Whether actors are still restarted, and what every actor's supervisor is to
    // send its actor (0: nothing yet).
    let (stop_tx, stop_rx) = watch::channel(false);
    let (actor_signal, actor_signals) = watch::channel(0);
    let (fail_tx, mut fail_rx) = mpsc::unbounded_channel();
    let mut actors: Vec<_> = (0..k)
        .map(|i| {
            tokio::spawn(supervise_actor(
                i,
                opts.clone(),
                spec_bytes.clone(),
                stop_rx.clone(),
                actor_signals.clone(),
                fail_tx.clone(),
            ))
        })
        .collect();
    drop((fail_tx, stop_rx, actor_signals));

    let mut failure = None;
    let deadline = async {
        match opts.deadline {
            Some(d) => tokio::time::sleep(d).await,
            None => std::future::pending().await,
        }
    };
    let learner_status = tokio::select! {
        s = learner.wait() => Some(s),
        _ = deadline => { report.signal = Some(libc::SIGTERM); None }
        _ = sigint.recv() => { report.signal = Some(libc::SIGINT); None }
        _ = sigterm.recv() => { report.signal = Some(libc::SIGTERM); None }
        Some(msg) = fail_rx.recv() => { failure = Some(msg); None }
    };
    // Shut down: actors are no longer restarted; the learner (unless it ended)
    // gets SIGTERM and its grace to write its checkpoint; then the actors get
    // SIGTERM, and SIGKILL what is left after theirs. `learner` is signalled
    // only while its `wait` has not completed, so its pid is still its own.
    let _ = stop_tx.send(true);
    let learner_status = match learner_status {
        Some(s) => Some(s),
        None => {
            signal_child(&learner, libc::SIGTERM);
            match tokio::time::timeout(opts.learner_grace, learner.wait()).await {
                Ok(s) => Some(s),
                Err(_) => {
                    tracing::warn!("learner did not stop within {:?}; killing it", opts.learner_grace);
                    signal_child(&learner, libc::SIGKILL);
                    Some(learner.wait().await)
                }
            }
        }
    };
    let _ = actor_signal.send(libc::SIGTERM);
    let deadline = tokio::time::Instant::now() + opts.grace;
    // (restarts, whether its supervisor returned) per actor.
    let mut ended = vec![(0, false); k];
    for (handle, end) in actors.iter_mut().zip(&mut ended) {
        if let Ok(joined) = tokio::time::timeout_at(deadline, &mut *handle).await {
            *end = (joined.unwrap_or(0), true);
        }
    }
    if ended.iter().any(|&(_, returned)| !returned) {
        let _ = actor_signal.send(libc::SIGKILL);
        for (handle, end) in actors.iter_mut().zip(&mut ended).filter(|(_, end)| !end.1) {
            match tokio::time::timeout(Duration::from_secs(5), &mut *handle).await {
                Ok(joined) => *end = (joined.unwrap_or(0), true),
                Err(_) => handle.abort(),
            }
        }
    }
    report.restarts = ended.iter().map(|&(r, _)| r).collect();
    // Children killed with SIGKILL leave their nodes behind.
    cleanup_dead_nodes()?;
    report.leftover_services = run_services(&spec.run_id)?;
    report.learner_exit = match &learner_status {
        Some(Ok(s)) => s.code(),
        _ => None,
    };
    if let Some(msg) = failure {
        return Err(RuntimeError::Failed(msg));
    }
    match learner_status {
        Some(Ok(s)) if s.success() || report.signal.is_some() => Ok(report),
        Some(Ok(s)) => Err(RuntimeError::Failed(format!("the learner failed ({})", describe(&s)))),
        Some(Err(cause)) => Err(RuntimeError::Process { what: "waiting for the learner".into(), cause }),
        None => Ok(report),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mastavn_run::config::TrainConfig;

    /// The footprint grows with actors and envs, and too little room is an
    /// error that says how much is needed and how to get it.
    #[test]
    fn shm_footprint_and_the_too_small_error() {
        let mut spec = RunSpec {
            run_id: "x".into(),
            config: TrainConfig::load("smoke").unwrap(),
            out: "o".into(),
            resume: false,
            init: None,
            loop_seconds: None,
        };
        spec.config.runtime.actors = 2;
        let two = shm_footprint(&spec).unwrap();
        spec.config.runtime.actors = 4;
        let four = shm_footprint(&spec).unwrap();
        assert!(four > 2 * two - two / 10 && four < 2 * two + two / 10, "{two} {four}");
        assert!(shm_room(&spec, four, four).is_ok());
        let err = shm_room(&spec, four, 64 << 20).unwrap_err().to_string();
        let need = format!("needs {:.0} MiB", four as f64 / (1u64 << 20) as f64);
        assert!(err.contains("/dev/shm has 64 MiB free") && err.contains(&need), "{err}");
        assert!(err.contains("4 actors"), "{err}");
    }
}
