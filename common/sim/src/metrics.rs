//! Episode metrics and their summary (paper §4.1.3).
//!
//! Metrics are taken on the **first agent to finish**: in a successful
//! episode the agent that stopped on the target (the lowest index on a tie);
//! otherwise nobody completed the task, success, SPL and SNA are 0, and the
//! distance to goal is that of the agent that ended closest to the target.
//! - SPL = S · d₀ / max(d₀, path length), d₀ the geodesic start distance.
//! - SNA = S · n* / max(n*, actions taken), n* the fewest actions (turns and
//!   the final STOP included) along a shortest path from the start pose.
//!
//! Summaries give means in percent with a 95% confidence half-width from the
//! normal approximation (1.96 · sample std / √n).

use serde::{Deserialize, Serialize};

use crate::env::{Env, Outcome};

/// Metrics of one finished episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMetrics {
    /// Episode id.
    pub episode: u32,
    /// Scene name.
    pub scene: String,
    /// The agent the metrics are taken on.
    pub agent: usize,
    /// Whether an agent stopped on the target.
    pub success: bool,
    /// Success weighted by path length, in [0, 1].
    pub spl: f64,
    /// Success weighted by number of actions, in [0, 1].
    pub sna: f64,
    /// Geodesic distance of that agent to the target at the end, metres.
    pub distance_to_goal: f64,
    /// Steps the episode lasted.
    pub steps: u32,
}

/// SPL of one agent.
pub fn spl(success: bool, start_distance: f64, path_length: f64) -> f64 {
    if !success {
        return 0.0;
    }
    if start_distance <= 0.0 {
        return 1.0;
    }
    start_distance / start_distance.max(path_length)
}

/// SNA of one agent.
pub fn sna(success: bool, optimal_actions: u32, actions: u32) -> f64 {
    if !success {
        return 0.0;
    }
    optimal_actions as f64 / optimal_actions.max(actions).max(1) as f64
}

impl EpisodeMetrics {
    /// The metrics of `env`'s finished episode.
    ///
    /// # Panics
    /// If the episode is still running.
    pub fn of(env: &Env) -> EpisodeMetrics {
        let outcome = env.outcome();
        assert!(outcome.done(), "metrics of a running episode");
        let agents = env.agents();
        let goal = env.goal();
        let (agent, success) = match outcome {
            Outcome::Success { agent } => (agent, true),
            _ => {
                let closest = (0..agents.len())
                    .min_by_key(|&i| (goal.distance(agents[i].pose.node), i))
                    .expect("at least one agent");
                (closest, false)
            }
        };
        let a = &agents[agent];
        let grid = env.scene().grid as f64;
        EpisodeMetrics {
            episode: env.episode_id(),
            scene: env.scene().name.clone(),
            agent,
            success,
            spl: spl(success, a.start_distance as f64, a.moves as f64),
            sna: sna(success, a.optimal_actions, a.actions),
            distance_to_goal: goal.distance(a.pose.node) as f64 * grid,
            steps: env.steps(),
        }
    }
}

/// Mean of a metric with its 95% confidence half-width.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Estimate {
    /// Mean.
    pub mean: f64,
    /// Half-width of the 95% confidence interval.
    pub ci95: f64,
}

impl Estimate {
    /// From samples (0 ± 0 when empty).
    pub fn of(values: impl Iterator<Item = f64> + Clone) -> Estimate {
        let n = values.clone().count();
        if n == 0 {
            return Estimate { mean: 0.0, ci95: 0.0 };
        }
        let mean = values.clone().sum::<f64>() / n as f64;
        if n == 1 {
            return Estimate { mean, ci95: 0.0 };
        }
        let var = values.map(|v| (v - mean) * (v - mean)).sum::<f64>() / (n - 1) as f64;
        Estimate { mean, ci95: 1.96 * (var / n as f64).sqrt() }
    }

    fn scaled(self, k: f64) -> Estimate {
        Estimate { mean: self.mean * k, ci95: self.ci95 * k }
    }
}

/// Metrics over an episode set; SR, SPL and SNA in percent.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Episodes evaluated.
    pub episodes: usize,
    /// Success rate, %.
    pub sr: Estimate,
    /// SPL, %.
    pub spl: Estimate,
    /// SNA, %.
    pub sna: Estimate,
    /// Distance to goal at the end, metres.
    pub distance_to_goal: Estimate,
    /// Mean episode length in steps.
    pub mean_steps: f64,
}

impl Summary {
    /// Summarises per-episode metrics.
    pub fn of(metrics: &[EpisodeMetrics]) -> Summary {
        let it = metrics.iter();
        Summary {
            episodes: metrics.len(),
            sr: Estimate::of(it.clone().map(|m| f64::from(u8::from(m.success)))).scaled(100.0),
            spl: Estimate::of(it.clone().map(|m| m.spl)).scaled(100.0),
            sna: Estimate::of(it.clone().map(|m| m.sna)).scaled(100.0),
            distance_to_goal: Estimate::of(it.clone().map(|m| m.distance_to_goal)),
            mean_steps: if metrics.is_empty() {
                0.0
            } else {
                it.map(|m| m.steps as f64).sum::<f64>() / metrics.len() as f64
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spl_on_hand_computed_cases() {
        // Optimal path: d0 = path = 6 → 1.
        assert_eq!(spl(true, 6.0, 6.0), 1.0);
        // Detour: 6 / 8 = 0.75.
        assert_eq!(spl(true, 6.0, 8.0), 0.75);
        // Failure scores 0 however short the path.
        assert_eq!(spl(false, 6.0, 6.0), 0.0);
    }

    #[test]
    fn sna_on_hand_computed_cases() {
        // n* = 4 moves + 1 turn + STOP = 6; taken 6 → 1; taken 8 → 0.75.
        assert_eq!(sna(true, 6, 6), 1.0);
        assert_eq!(sna(true, 6, 8), 0.75);
        assert_eq!(sna(false, 6, 6), 0.0);
    }

    #[test]
    fn summary_means_and_interval() {
        let m = |success: bool, spl: f64| EpisodeMetrics {
            episode: 0,
            scene: "s".into(),
            agent: 0,
            success,
            spl,
            sna: spl,
            distance_to_goal: 0.0,
            steps: 10,
        };
        let s = Summary::of(&[m(true, 1.0), m(false, 0.0), m(true, 0.5), m(false, 0.0)]);
        assert_eq!(s.episodes, 4);
        assert!((s.sr.mean - 50.0).abs() < 1e-12);
        assert!((s.spl.mean - 37.5).abs() < 1e-12);
        // Sample std of {1,0,1,0} is sqrt(1/3); half-width 1.96·sqrt(1/3)/2.
        let expect = 100.0 * 1.96 * (1.0f64 / 3.0).sqrt() / 2.0;
        assert!((s.sr.ci95 - expect).abs() < 1e-9, "{}", s.sr.ci95);
    }
}
