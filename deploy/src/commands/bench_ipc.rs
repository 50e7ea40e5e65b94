//! `mastavn bench ipc`: the wire on its own.
//!
//! Rollouts: a sender thread fills and sends rollouts through iceoryx2
//! shared memory; this thread receives them in place.
//! - **throughput**: back-to-back sends (the sender writes every float of
//!   every payload; the receiver's buffer of 4 applies back-pressure).
//! - **latency**: then 200 sends spaced 5 ms apart, so none waits in the
//!   queue: from just before `send` (the header's wall-clock stamp) to the
//!   receiver holding the sample, wake-up from the event included.
//!
//! Weights: this process publishes a MAST parameter vector at the default
//! model size to K subscriber processes (this binary re-run with
//! `--weights-child`), one version at a time, each 2 ms after every
//! subscriber reported the previous one, so all are asleep in their event
//! wait when it comes, as actors are in sync mode.
//! - **broadcast**: from the header's send stamp (after the vector is
//!   written) to the last subscriber having validated and copied it into its
//!   own buffer; subscribers stamp that moment and report it on stdout. Both
//!   stamps are `now_ns`, the system-wide wall clock (CLOCK_REALTIME, so
//!   comparable across processes; not monotonic: a clock step mid-run would
//!   show as one outlier).
//! - **publish**: the learner's time in `publish` (zeroing, writing the
//!   vector, send, notify).

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};
use serde_json::json;

use mastavn_model::mast::{Mast, MastConfig};
use mastavn_model::{ObsSpec, Policy};
use mastavn_wire::{
    now_ns, RolloutDims, RolloutLayout, RolloutReceiver, RolloutSender, SegmentStats, WeightsCounters,
    WeightsError, WeightsPublisher, WeightsSubscriber,
};

use crate::cli::BenchIpcArgs;

/// Dimensions whose payload is `floats` long (a single environment step
/// with an oversized depth image).
fn dims_for(floats: usize) -> RolloutDims {
    let base = RolloutDims { steps: 1, envs: 1, agents: 1, depth_len: 0, audio_len: 0, state_len: 0 };
    let overhead = RolloutLayout::new(base).len;
    RolloutDims { depth_len: (floats - overhead) as u32, ..base }
}

const LATENCY_SAMPLES: usize = 200;

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

pub fn run(a: BenchIpcArgs) -> Result<()> {
    if let Some(spec) = &a.weights_child {
        return weights_child(spec);
    }
    if a.samples == 0 {
        bail!("--samples must be at least 1");
    }
    if a.subscribers == 0 || a.versions == 0 {
        bail!("--subscribers and --versions must be at least 1");
    }
    rollouts(&a)?;
    let out = weights(&a)?;
    print(&a, &out)
}

fn print(a: &BenchIpcArgs, out: &serde_json::Value) -> Result<()> {
    if a.json {
        println!("{out}");
    } else {
        println!("{}", serde_json::to_string_pretty(out)?);
    }
    Ok(())
}

fn rollouts(a: &BenchIpcArgs) -> Result<()> {
    for (label, bytes) in [("1MB", 1usize << 20), ("16MB", 16usize << 20)] {
        let run_id = format!("bench-ipc-{}-{label}", std::process::id());
        let dims = dims_for(bytes / 4);
        let mut rx = RolloutReceiver::create(&run_id, dims, 2, 4)?;
        let n = a.samples;
        let sender_run = run_id.clone();
        let sender = std::thread::spawn(move || -> Result<(f64, u64)> {
            let mut tx = RolloutSender::create(&sender_run, 0, dims, 2, 4)?;
            // A send that reached no receiver (iceoryx2 gives a blocking
            // send up while the receiver has not attached to this sender's
            // connection yet and its queue is full) is sent again.
            let mut resent = 0u64;
            let labels = {
                let l = RolloutLayout::new(dims);
                l.actions..l.log_probs
            };
            // Every float `v` but the action and teacher label (the receiver refuses non-actions).
            let fill = |p: &mut [f32], v: f32| {
                p.fill(v);
                p[labels.clone()].fill(0.0);
            };
            let mut send = |tx: &mut RolloutSender, version: u64, v: f32| -> Result<()> {
                while tx.send(version, SegmentStats::default(), |p| fill(p, v))?.is_none() {
                    resent += 1;
                }
                Ok(())
            };
            let start = Instant::now();
            for k in 0..n {
                send(&mut tx, k as u64, k as f32)?;
            }
            let elapsed = start.elapsed().as_secs_f64();
            for k in 0..LATENCY_SAMPLES {
                std::thread::sleep(Duration::from_millis(5));
                send(&mut tx, (n + k) as u64, 1.0)?;
            }
            // Samples live in this thread's segment until received.
            std::thread::sleep(Duration::from_millis(500));
            Ok((elapsed, resent))
        });
        let mut latencies = Vec::with_capacity(n + LATENCY_SAMPLES);
        let watchdog = Instant::now() + Duration::from_secs(600);
        while latencies.len() < n + LATENCY_SAMPLES {
            if Instant::now() > watchdog {
                bail!("ipc bench: only {} of {n} rollouts arrived", latencies.len());
            }
            let got = rx.receive(Duration::from_secs(5), |h, p| {
                latencies.push((now_ns().saturating_sub(h.sent_ns)) as f64 / 1e3);
                debug_assert!(h.seq as usize >= n || p[0] == h.seq as f32);
            })?;
            if got.is_none() && latencies.is_empty() {
                bail!("ipc bench: no rollout within 5 s");
            }
        }
        let (send_s, resent) = match sender.join() {
            Ok(r) => r?,
            Err(_) => bail!("ipc bench sender thread panicked"),
        };
        let mut latencies = latencies.split_off(n);
        latencies.sort_by(f64::total_cmp);
        let out = json!({
            "bench": "ipc",
            "payload": label,
            "payload_bytes": RolloutLayout::new(dims).bytes(),
            "samples": n,
            "latency_samples": LATENCY_SAMPLES,
            "latency_us_p50": percentile(&latencies, 0.5),
            "latency_us_p99": percentile(&latencies, 0.99),
            "throughput_samples_per_s": n as f64 / send_s,
            "throughput_gb_per_s": (n * RolloutLayout::new(dims).bytes()) as f64 / send_s / 1e9,
            "rejected": rx.rejected().values().sum::<u64>(),
            "resent_undelivered": resent,
        });
        print(a, &out)?;
    }
    Ok(())
}

/// Floats of MAST's parameter vector at the default size (the model
/// `bench model` measures: 2 agents, 64×64 depth, 16 kHz spectrogram).
fn mast_params() -> Result<usize> {
    let spec = ObsSpec { depth_rows: 64, depth_cols: 64, audio: [65, 26, 2] };
    Ok(Mast::new(MastConfig::default(), spec, 2)?.params().numel())
}

/// Subscriber processes, killed if the bench fails before they finish.
struct Children(Vec<Child>);

impl Drop for Children {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// One line a subscriber printed: `ready`, or `<version> <sent_ns> <done_ns>`.
enum Report {
    Ready,
    Got { version: u64, sent_ns: u64, done_ns: u64 },
}

fn parse_report(line: &str) -> Result<Report> {
    if line == "ready" {
        return Ok(Report::Ready);
    }
    let mut it = line.split(' ').map(str::parse::<u64>);
    match (it.next(), it.next(), it.next()) {
        (Some(Ok(version)), Some(Ok(sent_ns)), Some(Ok(done_ns))) => {
            Ok(Report::Got { version, sent_ns, done_ns })
        }
        _ => bail!("unexpected subscriber line `{line}`"),
    }
}

const REPORT_TIMEOUT: Duration = Duration::from_secs(30);

fn weights(a: &BenchIpcArgs) -> Result<serde_json::Value> {
    let params = mast_params()?;
    let k = a.subscribers;
    let run_id = format!("bench-ipc-{}-weights", std::process::id());
    let mut tx = WeightsPublisher::create(&run_id, params, k)?;
    let exe = std::env::current_exe()?;
    let (lines_tx, lines) = mpsc::channel::<Result<String, String>>();
    let mut children = Children(Vec::new());
    for _ in 0..k {
        let mut child = Command::new(&exe)
            .args(["bench", "ipc", "--weights-child", &format!("{run_id}:{params}:{}", a.versions)])
            .stdout(Stdio::piped())
            .spawn()
            .context("starting a weights subscriber")?;
        let stdout = child.stdout.take().ok_or_else(|| anyhow!("subscriber stdout"))?;
        children.0.push(child);
        let lines_tx = lines_tx.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                if lines_tx.send(line.map_err(|e| e.to_string())).is_err() {
                    return;
                }
            }
            let _ = lines_tx.send(Err("subscriber closed its stdout".into()));
        });
    }
    let next = || -> Result<Report> {
        match lines.recv_timeout(REPORT_TIMEOUT) {
            Ok(Ok(line)) => parse_report(&line),
            Ok(Err(e)) => bail!("weights bench: {e}"),
            Err(_) => bail!("weights bench: no subscriber report within {REPORT_TIMEOUT:?}"),
        }
    };
    for _ in 0..k {
        if !matches!(next()?, Report::Ready) {
            bail!("weights bench: a subscriber reported before it was ready");
        }
    }
    let mut broadcast = Vec::with_capacity(a.versions as usize);
    let mut publish = Vec::with_capacity(a.versions as usize);
    for v in 1..=a.versions {
        std::thread::sleep(Duration::from_millis(2));
        let counters = WeightsCounters { updates: v, env_steps: v };
        let start = Instant::now();
        let reached = tx.publish(v, counters, |p| p.fill(v as f32))?;
        publish.push(start.elapsed().as_secs_f64() * 1e6);
        if reached != k {
            bail!("weights bench: version {v} reached {reached} of {k} subscribers");
        }
        let mut last_done = 0;
        for _ in 0..k {
            match next()? {
                Report::Got { version, sent_ns, done_ns } if version == v => {
                    last_done = last_done.max(done_ns.saturating_sub(sent_ns));
                }
                Report::Got { version, .. } => bail!("weights bench: got version {version}, sent {v}"),
                Report::Ready => bail!("weights bench: a subscriber reported ready twice"),
            }
        }
        broadcast.push(last_done as f64 / 1e3);
    }
    // Every subscriber has its last version: the samples may go.
    for c in &mut children.0 {
        let status = c.wait()?;
        if !status.success() {
            bail!("weights bench: a subscriber exited with {status}");
        }
    }
    broadcast.sort_by(f64::total_cmp);
    publish.sort_by(f64::total_cmp);
    Ok(json!({
        "bench": "ipc",
        "case": "weights",
        "subscribers": k,
        "params": params,
        "payload_bytes": params * 4,
        "versions": a.versions,
        "shared_memory_bytes": tx.shared_memory_bytes(),
        "broadcast_us_p50": percentile(&broadcast, 0.5),
        "broadcast_us_p99": percentile(&broadcast, 0.99),
        "publish_us_p50": percentile(&publish, 0.5),
        "publish_us_p99": percentile(&publish, 0.99),
    }))
}

/// A subscriber process: follows every version to the last, stamping the
/// moment each is copied out, and reports on stdout.
fn weights_child(spec: &str) -> Result<()> {
    let mut parts = spec.splitn(3, ':');
    let (Some(run_id), Some(params), Some(versions)) = (parts.next(), parts.next(), parts.next()) else {
        bail!("--weights-child wants RUN:PARAMS:VERSIONS, got `{spec}`");
    };
    let (params, versions): (usize, u64) = (params.parse()?, versions.parse()?);
    let deadline = Instant::now() + REPORT_TIMEOUT;
    let mut rx = loop {
        match WeightsSubscriber::create(run_id, params) {
            Err(WeightsError::NotPublished { .. }) if Instant::now() < deadline => {
                std::thread::sleep(Duration::from_millis(10))
            }
            r => break r?,
        }
    };
    println!("ready");
    let mut buf = vec![0.0; params];
    while rx.version() < versions {
        let Some(u) = rx.wait_newer_than(rx.version(), REPORT_TIMEOUT, &mut buf)? else {
            bail!("weights subscriber: nothing newer than {} within {REPORT_TIMEOUT:?}", rx.version());
        };
        let done_ns = now_ns();
        if buf[0] != u.version as f32 || buf[params - 1] != u.version as f32 {
            bail!("weights subscriber: version {} arrived with a wrong payload", u.version);
        }
        println!("{} {} {done_ns}", u.version, u.sent_ns);
    }
    Ok(())
}
