//! A segment: everything the learner needs about T steps of E environments
//! × N agents — the PPO [`Rollout`] buffers, the observations the learner
//! re-evaluates (`[t][e][n]` depth and spectrograms) and each agent's
//! temporal state at the segment start (for BPTT).
//!
//! The actor fills one segment per rollout; the learner's training batch is
//! a segment with the environments of every actor side by side. Between the
//! two the segment travels as a rollout sample ([`RolloutLayout`]): the
//! actor collects the observations straight into a loaned sample and adds
//! the rest with [`Segment::write_payload_rest`] ([`Segment::write_payload`]
//! lays out a whole segment collected into its own buffers),
//! [`Segment::read_payload`] copies a received sample into environment
//! slots of the batch — the one copy on the learner side.

use mastavn_model::SegmentInputs;
use mastavn_ppo::Rollout;
use mastavn_wire::{RolloutDims, RolloutLayout};

pub use mastavn_model::SeqBuffers;

/// The buffers of one segment; lengths fixed at creation.
#[derive(Clone, Debug, PartialEq)]
pub struct Segment {
    dims: RolloutDims,
    /// PPO buffers.
    pub rollout: Rollout,
    /// Depth, `[t][e][n][depth_len]`.
    pub depth: Vec<f32>,
    /// Spectrograms, `[t][e][n][audio_len]`.
    pub audio: Vec<f32>,
    /// Temporal state at the segment start, `[e][n][state_len]`.
    pub state_start: Vec<f32>,
}

impl Segment {
    /// Zeroed buffers for `dims`.
    pub fn new(dims: RolloutDims) -> Segment {
        let (t, e, n) = (dims.steps as usize, dims.envs as usize, dims.agents as usize);
        Segment {
            dims,
            rollout: Rollout::new(t, e, n),
            depth: vec![0.0; t * e * n * dims.depth_len as usize],
            audio: vec![0.0; t * e * n * dims.audio_len as usize],
            state_start: vec![0.0; e * n * dims.state_len as usize],
        }
    }

    /// The sizes.
    pub fn dims(&self) -> RolloutDims {
        self.dims
    }

    /// Every environment of the segment as the policy trains on it.
    pub fn inputs(&self) -> SegmentInputs<'_> {
        self.inputs_over(&self.depth, &self.audio).expect("a segment's buffers have the lengths of its dims")
    }

    /// [`Segment::inputs`] with the observations read from `depth` and `audio`
    /// (laid out as this segment's, `[t][e][n][len]`) instead of this segment's
    /// own buffers: a learner with one actor reads them in the received
    /// payload, in shared memory, with no copy. Refused if their lengths do
    /// not fit the dims.
    pub fn inputs_over<'a>(
        &'a self,
        depth: &'a [f32],
        audio: &'a [f32],
    ) -> mastavn_model::Result<SegmentInputs<'a>> {
        let d = self.dims;
        let (steps, envs) = (d.steps as usize, d.envs as usize);
        let dones =
            (0..steps).flat_map(|t| (0..envs).map(move |e| u8::from(self.rollout.done(t, e)))).collect();
        SegmentInputs::new(steps, envs, depth, audio, &self.state_start, dones)
    }

    /// The observations, start state and dones of environments `envs` (in
    /// that order) over the segment.
    pub fn seq(&self, envs: &[usize]) -> SeqBuffers {
        self.inputs().select(envs)
    }

    /// Lays the whole segment out as a rollout payload (`layout` must be
    /// that of [`Segment::dims`]).
    pub fn write_payload(&self, layout: &RolloutLayout, out: &mut [f32]) {
        assert_eq!(out.len(), layout.len, "payload length");
        out[layout.depth..layout.depth + self.depth.len()].copy_from_slice(&self.depth);
        out[layout.audio..layout.audio + self.audio.len()].copy_from_slice(&self.audio);
        self.write_payload_rest(layout, out);
    }

    /// Every section of the payload except the observations (depth and
    /// spectrograms): the start state and the PPO buffers, a few floats
    /// per agent-step. An actor that collected the observations straight
    /// into the payload ([`crate::collect::Collector::collect_into`])
    /// finishes the sample with this.
    pub fn write_payload_rest(&self, layout: &RolloutLayout, out: &mut [f32]) {
        assert_eq!(layout.dims, self.dims, "layout of another segment shape");
        assert_eq!(out.len(), layout.len, "payload length");
        let r = &self.rollout;
        let steps = r.len();
        out[layout.state..layout.state + self.state_start.len()].copy_from_slice(&self.state_start);
        let sections = [
            (layout.log_probs, r.log_probs()),
            (layout.values, r.values()),
            (layout.rewards, r.rewards()),
            (layout.bootstrap_values, r.bootstrap_values()),
        ];
        for (at, src) in sections {
            out[at..at + src.len()].copy_from_slice(src);
        }
        let flags = [
            (layout.active, r.active()),
            (layout.dones, r.dones()),
            (layout.bootstrap_active, r.bootstrap_active()),
        ];
        for (at, src) in flags {
            for (o, &b) in out[at..at + src.len()].iter_mut().zip(src) {
                *o = f32::from(u8::from(b));
            }
        }
        for (at, src) in [(layout.actions, r.actions()), (layout.teacher, r.teacher())] {
            for (o, &a) in out[at..at + steps].iter_mut().zip(src) {
                *o = a as f32;
            }
        }
    }

    /// Copies a received payload of `layout` (a segment of `k` environments,
    /// same steps and agents) into environments `first..first + k` of this
    /// segment.
    pub fn read_payload(&mut self, layout: &RolloutLayout, payload: &[f32], first: usize) {
        self.read_payload_on(layout, payload, first, 1);
    }

    /// [`Segment::read_payload`] with the observations (all but a few floats
    /// per agent-step) copied on `threads` threads at once, each a
    /// contiguous run of the per-step blocks (the first on this thread): a
    /// rollout of the training presets is tens of MB, milliseconds of copying
    /// on one thread of the learner.
    pub fn read_payload_on(&mut self, layout: &RolloutLayout, payload: &[f32], first: usize, threads: usize) {
        self.read_payload_parts(layout, payload, first, Some(threads));
    }

    /// [`Segment::read_payload`] of everything but the observations (a few
    /// floats per agent-step), for a learner that reads the observations in
    /// the payload itself ([`Segment::inputs_over`]); this segment's own
    /// observation buffers are left as they are.
    pub fn read_payload_except_observations(
        &mut self,
        layout: &RolloutLayout,
        payload: &[f32],
        first: usize,
    ) {
        self.read_payload_parts(layout, payload, first, None);
    }

    /// The copy, with the observations on `observations` threads, or without them.
    fn read_payload_parts(
        &mut self,
        layout: &RolloutLayout,
        payload: &[f32],
        first: usize,
        observations: Option<usize>,
    ) {
        let (d, src) = (self.dims, layout.dims);
        assert!(
            src.steps == d.steps
                && src.agents == d.agents
                && src.depth_len == d.depth_len
                && src.audio_len == d.audio_len
                && src.state_len == d.state_len,
            "payload of another shape"
        );
        assert_eq!(payload.len(), layout.len, "payload length");
        let (steps, e, k, n) = (d.steps as usize, d.envs as usize, src.envs as usize, d.agents as usize);
        assert!(first + k <= e, "environments {first}..{} of {e}", first + k);
        // Per-step blocks of `per` floats for each of `k` envs land at env
        // `first` of the `e` envs of each step.
        let block = |dst: &mut [f32], src: &[f32], per: usize| {
            for t in 0..steps {
                let from = &src[t * k * per..(t + 1) * k * per];
                dst[(t * e + first) * per..(t * e + first + k) * per].copy_from_slice(from);
            }
        };
        if let Some(threads) = observations {
            let mut copies = Vec::with_capacity(2 * steps);
            for (dst, at, per) in [
                (&mut self.depth, layout.depth, n * d.depth_len as usize),
                (&mut self.audio, layout.audio, n * d.audio_len as usize),
            ] {
                if per == 0 {
                    continue;
                }
                let src = &payload[at..at + steps * k * per];
                for (to, from) in dst.chunks_mut(e * per).zip(src.chunks(k * per)) {
                    copies.push((&mut to[first * per..(first + k) * per], from));
                }
            }
            copy_on(&mut copies, threads);
        }
        let s = n * d.state_len as usize;
        self.state_start[first * s..(first + k) * s]
            .copy_from_slice(&payload[layout.state..layout.state + k * s]);
        let r = &mut self.rollout;
        let per_step = |dst: &mut [f32], at: usize| block(dst, &payload[at..], n);
        per_step(r.log_probs_mut(), layout.log_probs);
        per_step(r.values_mut(), layout.values);
        per_step(r.rewards_mut(), layout.rewards);
        for t in 0..steps {
            for j in 0..k * n {
                let (i, from) = ((t * e + first) * n + j, t * k * n + j);
                r.actions_mut()[i] = payload[layout.actions + from] as usize;
                r.teacher_mut()[i] = payload[layout.teacher + from] as usize;
                r.active_mut()[i] = payload[layout.active + from] != 0.0;
            }
            for j in 0..k {
                r.dones_mut()[t * e + first + j] = payload[layout.dones + t * k + j] != 0.0;
            }
        }
        for j in 0..k * n {
            r.bootstrap_values_mut()[first * n + j] = payload[layout.bootstrap_values + j];
            r.bootstrap_active_mut()[first * n + j] = payload[layout.bootstrap_active + j] != 0.0;
        }
    }
}

/// Does every `(to, from)` copy, cut into `threads` contiguous runs of about
/// equal floats done at once (the first on this thread).
fn copy_on(copies: &mut [(&mut [f32], &[f32])], threads: usize) {
    let total: usize = copies.iter().map(|(_, from)| from.len()).sum();
    let share = total.div_ceil(threads.max(1)).max(1);
    std::thread::scope(|s| {
        let mut rest = copies;
        let mut mine = None;
        while !rest.is_empty() {
            // The shortest run of copies reaching `share` floats.
            let (mut len, mut end) = (0, 0);
            while end < rest.len() && len < share {
                len += rest[end].1.len();
                end += 1;
            }
            let (run, tail) = rest.split_at_mut(end);
            rest = tail;
            let copy = move || run.iter_mut().for_each(|(to, from)| to.copy_from_slice(from));
            match mine {
                None => mine = Some(copy),
                Some(_) => {
                    s.spawn(copy);
                }
            }
        }
        if let Some(mut copy) = mine {
            copy();
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use mastavn_ppo::AgentStep;

    fn filled(dims: RolloutDims, salt: f32) -> Segment {
        let mut s = Segment::new(dims);
        let (t, e, n) = (dims.steps as usize, dims.envs as usize, dims.agents as usize);
        for (i, v) in s.depth.iter_mut().enumerate() {
            *v = salt + i as f32 * 0.5;
        }
        for (i, v) in s.audio.iter_mut().enumerate() {
            *v = salt - i as f32;
        }
        for (i, v) in s.state_start.iter_mut().enumerate() {
            *v = salt * 2.0 + i as f32;
        }
        for step in 0..t {
            for env in 0..e {
                for a in 0..n {
                    let k = ((step * e + env) * n + a) as f32;
                    s.rollout.record(
                        step,
                        env,
                        a,
                        AgentStep {
                            action: (step + env + a) % 4,
                            teacher: (step + 2 * env + 3 * a) % 4,
                            log_prob: -k - salt,
                            value: k * 0.25 + salt,
                            reward: k - 3.0,
                            active: (step + a) % 3 != 0,
                        },
                    );
                }
                s.rollout.set_done(step, env, (step * 7 + env) % 4 == 1);
            }
        }
        for env in 0..e {
            for a in 0..n {
                s.rollout.set_bootstrap(env, a, salt + (env * n + a) as f32, a == 0);
            }
        }
        s
    }

    /// A segment written as a payload and read back into slots of a wider
    /// batch is the same data: two actors' segments side by side equal a
    /// segment of all their environments.
    #[test]
    fn payload_round_trip_into_batch_slots() {
        let one = RolloutDims { steps: 3, envs: 2, agents: 2, depth_len: 5, audio_len: 4, state_len: 3 };
        let both = RolloutDims { envs: 4, ..one };
        let (a, b) = (filled(one, 1.0), filled(one, 100.0));
        let layout = RolloutLayout::new(one);
        let mut batch = Segment::new(both);
        for (seg, first) in [(&b, 2), (&a, 0)] {
            let mut payload = vec![f32::NAN; layout.len];
            seg.write_payload(&layout, &mut payload);
            assert!(payload.iter().all(|v| v.is_finite()), "every float of the payload is written");
            batch.read_payload(&layout, &payload, first);
        }
        for (half, seg) in [([0usize, 1], &a), ([2, 3], &b)] {
            let got = batch.seq(&half);
            let want = seg.seq(&[0, 1]);
            assert_eq!(got.view().depth, want.view().depth);
            assert_eq!(got.view().audio, want.view().audio);
            assert_eq!(got.view().state, want.view().state);
            assert_eq!(got.view().dones, want.view().dones);
            for t in 0..3 {
                for (k, &env) in half.iter().enumerate() {
                    assert_eq!(batch.rollout.done(t, env), seg.rollout.done(t, k));
                    for n in 0..2 {
                        let (i, j) = (batch.rollout.idx(t, env, n), seg.rollout.idx(t, k, n));
                        let r = &batch.rollout;
                        assert_eq!(r.actions()[i], seg.rollout.actions()[j]);
                        assert_eq!(r.teacher()[i], seg.rollout.teacher()[j]);
                        assert_eq!(r.log_probs()[i], seg.rollout.log_probs()[j]);
                        assert_eq!(r.values()[i], seg.rollout.values()[j]);
                        assert_eq!(r.rewards()[i], seg.rollout.rewards()[j]);
                        assert_eq!(r.active()[i], seg.rollout.active()[j]);
                    }
                }
            }
            for (k, &env) in half.iter().enumerate() {
                for n in 0..2 {
                    let (i, j) = (batch.rollout.agent_idx(env, n), seg.rollout.agent_idx(k, n));
                    assert_eq!(batch.rollout.bootstrap_values()[i], seg.rollout.bootstrap_values()[j]);
                    assert_eq!(batch.rollout.bootstrap_active()[i], seg.rollout.bootstrap_active()[j]);
                }
            }
        }
        // One actor's segment read at slot 0 of a batch of its own width is
        // the segment itself.
        let mut same = Segment::new(one);
        let mut payload = vec![0.0; layout.len];
        a.write_payload(&layout, &mut payload);
        same.read_payload(&layout, &payload, 0);
        assert_eq!(same, a);
    }

    /// Everything but the observations, read into a batch of the payload's
    /// own width, plus the observations read in the payload itself, is what
    /// the whole copy gives the policy; the batch's observation buffers are
    /// left alone.
    #[test]
    fn inputs_over_the_payload_equal_those_of_the_copy() {
        let dims = RolloutDims { steps: 3, envs: 2, agents: 2, depth_len: 5, audio_len: 4, state_len: 3 };
        let layout = RolloutLayout::new(dims);
        let mut payload = vec![f32::NAN; layout.len];
        filled(dims, 7.0).write_payload(&layout, &mut payload);
        let mut copied = Segment::new(dims);
        copied.read_payload(&layout, &payload, 0);
        let mut rest = Segment::new(dims);
        rest.read_payload_except_observations(&layout, &payload, 0);
        assert_eq!(rest.rollout, copied.rollout);
        assert_eq!(rest.state_start, copied.state_start);
        assert!(rest.depth.iter().chain(&rest.audio).all(|&v| v == 0.0), "observations not copied");
        let (depth, audio) =
            (&payload[layout.depth..][..rest.depth.len()], &payload[layout.audio..][..rest.audio.len()]);
        let over = rest.inputs_over(depth, audio).unwrap();
        for envs in [vec![0, 1], vec![1], vec![1, 0]] {
            assert_eq!(over.select(&envs), copied.inputs().select(&envs), "envs {envs:?}");
        }
        assert!(rest.inputs_over(&depth[1..], audio).is_err(), "a short depth section is refused");
    }

    /// Cut over any number of threads, the copy fills the batch exactly as
    /// one thread does, with or without depth.
    #[test]
    fn reading_on_threads_equals_reading_on_one() {
        for depth_len in [0, 5] {
            let one = RolloutDims { steps: 5, envs: 2, agents: 2, depth_len, audio_len: 7, state_len: 3 };
            let layout = RolloutLayout::new(one);
            let payloads: Vec<Vec<f32>> = [1.0, 100.0, -50.0]
                .map(|salt| {
                    let mut p = vec![f32::NAN; layout.len];
                    filled(one, salt).write_payload(&layout, &mut p);
                    p
                })
                .into();
            let read = |threads: usize| {
                let mut batch = Segment::new(RolloutDims { envs: 6, ..one });
                for (slot, p) in [2, 0, 1].into_iter().zip(&payloads) {
                    batch.read_payload_on(&layout, p, slot * 2, threads);
                }
                batch
            };
            let want = read(1);
            assert!(want.depth.iter().chain(&want.audio).all(|v| v.is_finite()));
            for threads in [0, 2, 3, 4, 7, 64] {
                assert_eq!(read(threads), want, "{threads} threads, depth_len {depth_len}");
            }
        }
    }
}
