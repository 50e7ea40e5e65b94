//! Command-line flags.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand, ValueEnum};

/// Multi-agent audio-visual navigation: scenes, rendering, episodes and
/// evaluation.
#[derive(Parser, Debug)]
#[command(name = "mastavn", version, about)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// List or draw scenes.
    #[command(subcommand)]
    Scenes(ScenesCommand),
    /// Render an agent's depth (and optionally RGB) view to PNG.
    Render(RenderArgs),
    /// Draw an episode set and write it as JSON.
    Episodes(EpisodesArgs),
    /// Evaluate a policy over an episode set.
    Eval(EvalArgs),
}

#[derive(Subcommand, Debug)]
pub enum ScenesCommand {
    /// List the scenes of a set.
    List(ListArgs),
    /// Draw a scene from above with its navigation graph.
    Draw(DrawArgs),
}

/// Scene set names as typed on the command line.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum SetArg {
    #[value(name = "replica-like")]
    ReplicaLike,
    #[value(name = "mp3d-like")]
    Mp3dLike,
}

impl From<SetArg> for mastavn_sim::SceneSet {
    fn from(s: SetArg) -> Self {
        match s {
            SetArg::ReplicaLike => mastavn_sim::SceneSet::ReplicaLike,
            SetArg::Mp3dLike => mastavn_sim::SceneSet::Mp3dLike,
        }
    }
}

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum SplitArg {
    Train,
    Val,
    Test,
}

impl From<SplitArg> for mastavn_sim::Split {
    fn from(s: SplitArg) -> Self {
        match s {
            SplitArg::Train => mastavn_sim::Split::Train,
            SplitArg::Val => mastavn_sim::Split::Val,
            SplitArg::Test => mastavn_sim::Split::Test,
        }
    }
}

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum SoundsArg {
    Heard,
    Unheard,
}

impl From<SoundsArg> for mastavn_sim::Sounds {
    fn from(s: SoundsArg) -> Self {
        match s {
            SoundsArg::Heard => mastavn_sim::Sounds::Heard,
            SoundsArg::Unheard => mastavn_sim::Sounds::Unheard,
        }
    }
}

#[derive(Args, Debug)]
pub struct ListArgs {
    /// Scene set.
    #[arg(long)]
    pub set: SetArg,
    /// Only scenes of this split.
    #[arg(long)]
    pub split: Option<SplitArg>,
    /// One JSON array instead of a table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
pub struct DrawArgs {
    /// Scene set.
    #[arg(long)]
    pub set: SetArg,
    /// Scene name (see `mastavn scenes list`).
    #[arg(long)]
    pub scene: String,
    /// Output PNG.
    #[arg(long)]
    pub out: PathBuf,
    /// Episode file (from `mastavn episodes`) to mark a start and goal from.
    #[arg(long)]
    pub episodes: Option<PathBuf>,
    /// Which episode of that file (its `id`); it must be in this scene.
    #[arg(long, requires = "episodes")]
    pub episode: Option<u32>,
    /// Pixels per grid cell.
    #[arg(long, default_value_t = 20)]
    pub px_per_cell: u32,
}

#[derive(Args, Debug)]
pub struct RenderArgs {
    /// Scene set.
    #[arg(long)]
    pub set: SetArg,
    /// Scene name.
    #[arg(long)]
    pub scene: String,
    /// Grid node index.
    #[arg(long, allow_negative_numbers = true)]
    pub node: i64,
    /// Heading in degrees counter-clockwise from north (0, 90, 180, 270).
    #[arg(long, allow_negative_numbers = true)]
    pub heading: i64,
    /// Output PNG of the depth image (near black, far white).
    #[arg(long)]
    pub out: PathBuf,
    /// Also write the RGB view here.
    #[arg(long)]
    pub rgb: Option<PathBuf>,
    /// Image side in pixels.
    #[arg(long, default_value_t = 64)]
    pub size: u32,
    /// Horizontal field of view in degrees.
    #[arg(long, default_value_t = 90.0)]
    pub hfov: f32,
}

#[derive(Args, Debug)]
pub struct EpisodesArgs {
    /// Scene set.
    #[arg(long)]
    pub set: SetArg,
    /// Scene split.
    #[arg(long)]
    pub split: SplitArg,
    /// Heard (training) or unheard (held-out) sounds.
    #[arg(long, default_value = "heard")]
    pub sounds: SoundsArg,
    /// Number of episodes.
    #[arg(long)]
    pub count: usize,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Agents per episode (1..=8).
    #[arg(long, default_value_t = 2)]
    pub agents: usize,
    /// Output JSON file.
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum PolicyArg {
    /// Uniformly random actions (STOP included).
    Random,
    /// Random moves and turns, STOP only on the target (the published
    /// random baseline's convention).
    RandomWalk,
    /// Shortest path with the fewest turns (upper bound).
    Oracle,
}

#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Policy to evaluate.
    #[arg(long)]
    pub policy: PolicyArg,
    /// Scene set.
    #[arg(long, default_value = "replica-like")]
    pub set: SetArg,
    /// Scene split.
    #[arg(long, default_value = "test")]
    pub split: SplitArg,
    /// Heard or unheard sounds.
    #[arg(long, default_value = "heard")]
    pub sounds: SoundsArg,
    /// Agents per episode (1..=8).
    #[arg(long, default_value_t = 2)]
    pub agents: usize,
    /// Number of episodes.
    #[arg(long, default_value_t = 100)]
    pub episodes: usize,
    /// Seed of the episode set (and of the random policy).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Evaluate on this episode file instead of drawing a set.
    #[arg(long, conflicts_with_all = ["set", "split", "sounds", "agents", "episodes"])]
    pub episode_file: Option<PathBuf>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}
