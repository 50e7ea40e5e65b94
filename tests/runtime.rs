//! The distributed runtime as users run it: `mastavn train` starting a real
//! learner and real actor processes that meet over real iceoryx2 shared
//! memory. Every wait is bounded by a watchdog that kills the run (its
//! children die with it); no test asserts how long anything took.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

mod common;
use common::{tiny, TempDir};

/// A scratch directory of this crate's.
fn temp_dir(tag: &str) -> TempDir {
    TempDir::new("rt", tag)
}

/// A `mastavn train` launcher process.
struct Run {
    child: Child,
    out: PathBuf,
    run_id: String,
}

const WATCHDOG: Duration = Duration::from_secs(240);

impl Run {
    fn start(dir: &TempDir, name: &str, config: &str, args: &[&str]) -> Run {
        let cfg = dir.path(&format!("{name}.toml"));
        std::fs::write(&cfg, config).unwrap();
        let out = dir.path(name);
        // Unique per test and run: tests run side by side.
        let run_id = format!("t{}-{}-{name}", std::process::id(), dir.tag);
        let log = std::fs::File::create(dir.path(&format!("{name}.log"))).unwrap();
        let child = Command::new(env!("CARGO_BIN_EXE_mastavn"))
            .args(["train", "--config", cfg.to_str().unwrap(), "--out", out.to_str().unwrap()])
            .args(["--run-id", &run_id, "--json"])
            .args(args)
            .stdout(Stdio::piped())
            .stderr(log)
            .spawn()
            .expect("mastavn starts");
        Run { child, out, run_id }
    }

    /// Waits for the launcher (killing it at the watchdog) and returns its
    /// status and stdout.
    fn finish(mut self) -> (ExitStatus, String, PathBuf) {
        let deadline = Instant::now() + WATCHDOG;
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                let mut stdout = String::new();
                use std::io::Read;
                self.child.stdout.take().unwrap().read_to_string(&mut stdout).unwrap();
                return (status, stdout, self.out.clone());
            }
            if Instant::now() > deadline {
                let _ = self.child.kill();
                panic!("watchdog: run {} did not end within {WATCHDOG:?}", self.run_id);
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// Waits until `metrics.jsonl` has at least `n` lines.
    fn wait_updates(&mut self, n: usize) {
        let deadline = Instant::now() + WATCHDOG;
        let path = self.out.join("metrics.jsonl");
        loop {
            let lines = std::fs::read_to_string(&path).map(|t| t.lines().count()).unwrap_or(0);
            if lines >= n {
                return;
            }
            if let Some(status) = self.child.try_wait().unwrap() {
                panic!("run {} ended ({status}) before {n} updates", self.run_id);
            }
            if Instant::now() > deadline {
                let _ = self.child.kill();
                panic!("watchdog: run {} made no {n} updates within {WATCHDOG:?}", self.run_id);
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    fn pid(&self) -> u32 {
        self.child.id()
    }
}

impl Drop for Run {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// `mastavn train --inline --config CFG --out OUT --json ARGS…`, which must
/// succeed; its report.
fn train_inline(cfg: &Path, out: &Path, args: &[&str]) -> Value {
    let run = Command::new(env!("CARGO_BIN_EXE_mastavn"))
        .args(["train", "--inline", "--config", cfg.to_str().unwrap()])
        .args(["--out", out.to_str().unwrap(), "--json"])
        .args(args)
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    serde_json::from_slice(&run.stdout).unwrap()
}

fn json_file(path: &Path) -> Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap()
}

fn succeeded(run: Run) -> Value {
    let (status, stdout, _) = run.finish();
    assert!(status.success(), "launcher failed: {status}\n{stdout}");
    serde_json::from_str(stdout.trim()).unwrap_or_else(|e| panic!("{e}: {stdout}"))
}

/// (pid, command line) of the live children of `parent`.
fn children(parent: u32) -> Vec<(u32, String)> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<u32>() else { continue };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else { continue };
        // The fields after the command name, which is in parentheses.
        let rest = &stat[stat.rfind(')').map_or(0, |i| i + 2)..];
        let fields: Vec<&str> = rest.split_whitespace().collect();
        if fields.len() > 2 && fields[1].parse::<u32>() == Ok(parent) && fields[0] != "Z" {
            let cmd = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
            let cmd = String::from_utf8_lossy(&cmd).replace('\0', " ");
            out.push((pid, cmd));
        }
    }
    out
}

fn alive(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .map(|s| {
            let rest = &s[s.rfind(')').map_or(0, |i| i + 2)..];
            !rest.starts_with('Z')
        })
        .unwrap_or(false)
}

fn signal(pid: u32, sig: i32) {
    let status = Command::new("kill").arg(format!("-{sig}")).arg(pid.to_string()).status().unwrap();
    assert!(status.success(), "kill -{sig} {pid}");
}

fn seqs(learner: &Value, actor: usize) -> Vec<u64> {
    learner["consumed_seqs"][actor].as_array().unwrap().iter().map(|v| v.as_u64().unwrap()).collect()
}

/// Sync mode, two runs side by side with the same seed and different run
/// ids: every rollout of both actors is trained on exactly once, in
/// sequence, both actors end on the final weight version, nothing is left in
/// shared memory, and the two runs end with bit-identical weights.
#[test]
fn sync_runs_consume_every_rollout_once_and_reproduce() {
    let dir = temp_dir("sync");
    let a = Run::start(&dir, "a", &tiny(""), &["--actors", "2", "--mode", "sync"]);
    let b = Run::start(&dir, "b", &tiny(""), &["--actors", "2", "--mode", "sync"]);
    let (ra, rb) = (succeeded(a), succeeded(b));
    for r in [&ra, &rb] {
        let l = &r["learner"];
        // 96 env steps / (8 steps × 2 envs × 2 actors) = 3 updates.
        assert_eq!(l["updates"].as_u64(), Some(3), "{r}");
        assert_eq!(l["weight_version"].as_u64(), Some(4));
        assert_eq!(seqs(l, 0), [0, 1, 2]);
        assert_eq!(seqs(l, 1), [0, 1, 2]);
        assert_eq!((l["duplicates"].as_u64(), l["stale_dropped"].as_u64()), (Some(0), Some(0)));
        assert_eq!(l["rejected"], serde_json::json!({}));
        assert_eq!(r["leftover_services"], serde_json::json!([]));
        assert_eq!(r["restarts"], serde_json::json!([0, 0]));
        let out = PathBuf::from(r["checkpoint"].as_str().unwrap()).parent().unwrap().to_path_buf();
        for i in 0..2 {
            let actor = json_file(&out.join(format!("actor-{i}.json")));
            assert_eq!(actor["weight_version"], l["weight_version"], "actor {i} on the final version");
            assert!(actor["sent"].as_u64().unwrap() >= 3);
            // Every agent-step heard something: each spectrogram lookup is a
            // hit or a miss, and the first ones cannot have hit.
            let caches = actor["caches"].as_array().expect("cache counters");
            let spec = caches.iter().find(|c| c["name"] == "spectrogram").expect("spectrogram cache");
            let lookups = spec["hits"].as_u64().unwrap() + spec["misses"].as_u64().unwrap();
            assert!(lookups >= 3 * 8 * 2 * 2 && spec["misses"].as_u64().unwrap() > 0, "{spec}");
        }
    }
    assert_ne!(ra["run_id"], rb["run_id"]);
    assert_eq!(ra["learner"]["weights_hash"], rb["learner"]["weights_hash"]);
}

/// One actor in sync mode is the single-process training loop split in two
/// processes: same episodes, same actions, same updates, same weights. The
/// actor steps its environments on 2 threads and the inline run on 1, which
/// changes nothing either.
#[test]
fn one_sync_actor_trains_exactly_like_inline() {
    let dir = temp_dir("inline");
    let threads = |k: usize| tiny("").replace("envs = 2\n", &format!("envs = 2\nthreads = {k}\n"));
    assert!(threads(2).contains("threads = 2"), "the tiny config sets env.envs");
    // The distributed run also validates (after updates 3 and 6): that
    // changes nothing in its training.
    let validating = threads(2) + "\n[validate]\nevery = 3\nepisodes = 1\n";
    let run = Run::start(&dir, "dist", &validating, &["--actors", "1"]);
    let dist = succeeded(run);
    let metrics = std::fs::read_to_string(dir.path("dist").join("metrics.jsonl")).unwrap();
    let validated: Vec<u64> = metrics
        .lines()
        .map(|l| serde_json::from_str::<Value>(l).unwrap())
        .filter(|l| l["val"]["episodes"] == 1)
        .map(|l| l["update"].as_u64().unwrap())
        .collect();
    assert_eq!(validated, [3, 6]);
    assert!(dir.path("dist").join("best.safetensors").exists());
    let cfg = dir.path("inline.toml");
    std::fs::write(&cfg, threads(1)).unwrap();
    let inline = train_inline(&cfg, &dir.path("inline"), &[]);
    assert_eq!(dist["learner"]["updates"].as_u64(), Some(6));
    assert_eq!(inline["env_steps"], dist["env_steps"]);
    assert_eq!(inline["weights_hash"], dist["learner"]["weights_hash"]);

    // Started from that run's weights (`--init`), both train alike again, to
    // other weights than from scratch.
    let init = dir.path("dist").join("checkpoint.safetensors");
    let init = init.to_str().unwrap();
    let again = succeeded(Run::start(&dir, "dist-init", &threads(2), &["--actors", "1", "--init", init]));
    let inline_again = train_inline(&cfg, &dir.path("inline-init"), &["--init", init]);
    assert_eq!(again["learner"]["updates"].as_u64(), Some(6), "fresh counters");
    assert_eq!(inline_again["weights_hash"], again["learner"]["weights_hash"]);
    assert_ne!(inline_again["weights_hash"], inline["weights_hash"]);
}

/// DAgger distributed: the actors mix the teacher's actions in with the β
/// of the weight version they act with and send the teacher's labels with
/// every rollout; one sync actor trains exactly like `--inline`, and async
/// actors deliver rollouts the learner takes (none rejected).
#[test]
fn dagger_trains_alike_distributed_and_inline() {
    let dir = temp_dir("dagger");
    let dagger = |extra: &str| {
        tiny(&format!("[dagger]\nbeta_end = 0.2\n{extra}"))
            .replace("seed = 5\n", "seed = 5\nalgo = \"dagger\"\n")
            .replace("total_env_steps = 96", "total_env_steps = 192")
    };
    assert!(dagger("").contains("algo = \"dagger\""));
    let dist = succeeded(Run::start(&dir, "dist", &dagger(""), &["--actors", "1"]));
    let cfg = dir.path("inline.toml");
    std::fs::write(&cfg, dagger("")).unwrap();
    let inline = train_inline(&cfg, &dir.path("inline"), &[]);
    assert_eq!(dist["learner"]["updates"].as_u64(), Some(12));
    assert_eq!(inline["weights_hash"], dist["learner"]["weights_hash"]);
    let metrics = std::fs::read_to_string(dir.path("dist").join("metrics.jsonl")).unwrap();
    let beta: Vec<f64> = metrics
        .lines()
        .map(|l| serde_json::from_str::<Value>(l).unwrap()["beta"].as_f64().unwrap())
        .collect();
    assert_eq!(beta.len(), 12);
    assert!(beta[0] == 1.0 && beta.windows(2).all(|w| w[1] < w[0]) && beta[11] > 0.2, "{beta:?}");
    // The same run with PPO trains to other weights.
    let ppo = succeeded(Run::start(
        &dir,
        "ppo",
        &dagger("").replace("algo = \"dagger\"\n", ""),
        &["--actors", "1"],
    ));
    assert_ne!(ppo["learner"]["weights_hash"], dist["learner"]["weights_hash"]);

    let run = Run::start(&dir, "async", &dagger(""), &["--actors", "2", "--mode", "async"]);
    let r = succeeded(run);
    let l = &r["learner"];
    assert_eq!((l["mode"].as_str(), l["updates"].as_u64()), (Some("async"), Some(6)));
    assert_eq!(l["rejected"], serde_json::json!({}));
}

/// Async mode: actors never wait; every rollout trained on is within the
/// lag bound, and what was sent is accounted for.
#[test]
fn async_mode_bounds_the_policy_lag() {
    let dir = temp_dir("async");
    let cfg =
        tiny("[runtime]\nmax_policy_lag = 1\n").replace("total_env_steps = 96", "total_env_steps = 192");
    let run = Run::start(&dir, "run", &cfg, &["--actors", "2", "--mode", "async"]);
    let r = succeeded(run);
    let l = &r["learner"];
    assert_eq!(l["mode"], "async");
    assert_eq!(l["updates"].as_u64(), Some(6));
    assert!(l["max_lag"].as_u64().unwrap() <= 1, "{l}");
    let consumed: u64 = l["consumed"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap()).sum();
    assert_eq!(consumed, 12, "two rollouts per update");
    let out = PathBuf::from(r["checkpoint"].as_str().unwrap()).parent().unwrap().to_path_buf();
    // An actor still starting up when the learner is done (async: the other
    // one may have sent every rollout) is killed after the grace period
    // before its first report, having sent nothing. An actor past its
    // start-up stops on its own: a send blocked on the learner's full queue
    // gives up at SIGTERM, so its report is final and exact.
    let mut sent = 0;
    for i in 0..2 {
        let consumed_i = l["consumed"][i].as_u64().unwrap();
        match std::fs::read_to_string(out.join(format!("actor-{i}.json"))) {
            Ok(text) => {
                let a: Value = serde_json::from_str(&text).unwrap();
                let sent_i = a["sent"].as_u64().unwrap();
                assert_eq!(a["stopped"], true, "actor {i} was killed instead of stopping: {a}");
                assert!(consumed_i <= sent_i, "actor {i}: consumed {consumed_i} > delivered {sent_i}");
                sent += sent_i;
            }
            Err(_) => assert_eq!(consumed_i, 0, "actor {i} sent rollouts but wrote no report"),
        }
    }
    let dropped = l["stale_dropped"].as_u64().unwrap();
    assert!(consumed + dropped <= sent, "consumed {consumed} + dropped {dropped} > delivered {sent}");
    assert_eq!(l["duplicates"].as_u64(), Some(0));
    assert_eq!(r["leftover_services"], serde_json::json!([]));
}

/// An actor killed with SIGKILL mid-run is restarted; the learner trains to
/// the end and never sees a partial or invalid rollout.
#[test]
fn killed_actor_is_restarted_and_training_completes() {
    let dir = temp_dir("kill");
    let cfg = tiny("").replace("total_env_steps = 96", "total_env_steps = 320");
    let mut run = Run::start(&dir, "run", &cfg, &["--actors", "2"]);
    run.wait_updates(2);
    let victim = children(run.pid())
        .into_iter()
        .find(|(_, cmd)| cmd.contains("actor --index 0"))
        .expect("actor 0 is a child of the launcher");
    signal(victim.0, 9);
    let r = succeeded(run);
    let l = &r["learner"];
    assert_eq!(l["updates"].as_u64(), Some(10));
    assert!(r["restarts"][0].as_u64().unwrap() >= 1, "{r}");
    assert_eq!(l["rejected"], serde_json::json!({}));
    assert_eq!(l["duplicates"].as_u64(), Some(0));
    assert_eq!(r["leftover_services"], serde_json::json!([]));
}

/// SIGTERM to the launcher: the learner checkpoints, every process of the
/// run exits, nothing is left in shared memory.
#[test]
fn sigterm_checkpoints_and_leaves_nothing_behind() {
    let dir = temp_dir("term");
    let cfg = tiny("").replace("total_env_steps = 96", "total_env_steps = 100000");
    let mut run = Run::start(&dir, "run", &cfg, &["--actors", "2"]);
    run.wait_updates(2);
    let kids: Vec<u32> = children(run.pid()).into_iter().map(|(pid, _)| pid).collect();
    assert_eq!(kids.len(), 3, "learner and two actors");
    signal(run.pid(), 15);
    let r = succeeded(run);
    assert_eq!(r["signal"].as_i64(), Some(15));
    assert!(kids.iter().all(|&pid| !alive(pid)), "a child outlived the launcher");
    assert_eq!(r["leftover_services"], serde_json::json!([]));
    let l = &r["learner"];
    assert_eq!(l["interrupted"], true);
    let updates = l["updates"].as_u64().unwrap();
    assert!(updates >= 2);
    // The checkpoint holds the counters of the last update.
    let ckpt = std::fs::read(r["checkpoint"].as_str().unwrap()).unwrap();
    let header_len = u64::from_le_bytes(ckpt[..8].try_into().unwrap()) as usize;
    let header: Value = serde_json::from_slice(&ckpt[8..8 + header_len]).unwrap();
    assert_eq!(header["__metadata__"]["mastavn.updates"].as_str(), Some(updates.to_string().as_str()));
}

/// SIGTERM to `train --inline`: it stops after the update under way, checkpoints every
/// update it logged and skips the final evaluation; the distributed runtime resumes the
/// checkpoint (one sync actor trains as the inline loop does) and finishes the budget.
#[test]
fn sigterm_to_an_inline_run_checkpoints_and_a_distributed_resume_finishes_it() {
    let dir = temp_dir("interm");
    let cfg = dir.path("long.toml");
    std::fs::write(&cfg, tiny("").replace("total_env_steps = 96", "total_env_steps = 100000")).unwrap();
    let out = dir.path("run");
    let child = Command::new(env!("CARGO_BIN_EXE_mastavn"))
        .args([
            "train",
            "--inline",
            "--config",
            cfg.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--json",
        ])
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(dir.path("inline.log")).unwrap())
        .spawn()
        .expect("mastavn starts");
    let mut run = Run { child, out: out.clone(), run_id: "inline".into() };
    run.wait_updates(2);
    signal(run.pid(), 15);
    let (status, stdout, _) = run.finish();
    assert!(status.success(), "an interrupted inline run exits cleanly: {status}");
    let r: Value = serde_json::from_str(stdout.trim()).unwrap_or_else(|e| panic!("{e}: {stdout}"));
    assert_eq!(r["interrupted"], true, "{r}");
    assert!(r["eval"].is_null(), "no final evaluation after a stop: {r}");
    let logged = std::fs::read_to_string(out.join("metrics.jsonl")).unwrap().lines().count() as u64;
    let ckpt = std::fs::read(out.join("checkpoint.safetensors")).unwrap();
    let header_len = u64::from_le_bytes(ckpt[..8].try_into().unwrap()) as usize;
    let header: Value = serde_json::from_slice(&ckpt[8..8 + header_len]).unwrap();
    assert_eq!(header["__metadata__"]["mastavn.updates"].as_str(), Some(logged.to_string().as_str()));
    // Two updates more (16 env steps each), resumed by one sync actor as the inline loop ran.
    let budget = (logged + 2) * 16;
    let short = tiny("").replace("total_env_steps = 96", &format!("total_env_steps = {budget}"));
    let resumed = Run::start(&dir, "run", &short, &["--resume", "--actors", "1"]);
    let r = succeeded(resumed);
    assert_eq!(r["resumed_env_steps"].as_u64(), Some(logged * 16), "{r}");
    assert_eq!(r["env_steps"].as_u64(), Some(budget), "{r}");
}

/// A launcher killed with SIGKILL takes its children with it and leaves
/// stale shared memory; the next start cleans it, and `--resume` continues
/// from the last checkpoint (losing at most one checkpoint interval) to the
/// configured budget.
#[test]
fn sigkilled_run_resumes_and_its_stale_resources_are_cleaned() {
    let dir = temp_dir("resume");
    let cfg = tiny("").replace("total_env_steps = 96", "total_env_steps = 320\ncheckpoint_every = 1");
    let mut run = Run::start(&dir, "run", &cfg, &["--actors", "2"]);
    run.wait_updates(3);
    let killed_id = run.run_id.clone();
    let kids: Vec<u32> = children(run.pid()).into_iter().map(|(pid, _)| pid).collect();
    signal(run.pid(), 9);
    let (_, _, out) = run.finish();
    let deadline = Instant::now() + Duration::from_secs(30);
    while kids.iter().any(|&pid| alive(pid)) {
        assert!(Instant::now() < deadline, "children outlived a SIGKILLed launcher");
        std::thread::sleep(Duration::from_millis(20));
    }
    let trained = std::fs::read_to_string(out.join("metrics.jsonl")).unwrap().lines().count() as u64;
    // Resume in the same directory under a new run id.
    let cfg_path = dir.path("run.toml");
    let resumed = Command::new(env!("CARGO_BIN_EXE_mastavn"))
        .args(["train", "--config", cfg_path.to_str().unwrap(), "--out", out.to_str().unwrap()])
        .args(["--resume", "--json", "--run-id", &format!("t{}-resume-again", std::process::id())])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let run2 = Run { child: resumed, out: out.clone(), run_id: "resumed".into() };
    let r = succeeded(run2);
    assert_eq!(r["learner"]["updates"].as_u64(), Some(10), "{r}");
    // Whoever started first since the kill (this launcher or another test's)
    // removed the dead run's shared memory.
    assert_eq!(mastavn_wire::admin::run_services(&killed_id).unwrap(), Vec::<String>::new());
    let lines: Vec<Value> = std::fs::read_to_string(out.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let numbers: Vec<u64> = lines.iter().map(|l| l["update"].as_u64().unwrap()).collect();
    // The resumed run starts after its checkpoint (written after every
    // update, so at most the last update before the kill is redone, its old
    // line dropped) and runs on to the budget with the same counters: every
    // update is in the log once.
    assert!(trained >= 3, "{numbers:?}");
    let resumed = r["resumed_env_steps"].as_u64().unwrap();
    assert!(resumed == trained * 32 || resumed + 32 == trained * 32, "{resumed} after {trained} updates");
    assert_eq!(numbers, (1..=10).collect::<Vec<_>>());
    // 8 steps × 2 envs × 2 actors per update.
    for l in &lines {
        assert_eq!(l["env_steps"].as_u64(), Some(l["update"].as_u64().unwrap() * 32), "{l}");
    }
}

/// Malformed rollouts injected by a test publisher into a live run (NaN,
/// foreign run id, wrong length, wrong sizes) are rejected and counted, and
/// training goes on with the real ones only.
#[test]
fn malformed_rollouts_are_rejected_and_counted() {
    use mastavn_run::build::build_policy;
    use mastavn_run::checkpoint::obs_spec_for;
    use mastavn_run::config::TrainConfig;
    use mastavn_run::spec::{actor_dims, port_limits};
    use mastavn_wire::{RolloutDims, RolloutSender, SegmentStats};

    let dir = temp_dir("inject");
    let text = tiny("").replace("total_env_steps = 96", "total_env_steps = 1000000");
    let mut run = Run::start(&dir, "run", &text, &["--actors", "2"]);
    let config = TrainConfig::parse(&text, "test").unwrap();
    let spec = mastavn_run::RunSpec {
        run_id: run.run_id.clone(),
        config: config.clone(),
        out: run.out.clone(),
        resume: false,
        init: None,
        loop_seconds: None,
    };
    let state_len = build_policy(&config, obs_spec_for(&config)).unwrap().state_len();
    let dims = actor_dims(&spec, state_len);
    run.wait_updates(1);
    let (senders, _, queue) = port_limits(2);
    let mut forger = RolloutSender::create(&run.run_id, 0, dims, senders, queue).unwrap();
    let stats = SegmentStats::default();
    // At most two samples (the learner's queue per sender) before the
    // learner has surely attached to this new sender: iceoryx2 drops a send
    // into a full queue of a receiver that has not attached yet.
    forger.send(1, stats, |p| p.fill(f32::NAN)).unwrap();
    forger.send_with_header(|p| p.fill(0.0), |h| h.run ^= 1).unwrap();
    let lines = |run: &Run| std::fs::read_to_string(run.out.join("metrics.jsonl")).unwrap().lines().count();
    run.wait_updates(lines(&run) + 5);
    forger.send_with_header(|p| p.fill(0.0), |h| h.payload_len -= 1).unwrap();
    // A teacher label that is no action (the last agent-step's).
    let teacher_last = mastavn_wire::RolloutLayout::new(dims).log_probs - 1;
    forger.send(1, stats, |p| p[teacher_last] = 4.0).unwrap();
    let mut other =
        RolloutSender::create(&run.run_id, 1, RolloutDims { steps: 3, ..dims }, senders, queue).unwrap();
    other.send(1, stats, |p| p.fill(0.0)).unwrap();
    // Later updates mean the learner has drained what was queued before.
    run.wait_updates(lines(&run) + 5);
    signal(run.pid(), 15);
    let r = succeeded(run);
    let l = &r["learner"];
    for why in ["NonFinite", "ForeignRun", "Length", "Dims", "Action"] {
        assert_eq!(l["rejected"][why].as_u64(), Some(1), "{why}: {l}");
    }
    // Only the two real actors' rollouts were taken, each in order (the
    // SIGTERM may land after one actor's rollout for the next update).
    let updates = l["updates"].as_u64().unwrap();
    assert!(updates >= 11);
    for actor in 0..2 {
        let got = seqs(l, actor);
        let n = got.len() as u64;
        assert!(n == updates || n == updates + 1, "{got:?} for {updates} updates");
        assert_eq!(got, (0..n).collect::<Vec<u64>>());
    }
    assert_eq!(l["duplicates"].as_u64(), Some(0));
    drop((forger, other));
}

/// Bad configs and flags are refused before anything starts.
#[test]
fn bad_runtime_settings_name_the_key_and_start_nothing() {
    let dir = temp_dir("bad");
    for (name, cfg, args, key) in [
        ("zero", tiny("[runtime]\nactors = 0\n"), vec![], "runtime.actors"),
        ("flag", tiny(""), vec!["--actors", "0"], "--actors"),
        ("mode", tiny("[runtime]\nmode = \"eventually\"\n"), vec![], "mode"),
        ("lr", tiny("").replace("epochs = 1", "epochs = 1\nlr = -1.0"), vec![], "lr"),
    ] {
        let run = Run::start(&dir, name, &cfg, &args);
        let out = run.out.clone();
        let (status, _, _) = run.finish();
        assert!(!status.success(), "{name}");
        let log = std::fs::read_to_string(dir.path(&format!("{name}.log"))).unwrap();
        assert!(log.contains(key), "{name}: {log}");
        assert!(!out.exists(), "{name}: nothing started");
    }
}

/// The systemd path: `train --write-spec` writes the run spec, and the
/// daemons started by hand from it (no launcher) train to the end.
#[test]
fn daemons_run_from_a_spec_file_without_the_launcher() {
    let dir = temp_dir("spec");
    let cfg = dir.path("c.toml");
    std::fs::write(&cfg, tiny("")).unwrap();
    let out = dir.path("run");
    let spec = dir.path("run.spec");
    let run_id = format!("t{}-spec", std::process::id());
    let bin = env!("CARGO_BIN_EXE_mastavn");
    let status = Command::new(bin)
        .args(["train", "--config", cfg.to_str().unwrap(), "--out", out.to_str().unwrap()])
        .args(["--run-id", &run_id, "--actors", "2", "--write-spec", spec.to_str().unwrap()])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .unwrap();
    assert!(status.success());
    let daemon = |args: &[&str]| {
        Command::new(bin)
            .args(args)
            .args(["--spec", spec.to_str().unwrap()])
            .stderr(Stdio::null())
            .spawn()
            .unwrap()
    };
    let mut actors = [daemon(&["actor", "--index", "0"]), daemon(&["actor", "--index", "1"])];
    let learner = daemon(&["learner"]);
    let mut run = Run { child: learner, out: out.clone(), run_id };
    let deadline = Instant::now() + WATCHDOG;
    let status = loop {
        if let Some(s) = run.child.try_wait().unwrap() {
            break s;
        }
        assert!(Instant::now() < deadline, "watchdog: the learner did not finish");
        std::thread::sleep(Duration::from_millis(50));
    };
    for a in &actors {
        signal(a.id(), 15);
    }
    for a in &mut actors {
        let deadline = Instant::now() + WATCHDOG;
        while a.try_wait().unwrap().is_none() {
            if Instant::now() > deadline {
                let _ = a.kill();
                panic!("watchdog: an actor ignored SIGTERM");
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    assert!(status.success());
    let l = json_file(&out.join("learner.json"));
    assert_eq!(l["updates"].as_u64(), Some(3));
    assert_eq!(seqs(&l, 0), [0, 1, 2]);
    assert_eq!(seqs(&l, 1), [0, 1, 2]);
    drop(run);
}

#[test]
fn bench_e2e_reports_a_real_run_between_two_learner_spells() {
    let dir = temp_dir("bench");
    let cfg = dir.path("c.toml");
    std::fs::write(&cfg, tiny("")).unwrap();
    let child = Command::new(env!("CARGO_BIN_EXE_mastavn"))
        .args([
            "bench",
            "e2e",
            "--config",
            cfg.to_str().unwrap(),
            // The run's window counts from the first rollout, so a slow start-up on a loaded
            // machine still leaves it an update.
            "--seconds",
            "2",
            "--actors",
            "1",
            "--json",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("mastavn starts");
    let (status, stdout, _) = Run { child, out: dir.path("unused"), run_id: "bench".into() }.finish();
    assert!(status.success(), "bench e2e failed");
    let r: Value = serde_json::from_str(stdout.trim()).expect("one JSON object");
    let f = |key: &str| r[key].as_f64().unwrap_or_else(|| panic!("{key} missing: {r}"));
    assert!(r["updates"].as_u64().unwrap() >= 1 && f("e2e_agent_steps_per_s") > 0.0, "{r}");
    // The learner stopped itself once 2 s had passed since its first rollout.
    assert_eq!(r["window_reached"], Value::Bool(true), "{r}");
    assert!(f("seconds") >= 2.0, "{r}");
    assert_eq!(r["leftover_services"], Value::Array(vec![]));
    assert_eq!(r["restarts"], serde_json::json!([0]));
    // The learner alone before and after the run: their union's rate lies between theirs,
    // strictly when they differ.
    let spells: Vec<f64> = r["learner_standalone_before_after_agent_steps_per_s"]
        .as_array()
        .expect("two spells")
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(spells.len(), 2);
    let (lo, hi) = (spells[0].min(spells[1]), spells[0].max(spells[1]));
    let learner = f("learner_standalone_agent_steps_per_s");
    assert!(
        lo > 0.0 && lo * (1.0 - 1e-9) <= learner && learner <= hi * (1.0 + 1e-9),
        "{spells:?} vs {learner}"
    );
    assert!(lo == hi || (lo < learner && learner < hi), "{spells:?} vs {learner}: one spell only");
    let slower = f("actors_standalone_agent_steps_per_s").min(learner);
    let ratio = f("e2e_fraction_of_slower_standalone");
    assert!((ratio - f("e2e_agent_steps_per_s") / slower).abs() <= 1e-9 * ratio, "{r}");
    let peaks = r["gemm_peak_gflops_before_after"].as_array().expect("two GEMM probes");
    assert!(peaks.len() == 2 && peaks.iter().all(|p| p.as_f64().unwrap() > 0.0), "{r}");
}
