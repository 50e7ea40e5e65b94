//! Environment shards: E environments of N agents each, stepped in
//! lock-step, writing into flat batch buffers laid out env-major then agent
//! (`[env][agent][...]`), the layout rollouts are stored in.
//!
//! A finished environment is reset at once to its next episode, so after a
//! step the observation of a finished environment is the first observation
//! of its new episode and `dones[e]` says that the boundary was crossed (the
//! usual vectorised-environment convention). Environment `g` of `total`
//! (global index across actors) plays episode ids `g, g + total, g + 2·total,
//! …` of the episode stream, so a run is the same however it is sharded.
//!
//! With `threads` > 1 [`Shards::step`] steps (and resets) the environments on
//! that many threads, each taking the next environment not yet taken; a
//! collector instead cuts them into [`Group`]s that each step alone on one
//! thread for a whole segment ([`Shards::groups`]). Every environment's work
//! and its place in the buffers are the same as on one thread, and the
//! world's caches give the same values hit or miss, so the batch is the same
//! bit for bit whatever the thread count.

use std::sync::Arc;

use mastavn_sim::episode::EpisodeStream;
use mastavn_sim::metrics::EpisodeMetrics;
use mastavn_sim::{Action, Env, EnvConfig, Episode, EpisodeSpec, ObsMut, SimError, World};

/// How the shards are set up.
#[derive(Clone, Copy, Debug)]
pub struct ShardConfig {
    /// Environments in this batch.
    pub envs: usize,
    /// Global index of the first environment of this batch.
    pub first_env: usize,
    /// Environments across all batches (for episode assignment).
    pub total_envs: usize,
    /// Environment settings (agents per env, step limit, reward).
    pub env: EnvConfig,
    /// Where episodes come from.
    pub episodes: EpisodeSpec,
    /// Render RGB as well as depth.
    pub rgb: bool,
    /// Draw episodes from the first this-many scenes of the split only
    /// (0 = all).
    pub scene_limit: usize,
    /// Repeat the first this-many episodes of the stream (0 = never repeat).
    pub episode_limit: usize,
    /// Threads the environments are stepped on, and the policy acts on in a
    /// [`crate::collect::Collector`] (1 = the calling thread only); results
    /// do not depend on it.
    pub threads: usize,
}

/// Flat per-step outputs of the batch.
#[derive(Clone, Debug, Default)]
pub struct Batch {
    /// Depth, `envs × agents × pixels`.
    pub depth: Vec<f32>,
    /// RGB, `envs × agents × pixels × 3` (empty unless asked for).
    pub rgb: Vec<u8>,
    /// Audio spectrograms, `envs × agents × (hearing shape)` (empty when the
    /// world does not hear).
    pub audio: Vec<f32>,
    /// Reward of the last step, `envs × agents`.
    pub rewards: Vec<f32>,
    /// 1 where the agent acted in the last step (it was not frozen), else 0;
    /// frozen agents' steps are masked out of the loss.
    pub active: Vec<u8>,
    /// 1 where the environment's episode ended in the last step.
    pub dones: Vec<u8>,
    /// Metrics of the episodes that ended in the last step.
    pub finished: Vec<EpisodeMetrics>,
}

/// A batch of environments.
pub struct Shards {
    cfg: ShardConfig,
    world: Arc<World>,
    /// One episode stream per [`Group`] stepped at once (the first also serves
    /// [`Shards::step`]): a stream's draw depends only on the episode id, the
    /// stream holds scratch buffers.
    streams: Vec<EpisodeStream>,
    envs: Vec<Env>,
    /// Next episode round of each environment.
    rounds: Vec<u32>,
    /// The next episode of each environment that finished in this step.
    pending: Vec<Option<Episode>>,
    batch: Batch,
}

impl Shards {
    /// Creates the environments and resets each to its first episode.
    pub fn new(world: Arc<World>, cfg: ShardConfig) -> Result<Shards, SimError> {
        let n = cfg.env.agents;
        let stream = Self::new_stream(&cfg)?;
        let envs = (0..cfg.envs).map(|_| Env::new(world.clone(), cfg.env)).collect::<Result<_, _>>()?;
        let px = world.camera().pixels();
        let batch = Batch {
            depth: vec![0.0; cfg.envs * n * px],
            rgb: if cfg.rgb { vec![0; cfg.envs * n * px * 3] } else { Vec::new() },
            audio: vec![0.0; cfg.envs * n * world.hearing().map_or(0, |h| h.len())],
            rewards: vec![0.0; cfg.envs * n],
            active: vec![0; cfg.envs * n],
            dones: vec![0; cfg.envs],
            finished: Vec::with_capacity(cfg.envs),
        };
        let pending = (0..cfg.envs).map(|_| None).collect();
        let mut shards =
            Shards { cfg, world, streams: vec![stream], envs, rounds: vec![0; cfg.envs], pending, batch };
        for e in 0..cfg.envs {
            shards.start_next(e)?;
        }
        Ok(shards)
    }

    /// Environment `e`'s slices of the batch observation buffers (each
    /// buffer holds `envs` equal parts, or is empty).
    fn obs_of<'a>(
        depth: &'a mut [f32],
        rgb: &'a mut [u8],
        audio: &'a mut [f32],
        e: usize,
        envs: usize,
    ) -> ObsMut<'a> {
        fn part<T>(v: &mut [T], e: usize, envs: usize) -> &mut [T] {
            let k = v.len() / envs;
            &mut v[e * k..(e + 1) * k]
        }
        ObsMut { depth: part(depth, e, envs), rgb: part(rgb, e, envs), audio: part(audio, e, envs) }
    }

    fn start_next(&mut self, e: usize) -> Result<(), SimError> {
        let episode = self.next_episode(e)?;
        let b = &mut self.batch;
        self.envs[e].reset(&episode, Self::obs_of(&mut b.depth, &mut b.rgb, &mut b.audio, e, self.cfg.envs));
        Ok(())
    }

    fn new_stream(cfg: &ShardConfig) -> Result<EpisodeStream, SimError> {
        let spec = EpisodeSpec { agents: cfg.env.agents, ..cfg.episodes };
        Ok(EpisodeStream::limited(spec, cfg.scene_limit)?.cycling(cfg.episode_limit))
    }

    /// Draws environment `e`'s next episode of the stream.
    fn next_episode(&mut self, e: usize) -> Result<Episode, SimError> {
        next_episode(&self.cfg, &self.world, &mut self.streams[0], e, &mut self.rounds[e])
    }

    /// Steps every environment with its agents' actions (`envs × agents`),
    /// resetting those that finish, and returns the batch outputs.
    pub fn step(&mut self, actions: &[Action]) -> Result<&Batch, SimError> {
        let n = self.cfg.env.agents;
        assert_eq!(actions.len(), self.cfg.envs * n, "one action per agent of every env");
        self.batch.finished.clear();
        mark_active(&mut self.batch.active, &self.envs, n);
        let threads = self.cfg.threads;
        for_each_env(threads, self.parts(), |p| {
            let outcome = p.env.step(&actions[p.index * n..(p.index + 1) * n], p.obs, p.rewards);
            *p.done = u8::from(outcome.done());
        });
        // Episodes are drawn in environment order on this thread (the stream
        // is not shared), then the finished environments reset in parallel.
        let mut resets = 0;
        for e in 0..self.cfg.envs {
            if self.batch.dones[e] != 0 {
                self.batch.finished.push(EpisodeMetrics::of(&self.envs[e]));
                self.pending[e] = Some(self.next_episode(e)?);
                resets += 1;
            }
        }
        if resets > 0 {
            for_each_env(if resets > 1 { threads } else { 1 }, self.parts(), |p| {
                if let Some(episode) = p.pending.take() {
                    p.env.reset(&episode, p.obs);
                }
            });
        }
        Ok(&self.batch)
    }

    /// The environments cut into contiguous runs of `per` (the last may be
    /// shorter), each with its parts of the batch buffers and an episode
    /// stream of its own, to be stepped for a whole segment on a thread of
    /// its own ([`Group::step`]) with no barrier between the groups'
    /// steps. Stepping every group once is [`Shards::step`], bit for bit.
    pub fn groups(&mut self, per: usize) -> Result<Vec<Group<'_>>, SimError> {
        let per = per.clamp(1, self.cfg.envs.max(1));
        let count = self.cfg.envs.div_ceil(per);
        while self.streams.len() < count {
            self.streams.push(Self::new_stream(&self.cfg)?);
        }
        let (cfg, world) = (&self.cfg, &*self.world);
        let mut parts = Self::parts_of(&mut self.envs, &mut self.rounds, &mut self.batch, &mut self.pending);
        let groups = self.streams[..count]
            .iter_mut()
            .map(|stream| Group {
                parts: parts.split_off_front(per),
                cfg,
                world,
                stream,
                finished: Vec::new(),
            })
            .collect();
        Ok(groups)
    }

    /// Every environment with its parts of the batch buffers.
    fn parts(&mut self) -> Parts<'_> {
        Self::parts_of(&mut self.envs, &mut self.rounds, &mut self.batch, &mut self.pending)
    }

    /// [`Shards::parts`] from the fields it borrows (so that the other
    /// fields stay free).
    fn parts_of<'a>(
        envs: &'a mut [Env],
        rounds: &'a mut [u32],
        b: &'a mut Batch,
        pending: &'a mut [Option<Episode>],
    ) -> Parts<'a> {
        Parts {
            first: 0,
            envs,
            rounds,
            depth: &mut b.depth,
            rgb: &mut b.rgb,
            audio: &mut b.audio,
            rewards: &mut b.rewards,
            active: &mut b.active,
            dones: &mut b.dones,
            pending,
        }
    }

    /// The current batch outputs (observations of the current step).
    pub fn batch(&self) -> &Batch {
        &self.batch
    }

    /// The environments (read-only; privileged policies such as the oracle
    /// read their goal fields).
    pub fn envs(&self) -> &[Env] {
        &self.envs
    }

    /// The configuration.
    pub fn config(&self) -> &ShardConfig {
        &self.cfg
    }
}

/// Environment `e`'s next episode of the stream (episode ids `g, g + total,
/// g + 2·total, …` for global index `g`), counting its round.
fn next_episode(
    cfg: &ShardConfig,
    world: &World,
    stream: &mut EpisodeStream,
    e: usize,
    round: &mut u32,
) -> Result<Episode, SimError> {
    let id = (cfg.first_env + e + *round as usize * cfg.total_envs) as u32;
    *round += 1;
    stream.episode(world.store(), id)
}

/// Cuts the front `k` of `len` equal parts off `v` (the whole of `v` holds
/// `len` parts of equal size, or is empty).
fn cut<'b, T>(v: &mut &'b mut [T], k: usize, len: usize) -> &'b mut [T] {
    let per = v.len().checked_div(len).unwrap_or(0);
    let (front, back) = std::mem::take(v).split_at_mut(k * per);
    *v = back;
    front
}

/// A contiguous run of a batch's environments that steps on its own (see
/// [`Shards::groups`]): its parts of the batch buffers hold its environments'
/// observations and last-step outputs, laid out as the batch's.
pub struct Group<'a> {
    parts: Parts<'a>,
    cfg: &'a ShardConfig,
    world: &'a World,
    stream: &'a mut EpisodeStream,
    finished: Vec<EpisodeMetrics>,
}

impl Group<'_> {
    /// Index of the group's first environment in the batch.
    pub fn first(&self) -> usize {
        self.parts.first
    }

    /// Environments in the group.
    pub fn len(&self) -> usize {
        self.parts.envs.len()
    }

    /// Whether the group has no environment.
    pub fn is_empty(&self) -> bool {
        self.parts.envs.is_empty()
    }

    /// The group's environments.
    pub fn envs(&self) -> &[Env] {
        self.parts.envs
    }

    /// The current depth and audio observations of the group's agents.
    pub fn obs(&self) -> (&[f32], &[f32]) {
        (self.parts.depth, self.parts.audio)
    }

    /// Rewards of the last step, one per agent.
    pub fn rewards(&self) -> &[f32] {
        self.parts.rewards
    }

    /// 1 where the agent acted in the last step, one per agent.
    pub fn active(&self) -> &[u8] {
        self.parts.active
    }

    /// 1 where the environment's episode ended in the last step.
    pub fn dones(&self) -> &[u8] {
        self.parts.dones
    }

    /// Metrics of the episodes that ended in the last step, in environment
    /// order.
    pub fn finished(&self) -> &[EpisodeMetrics] {
        &self.finished
    }

    /// [`Shards::step`] for the group's environments alone, on this thread:
    /// `actions` holds one per agent of the group.
    pub fn step(&mut self, actions: &[Action]) -> Result<(), SimError> {
        let n = self.cfg.env.agents;
        let p = &mut self.parts;
        let k = p.envs.len();
        assert_eq!(actions.len(), k * n, "one action per agent of every env of the group");
        self.finished.clear();
        mark_active(p.active, p.envs, n);
        for j in 0..k {
            let obs = Shards::obs_of(p.depth, p.rgb, p.audio, j, k);
            let outcome =
                p.envs[j].step(&actions[j * n..(j + 1) * n], obs, &mut p.rewards[j * n..(j + 1) * n]);
            p.dones[j] = u8::from(outcome.done());
        }
        for j in 0..k {
            if p.dones[j] != 0 {
                self.finished.push(EpisodeMetrics::of(&p.envs[j]));
                let episode = next_episode(self.cfg, self.world, self.stream, p.first + j, &mut p.rounds[j])?;
                p.envs[j].reset(&episode, Shards::obs_of(p.depth, p.rgb, p.audio, j, k));
            }
        }
        Ok(())
    }
}

/// Sets each agent's flag to 1 where it is not frozen (it acts in the step
/// about to be taken), else 0.
fn mark_active(active: &mut [u8], envs: &[Env], agents: usize) {
    for (flags, env) in active.chunks_mut(agents).zip(envs) {
        for (flag, agent) in flags.iter_mut().zip(env.agents()) {
            *flag = u8::from(!agent.frozen);
        }
    }
}

/// One environment and its slices of the batch buffers.
struct EnvSlot<'a> {
    index: usize,
    env: &'a mut Env,
    obs: ObsMut<'a>,
    rewards: &'a mut [f32],
    done: &'a mut u8,
    pending: &'a mut Option<Episode>,
}

/// A contiguous run of environments starting at `first`, with their parts of
/// the batch buffers (each buffer holds equal parts per environment, or is
/// empty).
struct Parts<'a> {
    first: usize,
    envs: &'a mut [Env],
    /// Episode rounds (how many each environment has drawn).
    rounds: &'a mut [u32],
    depth: &'a mut [f32],
    rgb: &'a mut [u8],
    audio: &'a mut [f32],
    rewards: &'a mut [f32],
    active: &'a mut [u8],
    dones: &'a mut [u8],
    /// [`Shards::step`]'s episodes drawn for the environments that finished.
    pending: &'a mut [Option<Episode>],
}

impl<'a> Parts<'a> {
    /// Cuts off the first `k` environments (all there are if fewer).
    fn split_off_front(&mut self, k: usize) -> Parts<'a> {
        let envs = self.envs.len();
        let k = k.min(envs);
        let front = Parts {
            first: self.first,
            rounds: cut(&mut self.rounds, k, envs),
            depth: cut(&mut self.depth, k, envs),
            rgb: cut(&mut self.rgb, k, envs),
            audio: cut(&mut self.audio, k, envs),
            rewards: cut(&mut self.rewards, k, envs),
            active: cut(&mut self.active, k, envs),
            dones: cut(&mut self.dones, k, envs),
            pending: cut(&mut self.pending, k, envs),
            envs: cut(&mut self.envs, k, envs),
        };
        self.first += k;
        front
    }

    /// Calls `f` on each environment in order.
    fn run(mut self, f: &(impl Fn(EnvSlot<'_>) + Sync)) {
        while !self.envs.is_empty() {
            let one = self.split_off_front(1);
            f(EnvSlot {
                index: one.first,
                env: &mut one.envs[0],
                obs: ObsMut { depth: one.depth, rgb: one.rgb, audio: one.audio },
                rewards: one.rewards,
                done: &mut one.dones[0],
                pending: &mut one.pending[0],
            });
        }
    }
}

/// Runs `f` on every environment of `parts` on `threads` threads (the calling
/// thread is one): each takes the next environment not yet taken, so a thread
/// that meets a slow step (an uncached observation costs about a millisecond of
/// impulse response and spectrogram, a cached one a few µs) does not hold the others
/// idle behind a fixed share. Environments are independent, so which thread
/// steps one changes nothing in the results.
fn for_each_env(threads: usize, mut parts: Parts<'_>, f: impl Fn(EnvSlot<'_>) + Sync) {
    let envs = parts.envs.len();
    let threads = threads.clamp(1, envs.max(1));
    if threads == 1 {
        return parts.run(&f);
    }
    let mut queue = Vec::with_capacity(envs);
    while !parts.envs.is_empty() {
        queue.push(parts.split_off_front(1));
    }
    let queue = std::sync::Mutex::new(queue.into_iter());
    let work = || loop {
        // The lock is held only to take the next environment.
        let next = queue.lock().unwrap_or_else(|e| e.into_inner()).next();
        match next {
            Some(one) => one.run(&f),
            None => break,
        }
    };
    std::thread::scope(|s| {
        for _ in 1..threads {
            s.spawn(work);
        }
        work();
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use mastavn_sim::episode::EpisodeSet;
    use mastavn_sim::{Camera, Observations, SceneSet, Sounds, Split};

    fn config(envs: usize, first_env: usize, total_envs: usize) -> ShardConfig {
        ShardConfig {
            envs,
            first_env,
            total_envs,
            env: EnvConfig { agents: 2, ..EnvConfig::default() },
            episodes: EpisodeSpec {
                set: SceneSet::ReplicaLike,
                split: Split::Train,
                sounds: Sounds::Heard,
                seed: 9,
                agents: 2,
            },
            rgb: false,
            scene_limit: 0,
            episode_limit: 0,
            threads: 1,
        }
    }

    fn oracle_actions(shards: &Shards, out: &mut Vec<Action>) {
        out.clear();
        for env in shards.envs() {
            for a in env.agents() {
                out.push(env.goal().best_action(env.scene(), a.pose));
            }
        }
    }

    /// Stepping every group of a batch once is one [`Shards::step`] of the
    /// batch, bit for bit: observations, rewards, activity, ends and the
    /// episodes drawn after them, with an uneven cut (2 + 1 environments),
    /// RGB on, and wrong STOPs that freeze agents and end episodes early.
    #[test]
    fn stepping_every_group_once_is_one_step_of_the_batch() {
        let world = World::new(SceneSet::ReplicaLike, Camera::default()).unwrap();
        let cfg = ShardConfig { rgb: true, ..config(3, 0, 3) };
        let n = cfg.env.agents;
        let mut whole = Shards::new(world.clone(), cfg).unwrap();
        let mut grouped = Shards::new(world, cfg).unwrap();
        let mut actions = Vec::new();
        let (mut ended, mut frozen) = (0, 0);
        for step in 0..400 {
            oracle_actions(&whole, &mut actions);
            for (i, a) in actions.iter_mut().enumerate() {
                if (step * 5 + i) % 37 == 0 {
                    *a = Action::Stop;
                }
            }
            let mut finished = Vec::new();
            for mut g in grouped.groups(2).unwrap() {
                let (first, k) = (g.first(), g.len());
                g.step(&actions[first * n..(first + k) * n]).unwrap();
                assert_eq!(g.dones().iter().map(|&d| d as usize).sum::<usize>(), g.finished().len());
                finished.extend(g.finished().iter().cloned());
            }
            let b = whole.step(&actions).unwrap();
            let g = grouped.batch();
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&g.depth), bits(&b.depth), "step {step}");
            assert_eq!(g.rgb, b.rgb);
            assert_eq!(bits(&g.audio), bits(&b.audio));
            assert_eq!(bits(&g.rewards), bits(&b.rewards));
            assert_eq!((&g.active, &g.dones), (&b.active, &b.dones));
            assert_eq!(finished, b.finished);
            ended += b.finished.len();
            frozen += b.active.iter().filter(|&&a| a == 0).count();
        }
        assert!(ended >= 6 && frozen > 0, "{ended} episodes ended, {frozen} frozen agent-steps");
    }

    /// Oracle play through the shards: every episode succeeds, episodes are
    /// the stream's ids in the documented order, and observations equal a
    /// standalone environment's.
    #[test]
    fn shards_play_the_stream_in_order_and_match_single_envs() {
        let world = World::new(SceneSet::ReplicaLike, Camera::default()).unwrap();
        let cfg = config(3, 0, 3);
        let mut shards = Shards::new(world.clone(), cfg).unwrap();
        let eps = EpisodeSet::generate(world.store(), cfg.episodes, 9).unwrap();
        // Env 1 starts on episode 1: compare its first observation.
        let mut single = Env::new(world.clone(), cfg.env).unwrap();
        let mut obs = Observations::new(&world, 2, false);
        single.reset(&eps.episodes[1], obs.view_mut());
        let per_env = 2 * world.camera().pixels();
        assert_eq!(&shards.batch().depth[per_env..2 * per_env], &obs.depth[..]);

        let mut actions = Vec::new();
        let mut done_ids = Vec::new();
        for _ in 0..2000 {
            oracle_actions(&shards, &mut actions);
            let b = shards.step(&actions).unwrap();
            for m in &b.finished {
                assert!(m.success && m.spl == 1.0 && m.sna == 1.0);
                done_ids.push(m.episode);
            }
            assert_eq!(b.dones.iter().map(|&d| d as usize).sum::<usize>(), b.finished.len());
            if done_ids.len() >= 9 {
                break;
            }
        }
        // Environment e plays e, e + 3, e + 6, … in that order.
        for e in 0..3u32 {
            let played: Vec<u32> = done_ids.iter().copied().filter(|id| id % 3 == e).collect();
            let expect: Vec<u32> = (0..played.len() as u32).map(|k| e + 3 * k).collect();
            assert_eq!(played, expect);
        }
    }

    #[test]
    fn frozen_agents_are_marked_inactive() {
        let world = World::new(SceneSet::ReplicaLike, Camera::default()).unwrap();
        let mut shards = Shards::new(world, config(1, 0, 1)).unwrap();
        // Agent 0 stops off the target (starts are ≥ 4 steps away); agent 1 turns.
        shards.step(&[Action::Stop, Action::TurnLeft]).unwrap();
        let b = shards.step(&[Action::MoveForward, Action::TurnLeft]).unwrap();
        assert_eq!(b.active, vec![0, 1]);
        assert_eq!(b.rewards[0], 0.0);
    }

    #[test]
    fn bad_team_size_is_an_error() {
        let world = World::new(SceneSet::ReplicaLike, Camera::default()).unwrap();
        let mut cfg = config(1, 0, 1);
        cfg.env.agents = 9;
        assert!(matches!(Shards::new(world, cfg), Err(SimError::AgentCount(9))));
    }
}
