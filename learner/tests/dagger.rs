//! A learning test of DAgger on the whole training stack (the simulator, the
//! acoustics, MAST, the collector and the imitation update), small enough for
//! CI: a team of two imitating the oracle on two fixed episodes of one scene.
//! It can fail: playing the episodes alone (greedy, no teacher), the
//! student must come to pick the teacher's action from what it sees and
//! hears far more often than its initial weights do.

use std::sync::atomic::AtomicBool;

use mastavn_learner::train::train_inline;
use mastavn_model::Policy;
use mastavn_run::build::{build_policy, build_world, eval_episodes, obs_spec};
use mastavn_run::config::TrainConfig;
use mastavn_run::eval::{evaluate, NeuralPolicy};
use mastavn_sim::{EnvConfig, World};

const TINY_DAGGER: &str = r#"
seed = 1
algo = "dagger"
total_env_steps = 3840
rollout_steps = 16

[env]
set = "mp3d-like"
scenes = 1
episodes = 2
agents = 2
envs = 4
image_size = 32
max_steps = 60

[model]
stop_bias = -3.0

[model.mast]
d_model = 16
heads = 2
mlp_hidden = 16
depth_patch = 8

[dagger]
beta_start = 1.0
beta_end = 0.5
beta_env_steps = 0

[ppo]
lr = 0.002
epochs = 4
minibatches = 2
entropy_coef = 0.0
value_coef = 0.05

[eval]
episodes = 2
training_episodes = true
"#;

/// The greedy student playing the training episodes alone: (SR %, its
/// agreement with the teacher %).
fn play(cfg: &TrainConfig, world: &std::sync::Arc<World>, policy: &dyn Policy) -> (f64, f64) {
    let eps = eval_episodes(cfg, world).unwrap();
    let env = EnvConfig { agents: cfg.env.agents, max_steps: cfg.env.max_steps, reward: cfg.env.reward };
    let r = evaluate(world, &eps, &mut NeuralPolicy::new(policy), env).unwrap();
    (r.summary.sr.mean, r.teacher_agreement)
}

#[test]
fn dagger_moves_the_students_agreement_with_the_teacher_up() {
    // One seed's greedy play of two episodes is a noisy read-out (one wrong
    // turn sends the rest of an episode elsewhere): three runs that differ
    // in their seed (the actions' sampling and β's draws), their mean.
    let mut gains = Vec::new();
    for seed in 1..=3u64 {
        let text = TINY_DAGGER.replace("seed = 1", &format!("seed = {seed}"));
        let cfg = TrainConfig::parse(&text, "tiny dagger").unwrap();
        let world = build_world(&cfg, &[]).unwrap();
        let init = build_policy(&cfg, obs_spec(&world)).unwrap();
        let (sr0, agree0) = play(&cfg, &world, init.as_ref());
        let (trained, report) = train_inline(&cfg, None, None, &AtomicBool::new(false), |_| {}).unwrap();
        let (sr, agree) = play(&cfg, &world, trained.as_ref());
        eprintln!("seed {seed}, playing alone: SR {sr0:.0} → {sr:.0}, agreement with the teacher {agree0:.1} → {agree:.1}");
        let log = &report.log;
        assert_eq!(log.len(), 60, "3840 env steps / (16 steps × 4 envs)");
        let beta: Vec<f64> = [0, 30, 59].iter().map(|&u| log[u].beta).collect();
        assert!(beta[0] == 1.0 && (beta[1] - 0.75).abs() < 1e-12 && beta[2] > 0.5, "β {beta:?}");
        gains.push(agree - agree0);
    }
    let mean = gains.iter().sum::<f64>() / gains.len() as f64;
    assert!(mean > 10.0, "agreement gains {gains:.1?}, mean {mean:.1}");
}
