//! The two procedural scene sets and their train/val/test splits.
//!
//! - `replica-like`: 18 scenes on a 0.5 m grid, named after the Replica
//!   scenes SoundSpaces uses (apartments, FRL apartments, offices, rooms, a
//!   hotel room) and split 9 / 4 / 5.
//! - `mp3d-like`: 85 multi-room homes with corridors on a 1 m grid, named
//!   `house_00` … `house_84`, split 59 / 11 / 15 in index order.
//!
//! A scene is generated on first use and shared afterwards ([`SceneStore`]).

use std::fmt;
use std::str::FromStr;
use std::sync::{Arc, OnceLock};

use serde::{Deserialize, Serialize};

use crate::error::SimError;
use crate::generate::{generate, Style};
use crate::rng::seed_from;
use crate::scene::Scene;

/// A scene set.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum SceneSet {
    /// 18 Replica-like scenes, 0.5 m grid.
    #[serde(rename = "replica-like")]
    ReplicaLike,
    /// 85 Matterport3D-like homes, 1 m grid.
    #[serde(rename = "mp3d-like")]
    Mp3dLike,
}

/// A data split.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    /// Training scenes.
    Train,
    /// Validation scenes.
    Val,
    /// Test scenes.
    Test,
}

impl Split {
    /// All splits.
    pub const ALL: [Split; 3] = [Split::Train, Split::Val, Split::Test];

    /// The lowercase name.
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Val => "val",
            Split::Test => "test",
        }
    }
}

impl fmt::Display for Split {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Split {
    type Err = SimError;
    fn from_str(s: &str) -> Result<Self, SimError> {
        match s {
            "train" => Ok(Split::Train),
            "val" => Ok(Split::Val),
            "test" => Ok(Split::Test),
            _ => Err(SimError::UnknownSplit(s.to_string())),
        }
    }
}

const REPLICA: [(&str, Split); 18] = [
    ("apartment_0", Split::Train),
    ("apartment_1", Split::Test),
    ("apartment_2", Split::Train),
    ("frl_apartment_0", Split::Train),
    ("frl_apartment_1", Split::Train),
    ("frl_apartment_2", Split::Train),
    ("frl_apartment_3", Split::Val),
    ("frl_apartment_4", Split::Test),
    ("frl_apartment_5", Split::Test),
    ("hotel_0", Split::Val),
    ("office_0", Split::Train),
    ("office_1", Split::Train),
    ("office_2", Split::Val),
    ("office_3", Split::Test),
    ("office_4", Split::Test),
    ("room_0", Split::Train),
    ("room_1", Split::Train),
    ("room_2", Split::Val),
];

const MP3D_SPLIT: (usize, usize, usize) = (59, 11, 15);

impl SceneSet {
    /// Both sets.
    pub const ALL: [SceneSet; 2] = [SceneSet::ReplicaLike, SceneSet::Mp3dLike];

    /// The name used on the command line and in files.
    pub fn name(self) -> &'static str {
        match self {
            SceneSet::ReplicaLike => "replica-like",
            SceneSet::Mp3dLike => "mp3d-like",
        }
    }

    /// Cell side in metres.
    pub fn grid(self) -> f32 {
        match self {
            SceneSet::ReplicaLike => 0.5,
            SceneSet::Mp3dLike => 1.0,
        }
    }

    /// Audio sample rate (SoundSpaces' choice: 44.1 kHz for Replica,
    /// 16 kHz for Matterport3D).
    pub fn sample_rate(self) -> u32 {
        match self {
            SceneSet::ReplicaLike => 44_100,
            SceneSet::Mp3dLike => 16_000,
        }
    }

    /// Number of scenes.
    pub fn len(self) -> usize {
        match self {
            SceneSet::ReplicaLike => REPLICA.len(),
            SceneSet::Mp3dLike => MP3D_SPLIT.0 + MP3D_SPLIT.1 + MP3D_SPLIT.2,
        }
    }

    /// Never empty; present for clippy's `len_without_is_empty`.
    pub fn is_empty(self) -> bool {
        false
    }

    /// Name of scene `index`.
    pub fn scene_name(self, index: usize) -> String {
        match self {
            SceneSet::ReplicaLike => REPLICA[index].0.to_string(),
            SceneSet::Mp3dLike => format!("house_{index:02}"),
        }
    }

    /// Split of scene `index`.
    pub fn split_of(self, index: usize) -> Split {
        match self {
            SceneSet::ReplicaLike => REPLICA[index].1,
            SceneSet::Mp3dLike => {
                if index < MP3D_SPLIT.0 {
                    Split::Train
                } else if index < MP3D_SPLIT.0 + MP3D_SPLIT.1 {
                    Split::Val
                } else {
                    Split::Test
                }
            }
        }
    }

    /// Indices of the scenes in `split`, ascending.
    pub fn scenes_in(self, split: Split) -> Vec<usize> {
        (0..self.len()).filter(|&i| self.split_of(i) == split).collect()
    }

    /// Index of the scene called `name`.
    pub fn scene_index(self, name: &str) -> Result<usize, SimError> {
        (0..self.len()).find(|&i| self.scene_name(i) == name).ok_or_else(|| SimError::UnknownScene {
            set: self.name(),
            name: name.to_string(),
            hint: match self {
                SceneSet::ReplicaLike => REPLICA.iter().map(|r| r.0).collect::<Vec<_>>().join(", "),
                SceneSet::Mp3dLike => "house_00 … house_84".to_string(),
            },
        })
    }

    fn style(self, index: usize) -> Style {
        match self {
            SceneSet::Mp3dLike => Style::Home,
            SceneSet::ReplicaLike => {
                let name = REPLICA[index].0;
                if name.starts_with("apartment") {
                    Style::Apartment
                } else if name.starts_with("frl_apartment") {
                    Style::SmallApartment
                } else if name.starts_with("office") {
                    Style::Office
                } else if name.starts_with("hotel") {
                    Style::Hotel
                } else {
                    Style::SingleRoom
                }
            }
        }
    }

    /// Generates scene `index` (deterministic; prefer [`SceneStore`] to reuse it).
    pub fn generate(self, index: usize) -> Scene {
        let seed = seed_from(&[&"scene", &self.name(), &(index as u64)]);
        generate(&self.scene_name(index), self.style(index), self.grid(), seed)
    }
}

impl fmt::Display for SceneSet {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for SceneSet {
    type Err = SimError;
    fn from_str(s: &str) -> Result<Self, SimError> {
        match s {
            "replica-like" => Ok(SceneSet::ReplicaLike),
            "mp3d-like" => Ok(SceneSet::Mp3dLike),
            _ => Err(SimError::UnknownSet(s.to_string())),
        }
    }
}

/// The scenes of one set, generated on first use and shared by every
/// environment of the process.
pub struct SceneStore {
    set: SceneSet,
    scenes: Vec<OnceLock<Arc<Scene>>>,
}

impl SceneStore {
    /// An empty store for `set`.
    pub fn new(set: SceneSet) -> Self {
        Self { set, scenes: (0..set.len()).map(|_| OnceLock::new()).collect() }
    }

    /// A store holding exactly `scenes` (hand-made layouts for tests and
    /// experiments), labelled as `set`.
    pub fn with_scenes(set: SceneSet, scenes: Vec<Scene>) -> Self {
        let scenes = scenes.into_iter().map(|s| OnceLock::from(Arc::new(s))).collect();
        Self { set, scenes }
    }

    /// Number of scenes held.
    pub fn len(&self) -> usize {
        self.scenes.len()
    }

    /// Never empty for a real set; true only for an empty hand-made store.
    pub fn is_empty(&self) -> bool {
        self.scenes.is_empty()
    }

    /// The set.
    pub fn set(&self) -> SceneSet {
        self.set
    }

    /// Scene `index`, generating it the first time.
    pub fn get(&self, index: usize) -> &Arc<Scene> {
        self.scenes[index].get_or_init(|| Arc::new(self.set.generate(index)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_sizes_match_the_spec() {
        let count = |set: SceneSet, s: Split| set.scenes_in(s).len();
        assert_eq!(SceneSet::ReplicaLike.len(), 18);
        assert_eq!(Split::ALL.map(|s| count(SceneSet::ReplicaLike, s)), [9, 4, 5]);
        assert_eq!(SceneSet::Mp3dLike.len(), 85);
        assert_eq!(Split::ALL.map(|s| count(SceneSet::Mp3dLike, s)), [59, 11, 15]);
        assert_eq!(SceneSet::ReplicaLike.scene_index("hotel_0").unwrap(), 9);
        assert!(SceneSet::Mp3dLike.scene_index("house_85").is_err());
    }

    /// Every scene is one connected navigation component covering all
    /// walkable cells, every room is entered, and sizes are as designed.
    #[test]
    fn every_scene_is_connected_and_reasonable() {
        for set in SceneSet::ALL {
            for i in 0..set.len() {
                let s = set.generate(i);
                let walkable = (0..s.height)
                    .flat_map(|y| (0..s.width).map(move |x| (x, y)))
                    .filter(|&(x, y)| s.walkable(x, y))
                    .count();
                assert_eq!(s.num_nodes(), walkable, "{}: islands", s.name);
                assert!(s.num_nodes() >= 40, "{}: only {} nodes", s.name, s.num_nodes());
                for (r, room) in s.rooms.iter().enumerate() {
                    let reachable = (room.rect.y0..room.rect.y1)
                        .flat_map(|y| (room.rect.x0..room.rect.x1).map(move |x| (x, y)))
                        .any(|(x, y)| s.cell_node(x, y).is_some());
                    assert!(reachable, "{}: room {r} unreachable", s.name);
                    assert!(room.height > 2.0 && room.height < 4.0);
                }
                if std::env::var_os("MASTAVN_PRINT_SCENES").is_some() {
                    eprintln!(
                        "{} {}x{} rooms {} doors {} furniture {} nodes {} edges {}",
                        s.name,
                        s.width,
                        s.height,
                        s.rooms.len(),
                        s.openings.len(),
                        s.furniture.len(),
                        s.num_nodes(),
                        s.num_edges()
                    );
                }
            }
        }
    }

    #[test]
    fn generation_is_deterministic() {
        for set in SceneSet::ALL {
            for i in [0, set.len() - 1] {
                assert_eq!(set.generate(i).digest(), set.generate(i).digest());
            }
        }
        assert_ne!(SceneSet::Mp3dLike.generate(0).digest(), SceneSet::Mp3dLike.generate(1).digest());
    }

    /// The layouts (geometry, furniture boxes, graph) of both sets and an
    /// episode set drawn on them, pinned: acoustic detail added to the
    /// scenes (materials, furnishings) must leave what agents see and where
    /// they walk alone.
    #[test]
    fn layouts_and_episodes_are_pinned() {
        let layouts = SceneSet::ALL
            .map(|set| (0..set.len()).fold(0u64, |h, i| h.rotate_left(5) ^ set.generate(i).digest()));
        let store = SceneStore::new(SceneSet::Mp3dLike);
        let spec = crate::episode::EpisodeSpec {
            set: SceneSet::Mp3dLike,
            split: Split::Train,
            sounds: crate::episode::Sounds::Heard,
            seed: 3,
            agents: 2,
        };
        let eps = crate::episode::EpisodeSet::generate(&store, spec, 60).unwrap();
        let episodes = crate::rng::seed_from(&[&serde_json::to_string(&eps).unwrap().as_str()]);
        assert_eq!(
            (layouts, episodes),
            ([0x8cf0_7306_6083_e0d2, 0xa840_ad51_d0c5_e9e7], 0xeb08_39fd_8173_fd5b),
            "{layouts:#x?} {episodes:#x}"
        );
    }
}
