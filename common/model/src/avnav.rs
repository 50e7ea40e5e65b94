//! AV-Nav (Chen et al., SoundSpaces), the single-agent baseline: per agent a
//! CNN visual encoder (8×8/4 → 4×4/2 → 3×3/1, 32-64-64 channels, FC) and a
//! CNN audio encoder (5×5/2 → 3×3/2 → 3×3/1, FC), their features
//! concatenated into a GRU, linear actor and critic heads. With N agents the
//! weights are shared and the agents do not interact: each row of the batch
//! is one agent on its own.

use mastavn_nn::init::orthogonal;
use mastavn_nn::{Conv2dConfig, ParamId, ParamStore, Rng, Tape, Tensor, Var};
use serde::{Deserialize, Serialize};

use crate::layers::{Gru, Linear};
use crate::{
    act_once, check_len, unroll, ActOut, ModelError, ObsSpec, Policy, Result, SeqObs, StepObs, ACTIONS,
};

/// AV-Nav hyper-parameters.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AvNavConfig {
    /// Width of each encoder's output and of the GRU state (SoundSpaces: 512).
    pub hidden: usize,
    /// Seed of the initialisation.
    pub seed: u64,
}

impl Default for AvNavConfig {
    fn default() -> Self {
        AvNavConfig { hidden: 512, seed: 0 }
    }
}

#[derive(Clone, Copy, Debug)]
struct Conv {
    w: ParamId,
    b: ParamId,
    stride: usize,
}

/// A CNN: three convolutions with ReLU, flattened, then a linear layer.
#[derive(Clone, Debug)]
struct Cnn {
    convs: Vec<Conv>,
    fc: Linear,
    /// Input channels, rows, cols.
    input: [usize; 3],
}

fn out_dim(n: usize, k: usize, s: usize) -> Option<usize> {
    (n >= k).then(|| (n - k) / s + 1)
}

impl Cnn {
    fn new(
        store: &mut ParamStore,
        name: &str,
        input: [usize; 3],
        layers: [(usize, usize, usize); 3],
        hidden: usize,
        rng: &mut Rng,
    ) -> Result<Cnn> {
        let (mut c, mut h, mut w) = (input[0], input[1], input[2]);
        let mut convs = Vec::new();
        for (l, &(out, k, s)) in layers.iter().enumerate() {
            let (Some(h2), Some(w2)) = (out_dim(h, k, s), out_dim(w, k, s)) else {
                return Err(ModelError::Config(format!(
                    "{name}: a {h}x{w} input is too small for a {k}x{k} convolution"
                )));
            };
            let wt = orthogonal(&[out, c * k * k], std::f32::consts::SQRT_2, rng)?;
            let wt = Tensor::from_vec(&[out, c, k, k], wt.data().to_vec())?;
            convs.push(Conv {
                w: store.insert(&format!("{name}.conv{l}.w"), wt)?,
                b: store.insert(&format!("{name}.conv{l}.b"), Tensor::zeros(&[out])?)?,
                stride: s,
            });
            (c, h, w) = (out, h2, w2);
        }
        let fc = Linear::new(store, &format!("{name}.fc"), c * h * w, hidden, std::f32::consts::SQRT_2, rng)?;
        Ok(Cnn { convs, fc, input })
    }

    fn forward<'a>(&self, t: &mut Tape<'a>, store: &'a ParamStore, x: Var) -> Result<Var> {
        let mut x = x;
        for c in &self.convs {
            let (w, b) = (t.param(store, c.w), t.param(store, c.b));
            let cfg = Conv2dConfig { stride: (c.stride, c.stride), padding: (0, 0) };
            x = t.conv2d(x, w, Some(b), cfg)?;
            x = t.relu(x);
        }
        let dims = t.shape(x).to_vec();
        let flat = t.reshape(x, &[dims[0], dims[1..].iter().product()])?;
        let y = self.fc.forward(t, store, flat)?;
        Ok(t.relu(y))
    }
}

/// The AV-Nav policy.
pub struct AvNav {
    cfg: AvNavConfig,
    spec: ObsSpec,
    agents: usize,
    store: ParamStore,
    visual: Cnn,
    audio: Cnn,
    gru: Gru,
    actor: Linear,
    critic: Linear,
}

impl AvNav {
    /// A freshly initialised model for `agents` independent agents.
    pub fn new(cfg: AvNavConfig, spec: ObsSpec, agents: usize) -> Result<AvNav> {
        if !(1..=8).contains(&agents) {
            return Err(ModelError::Config(format!("agents = {agents} is outside 1..=8")));
        }
        if cfg.hidden == 0 {
            return Err(ModelError::Config("hidden must be positive".into()));
        }
        let mut rng = Rng::new(cfg.seed);
        let mut store = ParamStore::new();
        let s = &mut store;
        let h = cfg.hidden;
        let visual = Cnn::new(
            s,
            "visual",
            [1, spec.depth_rows, spec.depth_cols],
            [(32, 8, 4), (64, 4, 2), (64, 3, 1)],
            h,
            &mut rng,
        )?;
        let [freq, frames, ch] = spec.audio;
        let audio =
            Cnn::new(s, "audio", [ch, freq, frames], [(32, 5, 2), (64, 3, 2), (64, 3, 1)], h, &mut rng)?;
        let gru = Gru::new(s, "temporal.gru", 2 * h, h, &mut rng)?;
        let actor = Linear::new(s, "head.actor", h, ACTIONS, 0.01, &mut rng)?;
        let critic = Linear::new(s, "head.critic", h, 1, 1.0, &mut rng)?;
        Ok(AvNav { cfg, spec, agents, store, visual, audio, gru, actor, critic })
    }

    fn step<'a>(
        &self,
        t: &mut Tape<'a>,
        s: &'a ParamStore,
        obs: &StepObs<'_>,
        state: Var,
    ) -> Result<(Var, Var, Var)> {
        let (depth, audio) = (obs.depth, obs.audio);
        let bn = obs.envs * self.agents;
        check_len("depth", bn * self.spec.depth_len(), depth.len())?;
        check_len("audio", bn * self.spec.audio_len(), audio.len())?;
        let [c, r, w] = self.visual.input;
        let x = t.constant(Tensor::from_vec(&[bn, c, r, w], depth.to_vec())?);
        // Spectrograms are [freq][frames][ch]; the CNN wants [ch][freq][frames].
        let [ach, freq, frames] = self.audio.input;
        let mut planar = vec![0.0; audio.len()];
        let per = freq * frames * ach;
        for i in 0..bn {
            let src = &audio[i * per..(i + 1) * per];
            let dst = &mut planar[i * per..(i + 1) * per];
            for f in 0..freq {
                for tt in 0..frames {
                    for ch in 0..ach {
                        dst[(ch * freq + f) * frames + tt] = src[(f * frames + tt) * ach + ch];
                    }
                }
            }
        }
        let a = t.constant(Tensor::from_vec(&[bn, ach, freq, frames], planar)?);
        let v = self.visual.forward(t, s, x)?;
        let a = self.audio.forward(t, s, a)?;
        let feat = t.concat(&[v, a], 1)?;
        let new_state = self.gru.forward(t, s, feat, state)?;
        let logits = self.actor.forward(t, s, new_state)?;
        let values = self.critic.forward(t, s, new_state)?;
        Ok((logits, values, new_state))
    }

    /// The configuration.
    pub fn config(&self) -> &AvNavConfig {
        &self.cfg
    }
}

impl Policy for AvNav {
    fn agents(&self) -> usize {
        self.agents
    }

    fn obs_spec(&self) -> ObsSpec {
        self.spec
    }

    fn state_len(&self) -> usize {
        self.cfg.hidden
    }

    fn params(&self) -> &ParamStore {
        &self.store
    }

    fn params_mut(&mut self) -> &mut ParamStore {
        &mut self.store
    }

    fn act(&self, obs: &StepObs<'_>, state: &mut [f32], out: &mut ActOut) -> Result<()> {
        act_once(state, obs.envs * self.agents, self.cfg.hidden, out, |t, h| {
            let (logits, values, state) = self.step(t, &self.store, obs, h)?;
            Ok((logits, values, state, ()))
        })
    }

    fn evaluate<'a>(&self, t: &mut Tape<'a>, store: &'a ParamStore, seq: &SeqObs<'_>) -> Result<(Var, Var)> {
        unroll(t, seq, self.agents, self.cfg.hidden, self.spec, |t, obs, h| self.step(t, store, obs, h))
    }
}
