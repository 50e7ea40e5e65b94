//! Episode sets.
//!
//! An **episode** fixes a scene, a target node, the sound the target emits
//! and a start pose per agent. Sets are deterministic per (scene set, split,
//! sound split, seed, agents): episode `i` is drawn from its own seed, so the
//! first `k` episodes of a longer set are the `k` episodes of a shorter one.
//! Scenes of the split are used in turn (episode `i` in scene `i mod n`).
//!
//! Start rules: every start is at geodesic distance ≥ 4 grid steps
//! from the target, starts are distinct nodes, and for at least one agent the
//! geodesic/euclidean ratio is ≥ 1.1, so no episode is a straight walk.

use std::path::Path;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::error::SimError;
use crate::nav::{GoalField, Heading, Pose};
use crate::rng::{seed_from, Random, Rng};
use crate::set::{SceneSet, SceneStore, Split};

/// Number of sounds in the library.
pub const NUM_SOUNDS: u32 = 102;
/// Sound ids of each split: 73 train, 11 val, 18 test.
pub const SOUND_SPLITS: [(Split, std::ops::Range<u32>); 3] =
    [(Split::Train, 0..73), (Split::Val, 73..84), (Split::Test, 84..102)];

/// Minimum start distance to the target in grid steps.
pub const MIN_START_DISTANCE: u16 = 4;
/// Minimum geodesic/euclidean ratio, for at least one agent.
pub const MIN_DISTANCE_RATIO: f32 = 1.1;
/// Most agents a team may have.
pub const MAX_AGENTS: usize = 8;

/// Which sounds an episode set uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Sounds {
    /// The training sounds (in unseen scenes for val/test).
    Heard,
    /// Sounds held out from training: the val sounds on `val`, the test
    /// sounds on `test`.
    Unheard,
}

impl Sounds {
    /// The lowercase name.
    pub fn name(self) -> &'static str {
        match self {
            Sounds::Heard => "heard",
            Sounds::Unheard => "unheard",
        }
    }

    /// The sound ids this choice draws from on `split`.
    pub fn pool(self, split: Split) -> Result<std::ops::Range<u32>, SimError> {
        let of = |s: Split| SOUND_SPLITS.iter().find(|(t, _)| *t == s).expect("all splits").1.clone();
        match (self, split) {
            (Sounds::Heard, _) => Ok(of(Split::Train)),
            (Sounds::Unheard, Split::Train) => Err(SimError::UnheardOnTrain),
            (Sounds::Unheard, s) => Ok(of(s)),
        }
    }
}

impl FromStr for Sounds {
    type Err = SimError;
    fn from_str(s: &str) -> Result<Self, SimError> {
        match s {
            "heard" => Ok(Sounds::Heard),
            "unheard" => Ok(Sounds::Unheard),
            _ => Err(SimError::UnknownSounds(s.to_string())),
        }
    }
}

/// One episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Episode {
    /// Index within its set.
    pub id: u32,
    /// Scene name.
    pub scene: String,
    /// Scene index within the set.
    pub scene_index: usize,
    /// Target grid node (where the sound is).
    pub target: u32,
    /// Sound id.
    pub sound: u32,
    /// Start pose of each agent.
    pub starts: Vec<Pose>,
    /// Geodesic start distance of each agent in grid steps.
    pub start_distances: Vec<u16>,
}

/// What identifies an episode set.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct EpisodeSpec {
    /// Scene set.
    pub set: SceneSet,
    /// Split of the scenes.
    pub split: Split,
    /// Sounds used.
    pub sounds: Sounds,
    /// Seed.
    pub seed: u64,
    /// Agents per episode.
    pub agents: usize,
}

/// A set of episodes with the spec that made it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EpisodeSet {
    /// How the episodes were drawn.
    pub spec: EpisodeSpec,
    /// The episodes.
    pub episodes: Vec<Episode>,
}

/// Checks a team size.
pub fn check_agents(agents: usize) -> Result<(), SimError> {
    if agents == 0 || agents > MAX_AGENTS {
        return Err(SimError::AgentCount(agents));
    }
    Ok(())
}

impl EpisodeSet {
    /// Draws `count` episodes.
    pub fn generate(store: &SceneStore, spec: EpisodeSpec, count: usize) -> Result<Self, SimError> {
        let mut stream = EpisodeStream::new(spec)?;
        let episodes = (0..count as u32).map(|id| stream.episode(store, id)).collect::<Result<_, _>>()?;
        Ok(EpisodeSet { spec, episodes })
    }

    /// Writes the set as pretty JSON.
    pub fn save(&self, path: &Path) -> Result<(), SimError> {
        let json = serde_json::to_string_pretty(self).expect("episodes serialise");
        std::fs::write(path, json).map_err(|cause| SimError::Write { path: path.to_path_buf(), cause })
    }

    /// Reads a set written by [`EpisodeSet::save`], checking every episode
    /// against its scenes.
    pub fn load(path: &Path, store_for: impl Fn(SceneSet) -> SceneStore) -> Result<Self, SimError> {
        let bad = |reason: String| SimError::BadEpisodes { path: path.to_path_buf(), reason };
        let text = std::fs::read_to_string(path)
            .map_err(|cause| SimError::Read { path: path.to_path_buf(), cause })?;
        let set: EpisodeSet = serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
        let store = store_for(set.spec.set);
        for ep in &set.episodes {
            if ep.scene_index >= set.spec.set.len() || set.spec.set.scene_name(ep.scene_index) != ep.scene {
                return Err(bad(format!(
                    "episode {}: scene `{}` is not scene {} of {}",
                    ep.id, ep.scene, ep.scene_index, set.spec.set
                )));
            }
            let n = store.get(ep.scene_index).num_nodes() as u32;
            if ep.target >= n || ep.starts.iter().any(|p| p.node >= n) {
                return Err(bad(format!("episode {}: node out of range (scene has {n} nodes)", ep.id)));
            }
            if ep.starts.len() != set.spec.agents || ep.start_distances.len() != set.spec.agents {
                return Err(bad(format!(
                    "episode {}: {} starts for {} agents",
                    ep.id,
                    ep.starts.len(),
                    set.spec.agents
                )));
            }
        }
        Ok(set)
    }
}

/// Episodes of one spec drawn on demand by id: the same episodes as
/// [`EpisodeSet::generate`], without bound (training draws from it).
pub struct EpisodeStream {
    spec: EpisodeSpec,
    scenes: Vec<usize>,
    pool: std::ops::Range<u32>,
    field: GoalField,
    cycle: u32,
}

impl EpisodeStream {
    /// Checks the spec and prepares the draw.
    pub fn new(spec: EpisodeSpec) -> Result<Self, SimError> {
        EpisodeStream::limited(spec, 0)
    }

    /// Like [`EpisodeStream::new`], drawing only from the first `scenes`
    /// scenes of the split (0 = all of them): small training experiments.
    pub fn limited(spec: EpisodeSpec, scenes: usize) -> Result<Self, SimError> {
        check_agents(spec.agents)?;
        let pool = spec.sounds.pool(spec.split)?;
        let mut list = spec.set.scenes_in(spec.split);
        if scenes > 0 {
            list.truncate(scenes);
        }
        Ok(EpisodeStream { spec, scenes: list, pool, field: GoalField::default(), cycle: 0 })
    }

    /// Makes the stream repeat its first `episodes` episodes (0 = never
    /// repeat): id `i` is episode `i mod episodes`. Small fixed training sets
    /// (the smoke run learns a handful of episodes by heart).
    pub fn cycling(mut self, episodes: usize) -> Self {
        self.cycle = u32::try_from(episodes).unwrap_or(u32::MAX);
        self
    }

    /// The first `count` episodes of the stream as a set (the training
    /// episodes of a run, for evaluating on them); a cycling stream repeats
    /// its episodes, so each is evaluated `count / k` times.
    pub fn set(&mut self, store: &SceneStore, count: usize) -> Result<EpisodeSet, SimError> {
        let episodes = (0..count as u32).map(|id| self.episode(store, id)).collect::<Result<_, _>>()?;
        Ok(EpisodeSet { spec: self.spec, episodes })
    }

    /// The spec.
    pub fn spec(&self) -> &EpisodeSpec {
        &self.spec
    }

    /// Episode `id`.
    pub fn episode(&mut self, store: &SceneStore, id: u32) -> Result<Episode, SimError> {
        assert_eq!(store.set(), self.spec.set, "scene store of another set");
        let id = if self.cycle > 0 { id % self.cycle } else { id };
        draw_episode(store, &self.spec, &self.scenes, self.pool.clone(), id, &mut self.field)
    }
}

fn draw_episode(
    store: &SceneStore,
    spec: &EpisodeSpec,
    scenes: &[usize],
    pool: std::ops::Range<u32>,
    id: u32,
    field: &mut GoalField,
) -> Result<Episode, SimError> {
    const TRIES: usize = 200;
    let scene_index = scenes[id as usize % scenes.len()];
    let scene = store.get(scene_index);
    let mut rng = Rng::new(seed_from(&[
        &"episode",
        &spec.set.name(),
        &spec.split.name(),
        &spec.sounds.name(),
        &spec.seed,
        &(spec.agents as u64),
        &u64::from(id),
    ]));
    let sound = pool.start + rng.below((pool.end - pool.start) as usize) as u32;
    let n = scene.num_nodes();
    for _ in 0..TRIES {
        let target = rng.below(n) as u32;
        field.compute(scene, target);
        let far: Vec<u32> = (0..n as u32).filter(|&v| field.distance(v) >= MIN_START_DISTANCE).collect();
        if far.len() < spec.agents {
            continue;
        }
        let mut starts: Vec<Pose> = Vec::with_capacity(spec.agents);
        while starts.len() < spec.agents {
            let node = *rng.pick(&far);
            if starts.iter().all(|p| p.node != node) {
                starts.push(Pose { node, heading: Heading::from_index(rng.below(4)) });
            }
        }
        let winding = starts.iter().any(|p| {
            field.distance(p.node) as f32 >= MIN_DISTANCE_RATIO * scene.euclidean_steps(p.node, target)
        });
        if !winding {
            continue;
        }
        let start_distances = starts.iter().map(|p| field.distance(p.node)).collect();
        return Ok(Episode {
            id,
            scene: scene.name.clone(),
            scene_index,
            target,
            sound,
            starts,
            start_distances,
        });
    }
    Err(SimError::EpisodeGeneration { scene: scene.name.clone(), tries: TRIES, agents: spec.agents })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::set::SceneStore;

    #[test]
    fn episodes_follow_the_start_rules() {
        for set in SceneSet::ALL {
            let store = SceneStore::new(set);
            for split in Split::ALL {
                for agents in [1, 2, 4, 8] {
                    let spec = EpisodeSpec { set, split, sounds: Sounds::Heard, seed: 11, agents };
                    let eps = EpisodeSet::generate(&store, spec, 30).unwrap();
                    for ep in &eps.episodes {
                        let scene = store.get(ep.scene_index);
                        assert_eq!(set.split_of(ep.scene_index), split);
                        let mut f = GoalField::default();
                        f.compute(scene, ep.target);
                        let mut nodes: Vec<u32> = ep.starts.iter().map(|p| p.node).collect();
                        nodes.sort();
                        nodes.dedup();
                        assert_eq!(nodes.len(), agents, "distinct starts");
                        for (p, &d) in ep.starts.iter().zip(&ep.start_distances) {
                            assert_eq!(f.distance(p.node), d);
                            assert!(d >= MIN_START_DISTANCE);
                        }
                        assert!(ep.starts.iter().any(|p| f.distance(p.node) as f32
                            >= MIN_DISTANCE_RATIO * scene.euclidean_steps(p.node, ep.target)));
                        assert!(Sounds::Heard.pool(split).unwrap().contains(&ep.sound));
                    }
                }
            }
        }
    }

    /// A cycling stream repeats its first k episodes; its set is those k
    /// (the training episodes a smoke run is evaluated on), and a scene
    /// limit keeps every episode in the first scenes of the split.
    #[test]
    fn cycling_streams_repeat_their_first_episodes() {
        let store = SceneStore::new(SceneSet::ReplicaLike);
        let spec = EpisodeSpec {
            set: SceneSet::ReplicaLike,
            split: Split::Train,
            sounds: Sounds::Heard,
            seed: 4,
            agents: 2,
        };
        let mut plain = EpisodeStream::limited(spec, 2).unwrap();
        let mut cyc = EpisodeStream::limited(spec, 2).unwrap().cycling(5);
        let first: Vec<Episode> = (0..5).map(|id| plain.episode(&store, id).unwrap()).collect();
        for id in 0..17u32 {
            assert_eq!(cyc.episode(&store, id).unwrap(), first[id as usize % 5], "id {id}");
        }
        assert_ne!(plain.episode(&store, 5).unwrap(), first[0]);
        let set = cyc.set(&store, 12).unwrap();
        assert_eq!(set.episodes.len(), 12);
        assert!(set.episodes.iter().enumerate().all(|(i, ep)| *ep == first[i % 5]));
        let allowed = &SceneSet::ReplicaLike.scenes_in(Split::Train)[..2];
        assert!((0..40).all(|id| allowed.contains(&plain.episode(&store, id).unwrap().scene_index)));
        let open = EpisodeStream::limited(spec, 2).unwrap().set(&store, 7).unwrap();
        assert_eq!(open.episodes.len(), 7);
    }

    #[test]
    fn sets_are_deterministic_and_prefix_stable() {
        let store = SceneStore::new(SceneSet::ReplicaLike);
        let spec = EpisodeSpec {
            set: SceneSet::ReplicaLike,
            split: Split::Test,
            sounds: Sounds::Unheard,
            seed: 5,
            agents: 2,
        };
        let a = EpisodeSet::generate(&store, spec, 40).unwrap();
        let b = EpisodeSet::generate(&SceneStore::new(SceneSet::ReplicaLike), spec, 40).unwrap();
        assert_eq!(serde_json::to_string(&a).unwrap(), serde_json::to_string(&b).unwrap());
        let short = EpisodeSet::generate(&store, spec, 10).unwrap();
        assert_eq!(&a.episodes[..10], &short.episodes[..]);
        let other = EpisodeSet::generate(&store, EpisodeSpec { seed: 6, ..spec }, 40).unwrap();
        assert_ne!(a.episodes, other.episodes);
        // Unheard test episodes use only the 18 test sounds.
        assert!(a.episodes.iter().all(|e| (84..102).contains(&e.sound)));
    }

    #[test]
    fn bad_specs_are_rejected() {
        let store = SceneStore::new(SceneSet::ReplicaLike);
        let spec = EpisodeSpec {
            set: SceneSet::ReplicaLike,
            split: Split::Train,
            sounds: Sounds::Unheard,
            seed: 0,
            agents: 2,
        };
        assert!(matches!(EpisodeSet::generate(&store, spec, 1), Err(SimError::UnheardOnTrain)));
        let spec = EpisodeSpec { sounds: Sounds::Heard, agents: 0, ..spec };
        assert!(matches!(EpisodeSet::generate(&store, spec, 1), Err(SimError::AgentCount(0))));
        let spec = EpisodeSpec { agents: 9, ..spec };
        assert!(matches!(EpisodeSet::generate(&store, spec, 1), Err(SimError::AgentCount(9))));
    }

    #[test]
    fn save_load_round_trip_and_validation() {
        let dir = std::env::temp_dir().join(format!("mastavn-episodes-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let store = SceneStore::new(SceneSet::Mp3dLike);
        let spec = EpisodeSpec {
            set: SceneSet::Mp3dLike,
            split: Split::Val,
            sounds: Sounds::Heard,
            seed: 2,
            agents: 3,
        };
        let eps = EpisodeSet::generate(&store, spec, 5).unwrap();
        let path = dir.join("eps.json");
        eps.save(&path).unwrap();
        assert_eq!(EpisodeSet::load(&path, SceneStore::new).unwrap(), eps);
        let mut broken = eps.clone();
        broken.episodes[2].target = 100_000;
        broken.save(&path).unwrap();
        let err = EpisodeSet::load(&path, SceneStore::new).unwrap_err().to_string();
        assert!(err.contains("episode 2") && err.contains("out of range"), "{err}");
        std::fs::write(&path, "{not json").unwrap();
        assert!(matches!(EpisodeSet::load(&path, SceneStore::new), Err(SimError::BadEpisodes { .. })));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
