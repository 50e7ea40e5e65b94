//! The multi-agent navigation environment.
//!
//! N agents share a scene and a target. Each step every agent that is not
//! **frozen** acts; an agent that calls STOP away from the target is frozen
//! for the rest of the episode. The episode ends when an agent calls STOP on
//! the target (success), when every agent is frozen, or at the step limit.
//!
//! Reward per agent and step: minus `time_penalty` per action taken, plus
//! `distance_scale` × (decrease of its geodesic distance in grid steps), plus
//! `success` when the episode succeeds (to every agent by default, or only to
//! those that stopped on the target).
//!
//! `reset` and `step` write observations into caller-owned [`Observations`]
//! and rewards into a caller-owned slice; after the first reset in a scene
//! nothing is allocated per step.

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::episode::{check_agents, Episode};
use crate::error::SimError;
use crate::hearing::Emission;
use crate::nav::{Action, GoalField, Pose};
use crate::scene::{Scene, NO_NODE};
use crate::world::World;

/// Reward shaping.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RewardConfig {
    /// Penalty per action taken.
    pub time_penalty: f32,
    /// Reward per grid step of geodesic progress (negative when moving away).
    pub distance_scale: f32,
    /// Reward when the episode succeeds.
    pub success: f32,
    /// Give the success reward to every agent (team reward) rather than
    /// only to the agents that stopped on the target.
    pub team_success: bool,
}

impl Default for RewardConfig {
    fn default() -> Self {
        RewardConfig { time_penalty: 0.01, distance_scale: 0.25, success: 10.0, team_success: true }
    }
}

/// Environment settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvConfig {
    /// Agents per episode (1..=8).
    pub agents: usize,
    /// Step limit per episode.
    pub max_steps: u32,
    /// Reward shaping.
    pub reward: RewardConfig,
}

impl Default for EnvConfig {
    fn default() -> Self {
        EnvConfig { agents: 2, max_steps: 500, reward: RewardConfig::default() }
    }
}

/// Per-agent observation buffers, agent-major. Empty buffers are not
/// written (blind policies need none).
#[derive(Clone, Debug, Default)]
pub struct Observations {
    /// Normalised depth, `agents × rows × cols`.
    pub depth: Vec<f32>,
    /// RGB, `agents × rows × cols × 3`.
    pub rgb: Vec<u8>,
    /// Audio spectrograms, `agents × (the hearing's shape)`.
    pub audio: Vec<f32>,
}

impl Observations {
    /// Buffers for `agents` agents of `world` (RGB only when asked).
    pub fn new(world: &World, agents: usize, rgb: bool) -> Self {
        let px = world.camera().pixels();
        let audio = world.hearing().map_or(0, |h| h.len());
        Observations {
            depth: vec![0.0; agents * px],
            rgb: if rgb { vec![0; agents * px * 3] } else { Vec::new() },
            audio: vec![0.0; agents * audio],
        }
    }

    /// No buffers: nothing is rendered.
    pub fn none() -> Self {
        Observations::default()
    }

    /// The buffers as the environment writes them.
    pub fn view_mut(&mut self) -> ObsMut<'_> {
        ObsMut { depth: &mut self.depth, rgb: &mut self.rgb, audio: &mut self.audio }
    }
}

/// Where an environment writes one step's observations: per-agent buffers,
/// agent-major, possibly slices of a larger batch. Empty slices are skipped.
pub struct ObsMut<'a> {
    /// Normalised depth, `agents × rows × cols`, or empty.
    pub depth: &'a mut [f32],
    /// RGB, `agents × rows × cols × 3`, or empty.
    pub rgb: &'a mut [u8],
    /// Audio, `agents × (the hearing's shape)`, or empty.
    pub audio: &'a mut [f32],
}

/// State of one agent in the current episode.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AgentState {
    /// Current pose.
    pub pose: Pose,
    /// Called STOP away from the target; acts no more.
    pub frozen: bool,
    /// Called STOP on the target.
    pub succeeded: bool,
    /// Step (1-based) at which it called STOP.
    pub stop_step: Option<u32>,
    /// Actions taken (the STOP included).
    pub actions: u32,
    /// Successful forward moves (path length in grid steps).
    pub moves: u32,
    /// Blocked forward moves.
    pub collisions: u32,
    /// Geodesic start distance in grid steps.
    pub start_distance: u16,
    /// Fewest actions along a shortest path from the start (n* of SNA).
    pub optimal_actions: u32,
}

/// How an episode stands.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    /// Still going.
    Running,
    /// Agent `agent` stopped on the target (the lowest index when several
    /// did in the same step).
    Success {
        /// The agent that finished first.
        agent: usize,
    },
    /// Every agent stopped away from the target.
    AllStopped,
    /// The step limit was reached.
    StepLimit,
}

impl Outcome {
    /// Whether the episode is over.
    pub fn done(self) -> bool {
        self != Outcome::Running
    }
}

/// One environment: a team of agents in one scene at a time.
pub struct Env {
    world: Arc<World>,
    cfg: EnvConfig,
    scene_index: usize,
    scene: Arc<Scene>,
    episode_id: u32,
    sound: u32,
    field: GoalField,
    agents: Vec<AgentState>,
    steps: u32,
    outcome: Outcome,
}

impl Env {
    /// A new environment; call [`Env::reset`] before stepping.
    pub fn new(world: Arc<World>, cfg: EnvConfig) -> Result<Env, SimError> {
        check_agents(cfg.agents)?;
        let scene = world.scene(0).clone();
        Ok(Env {
            world,
            cfg,
            scene_index: 0,
            scene,
            episode_id: 0,
            sound: 0,
            field: GoalField::default(),
            agents: Vec::with_capacity(cfg.agents),
            steps: 0,
            outcome: Outcome::StepLimit,
        })
    }

    /// Starts `episode` and writes the first observations.
    ///
    /// # Panics
    /// If the episode has a different number of agents than the config
    /// (episode sets are validated when loaded).
    pub fn reset(&mut self, episode: &Episode, obs: ObsMut<'_>) {
        assert_eq!(
            episode.starts.len(),
            self.cfg.agents,
            "episode {} has {} agents, env has {}",
            episode.id,
            episode.starts.len(),
            self.cfg.agents
        );
        if self.scene_index != episode.scene_index
            || !Arc::ptr_eq(&self.scene, self.world.scene(episode.scene_index))
        {
            self.scene_index = episode.scene_index;
            self.scene = self.world.scene(episode.scene_index).clone();
        }
        self.episode_id = episode.id;
        self.sound = episode.sound;
        self.field.compute(&self.scene, episode.target);
        self.agents.clear();
        for &pose in &episode.starts {
            self.agents.push(AgentState {
                pose,
                frozen: false,
                succeeded: false,
                stop_step: None,
                actions: 0,
                moves: 0,
                collisions: 0,
                start_distance: self.field.distance(pose.node),
                optimal_actions: self.field.optimal_actions(pose),
            });
        }
        self.steps = 0;
        self.outcome = Outcome::Running;
        self.observe(obs);
    }

    /// Applies one action per agent (ignored for frozen agents), writes each
    /// agent's reward and the new observations, and returns the outcome.
    ///
    /// # Panics
    /// If the episode is over, or the slices do not have one entry per agent.
    pub fn step(&mut self, actions: &[Action], obs: ObsMut<'_>, rewards: &mut [f32]) -> Outcome {
        assert!(!self.outcome.done(), "step after the episode ended; call reset");
        assert_eq!(actions.len(), self.agents.len(), "one action per agent");
        assert_eq!(rewards.len(), self.agents.len(), "one reward per agent");
        self.steps += 1;
        let r = self.cfg.reward;
        let mut first_success = None;
        for (i, (agent, &action)) in self.agents.iter_mut().zip(actions).enumerate() {
            rewards[i] = 0.0;
            if agent.frozen {
                continue;
            }
            agent.actions += 1;
            rewards[i] = -r.time_penalty;
            match action {
                Action::Stop => {
                    agent.stop_step = Some(self.steps);
                    if agent.pose.node == self.field.target() {
                        agent.succeeded = true;
                        first_success.get_or_insert(i);
                    } else {
                        agent.frozen = true;
                    }
                }
                Action::MoveForward => {
                    let next = self.scene.neighbour(agent.pose.node, agent.pose.heading);
                    if next == NO_NODE {
                        agent.collisions += 1;
                    } else {
                        let before = self.field.distance(agent.pose.node) as f32;
                        let after = self.field.distance(next) as f32;
                        agent.pose.node = next;
                        agent.moves += 1;
                        rewards[i] += r.distance_scale * (before - after);
                    }
                }
                Action::TurnLeft => agent.pose.heading = agent.pose.heading.left(),
                Action::TurnRight => agent.pose.heading = agent.pose.heading.right(),
            }
        }
        self.outcome = if let Some(agent) = first_success {
            for (i, a) in self.agents.iter().enumerate() {
                if r.team_success || a.succeeded {
                    rewards[i] += r.success;
                }
            }
            Outcome::Success { agent }
        } else if self.agents.iter().all(|a| a.frozen) {
            Outcome::AllStopped
        } else if self.steps >= self.cfg.max_steps {
            Outcome::StepLimit
        } else {
            Outcome::Running
        };
        self.observe(obs);
        self.outcome
    }

    fn observe(&self, obs: ObsMut<'_>) {
        let views = self.world.views(self.scene_index);
        let px = self.world.camera().pixels();
        if !obs.depth.is_empty() {
            for (a, out) in self.agents.iter().zip(obs.depth.chunks_exact_mut(px)) {
                views.depth_into(&self.scene, a.pose, out);
            }
        }
        if !obs.rgb.is_empty() {
            for (a, out) in self.agents.iter().zip(obs.rgb.chunks_exact_mut(px * 3)) {
                views.rgb_into(&self.scene, a.pose, out);
            }
        }
        if !obs.audio.is_empty() {
            let hearing = self.world.hearing().expect("audio buffers need a world that hears");
            let emission = Emission {
                scene_index: self.scene_index,
                scene: &self.scene,
                source: self.field.target(),
                sound: self.sound,
                step: self.steps,
            };
            for (a, out) in self.agents.iter().zip(obs.audio.chunks_exact_mut(hearing.len())) {
                hearing.hear(&emission, a.pose, out);
            }
        }
    }

    /// The configuration.
    pub fn config(&self) -> &EnvConfig {
        &self.cfg
    }

    /// The current scene.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// Index of the current scene in its set.
    pub fn scene_index(&self) -> usize {
        self.scene_index
    }

    /// The current episode's id.
    pub fn episode_id(&self) -> u32 {
        self.episode_id
    }

    /// The sound of the current episode.
    pub fn sound(&self) -> u32 {
        self.sound
    }

    /// Distances to the current target (privileged; for the oracle and metrics).
    pub fn goal(&self) -> &GoalField {
        &self.field
    }

    /// Agent states.
    pub fn agents(&self) -> &[AgentState] {
        &self.agents
    }

    /// Steps taken in this episode.
    pub fn steps(&self) -> u32 {
        self.steps
    }

    /// How the episode stands.
    pub fn outcome(&self) -> Outcome {
        self.outcome
    }

    /// The shared world.
    pub fn world(&self) -> &Arc<World> {
        &self.world
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixtures::box_room;
    use crate::metrics::EpisodeMetrics;
    use crate::nav::Heading;
    use crate::set::{SceneSet, SceneStore};
    use crate::vision::Camera;
    use Action::*;

    const EAST: usize = 3;
    const WEST: usize = 1;

    fn world() -> Arc<World> {
        let store = SceneStore::with_scenes(SceneSet::ReplicaLike, vec![box_room()]);
        World::from_store(store, Camera::default()).unwrap()
    }

    fn episode(world: &World, target: (u32, u32), starts: &[((u32, u32), usize)]) -> Episode {
        let s = world.scene(0);
        let node = |(x, y)| s.cell_node(x, y).unwrap();
        Episode {
            id: 0,
            scene: s.name.clone(),
            scene_index: 0,
            target: node(target),
            sound: 0,
            starts: starts
                .iter()
                .map(|&(c, h)| Pose { node: node(c), heading: Heading::from_index(h) })
                .collect(),
            start_distances: vec![0; starts.len()],
        }
    }

    fn run(env: &mut Env, obs: &mut Observations, actions: &[&[Action]]) -> Vec<Vec<f32>> {
        let mut out = Vec::new();
        for a in actions {
            let mut r = vec![0.0; a.len()];
            env.step(a, obs.view_mut(), &mut r);
            out.push(r);
        }
        out
    }

    fn close(a: &[Vec<f32>], b: &[&[f32]]) {
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(b) {
            for (p, q) in x.iter().zip(y.iter()) {
                assert!((p - q).abs() < 1e-6, "{a:?} vs {b:?}");
            }
        }
    }

    #[test]
    fn reward_on_a_straight_walk_to_the_target() {
        let w = world();
        let mut env = Env::new(w.clone(), EnvConfig { agents: 1, ..EnvConfig::default() }).unwrap();
        let mut obs = Observations::new(&w, 1, false);
        // Start (1,1) facing east; target (5,1): 4 steps away.
        env.reset(&episode(&w, (5, 1), &[((1, 1), EAST)]), obs.view_mut());
        let r = run(
            &mut env,
            &mut obs,
            &[&[TurnLeft], &[TurnRight], &[MoveForward], &[MoveForward], &[MoveForward], &[MoveForward]],
        );
        // Turns cost the time penalty; each step closer earns 0.25.
        close(&r, &[&[-0.01], &[-0.01], &[0.24], &[0.24], &[0.24], &[0.24]]);
        let mut last = [0.0];
        assert_eq!(env.step(&[Stop], obs.view_mut(), &mut last), Outcome::Success { agent: 0 });
        assert!((last[0] - 9.99).abs() < 1e-6);
        let m = EpisodeMetrics::of(&env);
        assert!(m.success);
        assert_eq!(m.spl, 1.0);
        // n* = 4 moves + 0 turns + STOP = 5; 7 actions were taken.
        assert!((m.sna - 5.0 / 7.0).abs() < 1e-12);
    }

    #[test]
    fn moving_away_costs_the_same_and_collisions_stay() {
        let w = world();
        let mut env = Env::new(w.clone(), EnvConfig { agents: 1, ..EnvConfig::default() }).unwrap();
        let mut obs = Observations::none();
        env.reset(&episode(&w, (5, 1), &[((1, 1), WEST)]), obs.view_mut());
        let r = run(&mut env, &mut obs, &[&[MoveForward], &[MoveForward]]);
        // Away from the target: −0.01 − 0.25; then the west wall: a collision.
        close(&r, &[&[-0.26], &[-0.01]]);
        let a = env.agents()[0];
        assert_eq!((a.moves, a.collisions, a.actions), (1, 1, 2));
        assert_eq!(env.scene().node_cell(a.pose.node), (0, 1));
    }

    #[test]
    fn wrong_stop_freezes_and_team_shares_success() {
        let w = world();
        for team in [true, false] {
            let cfg = EnvConfig {
                agents: 2,
                reward: RewardConfig { team_success: team, ..RewardConfig::default() },
                ..EnvConfig::default()
            };
            let mut env = Env::new(w.clone(), cfg).unwrap();
            let mut obs = Observations::new(&w, 2, true);
            env.reset(&episode(&w, (3, 1), &[((0, 3), EAST), ((2, 1), EAST)]), obs.view_mut());
            // Agent 0 stops in the wrong place and is frozen; its later
            // actions are ignored and earn nothing.
            let mut r = [0.0; 2];
            assert_eq!(env.step(&[Stop, TurnLeft], obs.view_mut(), &mut r), Outcome::Running);
            close(&[r.to_vec()], &[&[-0.01, -0.01]]);
            assert!(env.agents()[0].frozen);
            assert_eq!(env.step(&[MoveForward, TurnRight], obs.view_mut(), &mut r), Outcome::Running);
            close(&[r.to_vec()], &[&[0.0, -0.01]]);
            assert_eq!(env.agents()[0].actions, 1);
            assert_eq!(env.step(&[MoveForward, MoveForward], obs.view_mut(), &mut r), Outcome::Running);
            close(&[r.to_vec()], &[&[0.0, 0.24]]);
            let out = env.step(&[MoveForward, Stop], obs.view_mut(), &mut r);
            assert_eq!(out, Outcome::Success { agent: 1 });
            let expect0 = if team { 10.0 } else { 0.0 };
            close(&[r.to_vec()], &[&[expect0, 9.99]]);
            let m = EpisodeMetrics::of(&env);
            assert_eq!((m.agent, m.success), (1, true));
        }
    }

    #[test]
    fn all_frozen_and_step_limit_end_the_episode() {
        let w = world();
        let mut env = Env::new(w.clone(), EnvConfig { agents: 2, ..EnvConfig::default() }).unwrap();
        let mut obs = Observations::none();
        let ep = episode(&w, (5, 3), &[((0, 0), EAST), ((1, 0), EAST)]);
        env.reset(&ep, obs.view_mut());
        let mut r = [0.0; 2];
        assert_eq!(env.step(&[Stop, Stop], obs.view_mut(), &mut r), Outcome::AllStopped);
        let m = EpisodeMetrics::of(&env);
        assert!(!m.success && m.spl == 0.0 && m.sna == 0.0);
        // Agent 1 ended closer: (1,0) is 4 + 3 = 7 steps from (5,3), i.e. 3.5 m.
        assert_eq!((m.agent, m.distance_to_goal), (1, 3.5));

        let mut env =
            Env::new(w.clone(), EnvConfig { agents: 2, max_steps: 3, ..EnvConfig::default() }).unwrap();
        env.reset(&ep, obs.view_mut());
        let turn = [TurnLeft, TurnLeft];
        assert_eq!(env.step(&turn, obs.view_mut(), &mut r), Outcome::Running);
        assert_eq!(env.step(&turn, obs.view_mut(), &mut r), Outcome::Running);
        assert_eq!(env.step(&turn, obs.view_mut(), &mut r), Outcome::StepLimit);
    }

    #[test]
    fn observations_follow_the_agents() {
        let w = world();
        let mut env = Env::new(w.clone(), EnvConfig { agents: 2, ..EnvConfig::default() }).unwrap();
        let mut obs = Observations::new(&w, 2, true);
        env.reset(&episode(&w, (5, 3), &[((1, 1), EAST), ((1, 1), WEST)]), obs.view_mut());
        let px = w.camera().pixels();
        // Facing east there is 2.25 m of room ahead; facing west, 0.75 m.
        let centre = (w.camera().height as usize / 2) * w.camera().width as usize + 32;
        assert!((obs.depth[centre] - 0.225).abs() < 1e-4, "{}", obs.depth[centre]);
        assert!((obs.depth[px + centre] - 0.075).abs() < 1e-4, "{}", obs.depth[px + centre]);
        assert_eq!(obs.rgb.len(), 2 * px * 3);
    }
}
