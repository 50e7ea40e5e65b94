//! The rollout sample: header and payload sections.

use iceoryx2::prelude::ZeroCopySend;

/// First field of every header: "MASTAVN1" in ASCII.
pub const MAGIC: u64 = u64::from_le_bytes(*b"MASTAVN1");

/// Actions an agent chooses from (STOP, forward, left, right): every action and teacher
/// label of a rollout is one of `0..ACTIONS`, written as a float.
pub const ACTIONS: usize = 4;

/// Sizes that fix a rollout's layout.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, ZeroCopySend)]
#[repr(C)]
pub struct RolloutDims {
    /// Steps T.
    pub steps: u32,
    /// Environments E.
    pub envs: u32,
    /// Agents per environment N.
    pub agents: u32,
    /// Floats of one depth image.
    pub depth_len: u32,
    /// Floats of one spectrogram.
    pub audio_len: u32,
    /// Floats of one agent's temporal state.
    pub state_len: u32,
}

/// The header of a rollout sample.
#[derive(Clone, Copy, Debug, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
pub struct RolloutHeader {
    /// [`MAGIC`].
    pub magic: u64,
    /// [`crate::run_hash`] of the run id.
    pub run: u64,
    /// Sending actor.
    pub actor: u32,
    /// Padding (zero).
    pub reserved: u32,
    /// Per-actor sequence number, from 0.
    pub seq: u64,
    /// Weight version the behaviour policy had.
    pub weight_version: u64,
    /// Sizes of the sections.
    pub dims: RolloutDims,
    /// Floats in the payload (must equal the layout's total).
    pub payload_len: u64,
    /// Episodes finished in this segment.
    pub episodes: u32,
    /// Of which successful.
    pub successes: u32,
    /// Sum of their SPL.
    pub spl_sum: f32,
    /// Padding (zero).
    pub reserved2: u32,
    /// Wall-clock send time, nanoseconds since the Unix epoch (latency and
    /// staleness measurements across processes).
    pub sent_ns: u64,
}

/// Offsets of the payload sections, in floats. Per-agent-step sections are
/// laid out `[t][e][n]`, `dones` `[t][e]`, start state and bootstrap
/// sections `[e][n]`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RolloutLayout {
    /// The sizes.
    pub dims: RolloutDims,
    /// Depth observations, `T·E·N·depth_len`.
    pub depth: usize,
    /// Spectrograms, `T·E·N·audio_len`.
    pub audio: usize,
    /// Temporal state at the segment start, `E·N·state_len`.
    pub state: usize,
    /// Actions (as floats), `T·E·N`.
    pub actions: usize,
    /// The teacher's actions (as floats), `T·E·N`.
    pub teacher: usize,
    /// Behaviour log-probabilities, `T·E·N`.
    pub log_probs: usize,
    /// Behaviour values, `T·E·N`.
    pub values: usize,
    /// Rewards, `T·E·N`.
    pub rewards: usize,
    /// Active masks (0/1), `T·E·N`.
    pub active: usize,
    /// Episode ended after this step (0/1), `T·E`.
    pub dones: usize,
    /// Bootstrap values, `E·N`.
    pub bootstrap_values: usize,
    /// Bootstrap active masks, `E·N`.
    pub bootstrap_active: usize,
    /// Total floats.
    pub len: usize,
}

impl RolloutLayout {
    /// The layout of `dims`.
    pub fn new(dims: RolloutDims) -> RolloutLayout {
        let (t, e, n) = (dims.steps as usize, dims.envs as usize, dims.agents as usize);
        let steps = t * e * n;
        let mut at = 0;
        let mut take = |len: usize| {
            let start = at;
            at += len;
            start
        };
        let depth = take(steps * dims.depth_len as usize);
        let audio = take(steps * dims.audio_len as usize);
        let state = take(e * n * dims.state_len as usize);
        let actions = take(steps);
        let teacher = take(steps);
        let log_probs = take(steps);
        let values = take(steps);
        let rewards = take(steps);
        let active = take(steps);
        let dones = take(t * e);
        let bootstrap_values = take(e * n);
        let bootstrap_active = take(e * n);
        RolloutLayout {
            dims,
            depth,
            audio,
            state,
            actions,
            teacher,
            log_probs,
            values,
            rewards,
            active,
            dones,
            bootstrap_values,
            bootstrap_active,
            len: at,
        }
    }

    /// Bytes of one payload.
    pub fn bytes(&self) -> usize {
        self.len * 4
    }
}

/// Why a received sample (rollout or weights) was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Reject {
    /// Not a MASTAVN rollout.
    Magic,
    /// Another run's sample.
    ForeignRun,
    /// Sizes other than the learner expects.
    Dims,
    /// Payload length other than the layout's.
    Length,
    /// A NaN or infinity in the payload.
    NonFinite,
    /// An action or teacher label that is not one of `0..ACTIONS`.
    Action,
    /// Weights whose version is not newer than the one already held.
    StaleVersion,
}

/// Checks a received sample against the run and the expected sizes.
pub fn validate(
    header: &RolloutHeader,
    payload: &[f32],
    run: u64,
    expect: &RolloutDims,
) -> Result<(), Reject> {
    validate_on(header, payload, run, expect, 1)
}

/// [`validate`] with the finiteness scan of the payload cut into `threads`
/// contiguous shares scanned at once (the first on this thread): a rollout of
/// the training presets is tens of MB, milliseconds of scanning on one thread
/// of the learner while its other cores wait.
pub fn validate_on(
    header: &RolloutHeader,
    payload: &[f32],
    run: u64,
    expect: &RolloutDims,
    threads: usize,
) -> Result<(), Reject> {
    if header.magic != MAGIC {
        return Err(Reject::Magic);
    }
    if header.run != run {
        return Err(Reject::ForeignRun);
    }
    if header.dims != *expect {
        return Err(Reject::Dims);
    }
    let layout = RolloutLayout::new(*expect);
    if header.payload_len as usize != layout.len || payload.len() != layout.len {
        return Err(Reject::Length);
    }
    if !all_finite_on(payload, threads) {
        return Err(Reject::NonFinite);
    }
    let steps = layout.teacher - layout.actions;
    if !payload[layout.actions..layout.teacher + steps].iter().all(|&a| is_action(a)) {
        return Err(Reject::Action);
    }
    Ok(())
}

/// Whether `a` is an action index written as a float: a whole number in `0..ACTIONS`.
fn is_action(a: f32) -> bool {
    (0.0..ACTIONS as f32).contains(&a) && a.fract() == 0.0
}

/// Below this many floats a payload is scanned on the calling thread alone.
const SCAN_ALONE: usize = 1 << 18;

/// [`all_finite`] on `threads` contiguous shares at once.
fn all_finite_on(xs: &[f32], threads: usize) -> bool {
    let threads = threads.clamp(1, xs.len().div_ceil(SCAN_ALONE).max(1));
    if threads == 1 {
        return all_finite(xs);
    }
    let share = xs.len().div_ceil(threads);
    std::thread::scope(|s| {
        let mut shares = xs.chunks(share);
        let first = shares.next().unwrap_or_default();
        let rest: Vec<_> = shares.map(|c| s.spawn(move || all_finite(c))).collect();
        let ok = all_finite(first);
        rest.into_iter().fold(ok, |ok, h| h.join().expect("finiteness scan") && ok)
    })
}

/// Whether no element is NaN or ±∞: those are the floats whose exponent bits are all set.
/// Runs over chunks with a branch-free maximum of the exponent bits (which vectorises,
/// unlike `iter().all(is_finite)`, whose early exit keeps it scalar and several times
/// slower), stopping at the first bad chunk.
fn all_finite(xs: &[f32]) -> bool {
    const EXP: u32 = 0x7f80_0000;
    xs.chunks(4096).all(|c| c.iter().fold(0u32, |m, v| m.max(v.to_bits() & EXP)) < EXP)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dims() -> RolloutDims {
        RolloutDims { steps: 3, envs: 2, agents: 2, depth_len: 5, audio_len: 4, state_len: 3 }
    }

    #[test]
    fn sections_tile_the_payload() {
        let l = RolloutLayout::new(dims());
        let steps = 12;
        assert_eq!(l.depth, 0);
        assert_eq!(l.audio, steps * 5);
        assert_eq!(l.state, steps * 9);
        assert_eq!(l.actions, steps * 9 + 4 * 3);
        assert_eq!(l.teacher, l.actions + steps);
        assert_eq!(l.log_probs, l.teacher + steps);
        assert_eq!(l.dones, l.active + steps);
        assert_eq!(l.len, l.bootstrap_active + 4);
        assert_eq!(l.bytes(), 4 * l.len);
    }

    #[test]
    fn non_finite_values_are_found_anywhere_and_extreme_finite_ones_pass() {
        let n = 3 * 4096 + 17;
        let finite = [0.0, -0.0, f32::MAX, f32::MIN, f32::MIN_POSITIVE, 1e-45, -1e-45];
        let mut xs: Vec<f32> = (0..n).map(|i| finite[i % finite.len()]).collect();
        assert!(all_finite(&xs));
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, -f32::NAN] {
            for at in [0, 4095, 4096, n / 2, n - 17, n - 1] {
                let keep = xs[at];
                xs[at] = bad;
                assert!(!all_finite(&xs), "{bad} at {at}");
                xs[at] = keep;
            }
        }
        assert!(all_finite(&[]));
    }

    #[test]
    fn the_threaded_scan_finds_what_one_thread_finds() {
        // Long enough for 1–4 shares of at least SCAN_ALONE floats each.
        let n = 4 * SCAN_ALONE + 4096 + 3;
        let mut xs = vec![1.5f32; n];
        for threads in [0, 1, 2, 3, 4, 7] {
            assert!(all_finite_on(&xs, threads), "{threads} threads");
            for at in [0, SCAN_ALONE - 1, SCAN_ALONE, n / 3, n / 2 + 1, 2 * SCAN_ALONE + 5, n - 1] {
                xs[at] = f32::NAN;
                assert!(!all_finite_on(&xs, threads), "NaN at {at}, {threads} threads");
                xs[at] = f32::NEG_INFINITY;
                assert!(!all_finite_on(&xs, threads), "-inf at {at}, {threads} threads");
                xs[at] = 1.5;
            }
        }
        assert!(all_finite_on(&[], 4) && !all_finite_on(&[f32::INFINITY], 4));
    }

    #[test]
    fn validation_names_what_is_wrong() {
        let d = dims();
        let l = RolloutLayout::new(d);
        let h =
            RolloutHeader { magic: MAGIC, run: 5, dims: d, payload_len: l.len as u64, ..Default::default() };
        let mut p = vec![0.5f32; l.len];
        let labels = l.actions..l.log_probs;
        p[labels.clone()].fill(3.0);
        assert_eq!(validate(&h, &p, 5, &d), Ok(()));
        for (at, bad) in [(l.actions, 4.0), (l.actions + 5, -1.0), (l.teacher, 0.5), (l.log_probs - 1, 7.0)] {
            let keep = std::mem::replace(&mut p[at], bad);
            assert_eq!(validate(&h, &p, 5, &d), Err(Reject::Action), "{bad} at {at}");
            p[at] = keep;
        }
        p[labels].fill(0.0);
        assert_eq!(validate(&h, &p, 5, &d), Ok(()));
        assert_eq!(validate(&h, &p, 6, &d), Err(Reject::ForeignRun));
        assert_eq!(validate(&RolloutHeader { magic: 1, ..h }, &p, 5, &d), Err(Reject::Magic));
        assert_eq!(validate(&h, &p[1..], 5, &d), Err(Reject::Length));
        let other = RolloutDims { steps: 4, ..d };
        assert_eq!(validate(&h, &p, 5, &other), Err(Reject::Dims));
        assert_eq!(validate_on(&h, &p, 5, &d, 3), Ok(()));
        p[7] = f32::NAN;
        assert_eq!(validate(&h, &p, 5, &d), Err(Reject::NonFinite));
        assert_eq!(validate_on(&h, &p, 5, &d, 3), Err(Reject::NonFinite));
    }
}
