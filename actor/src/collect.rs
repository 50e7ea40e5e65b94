//! Rollout collection: the actor loop. The policy acts for every agent of
//! every environment shard, actions are sampled from its logits, and each
//! step's observations, actions, behaviour log-probabilities, values,
//! rewards, done flags and active masks are written into preallocated
//! buffers: the PPO [`Rollout`] plus the observations the learner
//! re-evaluates. The temporal state at the segment start is kept for BPTT.

use mastavn_model::{ActOut, Policy, StepObs, ACTIONS};
use mastavn_ppo::{AgentStep, Rollout};
use mastavn_sim::metrics::EpisodeMetrics;
use mastavn_sim::rng::Rng;
use mastavn_sim::{Action, SimError};
use mastavn_wire::{RolloutDims, RolloutLayout};

use crate::segment::Segment;
pub use crate::segment::SeqBuffers;
use crate::shards::Shards;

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
    let max = logits.iter().fold(f32::NEG_INFINITY, |m, &v| m.max(v));
    let z: f32 = logits.iter().map(|&v| (v - max).exp()).sum();
    let log_z = max + z.ln();
    let u = rng.unit() as f32 * z;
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

/// The index of the largest logit (greedy action).
pub fn greedy(logits: &[f32]) -> usize {
    (0..logits.len()).max_by(|&a, &b| logits[a].total_cmp(&logits[b]).then(b.cmp(&a))).unwrap_or(0)
}

/// One actor: shards, the segment being collected and the policy's temporal
/// state.
pub struct Collector {
    shards: Shards,
    segment: Segment,
    state: Vec<f32>,
    out: ActOut,
    actions: Vec<Action>,
    indices: Vec<usize>,
    log_probs: Vec<f32>,
    rng: Rng,
    finished: Vec<EpisodeMetrics>,
    state_len: usize,
    /// One per thread the policy acts on (the shards' thread count).
    parts: Vec<ActPart>,
}

/// The outputs of `act` on one contiguous part of the environments.
struct ActPart {
    out: ActOut,
    result: mastavn_model::Result<()>,
}

impl Default for ActPart {
    fn default() -> Self {
        ActPart { out: ActOut::default(), result: Ok(()) }
    }
}

/// `policy.act` on the batch `obs`, its environments cut into `parts.len()`
/// contiguous runs each on its own thread (the calling thread takes the
/// last); `out` gets the outputs in environment order. An environment's
/// agents only attend to each other, and a row's products come out the same
/// in a batch of any size, so this is `policy.act(obs, state, out)` bit for
/// bit: the model test `act_on_parts_of_a_batch_is_act_on_the_batch_bit_for_bit`
/// checks it at the smoke config's size, the learner test
/// `segments_do_not_depend_on_env_threads` on whole segments. With `record`,
/// each part's thread also copies its share of the observations into
/// `record`'s (depth, audio) slices, laid out as `obs`.
fn act_in_parts(
    policy: &dyn Policy,
    obs: &StepObs<'_>,
    state: &mut [f32],
    parts: &mut [ActPart],
    out: &mut ActOut,
    record: Option<(&mut [f32], &mut [f32])>,
) -> mastavn_model::Result<()> {
    let e = obs.envs;
    if parts.len() <= 1 || e <= 1 {
        if let Some((depth, audio)) = record {
            depth.copy_from_slice(obs.depth);
            audio.copy_from_slice(obs.audio);
        }
        return policy.act(obs, state, out);
    }
    let per = e.div_ceil(parts.len());
    let used = e.div_ceil(per);
    let (dl, al, sl) = (obs.depth.len() / e, obs.audio.len() / e, state.len() / e);
    let (mut depth_rest, mut audio_rest) = match record {
        Some((d, a)) => (Some(d), Some(a)),
        None => (None, None),
    };
    std::thread::scope(|s| {
        let mut rest = state;
        for (i, part) in parts[..used].iter_mut().enumerate() {
            let (first, envs) = (i * per, per.min(e - i * per));
            let (st, tail) = std::mem::take(&mut rest).split_at_mut(envs * sl);
            rest = tail;
            let sub = StepObs {
                envs,
                depth: &obs.depth[first * dl..(first + envs) * dl],
                audio: &obs.audio[first * al..(first + envs) * al],
            };
            let depth_to = depth_rest.take().map(|d| {
                let (mine, tail) = d.split_at_mut(envs * dl);
                depth_rest = Some(tail);
                mine
            });
            let audio_to = audio_rest.take().map(|a| {
                let (mine, tail) = a.split_at_mut(envs * al);
                audio_rest = Some(tail);
                mine
            });
            let run = move || {
                if let (Some(d), Some(a)) = (depth_to, audio_to) {
                    d.copy_from_slice(sub.depth);
                    a.copy_from_slice(sub.audio);
                }
                part.result = policy.act(&sub, st, &mut part.out);
            };
            if i + 1 == used {
                run();
            } else {
                s.spawn(run);
            }
        }
    });
    out.logits.clear();
    out.values.clear();
    for part in &mut parts[..used] {
        std::mem::replace(&mut part.result, Ok(()))?;
        out.logits.extend_from_slice(&part.out.logits);
        out.values.extend_from_slice(&part.out.values);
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
            out: ActOut::default(),
            actions: vec![Action::Stop; e * n],
            indices: vec![0; e * n],
            log_probs: vec![0.0; e * n],
            rng: Rng::new(seed),
            finished: Vec::new(),
            state_len,
            parts: (0..shards.config().threads.max(1)).map(|_| ActPart::default()).collect(),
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

    /// The sizes of this collector's segments.
    pub fn dims(&self) -> RolloutDims {
        self.segment.dims()
    }

    /// The collection loop; observations go to `depth_out` and `audio_out`
    /// (`[t][e][n][..]`, a whole segment each).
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
        let (dl, al) = (depth_out.len() / steps.max(1), audio_out.len() / steps.max(1));
        for t in 0..steps {
            let b = self.shards.batch();
            let obs = StepObs { envs: e, depth: &b.depth, audio: &b.audio };
            let record = (&mut depth_out[t * dl..(t + 1) * dl], &mut audio_out[t * al..(t + 1) * al]);
            act_in_parts(policy, &obs, &mut self.state, &mut self.parts, &mut self.out, Some(record))?;
            for i in 0..e * n {
                let (a, lp) = sample(&self.out.logits[i * ACTIONS..(i + 1) * ACTIONS], &mut self.rng);
                self.indices[i] = a;
                self.log_probs[i] = lp;
                self.actions[i] = Action::from_index(a);
            }
            let b = self.shards.step(&self.actions)?;
            let rollout = &mut self.segment.rollout;
            for env in 0..e {
                for agent in 0..n {
                    let i = env * n + agent;
                    rollout.record(
                        t,
                        env,
                        agent,
                        AgentStep {
                            action: self.indices[i],
                            log_prob: self.log_probs[i],
                            value: self.out.values[i],
                            reward: b.rewards[i],
                            active: b.active[i] != 0,
                        },
                    );
                }
                let done = b.dones[env] != 0;
                rollout.set_done(t, env, done);
                if done {
                    self.state[env * n * self.state_len..(env + 1) * n * self.state_len].fill(0.0);
                }
            }
            self.finished.extend(b.finished.iter().cloned());
        }
        // Bootstrap values of the step after the segment (the state is not
        // advanced: the next segment starts from it).
        let b = self.shards.batch();
        let mut probe = self.state.clone();
        let obs = StepObs { envs: e, depth: &b.depth, audio: &b.audio };
        act_in_parts(policy, &obs, &mut probe, &mut self.parts, &mut self.out, None)?;
        for (env, shard) in self.shards.envs().iter().enumerate() {
            for (agent, a) in shard.agents().iter().enumerate() {
                self.segment.rollout.set_bootstrap(env, agent, self.out.values[env * n + agent], !a.frozen);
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

    fn collector() -> Collector {
        let camera = Camera { width: 8, height: 8, ..Camera::default() };
        let world = World::new(SceneSet::ReplicaLike, camera).unwrap();
        let cfg = ShardConfig {
            envs: 3,
            first_env: 0,
            total_envs: 3,
            env: EnvConfig { agents: 2, max_steps: 7, ..EnvConfig::default() },
            episodes: EpisodeSpec {
                set: SceneSet::ReplicaLike,
                split: Split::Train,
                sounds: Sounds::Heard,
                seed: 3,
                agents: 2,
            },
            rgb: false,
            scene_limit: 0,
            episode_limit: 0,
            threads: 1,
        };
        Collector::new(Shards::new(world, cfg).unwrap(), 5, 1, 11)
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
