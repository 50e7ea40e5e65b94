//! The wire between real processes over real iceoryx2 (this test binary
//! re-run as child processes):
//! - rollouts: two sender processes (`sender_process`) publish
//!   sequence-numbered rollouts plus forged ones; the receiver here must get
//!   every valid rollout exactly once, in place, and reject the forged ones;
//! - weights: this process publishes versions 1..=V while two subscriber
//!   processes (`weights_subscriber_process`) follow; each must see strictly
//!   increasing versions with exact payloads and end on V.
//!
//! Every wait is bounded, so a hang fails instead of stalling CI.

use std::path::PathBuf;
use std::process::Command;
use std::time::{Duration, Instant};

use mastavn_wire::bench::Children;
use mastavn_wire::layout::Reject;
use mastavn_wire::{
    RolloutDims, RolloutLayout, RolloutReceiver, RolloutSender, SegmentStats, TransportError,
    WeightsCounters, WeightsError, WeightsPublisher, WeightsSubscriber, ACTIONS,
};

const CHILD_ENV: &str = "MASTAVN_WIRE_SENDER";
const PER_SENDER: u64 = 5;
const SENDERS: u32 = 2;

fn dims() -> RolloutDims {
    RolloutDims { steps: 4, envs: 3, agents: 2, depth_len: 64, audio_len: 30, state_len: 8 }
}

/// Float `i` of actor `actor`'s rollout `seq`: the actions and teacher labels
/// are actions (whole numbers in `0..ACTIONS`, varying with the rollout and
/// the index), everything else a number that names the sender and sequence.
fn value(actor: u32, seq: u64, i: usize) -> f32 {
    let layout = RolloutLayout::new(dims());
    if (layout.actions..layout.log_probs).contains(&i) {
        ((u64::from(actor) + seq + i as u64 * 3) % ACTIONS as u64) as f32
    } else {
        (actor * 1000) as f32 + seq as f32 + (i % 7) as f32 * 0.125
    }
}

/// Fills a payload with `v`, its actions and teacher labels with the action
/// `⌊v⌋ mod ACTIONS` (the receiver refuses a label that is no action).
fn fill(p: &mut [f32], v: f32) {
    let layout = RolloutLayout::new(dims());
    p.fill(v);
    p[layout.actions..layout.log_probs].fill((v as usize % ACTIONS) as f32);
}

/// Whether `p` is what [`fill`] with `v` wrote.
fn filled_with(p: &[f32], v: f32) -> bool {
    let mut want = vec![0.0; p.len()];
    fill(&mut want, v);
    p == want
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
    // Forged: a NaN in the payload, another run's id, and a teacher label
    // that is no action.
    tx.send_with_header(
        |p| {
            p.fill(1.0);
            p[3] = f32::NAN;
        },
        |_| {},
    )
    .unwrap();
    tx.send_with_header(|p| p.fill(1.0), |h| h.run ^= 1).unwrap();
    let teacher = RolloutLayout::new(dims()).teacher;
    tx.send_with_header(
        |p| {
            p.fill(1.0);
            p[teacher + 5] = ACTIONS as f32;
        },
        |_| {},
    )
    .unwrap();
    // Samples live in this process's shared memory: stay until received.
    let deadline = Instant::now() + Duration::from_secs(60);
    while !ack_file(run).exists() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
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
                    "payload intact, actions and teacher labels included"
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
    while rx.rejected().values().sum::<u64>() < 3 * SENDERS as u64 && Instant::now() < drain_until {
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
    assert_eq!(rx.rejected().get(&Reject::Action), Some(&(SENDERS as u64)));
}

const WEIGHTS_CHILD_ENV: &str = "MASTAVN_WIRE_WEIGHTS";
const WEIGHTS_LEN: usize = 4096;
const VERSIONS: u64 = 200;
const SUBSCRIBERS: usize = 2;

fn weight(version: u64, i: usize) -> f32 {
    version as f32 + (i % 13) as f32 * 0.25
}

fn weights_counters(version: u64) -> WeightsCounters {
    WeightsCounters { updates: version * 3, env_steps: version * 1000 }
}

/// The subscriber side; does nothing unless started by the test below.
#[test]
#[ignore = "started as a separate process by weights_reach_every_subscriber_newest_last"]
fn weights_subscriber_process() {
    let Ok(run) = std::env::var(WEIGHTS_CHILD_ENV) else { return };
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut rx = loop {
        match WeightsSubscriber::create(&run, WEIGHTS_LEN) {
            Err(WeightsError::NotPublished { .. }) if Instant::now() < deadline => {
                std::thread::sleep(Duration::from_millis(20))
            }
            r => break r.unwrap(),
        }
    };
    let mut params = vec![0.0; WEIGHTS_LEN];
    let mut seen = Vec::new();
    while rx.version() < VERSIONS {
        assert!(Instant::now() < deadline, "watchdog: stuck at version {} after {seen:?}", rx.version());
        let held = rx.version();
        if let Some(u) = rx.wait_newer_than(held, Duration::from_millis(500), &mut params).unwrap() {
            assert!(u.version > held, "versions strictly increase: {} after {held}", u.version);
            assert!((1..=VERSIONS).contains(&u.version));
            assert_eq!(u.counters, weights_counters(u.version));
            let bad = params.iter().enumerate().find(|&(i, &v)| v != weight(u.version, i));
            assert!(bad.is_none(), "version {} payload differs at {bad:?}", u.version);
            seen.push(u.version);
        }
    }
    assert_eq!(seen.last(), Some(&VERSIONS));
    assert!(rx.rejected().is_empty(), "rejected {:?}", rx.rejected());
    eprintln!("subscriber saw {} of {VERSIONS} versions", seen.len());
}

#[test]
fn weights_reach_every_subscriber_newest_last() {
    let run = format!("wiretest-w-{}", std::process::id());
    let mut tx = WeightsPublisher::create(&run, WEIGHTS_LEN, SUBSCRIBERS + 2).unwrap();
    let exe = std::env::current_exe().unwrap();
    let mut children = Children(Vec::new());
    for _ in 0..SUBSCRIBERS {
        let child = Command::new(&exe)
            .args([
                "--exact",
                "weights_subscriber_process",
                "--ignored",
                "--nocapture",
                "--test-threads",
                "1",
            ])
            .env(WEIGHTS_CHILD_ENV, &run)
            .stdout(std::process::Stdio::null())
            .spawn()
            .unwrap();
        children.0.push(child);
    }
    // Publish once both listen, so they follow a stream of versions rather
    // than only the last (one that reconnected is served below).
    let watchdog = Instant::now() + Duration::from_secs(60);
    while tx.subscribers() < SUBSCRIBERS {
        assert!(Instant::now() < watchdog, "watchdog: only {} subscribers connected", tx.subscribers());
        for c in &mut children.0 {
            assert!(c.try_wait().unwrap().is_none(), "subscriber exited early");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    for v in 1..=VERSIONS {
        tx.publish(v, weights_counters(v), |p| p.iter_mut().enumerate().for_each(|(i, x)| *x = weight(v, i)))
            .unwrap();
        // Bursts of ten: a subscriber may skip versions, never go back.
        if v % 10 == 0 {
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    // The samples live in this process's shared memory: stay, serving any
    // subscriber that reconnected, until both have read the last version.
    for c in &mut children.0 {
        let deadline = Instant::now() + Duration::from_secs(60);
        loop {
            tx.serve_new_subscribers().unwrap();
            if let Some(status) = c.try_wait().unwrap() {
                assert!(status.success(), "subscriber exited with {status}");
                break;
            }
            assert!(Instant::now() < deadline, "subscriber did not finish");
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

/// Ends the whole test binary if the guarded section outlives `limit` (a
/// send that never returns cannot be failed any other way).
struct Watchdog(std::sync::Arc<std::sync::atomic::AtomicBool>);

impl Watchdog {
    fn start(what: &'static str, limit: Duration) -> Watchdog {
        let done = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let flag = done.clone();
        std::thread::spawn(move || {
            let until = Instant::now() + limit;
            while Instant::now() < until {
                if flag.load(std::sync::atomic::Ordering::Relaxed) {
                    return;
                }
                std::thread::sleep(Duration::from_millis(50));
            }
            eprintln!("watchdog: {what} still running after {limit:?}");
            std::process::abort();
        });
        Watchdog(done)
    }
}

impl Drop for Watchdog {
    fn drop(&mut self) {
        self.0.store(true, std::sync::atomic::Ordering::Relaxed);
    }
}

/// A send that reaches no receiver is reported as undelivered (and its
/// sequence number used again); a send blocked on a full queue gives up
/// with `Stopped` once the sender's stop flag is set.
#[test]
fn undelivered_and_abandoned_sends_are_reported() {
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;
    let _guard = Watchdog::start("undelivered_and_abandoned_sends_are_reported", Duration::from_secs(60));
    let run = format!("wirestop-{}", std::process::id());
    let stats = SegmentStats::default();
    let stop = Arc::new(AtomicBool::new(false));
    let mut tx = RolloutSender::create_stoppable(&run, 0, dims(), 1, 1, stop.clone()).unwrap();
    assert_eq!(tx.send(1, stats, |p| fill(p, 0.5)).unwrap(), None, "no receiver yet");
    let mut rx = RolloutReceiver::create(&run, dims(), 1, 1).unwrap();
    assert_eq!(tx.send(2, stats, |p| fill(p, 0.5)).unwrap(), Some(0), "delivered, with the unused number");
    // The receiver's queue (one sample) is full now: this send waits until
    // the flag is set.
    let setter = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(300));
            stop.store(true, Ordering::Relaxed);
        })
    };
    let err = tx.send(3, stats, |p| fill(p, 0.5)).unwrap_err();
    assert!(matches!(err, TransportError::Stopped), "{err}");
    setter.join().unwrap();
    let h = rx.receive(Duration::from_secs(5), |_, p| assert!(filled_with(p, 0.5))).unwrap();
    assert_eq!(h.map(|h| (h.seq, h.weight_version)), Some((0, 2)));
    assert!(
        rx.receive(Duration::from_millis(100), |_, _| {}).unwrap().is_none(),
        "the abandoned one never arrives"
    );
}

/// A loan zeroed on several threads is all zeros, also when its sample last
/// carried another rollout.
#[test]
fn loans_zeroed_on_threads_hold_only_zeros() {
    let _guard = Watchdog::start("loans_zeroed_on_threads_hold_only_zeros", Duration::from_secs(60));
    let run = format!("wirezero-{}", std::process::id());
    let mut tx = RolloutSender::create(&run, 0, dims(), 1, 1).unwrap();
    let mut rx = RolloutReceiver::create(&run, dims(), 1, 1).unwrap();
    for round in 0..3 {
        assert_eq!(tx.send(1, SegmentStats::default(), |p| fill(p, 7.0)).unwrap(), Some(round));
        let mut filled = false;
        let got = rx.receive(Duration::from_secs(5), |_, p| filled = filled_with(p, 7.0)).unwrap();
        assert!(got.is_some() && filled, "round {round}: the filled rollout arrives");
        let mut loan = tx.loan_on(round as usize + 2).unwrap();
        assert!(loan.payload_mut().iter().all(|&v| v == 0.0), "round {round}: a fresh loan is zeroed");
    }
}

/// A held rollout is the one sent, read in place; dropping it lets the
/// next one through.
#[test]
fn held_rollouts_are_the_ones_sent() {
    let _guard = Watchdog::start("held_rollouts_are_the_ones_sent", Duration::from_secs(60));
    let run = format!("wirehold-{}", std::process::id());
    let mut tx = RolloutSender::create(&run, 3, dims(), 4, 2).unwrap();
    let mut rx = RolloutReceiver::create(&run, dims(), 4, 2).unwrap().with_threads(2);
    for round in 0..3u64 {
        let value = round as f32 + 0.5;
        assert_eq!(tx.send(7 + round, SegmentStats::default(), |p| fill(p, value)).unwrap(), Some(round));
        let held = rx.receive_held(Duration::from_secs(5)).unwrap().expect("the rollout arrives");
        let h = held.header();
        assert_eq!((h.actor, h.seq, h.weight_version), (3, round, 7 + round));
        assert!(filled_with(held.payload(), value), "round {round}: the payload as sent");
        drop(held);
    }
    assert!(rx.receive_held(Duration::from_millis(100)).unwrap().is_none(), "nothing else was sent");
}

/// A loan to be overwritten is zeroed the first time its sample is loaned
/// and afterwards holds the last rollout written into it: every float is
/// either a zero or one of the rollouts, never anything else, and the
/// samples come round again (the zeroing is skipped).
#[test]
fn loans_to_overwrite_hold_zeros_or_an_earlier_rollout() {
    let _guard =
        Watchdog::start("loans_to_overwrite_hold_zeros_or_an_earlier_rollout", Duration::from_secs(60));
    let run = format!("wireover-{}", std::process::id());
    let mut tx = RolloutSender::create(&run, 0, dims(), 1, 1).unwrap();
    let mut rx = RolloutReceiver::create(&run, dims(), 1, 1).unwrap();
    let mut reused = 0;
    for round in 0..8u64 {
        let mut loan = tx.loan_overwrite_on(2).unwrap();
        let p = loan.payload_mut();
        let first = p[0];
        assert!(
            filled_with(p, first) && (first == 0.0 || (1.0..=round as f32).contains(&first)),
            "round {round}: the loan holds zeros or one earlier rollout ({first})"
        );
        reused += usize::from(first != 0.0);
        fill(p, round as f32 + 1.0);
        assert_eq!(loan.send(1, SegmentStats::default()).unwrap(), Some(round));
        let mut whole = false;
        let got = rx.receive(Duration::from_secs(5), |_, p| whole = filled_with(p, round as f32 + 1.0));
        assert!(got.unwrap().is_some() && whole, "round {round}: the rollout arrives whole");
    }
    assert!(reused > 0, "samples are loaned again without zeroing");
}
