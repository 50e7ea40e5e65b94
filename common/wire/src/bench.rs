//! The wire on its own (`mastavn bench ipc` prints it).
//!
//! - [`rollouts`]: a sender thread fills and sends rollouts through iceoryx2 shared memory;
//!   the calling thread receives them in place. **Throughput**: back-to-back sends (the
//!   sender writes every float of every payload; the receiver's buffer of 4 applies
//!   back-pressure). **Latency**: then [`LATENCY_SAMPLES`] sends spaced 5 ms apart, so none
//!   waits in the queue: from just before `send` (the header's wall-clock stamp) to the
//!   receiver holding the sample, wake-up from the event included.
//! - [`weights`]: this process publishes a parameter vector to K subscriber processes (each
//!   running [`weights_subscriber`]), one version at a time, each 2 ms after every subscriber
//!   reported the previous one, so all are asleep in their event wait when it comes, as
//!   actors are in sync mode. **Broadcast**: from the header's send stamp (after the vector
//!   is written) to the last subscriber having validated and copied it into its own buffer;
//!   subscribers stamp that moment and report it. Both stamps are [`now_ns`], the
//!   system-wide wall clock (CLOCK_REALTIME, so comparable across processes; not monotonic:
//!   a clock step mid-run would show as one outlier). **Publish**: the publisher's time in
//!   `publish` (zeroing, writing the vector, send, notify).

use std::io::{BufRead, BufReader, Read, Write};
use std::process::Child;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use serde::Serialize;

use crate::{
    now_ns, RolloutDims, RolloutLayout, RolloutReceiver, RolloutSender, SegmentStats, TransportError,
    WeightsCounters, WeightsError, WeightsPublisher, WeightsSubscriber,
};

/// Sends timed for the latency, after the throughput's.
pub const LATENCY_SAMPLES: usize = 200;

/// How long the weights bench waits for a subscriber's next report.
pub const REPORT_TIMEOUT: Duration = Duration::from_secs(30);

/// Why a bench stopped.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    #[error(transparent)]
    Transport(#[from] TransportError),
    #[error(transparent)]
    Weights(#[from] WeightsError),
    #[error("{what}: {source}")]
    Io { what: &'static str, source: std::io::Error },
    #[error("ipc bench: {0}")]
    Failed(String),
}

fn failed(why: impl Into<String>) -> BenchError {
    BenchError::Failed(why.into())
}

/// The element of `sorted` at quantile `p` (nearest rank).
fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

/// Dimensions whose payload is `floats` long (a single environment step with an oversized
/// depth image).
fn dims_for(floats: usize) -> RolloutDims {
    let base = RolloutDims { steps: 1, envs: 1, agents: 1, depth_len: 0, audio_len: 0, state_len: 0 };
    let overhead = RolloutLayout::new(base).len;
    RolloutDims { depth_len: floats.max(overhead).saturating_sub(overhead) as u32, ..base }
}

/// What [`rollouts`] measured.
#[derive(Clone, Debug, Serialize)]
pub struct RolloutBench {
    /// "ipc".
    pub bench: &'static str,
    /// The payload's label ("1MB", "16MB").
    pub payload: String,
    /// Bytes of one sample (header and payload).
    pub payload_bytes: usize,
    /// Back-to-back sends timed for the throughput.
    pub samples: usize,
    /// Spaced sends timed for the latency.
    pub latency_samples: usize,
    pub latency_us_p50: f64,
    pub latency_us_p99: f64,
    pub throughput_samples_per_s: f64,
    pub throughput_gb_per_s: f64,
    /// Samples the receiver refused (none when the wire works).
    pub rejected: u64,
    /// Sends that reached no receiver and went again (iceoryx2 gives a blocking send up
    /// while the receiver has not attached to the sender's connection yet).
    pub resent_undelivered: u64,
}

/// Sends `samples` rollouts of about `bytes` back to back, then [`LATENCY_SAMPLES`] spaced
/// ones, from a sender thread to this one, over services of run `run_id`.
pub fn rollouts(run_id: &str, label: &str, bytes: usize, samples: usize) -> Result<RolloutBench, BenchError> {
    if samples == 0 {
        return Err(failed("at least one sample is needed"));
    }
    let dims = dims_for(bytes / 4);
    let layout = RolloutLayout::new(dims);
    let mut rx = RolloutReceiver::create(run_id, dims, 2, 4)?;
    let n = samples;
    let sender_run = run_id.to_string();
    let sender = std::thread::spawn(move || -> Result<(f64, u64), BenchError> {
        let mut tx = RolloutSender::create(&sender_run, 0, dims, 2, 4)?;
        let mut resent = 0u64;
        let labels = layout.actions..layout.log_probs;
        // Every float `v` but the actions and teacher labels (the receiver refuses non-actions).
        let fill = |p: &mut [f32], v: f32| {
            p.fill(v);
            p[labels.clone()].fill(0.0);
        };
        let mut send = |tx: &mut RolloutSender, version: u64, v: f32| -> Result<(), BenchError> {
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
    let mut wrong = 0u64;
    let watchdog = Instant::now() + Duration::from_secs(600);
    while latencies.len() < n + LATENCY_SAMPLES {
        if Instant::now() > watchdog {
            return Err(failed(format!(
                "only {} of {} rollouts arrived",
                latencies.len(),
                n + LATENCY_SAMPLES
            )));
        }
        let got = rx.receive(Duration::from_secs(5), |h, p| {
            latencies.push((now_ns().saturating_sub(h.sent_ns)) as f64 / 1e3);
            let expect = if (h.weight_version as usize) < n { h.weight_version as f32 } else { 1.0 };
            wrong += u64::from(p[0] != expect);
        })?;
        if got.is_none() && latencies.is_empty() {
            return Err(failed("no rollout within 5 s"));
        }
    }
    let (send_s, resent) = sender.join().map_err(|_| failed("the sender thread panicked"))??;
    if wrong > 0 {
        return Err(failed(format!("{wrong} rollouts arrived with another payload than was sent")));
    }
    let mut latencies = latencies.split_off(n);
    latencies.sort_by(f64::total_cmp);
    Ok(RolloutBench {
        bench: "ipc",
        payload: label.to_string(),
        payload_bytes: layout.bytes(),
        samples: n,
        latency_samples: LATENCY_SAMPLES,
        latency_us_p50: percentile(&latencies, 0.5),
        latency_us_p99: percentile(&latencies, 0.99),
        throughput_samples_per_s: n as f64 / send_s,
        throughput_gb_per_s: (n * layout.bytes()) as f64 / send_s / 1e9,
        rejected: rx.rejected().values().sum(),
        resent_undelivered: resent,
    })
}

/// What [`weights`] measured.
#[derive(Clone, Debug, Serialize)]
pub struct WeightsBench {
    /// "ipc".
    pub bench: &'static str,
    /// "weights".
    pub case: &'static str,
    pub subscribers: usize,
    /// Floats of the parameter vector.
    pub params: usize,
    pub payload_bytes: usize,
    /// Versions broadcast.
    pub versions: u64,
    /// Shared memory the publisher holds.
    pub shared_memory_bytes: usize,
    pub broadcast_us_p50: f64,
    pub broadcast_us_p99: f64,
    pub publish_us_p50: f64,
    pub publish_us_p99: f64,
}

/// A subscriber of [`weights`]: its process and the stream its [`weights_subscriber`]
/// writes its reports to.
pub struct Subscriber {
    pub child: Child,
    pub reports: Box<dyn Read + Send>,
}

/// Child processes killed and reaped when dropped: subscribers of a bench that fails before
/// they finish, or of a test that panics.
pub struct Children(pub Vec<Child>);

impl Drop for Children {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// The prefix of every report line, so that other output on the stream is passed over.
const REPORT: &str = "weights-report";

/// One report of a subscriber: ready, or a version copied out.
enum Report {
    Ready,
    Got { version: u64, sent_ns: u64, done_ns: u64 },
}

/// The report on `line`, `None` when the line is not one.
fn parse_report(line: &str) -> Result<Option<Report>, BenchError> {
    let Some(rest) = line.strip_prefix(REPORT) else { return Ok(None) };
    if rest == " ready" {
        return Ok(Some(Report::Ready));
    }
    let mut it = rest.split_whitespace().map(str::parse::<u64>);
    match (it.next(), it.next(), it.next(), it.next()) {
        (Some(Ok(version)), Some(Ok(sent_ns)), Some(Ok(done_ns)), None) => {
            Ok(Some(Report::Got { version, sent_ns, done_ns }))
        }
        _ => Err(failed(format!("unexpected subscriber report `{line}`"))),
    }
}

/// Broadcasts `versions` versions of a `params`-float vector over run `run_id` to
/// `subscribers` processes, each started by `spawn` with the argument its
/// [`weights_subscriber`] takes.
pub fn weights(
    run_id: &str,
    params: usize,
    subscribers: usize,
    versions: u64,
    mut spawn: impl FnMut(&str) -> std::io::Result<Subscriber>,
) -> Result<WeightsBench, BenchError> {
    if params == 0 || subscribers == 0 || versions == 0 {
        return Err(failed("the parameters, subscribers and versions must each be at least 1"));
    }
    let k = subscribers;
    let mut tx = WeightsPublisher::create(run_id, params, k)?;
    let spec = format!("{run_id}:{params}:{versions}");
    let (lines_tx, lines) = mpsc::channel::<Result<String, String>>();
    let mut children = Children(Vec::new());
    for _ in 0..k {
        let Subscriber { child, reports } = spawn(&spec)
            .map_err(|source| BenchError::Io { what: "starting a weights subscriber", source })?;
        children.0.push(child);
        let lines_tx = lines_tx.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(reports).lines() {
                if lines_tx.send(line.map_err(|e| e.to_string())).is_err() {
                    return;
                }
            }
            let _ = lines_tx.send(Err("a subscriber closed its report stream".into()));
        });
    }
    let next = || -> Result<Report, BenchError> {
        loop {
            match lines.recv_timeout(REPORT_TIMEOUT) {
                Ok(Ok(line)) => {
                    if let Some(r) = parse_report(&line)? {
                        return Ok(r);
                    }
                }
                Ok(Err(e)) => return Err(failed(e)),
                Err(_) => return Err(failed(format!("no subscriber report within {REPORT_TIMEOUT:?}"))),
            }
        }
    };
    for _ in 0..k {
        if !matches!(next()?, Report::Ready) {
            return Err(failed("a subscriber reported before it was ready"));
        }
    }
    let mut broadcast = Vec::with_capacity(versions as usize);
    let mut publish = Vec::with_capacity(versions as usize);
    for v in 1..=versions {
        std::thread::sleep(Duration::from_millis(2));
        let counters = WeightsCounters { updates: v, env_steps: v };
        let start = Instant::now();
        let reached = tx.publish(v, counters, |p| p.fill(v as f32))?;
        publish.push(start.elapsed().as_secs_f64() * 1e6);
        if reached != k {
            return Err(failed(format!("version {v} reached {reached} of {k} subscribers")));
        }
        let mut last_done = 0;
        for _ in 0..k {
            match next()? {
                Report::Got { version, sent_ns, done_ns } if version == v => {
                    last_done = last_done.max(done_ns.saturating_sub(sent_ns));
                }
                Report::Got { version, .. } => {
                    return Err(failed(format!("got version {version}, sent {v}")))
                }
                Report::Ready => return Err(failed("a subscriber reported ready twice")),
            }
        }
        broadcast.push(last_done as f64 / 1e3);
    }
    // Every subscriber has its last version: the samples may go.
    for c in &mut children.0 {
        let status =
            c.wait().map_err(|source| BenchError::Io { what: "waiting for a subscriber", source })?;
        if !status.success() {
            return Err(failed(format!("a subscriber exited with {status}")));
        }
    }
    broadcast.sort_by(f64::total_cmp);
    publish.sort_by(f64::total_cmp);
    Ok(WeightsBench {
        bench: "ipc",
        case: "weights",
        subscribers: k,
        params,
        payload_bytes: params * 4,
        versions,
        shared_memory_bytes: tx.shared_memory_bytes(),
        broadcast_us_p50: percentile(&broadcast, 0.5),
        broadcast_us_p99: percentile(&broadcast, 0.99),
        publish_us_p50: percentile(&publish, 0.5),
        publish_us_p99: percentile(&publish, 0.99),
    })
}

/// A subscriber of [`weights`], given the `RUN:PARAMS:VERSIONS` argument it was started
/// with: follows every version to the last, stamping the moment each is copied out, and
/// reports on `out`.
pub fn weights_subscriber(spec: &str, out: &mut impl Write) -> Result<(), BenchError> {
    let mut parts = spec.splitn(3, ':');
    let parsed = match (parts.next(), parts.next(), parts.next()) {
        (Some(run_id), Some(params), Some(versions)) => {
            params.parse::<usize>().ok().zip(versions.parse::<u64>().ok()).map(|p| (run_id, p))
        }
        _ => None,
    };
    let Some((run_id, (params, versions))) = parsed.filter(|(_, (p, _))| *p > 0) else {
        return Err(failed(format!("a weights subscriber wants RUN:PARAMS:VERSIONS, got `{spec}`")));
    };
    let io = |source| BenchError::Io { what: "writing a subscriber report", source };
    let deadline = Instant::now() + REPORT_TIMEOUT;
    let mut rx = loop {
        match WeightsSubscriber::create(run_id, params) {
            Err(WeightsError::NotPublished { .. }) if Instant::now() < deadline => {
                std::thread::sleep(Duration::from_millis(10))
            }
            r => break r?,
        }
    };
    writeln!(out, "{REPORT} ready").and_then(|_| out.flush()).map_err(io)?;
    let mut buf = vec![0.0; params];
    while rx.version() < versions {
        let Some(u) = rx.wait_newer_than(rx.version(), REPORT_TIMEOUT, &mut buf)? else {
            return Err(failed(format!("nothing newer than {} within {REPORT_TIMEOUT:?}", rx.version())));
        };
        let done_ns = now_ns();
        if buf[0] != u.version as f32 || buf[params - 1] != u.version as f32 {
            return Err(failed(format!("version {} arrived with a wrong payload", u.version)));
        }
        writeln!(out, "{REPORT} {} {} {done_ns}", u.version, u.sent_ns)
            .and_then(|_| out.flush())
            .map_err(io)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::process::{Command, Stdio};

    /// Set in the subscriber processes [`weights_reach_every_subscriber_process`] starts.
    const CHILD: &str = "MASTAVN_WIRE_BENCH_SUBSCRIBER";

    #[test]
    fn rollouts_arrive_whole_and_are_timed() {
        let run = format!("wire-bench-test-{}", std::process::id());
        let r = rollouts(&run, "64KB", 64 << 10, 50).unwrap();
        assert_eq!((r.samples, r.latency_samples, r.rejected), (50, LATENCY_SAMPLES, 0));
        assert!(r.payload_bytes >= 64 << 10 && r.payload_bytes < (64 << 10) + 4096, "{r:?}");
        assert!(r.throughput_samples_per_s > 0.0 && r.throughput_gb_per_s > 0.0, "{r:?}");
        assert!(r.latency_us_p50 > 0.0 && r.latency_us_p99 >= r.latency_us_p50, "{r:?}");
    }

    /// In the processes the test below starts: one subscriber (its reports on stderr, which
    /// the test harness leaves alone). Elsewhere a no-op.
    #[test]
    fn subscriber_process() {
        if let Ok(spec) = std::env::var(CHILD) {
            weights_subscriber(&spec, &mut std::io::stderr()).unwrap();
        }
    }

    #[test]
    fn weights_reach_every_subscriber_process() {
        let run = format!("wire-bench-weights-{}", std::process::id());
        let exe = std::env::current_exe().unwrap();
        let spawn = |spec: &str| {
            let mut child = Command::new(&exe)
                .args(["--exact", "bench::tests::subscriber_process", "--nocapture", "--test-threads=1"])
                .env(CHILD, spec)
                .stdout(Stdio::null())
                .stderr(Stdio::piped())
                .spawn()?;
            let reports = Box::new(child.stderr.take().expect("piped stderr"));
            Ok(Subscriber { child, reports })
        };
        let w = weights(&run, 1000, 2, 5, spawn).unwrap();
        assert_eq!((w.subscribers, w.params, w.payload_bytes, w.versions), (2, 1000, 4000, 5));
        assert!(w.shared_memory_bytes >= 4000, "{w:?}");
        assert!(w.broadcast_us_p99 >= w.broadcast_us_p50 && w.broadcast_us_p50 > 0.0, "{w:?}");
        assert!(w.publish_us_p99 >= w.publish_us_p50 && w.publish_us_p50 > 0.0, "{w:?}");
    }

    #[test]
    fn bad_arguments_are_refused_with_the_reason() {
        let e = weights_subscriber("run:many:3", &mut Vec::new()).unwrap_err().to_string();
        assert!(e.contains("RUN:PARAMS:VERSIONS") && e.contains("run:many:3"), "{e}");
        let e = weights("r", 10, 0, 1, |_| unreachable!()).unwrap_err().to_string();
        assert!(e.contains("subscribers"), "{e}");
        assert!(parse_report("weights-report 1 2").is_err());
        assert!(parse_report("running 1 test").unwrap().is_none());
    }
}
