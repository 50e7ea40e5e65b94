//! Rollouts between real processes over real iceoryx2: two sender
//! processes (this test binary re-run as `sender_process`) publish
//! sequence-numbered rollouts plus forged ones; the receiver here must get
//! every valid rollout exactly once, in place, and reject the forged ones.
//! Every wait is bounded, so a hang fails instead of stalling CI.

use std::path::PathBuf;
use std::process::{Child, Command};
use std::time::{Duration, Instant};

use mastavn_wire::layout::Reject;
use mastavn_wire::{RolloutDims, RolloutReceiver, RolloutSender, SegmentStats};

const CHILD_ENV: &str = "MASTAVN_WIRE_SENDER";
const PER_SENDER: u64 = 5;
const SENDERS: u32 = 2;

fn dims() -> RolloutDims {
    RolloutDims { steps: 4, envs: 3, agents: 2, depth_len: 64, audio_len: 30, state_len: 8 }
}

fn value(actor: u32, seq: u64, i: usize) -> f32 {
    (actor * 1000) as f32 + seq as f32 + (i % 7) as f32 * 0.125
}

fn ack_file(run: &str) -> PathBuf {
    std::env::temp_dir().join(format!("{run}.ack"))
}

/// The sender side; does nothing unless started by the test below.
#[test]
#[ignore = "started as a separate process by rollouts_cross_processes_exactly_once"]
fn sender_process() {
    let Ok(spec) = std::env::var(CHILD_ENV) else { return };
    let (run, actor) = spec.split_once(':').expect("run:actor");
    let actor: u32 = actor.parse().unwrap();
    let mut tx = RolloutSender::create(run, actor, dims(), 4, 16).unwrap();
    for seq in 0..PER_SENDER {
        let stats = SegmentStats { episodes: 1, successes: 1, spl_sum: 0.5 };
        tx.send(seq, stats, |p| p.iter_mut().enumerate().for_each(|(i, v)| *v = value(actor, seq, i)))
            .unwrap();
    }
    // Forged: a NaN in the payload, and another run's id.
    tx.send_with_header(
        |p| {
            p.fill(1.0);
            p[3] = f32::NAN;
        },
        |_| {},
    )
    .unwrap();
    tx.send_with_header(|p| p.fill(1.0), |h| h.run ^= 1).unwrap();
    // Samples live in this process's shared memory: stay until received.
    let deadline = Instant::now() + Duration::from_secs(60);
    while !ack_file(run).exists() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
    }
}

struct Children(Vec<Child>);

impl Drop for Children {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

#[test]
fn rollouts_cross_processes_exactly_once() {
    let run = format!("wiretest-{}", std::process::id());
    let _ = std::fs::remove_file(ack_file(&run));
    let mut rx = RolloutReceiver::create(&run, dims(), 4, 16).unwrap();
    let exe = std::env::current_exe().unwrap();
    let mut children = Children(Vec::new());
    for actor in 0..SENDERS {
        let child = Command::new(&exe)
            .args(["--exact", "sender_process", "--ignored", "--nocapture", "--test-threads", "1"])
            .env(CHILD_ENV, format!("{run}:{actor}"))
            .stdout(std::process::Stdio::null())
            .spawn()
            .unwrap();
        children.0.push(child);
    }
    let mut seen = vec![vec![0u32; PER_SENDER as usize]; SENDERS as usize];
    let watchdog = Instant::now() + Duration::from_secs(60);
    let mut received = 0;
    while received < SENDERS as u64 * PER_SENDER {
        assert!(Instant::now() < watchdog, "watchdog: only {received} rollouts arrived");
        let mut checked = false;
        let got = rx
            .receive(Duration::from_millis(500), |h, payload| {
                assert!(
                    payload.iter().enumerate().all(|(i, &v)| v == value(h.actor, h.seq, i)),
                    "payload intact"
                );
                assert_eq!((h.episodes, h.successes), (1, 1));
                checked = true;
            })
            .unwrap();
        if let Some(h) = got {
            assert!(checked);
            assert_eq!(h.weight_version, h.seq);
            seen[h.actor as usize][h.seq as usize] += 1;
            received += 1;
        }
    }
    // The forged samples were sent after the valid ones; drain them.
    let drain_until = Instant::now() + Duration::from_secs(10);
    while rx.rejected().values().sum::<u64>() < 2 * SENDERS as u64 && Instant::now() < drain_until {
        assert!(rx.receive(Duration::from_millis(200), |_, _| {}).unwrap().is_none(), "no valid extras");
    }
    std::fs::write(ack_file(&run), b"done").unwrap();
    for c in &mut children.0 {
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            if let Some(status) = c.try_wait().unwrap() {
                assert!(status.success(), "sender exited with {status}");
                break;
            }
            assert!(Instant::now() < deadline, "sender did not exit");
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    let _ = std::fs::remove_file(ack_file(&run));
    assert!(seen.iter().flatten().all(|&n| n == 1), "every rollout exactly once: {seen:?}");
    assert_eq!(rx.rejected().get(&Reject::NonFinite), Some(&(SENDERS as u64)));
    assert_eq!(rx.rejected().get(&Reject::ForeignRun), Some(&(SENDERS as u64)));
}
