//! `mastavn bench ipc`: the rollout transport on its own. A sender thread
//! fills and sends rollouts through iceoryx2 shared memory; this thread
//! receives them in place.
//! - **throughput**: back-to-back sends (the sender writes every float of
//!   every payload; the receiver's buffer of 4 applies back-pressure).
//! - **latency**: then 200 sends spaced 5 ms apart, so none waits in the
//!   queue: from just before `send` (the header's wall-clock stamp) to the
//!   receiver holding the sample, wake-up from the event included.

use std::time::{Duration, Instant};

use anyhow::{bail, Result};
use serde_json::json;

use mastavn_wire::{now_ns, RolloutDims, RolloutLayout, RolloutReceiver, RolloutSender, SegmentStats};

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
    if a.samples == 0 {
        bail!("--samples must be at least 1");
    }
    for (label, bytes) in [("1MB", 1usize << 20), ("16MB", 16usize << 20)] {
        let run_id = format!("bench-ipc-{}-{label}", std::process::id());
        let dims = dims_for(bytes / 4);
        let mut rx = RolloutReceiver::create(&run_id, dims, 2, 4)?;
        let n = a.samples;
        let sender_run = run_id.clone();
        let sender = std::thread::spawn(move || -> Result<f64> {
            let mut tx = RolloutSender::create(&sender_run, 0, dims, 2, 4)?;
            let start = Instant::now();
            for k in 0..n {
                let v = k as f32;
                tx.send(k as u64, SegmentStats::default(), |p| p.fill(v))?;
            }
            let elapsed = start.elapsed().as_secs_f64();
            for k in 0..LATENCY_SAMPLES {
                std::thread::sleep(Duration::from_millis(5));
                tx.send((n + k) as u64, SegmentStats::default(), |p| p.fill(1.0))?;
            }
            // Samples live in this thread's segment until received.
            std::thread::sleep(Duration::from_millis(500));
            Ok(elapsed)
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
        let send_s = match sender.join() {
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
        });
        if a.json {
            println!("{out}");
        } else {
            println!("{}", serde_json::to_string_pretty(&out)?);
        }
    }
    Ok(())
}
