//! Validation while training ([`mastavn_run::config::ValidateSection`]): a fixed
//! set of episodes on scenes the run does not train on, played with the
//! current policy greedily and with sampled actions, on the schedule the
//! config sets. Both training loops (single-process and the learner daemon)
//! run it between updates, so a validation stalls training for its
//! duration (`ValStats::seconds`); a small set keeps that short.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use mastavn_model::Policy;
use mastavn_sim::{EnvConfig, EpisodeSet, EpisodeSpec, World};

use mastavn_run::build::build_world;
use mastavn_run::checkpoint::{save_policy, Schedule};
use mastavn_run::config::TrainConfig;
use mastavn_run::error::TrainError;
use mastavn_run::eval::{evaluate, EvalReport, NeuralPolicy};
use mastavn_run::log::{UpdateLog, ValStats};

/// Plays the validation set on schedule and keeps the best policy.
pub struct Validator {
    world: Arc<World>,
    episodes: EpisodeSet,
    env: EnvConfig,
    seed: u64,
    schedule: Schedule,
    best: Option<(f64, f64)>,
}

impl Validator {
    /// The validator `cfg` asks for (`None` when validation is off), over
    /// `world` if given (it must hold the validation sounds; see
    /// [`Validator::sounds`]), else over a world of its own.
    pub fn new(cfg: &TrainConfig, world: Option<Arc<World>>) -> Result<Option<Validator>, TrainError> {
        let v = &cfg.validate;
        if !v.enabled() {
            return Ok(None);
        }
        let world = match world {
            Some(w) => w,
            None => build_world(cfg, &[Validator::sounds(cfg)])?,
        };
        let spec = EpisodeSpec {
            set: cfg.env.set,
            split: v.split,
            sounds: v.sounds,
            seed: v.seed,
            agents: cfg.env.agents,
        };
        let episodes = EpisodeSet::generate(world.store(), spec, v.episodes)?;
        let env = EnvConfig { agents: cfg.env.agents, max_steps: cfg.env.max_steps, reward: cfg.env.reward };
        Ok(Some(Validator {
            world,
            episodes,
            env,
            seed: v.seed,
            schedule: Schedule::new(v.every, v.minutes),
            best: None,
        }))
    }

    /// The (split, sounds) whose sounds a shared world must hold.
    pub fn sounds(cfg: &TrainConfig) -> (mastavn_sim::Split, mastavn_sim::Sounds) {
        (cfg.validate.split, cfg.validate.sounds)
    }

    /// Whether a validation is due after update `done` (counted from 1).
    pub fn due(&mut self, done: u64) -> bool {
        self.schedule.due(done)
    }

    /// Plays the set with `policy`, greedy then sampled.
    pub fn run(&self, policy: &dyn Policy) -> Result<ValStats, TrainError> {
        let start = Instant::now();
        let greedy = self.play(&mut NeuralPolicy::new(policy))?;
        let sampled = self.play(&mut NeuralPolicy::sampling(policy, self.seed))?;
        let (g, s) = (&greedy.summary, &sampled.summary);
        Ok(ValStats {
            episodes: g.episodes,
            sr: g.sr.mean,
            spl: g.spl.mean,
            sna: g.sna.mean,
            sampled_sr: s.sr.mean,
            sampled_spl: s.spl.mean,
            sampled_sna: s.sna.mean,
            agreement: greedy.teacher_agreement,
            sampled_agreement: sampled.teacher_agreement,
            seconds: start.elapsed().as_secs_f64(),
        })
    }

    fn play(&self, policy: &mut NeuralPolicy<'_>) -> Result<EvalReport, TrainError> {
        Ok(evaluate(&self.world, &self.episodes, policy, self.env)?)
    }

    /// Continues the record of a resumed run: [`Validator::maybe_run`] then
    /// replaces the best policy only with one that beats `best` (greedy SR,
    /// then SPL), the best validation the run recorded before it stopped
    /// ([`best_recorded`]).
    pub fn continue_from(&mut self, best: Option<(f64, f64)>) {
        self.best = best;
    }

    /// Validates `policy` after update `done` if due; writes it to `best`
    /// if given (no optimiser state) when it beats every earlier validation
    /// (greedy SR, then SPL) of this process, and of the run before it
    /// resumed if [`Validator::continue_from`] said so. Returns what was
    /// measured.
    pub fn maybe_run(
        &mut self,
        done: u64,
        env_steps: u64,
        cfg: &TrainConfig,
        policy: &dyn Policy,
        best: Option<&Path>,
    ) -> Result<Option<ValStats>, TrainError> {
        if !self.due(done) {
            return Ok(None);
        }
        let stats = self.run(policy)?;
        let key = (stats.sr, stats.spl);
        if self.best.is_none_or(|b| key > b) {
            self.best = Some(key);
            if let Some(path) = best {
                save_policy(path, cfg, policy, None, done, env_steps)?;
            }
        }
        tracing::info!(
            update = done,
            val_sr = format!("{:.1}", stats.sr),
            val_spl = format!("{:.1}", stats.spl),
            val_sampled_sr = format!("{:.1}", stats.sampled_sr),
            val_agreement = format!("{:.1}", stats.agreement),
            seconds = format!("{:.1}", stats.seconds),
            "validation"
        );
        Ok(Some(stats))
    }
}

/// The best (greedy SR, SPL) among the validations a run's `metrics.jsonl`
/// records, every line read: also those after its last checkpoint, which a
/// resumed run trains again, since `best.safetensors` may hold one of them.
/// Lines that do not parse (a torn last line) are skipped; `None` without a
/// file or a validation.
pub fn best_recorded(metrics: &Path) -> Option<(f64, f64)> {
    let text = std::fs::read_to_string(metrics).ok()?;
    text.lines()
        .filter_map(|l| serde_json::from_str::<UpdateLog>(l).ok())
        .filter_map(|l| l.val.map(|v| (v.sr, v.spl)))
        .fold(None, |best, key| if best.is_none_or(|b| key > b) { Some(key) } else { best })
}

#[cfg(test)]
mod tests {
    use super::*;
    use mastavn_run::build::build_policy;
    use mastavn_run::checkpoint::{load_policy, obs_spec_for};

    fn tiny(validate: &str) -> TrainConfig {
        let text = format!(
            "[env]\nset = \"mp3d-like\"\nimage_size = 32\nmax_steps = 12\n[model.mast]\nd_model = 16\nheads = 2\n\
             mlp_hidden = 16\ndepth_patch = 8\n[validate]\n{validate}"
        );
        TrainConfig::parse(&text, "test").unwrap()
    }

    #[test]
    fn validation_is_off_by_default_and_deterministic_for_a_seed() {
        assert!(Validator::new(&tiny(""), None).unwrap().is_none());
        let cfg = tiny("every = 2\nepisodes = 3\nseed = 4\n");
        let mut v = Validator::new(&cfg, None).unwrap().unwrap();
        assert!(v
            .episodes
            .episodes
            .iter()
            .all(|e| cfg.env.set.split_of(e.scene_index) == mastavn_sim::Split::Val));
        let policy = build_policy(&cfg, obs_spec_for(&cfg)).unwrap();
        let a = v.run(policy.as_ref()).unwrap();
        let b = v.run(policy.as_ref()).unwrap();
        assert_eq!(
            (a.episodes, a.sr, a.spl, a.sampled_sr, a.sampled_sna),
            (3, b.sr, b.spl, b.sampled_sr, b.sampled_sna)
        );

        let dir = std::env::temp_dir().join(format!("mastavn-validate-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let best = dir.join("best.safetensors");
        assert_eq!(
            v.maybe_run(1, 10, &cfg, policy.as_ref(), Some(&best)).unwrap(),
            None,
            "not due at update 1"
        );
        assert!(!best.exists());
        let s = v.maybe_run(2, 20, &cfg, policy.as_ref(), Some(&best)).unwrap().expect("due at update 2");
        assert_eq!(s.sr, a.sr);
        let (_, _, meta) = load_policy(&best).unwrap();
        assert_eq!(meta.get(mastavn_run::checkpoint::UPDATES_KEY).map(String::as_str), Some("2"));
        // No better at update 4: the best stays the one of update 2.
        v.maybe_run(4, 40, &cfg, policy.as_ref(), Some(&best)).unwrap().expect("due at update 4");
        let (_, _, meta) = load_policy(&best).unwrap();
        assert_eq!(meta.get(mastavn_run::checkpoint::UPDATES_KEY).map(String::as_str), Some("2"));
        // A resumed run whose record is higher keeps the earlier best; one that starts
        // afresh writes its first validation.
        let mut resumed = Validator::new(&cfg, None).unwrap().unwrap();
        resumed.continue_from(Some((a.sr + 1.0, 0.0)));
        resumed.maybe_run(6, 60, &cfg, policy.as_ref(), Some(&best)).unwrap().expect("due at update 6");
        let (_, _, meta) = load_policy(&best).unwrap();
        assert_eq!(meta.get(mastavn_run::checkpoint::UPDATES_KEY).map(String::as_str), Some("2"));
        let mut fresh = Validator::new(&cfg, None).unwrap().unwrap();
        fresh.maybe_run(8, 80, &cfg, policy.as_ref(), Some(&best)).unwrap().expect("due at update 8");
        let (_, _, meta) = load_policy(&best).unwrap();
        assert_eq!(meta.get(mastavn_run::checkpoint::UPDATES_KEY).map(String::as_str), Some("8"));
        std::fs::remove_dir_all(&dir).unwrap();

        let err =
            TrainConfig::parse("[validate]\nevery = 1\nepisodes = 0\n", "test").unwrap_err().to_string();
        assert!(err.contains("validate.episodes"), "{err}");
    }

    /// The best of every recorded validation, a torn last line skipped.
    #[test]
    fn best_recorded_reads_every_validation_of_the_log() {
        let dir = std::env::temp_dir().join(format!("mastavn-best-recorded-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("metrics.jsonl");
        assert_eq!(best_recorded(&path), None, "no file");
        let line = |update: u64, val: Option<(f64, f64)>| {
            let l = UpdateLog {
                update,
                env_steps: update * 10,
                env_steps_per_s: 1.0,
                episodes: 0,
                sr: 0.0,
                spl: 0.0,
                max_policy_lag: 0,
                beta: 0.0,
                rollout_s: 0.0,
                learn_s: 0.0,
                ppo: Default::default(),
                val: val.map(|(sr, spl)| ValStats {
                    episodes: 2,
                    sr,
                    spl,
                    sna: 0.0,
                    sampled_sr: 0.0,
                    sampled_spl: 0.0,
                    sampled_sna: 0.0,
                    agreement: 0.0,
                    sampled_agreement: 0.0,
                    seconds: 1.0,
                }),
            };
            serde_json::to_string(&l).unwrap()
        };
        let text = [
            line(1, None),
            line(2, Some((50.0, 20.0))),
            line(3, Some((50.0, 30.0))),
            line(4, Some((40.0, 90.0))),
        ]
        .join("\n")
            + "\n{\"update\": 5, \"val";
        std::fs::write(&path, text).unwrap();
        assert_eq!(best_recorded(&path), Some((50.0, 30.0)), "SR first, then SPL");
        std::fs::write(&path, line(1, None) + "\n").unwrap();
        assert_eq!(best_recorded(&path), None, "no validation");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
