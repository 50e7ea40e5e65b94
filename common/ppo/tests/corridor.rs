//! Learning test: PPO through the public API must solve a tiny multi-agent task.
//!
//! Task: each of N = 2 agents per environment stands on its own corridor of 5 cells
//! (0..=4) and sees its cell one-hot. Actions: LEFT, RIGHT, STOP. STOP on cell 4 earns +1;
//! STOP anywhere ends that agent's part of the episode (it is then inactive, as a frozen
//! agent in MASTAVN), as does the step limit for the whole environment. Every action of an
//! active agent costs 0.01. The environment's episode ends when both agents have stopped or
//! after 10 steps. The optimal policy is RIGHT on cells 0..=3 and STOP on cell 4.
//!
//! The policy is a 2-layer tanh MLP (orthogonal init) with a 3-logit actor head and a value
//! head, trained by `mastavn_ppo::update`; everything is seeded, so the run is identical
//! every time.

use mastavn_nn::init::orthogonal;
use mastavn_nn::optim::Adam;
use mastavn_nn::{argmax_rows, sample_categorical, ParamId, ParamStore, Random, Rng, Tape, Tensor, Var};
use mastavn_ppo::{update_with, AgentStep, Objective, PpoConfig, Rollout, ValueNorm};

const CELLS: usize = 5;
const GOAL: usize = CELLS - 1;
const LEFT: usize = 0;
const RIGHT: usize = 1;
const STOP: usize = 2;
const MAX_STEPS: usize = 10;
const HIDDEN: usize = 32;

/// E environments of N agents.
struct Corridors {
    pos: Vec<usize>,
    active: Vec<bool>,
    steps: Vec<usize>,
    agents: usize,
    rng: Rng,
}

impl Corridors {
    fn new(envs: usize, agents: usize, seed: u64) -> Self {
        let mut c = Corridors {
            pos: vec![0; envs * agents],
            active: vec![true; envs * agents],
            steps: vec![0; envs],
            agents,
            rng: Rng::new(seed),
        };
        (0..envs).for_each(|e| c.reset(e));
        c
    }

    fn reset(&mut self, e: usize) {
        for n in 0..self.agents {
            self.pos[e * self.agents + n] = self.rng.below(GOAL);
            self.active[e * self.agents + n] = true;
        }
        self.steps[e] = 0;
    }

    /// Applies the actions of env `e`'s agents; returns the rewards and whether the episode
    /// ended (in which case the env has been reset).
    fn step(&mut self, e: usize, actions: &[usize]) -> (Vec<f32>, bool) {
        let mut rewards = vec![0.0; self.agents];
        for (n, &a) in actions.iter().enumerate() {
            let i = e * self.agents + n;
            if !self.active[i] {
                continue;
            }
            rewards[n] = -0.01;
            match a {
                LEFT => self.pos[i] = self.pos[i].saturating_sub(1),
                RIGHT => self.pos[i] = (self.pos[i] + 1).min(GOAL),
                _ => {
                    rewards[n] += if self.pos[i] == GOAL { 1.0 } else { 0.0 };
                    self.active[i] = false;
                }
            }
        }
        self.steps[e] += 1;
        let agents = e * self.agents..(e + 1) * self.agents;
        let done = self.steps[e] >= MAX_STEPS || self.active[agents].iter().all(|a| !a);
        if done {
            self.reset(e);
        }
        (rewards, done)
    }
}

/// Trunk 5 → 32 → 32 (tanh), actor head 32 → 3, critic head 32 → 1.
struct Mlp {
    layers: [(ParamId, ParamId); 4],
}

impl Mlp {
    fn new(store: &mut ParamStore, seed: u64) -> Self {
        let mut rng = Rng::new(seed);
        let mut layer = |name: &str, inp: usize, out: usize, gain: f32| {
            let w =
                store.insert(&format!("{name}.w"), orthogonal(&[inp, out], gain, &mut rng).unwrap()).unwrap();
            let b = store.insert(&format!("{name}.b"), Tensor::zeros(&[out]).unwrap()).unwrap();
            (w, b)
        };
        let g = 2f32.sqrt();
        let layers = [
            layer("fc0", CELLS, HIDDEN, g),
            layer("fc1", HIDDEN, HIDDEN, g),
            layer("actor", HIDDEN, 3, 0.01),
            layer("critic", HIDDEN, 1, 1.0),
        ];
        Mlp { layers }
    }

    /// (logits [B, 3], values [B, 1]) for cells `cells`.
    fn forward<'a>(
        &self,
        tape: &mut Tape<'a>,
        store: &'a ParamStore,
        cells: &[usize],
    ) -> mastavn_nn::Result<(Var, Var)> {
        let mut onehot = vec![0.0; cells.len() * CELLS];
        cells.iter().enumerate().for_each(|(r, &c)| onehot[r * CELLS + c] = 1.0);
        let x = tape.constant(Tensor::from_vec(&[cells.len(), CELLS], onehot)?);
        let linear = |tape: &mut Tape<'a>, x: Var, (w, b): (ParamId, ParamId)| {
            let (w, b) = (tape.param(store, w), tape.param(store, b));
            let y = tape.matmul(x, w)?;
            tape.bias_add(y, b)
        };
        let h = linear(tape, x, self.layers[0])?;
        let h = tape.tanh(h);
        let h = linear(tape, h, self.layers[1])?;
        let h = tape.tanh(h);
        let logits = linear(tape, h, self.layers[2])?;
        let values = linear(tape, h, self.layers[3])?;
        Ok((logits, values))
    }

    /// The greedy action and the probability of the optimal action, per cell.
    fn policy(&self, store: &ParamStore) -> (Vec<usize>, Vec<f32>) {
        let mut tape = Tape::no_grad();
        let (logits, _) = self.forward(&mut tape, store, &(0..CELLS).collect::<Vec<_>>()).unwrap();
        let lp = tape.categorical_log_prob(logits, &OPTIMAL).unwrap();
        (argmax_rows(tape.value(logits)), tape.value(lp).data().iter().map(|l| l.exp()).collect())
    }

    /// Greedy optimal in every cell, and the optimal action sampled with probability ≥ 0.9.
    fn solved(&self, store: &ParamStore) -> bool {
        let (greedy, p) = self.policy(store);
        greedy == OPTIMAL && p.iter().all(|&p| p >= 0.9)
    }
}

const OPTIMAL: [usize; CELLS] = [RIGHT, RIGHT, RIGHT, RIGHT, STOP];

#[test]
fn ppo_learns_the_optimal_corridor_policy() {
    let cfg = PpoConfig { clip: 0.2, value_clip: 0.2, lr: 3e-3, minibatches: 2, ..PpoConfig::default() };
    learns_the_corridor(cfg, 1.0);
}

/// MAPPO's value normalisation with its Huber loss (δ 10) and SoundSpaces' linear clip
/// decay, on rewards 100 times larger: the critic regresses unit-scale targets and PPO
/// still solves the corridor.
#[test]
fn ppo_with_value_normalisation_learns_the_corridor_at_any_reward_scale() {
    let cfg = PpoConfig {
        clip: 0.2,
        value_clip: 0.2,
        lr: 3e-3,
        minibatches: 2,
        value_norm: true,
        huber_delta: 10.0,
        clip_decay: true,
        ..PpoConfig::default()
    };
    learns_the_corridor(cfg, 100.0);
}

/// Trains the MLP on the corridors (rewards × `reward_scale`) until it is optimal for 5
/// updates in a row; panics if that takes more than 150.
fn learns_the_corridor(cfg: PpoConfig, reward_scale: f32) {
    let (steps, envs, agents) = (16, 8, 2);
    cfg.validate().unwrap();
    let mut value_norm = ValueNorm::default();
    let mut store = ParamStore::new();
    let mlp = Mlp::new(&mut store, 1);
    let mut adam = Adam::new(cfg.adam_config(), &store);
    let mut world = Corridors::new(envs, agents, 2);
    let mut act_rng = Rng::new(3);
    let mut rollout = Rollout::new(steps, envs, agents);
    // The caller's observation store: each agent's cell, [t][e][n] like the rollout.
    let mut cells = vec![0usize; steps * envs * agents];

    assert!(!mlp.solved(&store), "the initial policy must not already be optimal");
    let (max_updates, streak_needed) = (150u64, 5);
    let mut streak = 0;
    let mut solved_at = None;
    for it in 0..max_updates {
        adam.config.lr = cfg.lr_at(it, max_updates);
        let cfg = PpoConfig { clip: cfg.clip_at(it, max_updates), ..cfg.clone() };
        // Rollout into the preallocated buffers.
        for t in 0..steps {
            let now = world.pos.clone();
            cells[t * envs * agents..(t + 1) * envs * agents].copy_from_slice(&now);
            let mut tape = Tape::no_grad();
            let (logits, values) = mlp.forward(&mut tape, &store, &now).unwrap();
            let actions = sample_categorical(tape.value(logits), &mut act_rng);
            let logp = tape.categorical_log_prob(logits, &actions).unwrap();
            let (logp, values) = (tape.value(logp).data().to_vec(), tape.value(values).data().to_vec());
            for e in 0..envs {
                let active: Vec<bool> = world.active[e * agents..(e + 1) * agents].to_vec();
                let (rewards, done) = world.step(e, &actions[e * agents..(e + 1) * agents]);
                for n in 0..agents {
                    let i = e * agents + n;
                    let s = AgentStep {
                        action: actions[i],
                        teacher: 0,
                        log_prob: logp[i],
                        value: values[i],
                        reward: rewards[n] * reward_scale,
                        active: active[n],
                    };
                    rollout.record(t, e, n, s);
                }
                rollout.set_done(t, e, done);
            }
        }
        // Bootstrap values of the step after the segment.
        let mut tape = Tape::no_grad();
        let (_, values) = mlp.forward(&mut tape, &store, &world.pos).unwrap();
        for e in 0..envs {
            for n in 0..agents {
                let i = e * agents + n;
                rollout.set_bootstrap(e, n, tape.value(values).data()[i], world.active[i]);
            }
        }
        drop(tape);

        let norm = cfg.value_norm.then_some(&mut value_norm);
        let stats = update_with(
            Objective::Ppo,
            &cfg,
            &mut store,
            &mut adam,
            norm,
            &rollout,
            100 + it,
            |tape, store, env_ids| {
                let rows: Vec<usize> = (0..steps)
                    .flat_map(|t| {
                        env_ids
                            .iter()
                            .flat_map(move |&e| (0..agents).map(move |n| (t * envs + e) * agents + n))
                    })
                    .map(|i| cells[i])
                    .collect();
                mlp.forward(tape, store, &rows)
            },
        )
        .unwrap();
        assert!(stats.loss.is_finite() && stats.approx_kl.is_finite(), "update {it}: {stats:?}");

        streak = if mlp.solved(&store) { streak + 1 } else { 0 };
        if streak == streak_needed {
            solved_at = Some(it);
            break;
        }
    }
    let solved_at =
        solved_at.unwrap_or_else(|| panic!("not solved in {max_updates} updates: {:?}", mlp.policy(&store)));
    eprintln!(
        "corridor solved ({streak_needed} updates in a row) at update {solved_at}: {:?}",
        mlp.policy(&store)
    );
}
