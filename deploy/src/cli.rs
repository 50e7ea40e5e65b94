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
    /// Write a room impulse response as a float WAV.
    Rir(RirArgs),
    /// Write the audio observation (spectrogram) of a WAV file as `.npy`.
    Spectrogram(SpectrogramArgs),
    /// List or export the sound library.
    #[command(subcommand)]
    Sounds(SoundsCommand),
    /// Train a policy (PPO). With no flags: the built-in `smoke` config.
    Train(TrainArgs),
    /// Benchmarks (one JSON line per case with --json).
    #[command(subcommand)]
    Bench(BenchCommand),
    /// Figures as PNG.
    #[command(subcommand)]
    Figure(FigureCommand),
    /// The learner daemon of a run (started by `mastavn train`, or by
    /// systemd with --spec; reads the run spec from stdin by default).
    #[command(hide = true)]
    Learner(LearnerArgs),
    /// An actor daemon of a run (started by `mastavn train`; reads the run
    /// spec from stdin).
    #[command(hide = true)]
    Actor(ActorArgs),
}

#[derive(Subcommand, Debug)]
pub enum FigureCommand {
    /// The learning curve (SR and SPL of recent training episodes against
    /// env steps) of a run's metrics.jsonl.
    Curve(CurveArgs),
    /// Every agent's path in one episode on the top-down map (paper Fig. 5).
    Trajectories(TrajectoriesArgs),
    /// MAST's decoder cross-attention at one step of an episode (paper
    /// Fig. 6): for each agent's query (rows), its attention over every
    /// agent's depth and spectrogram patches, drawn over those observations.
    Attention(TrajectoriesArgs),
}

#[derive(Args, Debug)]
pub struct TrajectoriesArgs {
    /// A checkpoint written by `mastavn train`.
    #[arg(long)]
    pub policy: PathBuf,
    /// Take the episode from the run's training episodes (its config's
    /// training stream) instead of a fresh set.
    #[arg(long)]
    pub training: bool,
    /// Scene split of a fresh set.
    #[arg(long, default_value = "test", conflicts_with = "training")]
    pub split: SplitArg,
    /// Heard or unheard sounds of a fresh set.
    #[arg(long, default_value = "heard", conflicts_with = "training")]
    pub sounds: SoundsArg,
    /// Seed of a fresh set (and of action sampling).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Episode index in the set.
    #[arg(long, default_value_t = 0)]
    pub episode: usize,
    /// Sample actions instead of taking the most likely one.
    #[arg(long)]
    pub sample: bool,
    /// Pixels per grid cell (trajectories).
    #[arg(long, default_value_t = 16)]
    pub px_per_cell: u32,
    /// The step of the episode whose attention is drawn (attention; the
    /// episode is played up to it).
    #[arg(long, default_value_t = 0)]
    pub step: usize,
    /// Output PNG.
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Args, Debug)]
pub struct CurveArgs {
    /// A metrics.jsonl written by `mastavn train`.
    #[arg(long)]
    pub metrics: PathBuf,
    /// Output PNG.
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Args, Debug)]
pub struct LearnerArgs {
    /// Read the run spec from this file (written by `train --write-spec`)
    /// instead of stdin.
    #[arg(long)]
    pub spec: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub struct ActorArgs {
    /// This actor's index in 0..actors.
    #[arg(long)]
    pub index: usize,
    /// Read the run spec from this file (written by `train --write-spec`)
    /// instead of stdin.
    #[arg(long)]
    pub spec: Option<PathBuf>,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum ModeArg {
    /// One rollout per actor per weight version (on-policy, reproducible).
    Sync,
    /// Actors never wait; rollouts older than max_policy_lag are dropped.
    Async,
}

#[derive(Args, Debug)]
pub struct TrainArgs {
    /// Run environments and learner in this one process (no IPC, no child
    /// processes).
    #[arg(long)]
    pub inline: bool,
    /// Actor processes (overrides `runtime.actors`).
    #[arg(long, conflicts_with = "actors_per_core")]
    pub actors: Option<usize>,
    /// Actor processes per CPU core (rounded, at least 1).
    #[arg(long)]
    pub actors_per_core: Option<f64>,
    /// Sync or async (overrides `runtime.mode`).
    #[arg(long, value_enum)]
    pub mode: Option<ModeArg>,
    /// Continue the run in --out from its checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// Start from the weights of this checkpoint (a policy of the same model
    /// kind and shape; the optimiser and counters start fresh).
    #[arg(long, conflicts_with = "resume")]
    pub init: Option<PathBuf>,
    /// Run id (prefix of every shared-memory service; default: a fresh one).
    #[arg(long)]
    pub run_id: Option<String>,
    /// Pin the learner and actors to cores (overrides `runtime.pin`).
    #[arg(long)]
    pub pin: bool,
    /// Write the run spec (config with overrides, run id, output directory)
    /// to this file and exit without training: for starting the daemons
    /// under systemd (deploy/systemd/).
    #[arg(long, conflicts_with = "inline")]
    pub write_spec: Option<PathBuf>,
    /// A preset (replica-dagger, the default: DAgger on the whole replica-like
    /// train split, ~16 min on 2 cores; smoke: the 2-episode set; replica,
    /// mp3d, ablation-no-encoder, ablation-no-decoder, avnav) or a TOML file.
    #[arg(long, default_value = "replica-dagger")]
    pub config: String,
    /// Directory for metrics.jsonl and the report.
    #[arg(long, default_value = "runs/latest")]
    pub out: PathBuf,
    /// Print the final report as one JSON object.
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
pub struct RirArgs {
    /// Scene set (scene mode).
    #[arg(long, required_unless_present = "shoebox")]
    pub set: Option<SetArg>,
    /// Scene name (scene mode).
    #[arg(long, required_unless_present = "shoebox")]
    pub scene: Option<String>,
    /// Source: a grid node (scene mode) or X,Y,Z metres (shoebox mode).
    #[arg(long, allow_negative_numbers = true)]
    pub source: String,
    /// Receiver: a grid node (scene mode) or X,Y,Z metres (shoebox mode).
    #[arg(long, allow_negative_numbers = true)]
    pub receiver: String,
    /// Receiver heading in degrees counter-clockwise from north (0, 90, 180, 270).
    #[arg(long, default_value_t = 0, allow_negative_numbers = true)]
    pub heading: i64,
    /// A closed box LX,LY,LZ in metres instead of a scene.
    #[arg(long, conflicts_with_all = ["set", "scene"])]
    pub shoebox: Option<String>,
    /// Absorption of every surface of the shoebox, in (0, 1).
    #[arg(long, requires = "shoebox")]
    pub absorption: Option<f32>,
    /// Absorption area of furniture standing in the shoebox, m² in every
    /// band (it shortens the late tail).
    #[arg(long, requires = "shoebox", default_value_t = 0.0)]
    pub furniture_m2: f32,
    /// One omnidirectional channel, no head model (shoebox mode).
    #[arg(long, requires = "shoebox")]
    pub omni: bool,
    /// Sample rate in Hz (default: the set's, 16000 for a shoebox).
    #[arg(long)]
    pub sample_rate: Option<u32>,
    /// Response length in seconds.
    #[arg(long, default_value_t = 0.5)]
    pub seconds: f32,
    /// Highest image-source order.
    #[arg(long, default_value_t = 2)]
    pub order: u32,
    /// Output WAV (32-bit float).
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Args, Debug)]
pub struct SpectrogramArgs {
    /// Input WAV (mono or stereo, any sample rate).
    pub input: PathBuf,
    /// Convolve the (mono-mixed) input with this RIR WAV first; the output
    /// has the RIR's channels and sample rate.
    #[arg(long)]
    pub rir: Option<PathBuf>,
    /// Output `.npy` (float32, shape 65 × frames × channels).
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Subcommand, Debug)]
pub enum SoundsCommand {
    /// List the sounds with their family and split.
    List(SoundsListArgs),
    /// Write one sound as a WAV file.
    Export(SoundsExportArgs),
}

#[derive(Args, Debug)]
pub struct SoundsListArgs {
    /// Only sounds of this split.
    #[arg(long)]
    pub split: Option<SplitArg>,
    /// A folder of WAV files to list instead of the procedural library.
    #[arg(long)]
    pub folder: Option<PathBuf>,
    /// One JSON array instead of a table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
pub struct SoundsExportArgs {
    /// Sound id.
    #[arg(long)]
    pub id: usize,
    /// Sample rate in Hz.
    #[arg(long, default_value_t = 16_000)]
    pub sample_rate: u32,
    /// Output WAV.
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Subcommand, Debug)]
pub enum BenchCommand {
    /// Simulator throughput: warm (cached) full observations and cold
    /// (uncached RIR + convolution + spectrogram) ones, on one core.
    Sim(BenchSimArgs),
    /// Model throughput on one core: the GEMM peak, MAST `act` and PPO
    /// training, with achieved GFLOP/s.
    Model(BenchModelArgs),
    /// Rollout transport over iceoryx2: publish→receive latency and
    /// throughput for 1 MB and 16 MB rollouts (sender and receiver on two
    /// threads, each with its own node); then the weights broadcast from
    /// this process to K subscriber processes.
    Ipc(BenchIpcArgs),
    /// End to end: a real run (learner + actor processes) for a while, with
    /// the actors' and the learner's standalone rates measured first.
    E2e(BenchE2eArgs),
}

#[derive(Args, Debug)]
pub struct BenchE2eArgs {
    /// Seconds of the real run, counted from the learner's first rollout
    /// (the actors' start-up comes on top; each standalone measurement takes
    /// a third of this, the learner's in two halves, before and after the run).
    #[arg(long, default_value_t = 60.0)]
    pub seconds: f64,
    /// Actor processes.
    #[arg(long, default_value_t = 2)]
    pub actors: usize,
    /// A preset or TOML file (default: smoke, the 2-episode set whose
    /// acoustics caches warm within minutes: the warm-cache bound).
    #[arg(long, default_value = "smoke")]
    pub config: String,
    /// Sync or async.
    #[arg(long, value_enum, default_value = "sync")]
    pub mode: ModeArg,
    /// Measure the actor and the learner standalone only (no real run).
    #[arg(long)]
    pub standalone: bool,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
pub struct BenchIpcArgs {
    /// Rollouts sent per payload size.
    #[arg(long, default_value_t = 2000)]
    pub samples: usize,
    /// Subscriber processes of the weights broadcast.
    #[arg(long, default_value_t = 2)]
    pub subscribers: usize,
    /// Weight versions broadcast, one at a time.
    #[arg(long, default_value_t = 200)]
    pub versions: u64,
    /// Print one JSON object per case.
    #[arg(long)]
    pub json: bool,
    /// Internal: run as one weights subscriber (`RUN:PARAMS:VERSIONS`).
    #[arg(long, hide = true)]
    pub weights_child: Option<String>,
}

#[derive(Args, Debug)]
pub struct BenchModelArgs {
    /// Seconds per measured case.
    #[arg(long, default_value_t = 5.0)]
    pub seconds: f64,
    /// A preset or TOML file whose model and observation sizes (image size,
    /// the scene set's sample rate) are measured.
    #[arg(long, default_value = "smoke")]
    pub config: String,
    /// Environments per `act` batch (2 agents each).
    #[arg(long, default_value_t = 64)]
    pub envs: usize,
    /// Steps of the training case's BPTT sequence (the tables' 8 by default; a
    /// config's `rollout_steps` times it as its learner does).
    #[arg(long, default_value_t = 8)]
    pub train_steps: usize,
    /// Environments of the training case (16 by default; a config's learner
    /// gives each of its threads `envs / minibatches / threads`: 8 for replica).
    #[arg(long, default_value_t = 16)]
    pub train_envs: usize,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum SimCase {
    Warm,
    Cold,
    Miss,
    /// The training stream of `--config` (run only when named).
    Stream,
}

#[derive(Args, Debug)]
pub struct BenchSimArgs {
    /// Scene set (its sample rate is used).
    #[arg(long, default_value = "mp3d-like")]
    pub set: SetArg,
    /// Seconds per measured case.
    #[arg(long, default_value_t = 5.0)]
    pub seconds: f64,
    /// Environments stepped together.
    #[arg(long, default_value_t = 16)]
    pub envs: usize,
    /// Agents per environment.
    #[arg(long, default_value_t = 2)]
    pub agents: usize,
    /// Run only this case (`stream` runs only when named).
    #[arg(long)]
    pub case: Option<SimCase>,
    /// The `stream` case's training config, a preset or TOML file: its scene
    /// set, split, environments, agents, episode stream and cache sizes
    /// (`--set`, `--envs` and `--agents` are the other cases').
    #[arg(long, default_value = "replica")]
    pub config: String,
    /// Print one JSON object per case.
    #[arg(long)]
    pub json: bool,
}

#[derive(Subcommand, Debug)]
pub enum ScenesCommand {
    /// List the scenes of a set.
    List(ListArgs),
    /// Draw a scene from above with its navigation graph.
    Draw(DrawArgs),
    /// How much direction one audio observation carries: the spectrogram's
    /// interaural level difference against the source's azimuth over
    /// random (scene, source, listener, heading, sound) samples.
    Cue(CueArgs),
    /// Room acoustics: per room its volume, surfaces, furniture and soft
    /// furnishings, Eyring RT60 per octave band, the T30 measured from a
    /// synthesised response, and the critical distance; the set's spread.
    Acoustics(AcousticsArgs),
    /// What one step of observation tells about the teacher's (oracle's)
    /// next action: a memory-less linear probe fitted on the train scenes,
    /// scored on the val scenes against the majority class.
    Probe(ProbeArgs),
}

#[derive(Args, Debug)]
pub struct ProbeArgs {
    /// Scene set.
    #[arg(long)]
    pub set: SetArg,
    /// Samples from the train scenes (the probe's fit).
    #[arg(long, default_value_t = 4000)]
    pub samples: usize,
    /// Samples from the val scenes (its score).
    #[arg(long, default_value_t = 2000)]
    pub val_samples: usize,
    /// Seed of the draw.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// One JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
pub struct AcousticsArgs {
    /// Scene set.
    #[arg(long)]
    pub set: SetArg,
    /// Only this scene.
    #[arg(long)]
    pub scene: Option<String>,
    /// Only scenes of this split.
    #[arg(long, conflicts_with = "scene")]
    pub split: Option<SplitArg>,
    /// Skip the synthesised responses (Eyring figures only).
    #[arg(long)]
    pub no_measure: bool,
    /// Sample rate of the measured responses in Hz (default: the set's).
    #[arg(long)]
    pub sample_rate: Option<u32>,
    /// One JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
pub struct CueArgs {
    /// Scene set.
    #[arg(long)]
    pub set: SetArg,
    /// Scenes of this split.
    #[arg(long, default_value = "train")]
    pub split: SplitArg,
    /// Samples drawn (cycling through the split's scenes).
    #[arg(long, default_value_t = 2000)]
    pub samples: usize,
    /// Seed of the draw.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Sample rate in Hz (default: the set's).
    #[arg(long)]
    pub sample_rate: Option<u32>,
    /// One JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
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

#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Policy to evaluate: `random` (uniform, STOP included), `random-walk`
    /// (random moves and turns, STOP only on the target: the published
    /// random baseline's convention), `oracle` (shortest path with the
    /// fewest turns), or a checkpoint file written by `mastavn train`.
    #[arg(long)]
    pub policy: String,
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
    /// Sample actions from a checkpoint's policy (seeded by --seed) instead
    /// of taking the most likely one.
    #[arg(long)]
    pub sample: bool,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}
