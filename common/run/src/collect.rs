//! Rollout collection: the actor loop. The policy acts for every agent of
//! every environment shard, actions are sampled from its logits, and each
//! step's observations, actions, behaviour log-probabilities, values,
//! rewards, done flags and active masks are written into preallocated
//! buffers: the PPO [`Rollout`] plus the observations the learner
//! re-evaluates. The temporal state at the segment start is kept for BPTT.

use mastavn_model::{ActOut, Policy, StepObs, ACTIONS};
use mastavn_ppo::{AgentStep, Rollout};
use mastavn_sim::metrics::EpisodeMetrics;
use mastavn_sim::rng::{Random, Rng};
use mastavn_sim::{Action, SimError};
use mastavn_wire::{RolloutDims, RolloutLayout};

use crate::segment::Segment;
pub use crate::segment::SeqBuffers;
use crate::shards::{Group, Shards};

// The wire's label check and the policy's head agree on the action count.
const _: () = assert!(ACTIONS == mastavn_wire::ACTIONS);

/// Errors of the actor loop.
#[derive(Debug, thiserror::Error)]
pub enum CollectError {
    /// From the simulator.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// From the policy.
    #[error(transparent)]
    Model(#[from] mastavn_model::ModelError),
}

/// Samples an action from one row of logits; returns it with its log-prob.
pub fn sample(logits: &[f32], rng: &mut Rng) -> (usize, f32) {
    sample_at(logits, rng.unit())
}

/// [`sample`] with the uniform draw `u` ∈ [0, 1) given.
pub fn sample_at(logits: &[f32], u: f64) -> (usize, f32) {
    let (max, z) = softmax_norm(logits);
    let log_z = max + z.ln();
    let u = u as f32 * z;
    let mut acc = 0.0;
    let mut pick = logits.len() - 1;
    for (i, &v) in logits.iter().enumerate() {
        acc += (v - max).exp();
        if u < acc {
            pick = i;
            break;
        }
    }
    (pick, logits[pick] - log_z)
}

pub use mastavn_ppo::loss::greedy;

/// (max, Σ exp(logit − max)) of a row of logits: log Z = max + ln of the sum.
fn softmax_norm(logits: &[f32]) -> (f32, f32) {
    let max = logits.iter().fold(f32::NEG_INFINITY, |m, &v| m.max(v));
    (max, logits.iter().map(|&v| (v - max).exp()).sum())
}

/// log softmax(logits)[a], as [`sample_at`] computes it for the action it draws.
pub fn log_prob_of(logits: &[f32], a: usize) -> f32 {
    let (max, z) = softmax_norm(logits);
    logits[a] - (max + z.ln())
}

/// The behaviour action of one agent-step when the teacher acts with probability
/// `beta` (DAgger's mixture): with the agent's uniform draw `u` below `beta` the
/// teacher's action, else a sample from the policy's `logits` with the draw
/// rescaled to [0, 1) (so each agent-step still takes one draw, and `beta` 0 samples
/// with `u` itself). Returns it with the policy's log-probability of it.
pub fn behaviour_action(logits: &[f32], teacher: usize, beta: f64, u: f64) -> (usize, f32) {
    if u < beta {
        (teacher, log_prob_of(logits, teacher))
    } else {
        sample_at(logits, (u - beta) / (1.0 - beta))
    }
}

/// One actor: shards, the segment being collected and the policy's temporal
/// state.
pub struct Collector {
    shards: Shards,
    segment: Segment,
    state: Vec<f32>,
    rng: Rng,
    /// The segment's uniform draws, one per agent and step in `[t][env][agent]`
    /// order: the order one thread stepping every environment would take them.
    draws: Vec<f64>,
    finished: Vec<EpisodeMetrics>,
    state_len: usize,
    /// β: the probability that an agent-step's behaviour action is the teacher's.
    teacher_share: f64,
    /// One per thread the environments are collected on (the shards' thread
    /// count).
    parts: Vec<GroupPart>,
}

/// What one thread collected for its [`Group`] of environments over a
/// segment, laid out as the rollout's buffers restricted to the group.
struct GroupPart {
    out: ActOut,
    actions: Vec<Action>,
    /// `[t][env of the group][agent]`.
    steps: Vec<AgentStep>,
    /// `[t][env of the group]`.
    dones: Vec<bool>,
    /// Episodes that ended, with the step they ended in, in (step, env) order.
    finished: Vec<(usize, EpisodeMetrics)>,
    /// Bootstrap value and activity, `[env of the group][agent]`.
    bootstrap: Vec<(f32, bool)>,
    probe: Vec<f32>,
    result: Result<(), CollectError>,
}

impl Default for GroupPart {
    fn default() -> Self {
        GroupPart {
            out: ActOut::default(),
            actions: Vec::new(),
            steps: Vec::new(),
            dones: Vec::new(),
            finished: Vec::new(),
            bootstrap: Vec::new(),
            probe: Vec::new(),
            result: Ok(()),
        }
    }
}

/// The segment of `group` (its environments stepped alone on this thread, no
/// barrier with the other groups): `steps` times act on the group's
/// observations from `state` (its environments' rows), choose each agent's
/// action with its draw of `draws` (`[t][env][agent]` over all `envs`
/// environments of `agents` agents) and the teacher share β
/// ([`behaviour_action`]), record the teacher's action from the agent's pose, step; each step's observations are
/// copied into `depth_to[t]` and `audio_to[t]` first. An environment's agents
/// only attend to each other and a row's products come out the same in a
/// batch of any size (the model test
/// `act_on_parts_of_a_batch_is_act_on_the_batch_bit_for_bit`), so with the
/// draws fixed a group's rows are those of one thread acting on the whole
/// batch, bit for bit (the learner test `segments_do_not_depend_on_env_threads`).
#[allow(clippy::too_many_arguments)]
fn collect_group(
    policy: &dyn Policy,
    group: &mut Group<'_>,
    state: &mut [f32],
    depth_to: Vec<&mut [f32]>,
    audio_to: Vec<&mut [f32]>,
    (draws, beta): (&[f64], f64),
    (envs, agents): (usize, usize),
    part: &mut GroupPart,
) -> Result<(), CollectError> {
    let (k, n, first) = (group.len(), agents, group.first());
    let per_env = state.len() / k.max(1);
    part.steps.clear();
    part.dones.clear();
    part.finished.clear();
    part.bootstrap.clear();
    part.actions.resize(k * n, Action::Stop);
    for (t, (depth_to, audio_to)) in depth_to.into_iter().zip(audio_to).enumerate() {
        let (depth, audio) = group.obs();
        depth_to.copy_from_slice(depth);
        audio_to.copy_from_slice(audio);
        policy.act(&StepObs { envs: k, depth, audio }, state, &mut part.out)?;
        let draws = &draws[(t * envs + first) * n..][..k * n];
        let start = part.steps.len();
        let poses =
            group.envs().iter().flat_map(|env| env.agents().iter().map(move |agent| (env, agent.pose)));
        for (i, (&u, (env, pose))) in draws.iter().zip(poses).enumerate() {
            let teacher = env.goal().best_action(env.scene(), pose) as usize;
            let logits = &part.out.logits[i * ACTIONS..(i + 1) * ACTIONS];
            let (a, log_prob) = behaviour_action(logits, teacher, beta, u);
            part.actions[i] = Action::from_index(a);
            let value = part.out.values[i];
            part.steps.push(AgentStep { action: a, teacher, log_prob, value, reward: 0.0, active: false });
        }
        group.step(&part.actions)?;
        for ((s, &reward), &active) in part.steps[start..].iter_mut().zip(group.rewards()).zip(group.active())
        {
            (s.reward, s.active) = (reward, active != 0);
        }
        for (j, &done) in group.dones().iter().enumerate() {
            part.dones.push(done != 0);
            if done != 0 {
                state[j * per_env..(j + 1) * per_env].fill(0.0);
            }
        }
        part.finished.extend(group.finished().iter().map(|m| (t, m.clone())));
    }
    // Bootstrap values of the step after the segment (the state is not
    // advanced: the next segment starts from it).
    part.probe.clear();
    part.probe.extend_from_slice(state);
    let (depth, audio) = group.obs();
    policy.act(&StepObs { envs: k, depth, audio }, &mut part.probe, &mut part.out)?;
    for (j, env) in group.envs().iter().enumerate() {
        for (a, agent) in env.agents().iter().enumerate() {
            part.bootstrap.push((part.out.values[j * n + a], !agent.frozen));
        }
    }
    Ok(())
}

impl Collector {
    /// A collector of `steps`-step segments over `shards` for a policy with
    /// `state_len` floats of temporal state per agent.
    pub fn new(shards: Shards, steps: usize, state_len: usize, seed: u64) -> Collector {
        let (e, n) = (shards.config().envs, shards.config().env.agents);
        let b = shards.batch();
        let dims = RolloutDims {
            steps: steps as u32,
            envs: e as u32,
            agents: n as u32,
            depth_len: (b.depth.len() / (e * n)) as u32,
            audio_len: (b.audio.len() / (e * n)) as u32,
            state_len: state_len as u32,
        };
        Collector {
            segment: Segment::new(dims),
            state: vec![0.0; e * n * state_len],
            rng: Rng::new(seed),
            draws: Vec::with_capacity(steps * e * n),
            finished: Vec::new(),
            state_len,
            teacher_share: 0.0,
            parts: (0..shards.config().threads.max(1)).map(|_| GroupPart::default()).collect(),
            shards,
        }
    }

    /// Runs one segment with `policy` (sampling actions) into the
    /// collector's own [`Segment`].
    pub fn collect(&mut self, policy: &dyn Policy) -> Result<(), CollectError> {
        let mut depth = std::mem::take(&mut self.segment.depth);
        let mut audio = std::mem::take(&mut self.segment.audio);
        let result = self.run(policy, &mut depth, &mut audio);
        (self.segment.depth, self.segment.audio) = (depth, audio);
        result
    }

    /// Runs one segment with `policy` straight into a rollout payload laid
    /// out by `layout` (the dims of [`Collector::dims`]), a loaned sample:
    /// each step's observations are written into their place in `payload`
    /// as they are observed, and the start state and PPO buffers (a few
    /// floats per agent-step, kept in the collector's [`Rollout`] as well)
    /// at the end. Every float of `payload` is written. The observations of
    /// [`Collector::segment`] are left as the last [`Collector::collect`]
    /// wrote them.
    pub fn collect_into(
        &mut self,
        policy: &dyn Policy,
        layout: &RolloutLayout,
        payload: &mut [f32],
    ) -> Result<(), CollectError> {
        assert_eq!(layout.dims, self.segment.dims(), "layout of another segment shape");
        assert_eq!(payload.len(), layout.len, "payload length");
        let (dl, al) = (self.segment.depth.len(), self.segment.audio.len());
        let (depth, rest) = payload[layout.depth..].split_at_mut(dl);
        let audio = &mut rest[layout.audio - layout.depth - dl..][..al];
        self.run(policy, depth, audio)?;
        self.segment.write_payload_rest(layout, payload);
        Ok(())
    }

    /// Sets β, the probability that the behaviour action of an agent-step is
    /// the teacher's rather than the policy's sample, for the segments to come
    /// (0, the default: the policy acts alone; see [`behaviour_action`]).
    /// Every segment records the teacher's actions either way.
    pub fn set_teacher_share(&mut self, beta: f64) {
        assert!((0.0..=1.0).contains(&beta), "teacher share {beta} outside [0, 1]");
        self.teacher_share = beta;
    }

    /// The sizes of this collector's segments.
    pub fn dims(&self) -> RolloutDims {
        self.segment.dims()
    }

    /// The collection loop; observations go to `depth_out` and `audio_out`
    /// (`[t][e][n][..]`, a whole segment each). The environments are cut
    /// into one contiguous group per thread, each collected on its thread
    /// for the whole segment ([`collect_group`]); the groups' records are
    /// then put in place.
    fn run(
        &mut self,
        policy: &dyn Policy,
        depth_out: &mut [f32],
        audio_out: &mut [f32],
    ) -> Result<(), CollectError> {
        let (e, n) = (self.shards.config().envs, self.shards.config().env.agents);
        let steps = self.segment.rollout.steps();
        self.segment.state_start.copy_from_slice(&self.state);
        self.finished.clear();
        self.draws.clear();
        for _ in 0..steps * e * n {
            self.draws.push(self.rng.unit());
        }
        let per = e.div_ceil(self.parts.len().clamp(1, e.max(1)));
        let mut groups = self.shards.groups(per)?;
        let used = groups.len();
        // Each group's share of every step's observations in the output.
        let (dl, al) = (depth_out.len() / (steps * e).max(1), audio_out.len() / (steps * e).max(1));
        let mut depth_to: Vec<Vec<&mut [f32]>> = (0..used).map(|_| Vec::with_capacity(steps)).collect();
        let mut audio_to: Vec<Vec<&mut [f32]>> = (0..used).map(|_| Vec::with_capacity(steps)).collect();
        let (mut d, mut a) = (depth_out, audio_out);
        for _ in 0..steps {
            for (g, group) in groups.iter().enumerate() {
                let (mine, rest) = std::mem::take(&mut d).split_at_mut(group.len() * dl);
                depth_to[g].push(mine);
                d = rest;
                let (mine, rest) = std::mem::take(&mut a).split_at_mut(group.len() * al);
                audio_to[g].push(mine);
                a = rest;
            }
        }
        let per_env = n * self.state_len;
        let draws = (&self.draws[..], self.teacher_share);
        std::thread::scope(|s| {
            let mut state = &mut self.state[..];
            let jobs = groups.iter_mut().zip(&mut self.parts).zip(depth_to.into_iter().zip(audio_to));
            for (g, ((group, part), (depth_to, audio_to))) in jobs.enumerate() {
                let (st, rest) = std::mem::take(&mut state).split_at_mut(group.len() * per_env);
                state = rest;
                let job = move || {
                    part.result = collect_group(policy, group, st, depth_to, audio_to, draws, (e, n), part);
                };
                if g + 1 == used {
                    job();
                } else {
                    s.spawn(job);
                }
            }
        });
        for part in &mut self.parts[..used] {
            std::mem::replace(&mut part.result, Ok(()))?;
        }
        drop(groups);
        // Group g holds environments g·per .. g·per + k (k = per but for the last).
        let spans = |g: usize| (g * per, per.min(e - g * per));
        let rollout = &mut self.segment.rollout;
        let mut cursors = vec![0; used];
        for t in 0..steps {
            for (g, part) in self.parts[..used].iter().enumerate() {
                let (first, k) = spans(g);
                for j in 0..k {
                    for agent in 0..n {
                        rollout.record(t, first + j, agent, part.steps[(t * k + j) * n + agent]);
                    }
                    rollout.set_done(t, first + j, part.dones[t * k + j]);
                }
                // Episodes in (step, environment) order, as one thread would end them.
                while let Some((at, m)) = part.finished.get(cursors[g]).filter(|f| f.0 == t) {
                    debug_assert_eq!(*at, t);
                    self.finished.push(m.clone());
                    cursors[g] += 1;
                }
            }
        }
        for (g, part) in self.parts[..used].iter().enumerate() {
            let (first, k) = spans(g);
            for j in 0..k {
                for agent in 0..n {
                    let (value, active) = part.bootstrap[j * n + agent];
                    rollout.set_bootstrap(first + j, agent, value, active);
                }
            }
        }
        Ok(())
    }

    /// The last segment.
    pub fn segment(&self) -> &Segment {
        &self.segment
    }

    /// The PPO buffers of the last segment.
    pub fn rollout(&self) -> &Rollout {
        &self.segment.rollout
    }

    /// Episodes that ended during the last segment.
    pub fn finished(&self) -> &[EpisodeMetrics] {
        &self.finished
    }

    /// The observations, start state and dones of environments `envs`
    /// (in that order) over the last segment.
    pub fn seq(&self, envs: &[usize]) -> SeqBuffers {
        self.segment.seq(envs)
    }

    /// The shards.
    pub fn shards(&self) -> &Shards {
        &self.shards
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shards::{ShardConfig, Shards};
    use mastavn_model::{ModelError, ObsSpec, SeqObs};
    use mastavn_nn::{ParamStore, Tape, Var};
    use mastavn_sim::episode::EpisodeSpec;
    use mastavn_sim::{Camera, EnvConfig, SceneSet, Sounds, Split, World};

    /// Logits and values that depend on the observation and the state, so
    /// that the actions (and the whole segment) depend on what was observed.
    struct Probe {
        store: ParamStore,
    }

    impl Policy for Probe {
        fn agents(&self) -> usize {
            2
        }
        fn obs_spec(&self) -> ObsSpec {
            ObsSpec { depth_rows: 0, depth_cols: 0, audio: [0, 0, 0] }
        }
        fn state_len(&self) -> usize {
            1
        }
        fn params(&self) -> &ParamStore {
            &self.store
        }
        fn params_mut(&mut self) -> &mut ParamStore {
            &mut self.store
        }
        fn act(&self, obs: &StepObs<'_>, state: &mut [f32], out: &mut ActOut) -> mastavn_model::Result<()> {
            let bn = state.len();
            let per = obs.depth.len() / bn;
            out.logits.clear();
            out.values.clear();
            for (i, h) in state.iter_mut().enumerate() {
                let mean = obs.depth[i * per..(i + 1) * per].iter().sum::<f32>() / per as f32;
                *h = 0.5 * *h + mean;
                out.logits.extend([-2.0, 4.0 * mean, *h, 0.1]);
                out.values.push(*h);
            }
            Ok(())
        }
        fn evaluate<'a>(
            &self,
            _: &mut Tape<'a>,
            _: &'a ParamStore,
            _: &SeqObs<'_>,
        ) -> mastavn_model::Result<(Var, Var)> {
            Err(ModelError::Config("not trained".into()))
        }
    }

    /// 3 replica-like environments of 2 agents with `max_steps`-step
    /// episodes from the stream of `seed`, stepped on `threads` threads, in
    /// `steps`-step segments.
    fn collector_of(max_steps: u32, seed: u64, threads: usize, steps: usize) -> Collector {
        let camera = Camera { width: 8, height: 8, ..Camera::default() };
        let world = World::new(SceneSet::ReplicaLike, camera).unwrap();
        let cfg = ShardConfig {
            envs: 3,
            first_env: 0,
            total_envs: 3,
            env: EnvConfig { agents: 2, max_steps, ..EnvConfig::default() },
            episodes: EpisodeSpec {
                set: SceneSet::ReplicaLike,
                split: Split::Train,
                sounds: Sounds::Heard,
                seed,
                agents: 2,
            },
            rgb: false,
            scene_limit: 0,
            episode_limit: 0,
            threads,
        };
        Collector::new(Shards::new(world, cfg).unwrap(), steps, 1, 11)
    }

    fn collector() -> Collector {
        collector_of(7, 3, 1, 5)
    }

    /// Collecting straight into a payload writes every float of it, and the
    /// same floats as collecting into the collector's own segment and laying
    /// that out, segment after segment (episodes end within them: 7 steps).
    #[test]
    fn collect_into_a_payload_equals_collect_then_write_payload() {
        let p = Probe { store: ParamStore::new() };
        let (mut own, mut direct) = (collector(), collector());
        let layout = RolloutLayout::new(own.dims());
        let mut want = vec![0.0; layout.len];
        let mut got = vec![f32::NAN; layout.len];
        for _ in 0..3 {
            own.collect(&p).unwrap();
            own.segment().write_payload(&layout, &mut want);
            got.fill(f32::NAN);
            direct.collect_into(&p, &layout, &mut got).unwrap();
            assert!(got.iter().all(|v| v.is_finite()), "every float is written");
            assert_eq!(got, want);
            assert_eq!(direct.rollout(), own.rollout());
            assert_eq!(direct.finished().len(), own.finished().len());
        }
        assert!(own.rollout().dones().iter().any(|&d| d), "episodes ended inside the segments");
        let actions = own.rollout().actions();
        assert!(actions.iter().any(|&a| a != actions[0]), "actions depend on the observations");
    }

    /// With β = 1 the teacher acts for everyone: every action is the label
    /// recorded beside it and every episode ends in success on a shortest
    /// path (SPL 1); with β = 0 the policy samples exactly as before.
    #[test]
    fn the_teacher_acting_alone_finds_every_target_on_a_shortest_path() {
        let p = Probe { store: ParamStore::new() };
        let mut c = collector_of(500, 5, 2, 16);
        c.set_teacher_share(1.0);
        let mut finished = Vec::new();
        for _ in 0..8 {
            c.collect(&p).unwrap();
            let r = c.rollout();
            assert_eq!(r.actions(), r.teacher());
            finished.extend(c.finished().iter().cloned());
        }
        assert!(finished.len() >= 3, "{} episodes ended", finished.len());
        for m in &finished {
            assert!(m.success && (m.spl - 1.0).abs() < 1e-9, "{m:?}");
        }
        let labels = c.rollout().teacher();
        assert!(labels.iter().any(|&a| a != labels[0]), "the labels follow the poses");
        // β = 0: the same draws sample the policy, actions other than the labels.
        let mut own = collector();
        own.set_teacher_share(0.0);
        own.collect(&p).unwrap();
        let mut plain = collector();
        plain.collect(&p).unwrap();
        assert_eq!(own.rollout(), plain.rollout());
        assert_ne!(own.rollout().actions(), own.rollout().teacher());
    }

    #[test]
    fn the_behaviour_mixture_takes_the_teacher_with_probability_beta() {
        let logits = [0.0f32, (3.0f32).ln(), -1.0, 0.5];
        let mut rng = Rng::new(8);
        for u in [0.0, 0.3, 0.999] {
            assert_eq!(behaviour_action(&logits, 2, 0.0, u), sample_at(&logits, u));
            let (a, lp) = behaviour_action(&logits, 2, 1.0, u);
            assert_eq!((a, lp), (2, log_prob_of(&logits, 2)));
        }
        // β = 0.4: P(a = 2) = 0.4 + 0.6 · p(2); the rest follow the softmax.
        let z: f32 = logits.iter().map(|v| v.exp()).sum();
        let p2 = (-1.0f32).exp() / z;
        let n = 100_000;
        let teacher_picks = (0..n).filter(|_| behaviour_action(&logits, 2, 0.4, rng.unit()).0 == 2).count();
        let want = 0.4 + 0.6 * p2 as f64;
        assert!((teacher_picks as f64 / n as f64 - want).abs() < 0.01, "{teacher_picks} vs {want}");
        for u in [0.1, 0.5, 0.9] {
            let (a, lp) = sample_at(&logits, u);
            assert_eq!(lp, log_prob_of(&logits, a));
        }
    }

    #[test]
    fn sampling_follows_the_softmax_and_reports_log_probs() {
        let logits = [0.0f32, (3.0f32).ln(), f32::NEG_INFINITY, 0.0];
        let mut rng = Rng::new(4);
        let mut counts = [0usize; 4];
        for _ in 0..50_000 {
            let (a, lp) = sample(&logits, &mut rng);
            counts[a] += 1;
            let p = [0.2f32, 0.6, 0.0, 0.2][a];
            assert!((lp - p.ln()).abs() < 1e-5);
        }
        assert_eq!(counts[2], 0);
        assert!((counts[1] as f64 / 50_000.0 - 0.6).abs() < 0.01, "{counts:?}");
        assert_eq!(greedy(&logits), 1);
    }
}
