//! The training configuration: one TOML file, unknown keys refused, a `///`
//! line on every field; missing sections and fields take the defaults below
//! (presets live in this crate's `configs/`).

use std::path::Path;

use serde::{Deserialize, Serialize};

use mastavn_model::avnav::AvNavConfig;
use mastavn_model::mast::{MastConfig, Variant};
use mastavn_ppo::{Objective, PpoConfig};
use mastavn_sim::{RewardConfig, SceneSet, Sounds, Split};

/// Which policy to train.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ModelKind {
    /// MAST with encoders and decoder.
    Mast,
    /// MAST without the encoders (paper's w/o EN).
    MastNoEncoder,
    /// MAST with an MLP instead of the decoder (paper's w/o DE).
    MastNoDecoder,
    /// The AV-Nav CNN + GRU baseline (agents do not interact).
    AvNav,
}

/// The environments the actors run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EnvSection {
    /// Scene set: "replica-like" or "mp3d-like".
    pub set: SceneSet,
    /// Split training episodes are drawn from.
    pub split: Split,
    /// Use only the first `scenes` scenes of the split (0 = all), for small
    /// experiments.
    pub scenes: usize,
    /// Repeat the first `episodes` episodes of the training stream (0 =
    /// fresh episodes forever): a small fixed training set.
    pub episodes: usize,
    /// Agents per environment (1..=8).
    pub agents: usize,
    /// Environments stepped together by the actor.
    pub envs: usize,
    /// Threads an actor (or `train --inline`) steps its environments and
    /// runs the policy's `act` on: the environments are cut into this many
    /// runs, rendered, heard and acted for in parallel. Results do not
    /// depend on it. 0 = every core for
    /// `train --inline`; the cores divided by the actors in sync mode
    /// (actors and learner take turns on the cores); 1 in async mode (they
    /// run at the same time) or when `runtime.pin` puts each actor on one
    /// core.
    pub threads: usize,
    /// Step limit per episode.
    pub max_steps: u32,
    /// Depth image side in pixels.
    pub image_size: u32,
    /// Reward shaping.
    pub reward: RewardConfig,
    /// Seed of the training episode stream.
    pub episode_seed: u64,
}

impl Default for EnvSection {
    fn default() -> Self {
        EnvSection {
            set: SceneSet::ReplicaLike,
            split: Split::Train,
            scenes: 0,
            episodes: 0,
            agents: 2,
            envs: 8,
            threads: 0,
            max_steps: 500,
            image_size: 64,
            reward: RewardConfig::default(),
            episode_seed: 0,
        }
    }
}

/// Acoustics settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AudioSection {
    /// Sample rate in Hz (0 = the set's: 44100 replica-like, 16000 mp3d-like).
    pub sample_rate: u32,
    /// RIR length in seconds.
    pub rir_seconds: f32,
    /// Image-source order.
    pub image_order: u32,
    /// Megabytes of RIRs cached per process.
    pub rir_cache_mb: usize,
    /// Megabytes of RIR spectra cached per process (one is 560 KB at 44.1 kHz
    /// with 0.5 s RIRs): a spectrogram miss whose RIR spectrum is kept skips a
    /// forward FFT (0 disables it).
    pub rir_spectrum_cache_mb: usize,
    /// Megabytes of spectrograms cached per process.
    pub spectrogram_cache_mb: usize,
    /// Megabytes of source-window spectra cached per process (by sound and
    /// second; one is 560 KB at 44.1 kHz).
    pub source_cache_mb: usize,
}

impl Default for AudioSection {
    fn default() -> Self {
        AudioSection {
            sample_rate: 0,
            rir_seconds: 0.5,
            image_order: 2,
            rir_cache_mb: 256,
            rir_spectrum_cache_mb: 256,
            spectrogram_cache_mb: 512,
            source_cache_mb: 128,
        }
    }
}

/// The policy.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ModelSection {
    /// Which policy.
    pub kind: ModelKind,
    /// MAST hyper-parameters (`variant` is set from `kind`).
    pub mast: MastConfig,
    /// AV-Nav hyper-parameters.
    pub avnav: AvNavConfig,
    /// Initial bias of the STOP logit (`head.actor.b[0]`); 0 starts from the
    /// uniform policy. Negative values make early STOPs rare, so agents move
    /// and meet the distance reward before a wrong STOP freezes them (with
    /// a uniform start a quarter of all actions are STOPs and the team is
    /// frozen within a few steps).
    pub stop_bias: f32,
}

impl Default for ModelSection {
    fn default() -> Self {
        ModelSection {
            kind: ModelKind::Mast,
            mast: MastConfig::default(),
            avnav: AvNavConfig::default(),
            stop_bias: 0.0,
        }
    }
}

impl ModelSection {
    /// The MAST config with the variant `kind` asks for.
    pub fn mast_config(&self) -> MastConfig {
        let variant = match self.kind {
            ModelKind::MastNoEncoder => Variant::NoEncoder,
            ModelKind::MastNoDecoder => Variant::NoDecoder,
            _ => Variant::Full,
        };
        MastConfig { variant, ..self.mast }
    }
}

/// Evaluation at the end of training.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EvalSection {
    /// Episodes (0 skips the evaluation).
    pub episodes: usize,
    /// Split of the evaluation scenes.
    pub split: Split,
    /// Heard or unheard sounds.
    pub sounds: Sounds,
    /// Seed of the evaluation episode set.
    pub seed: u64,
    /// Evaluate on the run's own training episodes (the first `episodes`
    /// of the training stream: same scenes, seed and sounds; with
    /// `env.episodes = k` each of the k is played `episodes / k` times)
    /// instead of a fresh set drawn from `split`, `sounds` and `seed`.
    pub training_episodes: bool,
    /// Greedy actions (true) or actions sampled from the policy (false,
    /// seeded by `seed`).
    pub greedy: bool,
}

/// Validation while training: a fixed episode set played with the current
/// policy, greedy and sampled, every `every` updates and/or every `minutes`
/// (both 0: off). The learner logs `val` in `metrics.jsonl` and keeps the
/// best policy so far (greedy SR, then SPL) in `best.safetensors` beside the
/// checkpoint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ValidateSection {
    /// Validate after every this many updates (0: not by count).
    pub every: u64,
    /// Validate whenever this many minutes have passed since the last (0:
    /// not by time).
    pub minutes: f64,
    /// Episodes of the validation set.
    pub episodes: usize,
    /// Split of its scenes.
    pub split: Split,
    /// Heard or unheard sounds.
    pub sounds: Sounds,
    /// Seed of the episode set and of the sampled play.
    pub seed: u64,
}

impl Default for ValidateSection {
    fn default() -> Self {
        ValidateSection {
            every: 0,
            minutes: 0.0,
            episodes: 50,
            split: Split::Val,
            sounds: Sounds::Heard,
            seed: 0,
        }
    }
}

impl ValidateSection {
    /// Whether validation is on.
    pub fn enabled(&self) -> bool {
        self.every > 0 || self.minutes > 0.0
    }
}

impl Default for EvalSection {
    fn default() -> Self {
        EvalSection {
            episodes: 50,
            split: Split::Train,
            sounds: Sounds::Heard,
            seed: 1,
            training_episodes: false,
            greedy: true,
        }
    }
}

/// How the policy learns.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Algo {
    /// PPO on the environment's rewards (the paper's method).
    #[default]
    Ppo,
    /// DAgger (Ross et al. 2011): the oracle is the teacher. Each agent-step's
    /// behaviour action is the teacher's with probability β (the `[dagger]`
    /// schedule), else the policy's sample; the update minimises the
    /// cross-entropy of the policy's logits against the teacher's action over
    /// active agent-steps, plus the PPO value loss on the environment's returns
    /// (so the critic is ready for PPO fine-tuning with `train --init`). The
    /// teacher sees the map and the target, the policy only depth and
    /// spectrograms: it is privileged during training alone.
    Dagger,
}

/// DAgger's teacher share β: the probability that an agent-step's behaviour
/// action is the teacher's, falling linearly from `beta_start` to `beta_end`
/// over the first `beta_env_steps` environment steps and staying there.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DaggerSection {
    /// β at the first update, in [0, 1].
    pub beta_start: f64,
    /// β from the end of the fall on, in [0, 1].
    pub beta_end: f64,
    /// Environment steps over which β falls (0: the whole run).
    pub beta_env_steps: u64,
}

impl Default for DaggerSection {
    fn default() -> Self {
        DaggerSection { beta_start: 1.0, beta_end: 0.0, beta_env_steps: 0 }
    }
}

/// How the actors' rollouts meet the learner's weight versions.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// Every actor sends one rollout per weight version and waits for the
    /// next: on-policy, bit-reproducible for a seed.
    Sync,
    /// Actors never wait; the learner trains on whatever arrives, dropping
    /// (and counting) rollouts more than `max_policy_lag` versions old.
    Async,
}

impl std::fmt::Display for Mode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Mode::Sync => "sync",
            Mode::Async => "async",
        })
    }
}

/// The distributed runtime (ignored by `train --inline`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RuntimeSection {
    /// Actor processes; each runs `env.envs` environments, so one update
    /// trains on `actors × env.envs` environments' segments.
    pub actors: usize,
    /// "sync" or "async".
    pub mode: Mode,
    /// Async mode: oldest behaviour weight version accepted, in versions
    /// behind the learner's.
    pub max_policy_lag: u64,
    /// Pin the learner to cores 0 .. `ppo.threads` and actor i to core
    /// (`ppo.threads` + i) mod cores.
    pub pin: bool,
}

impl Default for RuntimeSection {
    fn default() -> Self {
        RuntimeSection { actors: 2, mode: Mode::Sync, max_policy_lag: 2, pin: false }
    }
}

/// Everything a training run needs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// Seed of action sampling and minibatch order.
    pub seed: u64,
    /// "ppo" or "dagger" (imitation of the oracle; see [`Algo`]).
    pub algo: Algo,
    /// Stop after this many environment steps (steps × environments).
    pub total_env_steps: u64,
    /// Steps per rollout segment (BPTT length).
    pub rollout_steps: usize,
    /// Write a checkpoint every this many updates (0: only at the end).
    pub checkpoint_every: u64,
    /// Also write one whenever this many minutes have passed since the last
    /// (0: off), so a run stopped anywhere loses at most that much.
    pub checkpoint_minutes: f64,
    /// Environments.
    pub env: EnvSection,
    /// Acoustics.
    pub audio: AudioSection,
    /// Policy.
    pub model: ModelSection,
    /// PPO (its optimiser, epochs, minibatches, value and entropy terms serve
    /// DAgger's update too).
    pub ppo: PpoConfig,
    /// DAgger's teacher schedule (read when `algo = "dagger"`).
    pub dagger: DaggerSection,
    /// Final evaluation.
    pub eval: EvalSection,
    /// Validation while training.
    pub validate: ValidateSection,
    /// Actor and learner processes.
    pub runtime: RuntimeSection,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            seed: 0,
            algo: Algo::Ppo,
            total_env_steps: 20_000,
            rollout_steps: 32,
            checkpoint_every: 0,
            checkpoint_minutes: 0.0,
            env: EnvSection::default(),
            audio: AudioSection::default(),
            model: ModelSection::default(),
            ppo: PpoConfig::default(),
            dagger: DaggerSection::default(),
            eval: EvalSection::default(),
            validate: ValidateSection::default(),
            runtime: RuntimeSection::default(),
        }
    }
}

/// What is wrong with a config.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config {path}: {cause}")]
    Read {
        /// File.
        path: String,
        /// Cause.
        cause: std::io::Error,
    },
    /// TOML syntax, an unknown key or a wrong type (the message names it).
    #[error("config {path}: {message}")]
    Parse {
        /// File.
        path: String,
        /// toml's message, with the key and line.
        message: String,
    },
    /// A value that cannot work.
    #[error("config {path}: `{key}` = {value}: {reason}")]
    Value {
        /// File.
        path: String,
        /// Dotted key.
        key: String,
        /// The value.
        value: String,
        /// Why not.
        reason: String,
    },
}

/// The built-in presets, by name.
pub const PRESETS: [(&str, &str); 7] = [
    ("smoke", include_str!("../configs/smoke.toml")),
    ("replica-dagger", include_str!("../configs/replica-dagger.toml")),
    ("replica", include_str!("../configs/replica.toml")),
    ("mp3d", include_str!("../configs/mp3d.toml")),
    ("ablation-no-encoder", include_str!("../configs/ablation-no-encoder.toml")),
    ("ablation-no-decoder", include_str!("../configs/ablation-no-decoder.toml")),
    ("avnav", include_str!("../configs/avnav.toml")),
];

impl TrainConfig {
    /// Parses TOML text (`origin` names it in errors) and validates it.
    pub fn parse(text: &str, origin: &str) -> Result<TrainConfig, ConfigError> {
        let cfg: TrainConfig = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: origin.to_string(),
            message: e.to_string().trim().to_string(),
        })?;
        cfg.validate(origin)?;
        Ok(cfg)
    }

    /// A preset name (see [`PRESETS`]) or a path to a TOML file.
    pub fn load(name_or_path: &str) -> Result<TrainConfig, ConfigError> {
        if let Some((_, text)) = PRESETS.iter().find(|(n, _)| *n == name_or_path) {
            return TrainConfig::parse(text, &format!("preset `{name_or_path}`"));
        }
        let text = std::fs::read_to_string(Path::new(name_or_path))
            .map_err(|cause| ConfigError::Read { path: name_or_path.to_string(), cause })?;
        TrainConfig::parse(&text, name_or_path)
    }

    /// Checks values serde cannot.
    pub fn validate(&self, origin: &str) -> Result<(), ConfigError> {
        let bad = |key: &str, value: String, reason: &str| {
            Err(ConfigError::Value {
                path: origin.to_string(),
                key: key.to_string(),
                value,
                reason: reason.to_string(),
            })
        };
        if !(1..=8).contains(&self.env.agents) {
            return bad("env.agents", self.env.agents.to_string(), "must be in 1..=8");
        }
        if self.env.envs == 0 {
            return bad("env.envs", "0".into(), "must be at least 1");
        }
        if self.env.threads > 256 {
            return bad(
                "env.threads",
                self.env.threads.to_string(),
                "must be in 0..=256 (0: cores / actors)",
            );
        }
        if self.env.max_steps == 0 {
            return bad("env.max_steps", "0".into(), "must be at least 1");
        }
        if self.env.image_size == 0 || self.env.image_size > 1024 {
            return bad("env.image_size", self.env.image_size.to_string(), "must be in 1..=1024");
        }
        if !self.model.stop_bias.is_finite() || self.model.stop_bias.abs() > 20.0 {
            return bad("model.stop_bias", self.model.stop_bias.to_string(), "must be in [-20, 20]");
        }
        if !(1..=64).contains(&self.runtime.actors) {
            return bad("runtime.actors", self.runtime.actors.to_string(), "must be in 1..=64");
        }
        if self.rollout_steps == 0 {
            return bad("rollout_steps", "0".into(), "must be at least 1");
        }
        if self.total_env_steps == 0 {
            return bad("total_env_steps", "0".into(), "must be at least 1");
        }
        if !(self.validate.minutes >= 0.0 && self.validate.minutes.is_finite()) {
            return bad(
                "validate.minutes",
                self.validate.minutes.to_string(),
                "must be a number of minutes ≥ 0",
            );
        }
        if self.validate.enabled() && self.validate.episodes == 0 {
            return bad("validate.episodes", "0".into(), "must be at least 1 when validation is on");
        }
        if !(self.checkpoint_minutes >= 0.0 && self.checkpoint_minutes.is_finite()) {
            return bad(
                "checkpoint_minutes",
                self.checkpoint_minutes.to_string(),
                "must be a number of minutes ≥ 0",
            );
        }
        for (key, beta) in
            [("dagger.beta_start", self.dagger.beta_start), ("dagger.beta_end", self.dagger.beta_end)]
        {
            if !(0.0..=1.0).contains(&beta) {
                return bad(key, beta.to_string(), "must be a probability in [0, 1]");
            }
        }
        if !(self.audio.rir_seconds > 0.0 && self.audio.rir_seconds <= 10.0) {
            return bad("audio.rir_seconds", self.audio.rir_seconds.to_string(), "must be in (0, 10]");
        }
        if self.ppo.minibatches > self.env.envs {
            return bad(
                "ppo.minibatches",
                self.ppo.minibatches.to_string(),
                "must not exceed env.envs (minibatches split by environment)",
            );
        }
        match self.ppo.validate() {
            Ok(()) => {}
            Err(mastavn_ppo::PpoError::Config { key, value, reason }) => {
                return bad(&format!("ppo.{key}"), value, reason);
            }
            Err(e) => {
                return Err(ConfigError::Value {
                    path: origin.to_string(),
                    key: "ppo".into(),
                    value: String::new(),
                    reason: e.to_string(),
                });
            }
        }
        Ok(())
    }

    /// Audio sample rate in use.
    pub fn sample_rate(&self) -> u32 {
        if self.audio.sample_rate == 0 {
            self.env.set.sample_rate()
        } else {
            self.audio.sample_rate
        }
    }

    /// Threads an actor steps its environments on: `env.threads`, or when
    /// it is 0, for `train --inline` (`actors` = None) every core, for one of
    /// `actors` actor processes the cores divided by the actors in sync mode
    /// and 1 in async mode or with `runtime.pin`.
    pub fn env_threads(&self, actors: Option<usize>) -> usize {
        if self.env.threads > 0 {
            return self.env.threads;
        }
        let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
        match actors {
            None => cores,
            Some(_) if self.runtime.pin || self.runtime.mode == Mode::Async => 1,
            Some(k) => (cores / k.max(1)).max(1),
        }
    }

    /// What the learner's update minimises.
    pub fn objective(&self) -> Objective {
        match self.algo {
            Algo::Ppo => Objective::Ppo,
            Algo::Dagger => Objective::Imitation,
        }
    }

    /// β for the rollouts of update `u` (0-based; made with weight version
    /// `u + 1`) of a run with `actors` actors: 0 for PPO, else the `[dagger]`
    /// schedule, linear in the environment steps trained on before update `u`.
    pub fn teacher_share(&self, u: u64, actors: usize) -> f64 {
        if self.algo != Algo::Dagger {
            return 0.0;
        }
        let d = &self.dagger;
        let per = (self.rollout_steps * self.env.envs * actors.max(1)) as u64;
        let span = if d.beta_env_steps == 0 { self.total_env_steps } else { d.beta_env_steps };
        let frac = ((u * per) as f64 / span as f64).min(1.0);
        d.beta_start + (d.beta_end - d.beta_start) * frac
    }

    /// Number of PPO updates a run with `actors` actors makes (each update
    /// trains on one segment of every actor's `env.envs` environments).
    pub fn updates_for(&self, actors: usize) -> u64 {
        let per = (self.rollout_steps * self.env.envs * actors.max(1)) as u64;
        self.total_env_steps.div_ceil(per)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_preset_parses_and_the_dagger_preset_imitates_on_the_whole_split() {
        for (name, _) in PRESETS {
            TrainConfig::load(name).unwrap_or_else(|e| panic!("preset {name}: {e}"));
        }
        let d = TrainConfig::load("replica-dagger").unwrap();
        assert_eq!(
            (d.algo, d.env.scenes, d.env.episodes, d.env.set),
            (Algo::Dagger, 0, 0, SceneSet::ReplicaLike)
        );
        assert_eq!((d.eval.split, d.validate.split), (Split::Test, Split::Val));
        assert_eq!(d.teacher_share(0, 1), 1.0);
    }

    #[test]
    fn the_teacher_share_falls_linearly_then_holds_and_is_zero_for_ppo() {
        // 32 steps × 8 envs × 2 actors = 512 env steps per update.
        let text =
            "algo = \"dagger\"\ntotal_env_steps = 10240\n[env]\nenvs = 8\n[dagger]\nbeta_env_steps = 2048\n";
        let cfg = TrainConfig::parse(text, "test").unwrap();
        assert_eq!(cfg.objective(), Objective::Imitation);
        let beta: Vec<f64> = (0..6).map(|u| cfg.teacher_share(u, 2)).collect();
        assert_eq!(beta, [1.0, 0.75, 0.5, 0.25, 0.0, 0.0]);
        // Over the whole run when beta_env_steps is 0: 20 updates of 512.
        let whole =
            TrainConfig { dagger: DaggerSection { beta_env_steps: 0, beta_end: 0.2, ..cfg.dagger }, ..cfg };
        assert!((whole.teacher_share(10, 2) - 0.6).abs() < 1e-12);
        assert!((whole.teacher_share(40, 2) - 0.2).abs() < 1e-12);
        let ppo = TrainConfig { algo: Algo::Ppo, ..whole };
        assert_eq!((ppo.teacher_share(0, 2), ppo.objective()), (0.0, Objective::Ppo));
        let err = TrainConfig::parse("[dagger]\nbeta_start = 1.5\n", "test").unwrap_err().to_string();
        assert!(err.contains("dagger.beta_start") && err.contains("1.5"), "{err}");
        let err = TrainConfig::parse("algo = \"bc\"\n", "test").unwrap_err().to_string();
        assert!(err.contains("`bc`") && err.contains("dagger"), "{err}");
    }
}
