//! The training log: one [`UpdateLog`] line per update in `metrics.jsonl`,
//! the validations' [`ValStats`] inside it, and a run's [`TrainReport`].

use serde::{Deserialize, Serialize};

use mastavn_ppo::UpdateStats;
use mastavn_sim::metrics::Summary;

/// One line of the training log.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct UpdateLog {
    /// Updates done.
    pub update: u64,
    /// Environment steps so far.
    pub env_steps: u64,
    /// Environment steps per second of wall time so far.
    pub env_steps_per_s: f64,
    /// Episodes finished during this segment.
    pub episodes: usize,
    /// Success rate over the last 100 finished episodes, %.
    pub sr: f64,
    /// SPL over the last 100 finished episodes, %.
    pub spl: f64,
    /// Largest policy lag (versions) among the rollouts of this update (0
    /// in single-process training and in sync mode).
    #[serde(default)]
    pub max_policy_lag: u64,
    /// DAgger's teacher share β of this update's rollouts (0 for PPO); in
    /// async mode, of those acted with the newest weights (older versions'
    /// rollouts had the β of their version, up to `max_policy_lag` updates
    /// earlier in the schedule).
    #[serde(default)]
    pub beta: f64,
    /// Wall seconds this update waited for its rollouts: collecting them in
    /// single-process training; in the distributed runtime, from the end of
    /// the previous update's validation and checkpoint until the last rollout
    /// arrived (in sync mode the rest of the actors' collection, which starts
    /// when the weights are published, before that validation).
    #[serde(default)]
    pub rollout_s: f64,
    /// Wall seconds of the update itself (PPO or imitation, every epoch).
    #[serde(default)]
    pub learn_s: f64,
    /// PPO statistics of this update.
    pub ppo: UpdateStats,
    /// The validation run after this update, if one was.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub val: Option<ValStats>,
}

/// What a run produced.
#[derive(Clone, Debug, Serialize)]
pub struct TrainReport {
    /// Every update's log line.
    pub log: Vec<UpdateLog>,
    /// Wall time, seconds.
    pub seconds: f64,
    /// Environment steps taken.
    pub env_steps: u64,
    /// Stopped (by its stop flag) before the budget was reached.
    pub interrupted: bool,
    /// The final evaluation, if configured and not interrupted.
    pub eval: Option<Summary>,
}

/// One validation's results (percent).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ValStats {
    /// Episodes played (each way).
    pub episodes: usize,
    /// Greedy success rate.
    pub sr: f64,
    /// Greedy SPL.
    pub spl: f64,
    /// Greedy SNA.
    pub sna: f64,
    /// Success rate with sampled actions.
    pub sampled_sr: f64,
    /// SPL with sampled actions.
    pub sampled_spl: f64,
    /// SNA with sampled actions.
    pub sampled_sna: f64,
    /// Share of the greedy policy's decisions that were the teacher's
    /// (the oracle's action from the same pose).
    #[serde(default)]
    pub agreement: f64,
    /// The same for sampled actions.
    #[serde(default)]
    pub sampled_agreement: f64,
    /// Wall time the validation took, seconds.
    pub seconds: f64,
}
