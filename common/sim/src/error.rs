//! Errors of the simulator layer. Each variant says what was wrong with
//! which input, so binaries can print it as it is.

use std::path::PathBuf;

/// Errors from scenes, rendering, episodes and file output.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A scene-set name that is not known.
    #[error("unknown scene set `{0}` (expected `replica-like` or `mp3d-like`)")]
    UnknownSet(String),
    /// A split name that is not known.
    #[error("unknown split `{0}` (expected `train`, `val` or `test`)")]
    UnknownSplit(String),
    /// A sound-split name that is not known.
    #[error("unknown sound split `{0}` (expected `heard` or `unheard`)")]
    UnknownSounds(String),
    /// A scene name that is not in the set.
    #[error("no scene `{name}` in {set} (scenes: {hint})")]
    UnknownScene {
        /// The set searched.
        set: &'static str,
        /// The name asked for.
        name: String,
        /// The names that exist.
        hint: String,
    },
    /// A grid node index past the scene's nodes.
    #[error("node {node} is out of range: scene `{scene}` has {count} nodes (0..={max})", max = count.saturating_sub(1))]
    NodeOutOfRange {
        /// Scene name.
        scene: String,
        /// Node asked for.
        node: i64,
        /// Nodes in the scene.
        count: usize,
    },
    /// A heading that is not a multiple of 90°.
    #[error("heading {0}° is not a multiple of 90 (use 0, 90, 180 or 270)")]
    BadHeading(i64),
    /// A team size outside 1..=8.
    #[error("number of agents {0} is outside 1..=8")]
    AgentCount(usize),
    /// Unheard sounds asked for on the training split.
    #[error("`unheard` sounds are held out for evaluation: use split `val` or `test`, or `heard`")]
    UnheardOnTrain,
    /// An image size that is out of bounds.
    #[error("image size {width}x{height} is invalid (each side must be 1..=1024)")]
    ImageSize {
        /// Columns.
        width: u32,
        /// Rows.
        height: u32,
    },
    /// No valid episode could be drawn for a scene.
    #[error("could not draw a valid episode in scene `{scene}` after {tries} tries (scene too small for {agents} agents?)")]
    EpisodeGeneration {
        /// Scene name.
        scene: String,
        /// Attempts made.
        tries: usize,
        /// Agents per episode.
        agents: usize,
    },
    /// An episode file that is not a valid episode set.
    #[error("invalid episode file {path}: {reason}")]
    BadEpisodes {
        /// File.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A file that could not be written.
    #[error("cannot write {path}: {cause}")]
    Write {
        /// File.
        path: PathBuf,
        /// Cause.
        cause: std::io::Error,
    },
    /// A file that could not be read.
    #[error("cannot read {path}: {cause}")]
    Read {
        /// File.
        path: PathBuf,
        /// Cause.
        cause: std::io::Error,
    },
}
