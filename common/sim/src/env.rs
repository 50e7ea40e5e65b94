//! The multi-agent navigation environment (SPEC §2).
//!
//! N agents share a scene and a target. Each step every agent that is not
//! **frozen** acts; an agent that calls STOP away from the target is frozen
//! for the rest of the episode. The episode ends when an agent calls STOP on
//! the target (success), when every agent is frozen, or at the step limit.
//!
//! Reward per agent and step: −`time_penalty` per action taken,
//! + `distance_scale` × (decrease of its geodesic distance in grid steps),
//! + `success` when the episode succeeds (to every agent by default, or only
//! to those that stopped on the target).
//!
//! `reset` and `step` write observations into caller-owned [`Observations`]
//! and rewards into a caller-owned slice; after the first reset in a scene
//! nothing is allocated per step.

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::episode::{check_agents, Episode};
use crate::error::SimError;
use crate::nav::{Action, GoalField, Pose};
use crate::scene::{Scene, NO_NODE};
use crate::world::World;

/// Reward shaping.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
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
        RewardConfig {
            time_penalty: 0.01,
            distance_scale: 0.25,
            success: 10.0,
            team_success: true,
        }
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
        EnvConfig {
            agents: 2,
            max_steps: 500,
            reward: RewardConfig::default(),
        }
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
}

impl Observations {
    /// Buffers for `agents` agents of `world` (RGB only when asked).
    pub fn new(world: &World, agents: usize, rgb: bool) -> Self {
        let px = world.camera().pixels();
        Observations {
            depth: vec![0.0; agents * px],
            rgb: if rgb {
                vec![0; agents * px * 3]
            } else {
                Vec::new()
            },
        }
    }

    /// No buffers: nothing is rendered.
    pub fn none() -> Self {
        Observations::default()
    }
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
    pub fn reset(&mut self, episode: &Episode, obs: &mut Observations) {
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
    pub fn step(
        &mut self,
        actions: &[Action],
        obs: &mut Observations,
        rewards: &mut [f32],
    ) -> Outcome {
        assert!(
            !self.outcome.done(),
            "step after the episode ended; call reset"
        );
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

    fn observe(&self, obs: &mut Observations) {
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
