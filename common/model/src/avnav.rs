//! AV-Nav (Chen et al., SoundSpaces), the single-agent baseline: per agent a
//! CNN visual encoder and a CNN audio encoder (three convolutions of 32, 64
//! and 64 channels, ReLU after the first two only, then a linear layer and
//! ReLU), their features concatenated into a GRU, linear actor and critic
//! heads. With N agents the weights are shared and the agents do not
//! interact: each row of the batch is one agent on its own.
//!
//! The layers are SoundSpaces' (facebookresearch/sound-spaces,
//! `ss_baselines/av_nav/models/visual_cnn.py` and `audio_cnn.py`): the
//! visual CNN is 8×8/4 → 4×4/2 → 3×3/2; the audio CNN is 8×8/4 → 4×4/2 →
//! 3×3/1, or 5×5/2 → 3×3/2 → 3×3/1 when either side of the spectrogram is
//! under 30 (so 65×69 spectrograms at 44.1 kHz take the large kernels and
//! 65×26 ones at 16 kHz the small); neither applies a ReLU after its third
//! convolution.

use mastavn_nn::infer::{self, Buffer};
use mastavn_nn::init::orthogonal;
use mastavn_nn::{Conv2dConfig, ParamId, ParamStore, Rng, Tape, Tensor, Var};
use serde::{Deserialize, Serialize};

use crate::layers::{Gru, Linear};
use crate::{
    act_once, check_len, reset_ended, unroll, ActOut, ModelError, ObsSpec, Policy, Result, SeqObs, StepObs,
    WorkspacePool, ACTIONS,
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

/// A CNN: three convolutions, ReLU after all but the last, flattened, then a
/// linear layer and ReLU.
#[derive(Clone, Debug)]
struct Cnn {
    convs: Vec<Conv>,
    fc: Linear,
    /// Input channels, rows, cols.
    input: [usize; 3],
}

/// SoundSpaces' audio CNN layers (out channels, kernel, stride) for a
/// `freq × frames` spectrogram: small kernels when either side is under 30.
fn audio_layers(freq: usize, frames: usize) -> [(usize, usize, usize); 3] {
    if freq < 30 || frames < 30 {
        [(32, 5, 2), (64, 3, 2), (64, 3, 1)]
    } else {
        [(32, 8, 4), (64, 4, 2), (64, 3, 1)]
    }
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
        let last = self.convs.len() - 1;
        for (l, c) in self.convs.iter().enumerate() {
            let (w, b) = (t.param(store, c.w), t.param(store, c.b));
            let cfg = Conv2dConfig { stride: (c.stride, c.stride), padding: (0, 0) };
            x = t.conv2d(x, w, Some(b), cfg)?;
            if l < last {
                x = t.relu(x);
            }
        }
        let dims = t.shape(x).to_vec();
        let flat = t.reshape(x, &[dims[0], dims[1..].iter().product()])?;
        let y = self.fc.forward(t, store, flat)?;
        Ok(t.relu(y))
    }

    /// [`Cnn::forward`] of `x` (`bn` inputs) into `out` `[bn, hidden]`
    /// without a tape; the activations ping-pong between two buffers.
    fn infer(&self, store: &ParamStore, x: &[f32], bn: usize, ws: &mut CnnScratch, out: &mut [f32]) {
        let [c, h, w] = self.input;
        let mut dims = [bn, c, h, w];
        let numel = |d: [usize; 4]| d.iter().product::<usize>();
        let (mut cur, mut next) = (std::mem::take(&mut ws.ping), std::mem::take(&mut ws.pong));
        for (l, conv) in self.convs.iter().enumerate() {
            let cfg = Conv2dConfig { stride: (conv.stride, conv.stride), padding: (0, 0) };
            let (wt, b) = (store.value(conv.w), Some(store.value(conv.b)));
            let src: &[f32] = if l == 0 { x } else { cur.take(numel(dims)) };
            dims = infer::conv2d(src, dims, wt, b, cfg, &mut ws.cols, &mut next);
            if l + 1 < self.convs.len() {
                infer::relu(next.take(numel(dims)));
            }
            std::mem::swap(&mut cur, &mut next);
        }
        self.fc.infer(store, cur.take(numel(dims)), out);
        infer::relu(out);
        (ws.ping, ws.pong) = (cur, next);
    }

    /// Floating-point operations of one forward of one input (2 per
    /// multiply-add of the convolutions and the linear layer).
    fn flops(&self, store: &ParamStore) -> f64 {
        let [mut c, mut h, mut w] = self.input;
        let mut total = 0.0;
        for conv in &self.convs {
            let dims = store.value(conv.w).shape().dims().to_vec();
            let (o, k) = (dims[0], dims[2]);
            (h, w) = ((h - k) / conv.stride + 1, (w - k) / conv.stride + 1);
            total += 2.0 * (o * c * k * k * h * w) as f64;
            c = o;
        }
        total + 2.0 * (c * h * w * self.fc.output(store)) as f64
    }
}

/// Buffers of one CNN's inference.
#[derive(Debug, Default)]
struct CnnScratch {
    cols: Buffer,
    ping: Buffer,
    pong: Buffer,
}

/// Buffers of [`AvNav`]'s tape-free step, grown to the largest batch seen.
#[derive(Debug, Default)]
struct Workspace {
    /// Spectrograms as `[ch][freq][frames]`.
    planar: Buffer,
    cnn: CnnScratch,
    /// Encoder outputs `[bn, hidden]` each and their concatenation `[bn, 2·hidden]`.
    vis: Buffer,
    aud: Buffer,
    feat: Buffer,
    gx: Buffer,
    gh: Buffer,
    new_state: Buffer,
}

/// Spectrograms `[bn][freq][frames][ch]` into the CNN's `[bn][ch][freq][frames]`.
fn planar_audio(audio: &[f32], [ch, freq, frames]: [usize; 3], planar: &mut [f32]) {
    let per = freq * frames * ch;
    for (src, dst) in audio.chunks_exact(per).zip(planar.chunks_exact_mut(per)) {
        for f in 0..freq {
            for tt in 0..frames {
                for c in 0..ch {
                    dst[(c * freq + f) * frames + tt] = src[(f * frames + tt) * ch + c];
                }
            }
        }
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
    /// Buffers of [`Policy::act`]'s tape-free step, one per thread acting at
    /// once.
    workspaces: WorkspacePool<Workspace>,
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
            [(32, 8, 4), (64, 4, 2), (64, 3, 2)],
            h,
            &mut rng,
        )?;
        let [freq, frames, ch] = spec.audio;
        let audio = Cnn::new(s, "audio", [ch, freq, frames], audio_layers(freq, frames), h, &mut rng)?;
        let gru = Gru::new(s, "temporal.gru", 2 * h, h, &mut rng)?;
        let actor = Linear::new(s, "head.actor", h, ACTIONS, 0.01, &mut rng)?;
        let critic = Linear::new(s, "head.critic", h, 1, 1.0, &mut rng)?;
        Ok(AvNav {
            cfg,
            spec,
            agents,
            store,
            visual,
            audio,
            gru,
            actor,
            critic,
            workspaces: WorkspacePool::default(),
        })
    }

    /// The encoders' features `[rows, 2·hidden]` (visual then audio) of
    /// `rows` observations, whatever steps and environments they come from.
    fn encode<'a>(
        &self,
        t: &mut Tape<'a>,
        s: &'a ParamStore,
        rows: usize,
        depth: &[f32],
        audio: &[f32],
    ) -> Result<Var> {
        check_len("depth", rows * self.spec.depth_len(), depth.len())?;
        check_len("audio", rows * self.spec.audio_len(), audio.len())?;
        let [c, r, w] = self.visual.input;
        let x = t.constant(Tensor::from_vec(&[rows, c, r, w], depth.to_vec())?);
        // Spectrograms are [freq][frames][ch]; the CNN wants [ch][freq][frames].
        let [ach, freq, frames] = self.audio.input;
        let mut planar = vec![0.0; audio.len()];
        planar_audio(audio, self.audio.input, &mut planar);
        let a = t.constant(Tensor::from_vec(&[rows, ach, freq, frames], planar)?);
        let v = self.visual.forward(t, s, x)?;
        let a = self.audio.forward(t, s, a)?;
        Ok(t.concat(&[v, a], 1)?)
    }

    fn step<'a>(
        &self,
        t: &mut Tape<'a>,
        s: &'a ParamStore,
        obs: &StepObs<'_>,
        state: Var,
    ) -> Result<(Var, Var, Var)> {
        let feat = self.encode(t, s, obs.envs * self.agents, obs.depth, obs.audio)?;
        let new_state = self.gru.forward(t, s, feat, state)?;
        let logits = self.actor.forward(t, s, new_state)?;
        let values = self.critic.forward(t, s, new_state)?;
        Ok((logits, values, new_state))
    }

    /// Floating-point operations of one forward step for `envs`
    /// environments, counting 2 per multiply-add of every matrix product
    /// (convolutions, encoder and GRU projections, heads); elementwise work is
    /// left out.
    pub fn flops_per_step(&self, envs: usize) -> f64 {
        let h = self.cfg.hidden as f64;
        let per_agent = self.visual.flops(&self.store)
            + self.audio.flops(&self.store)
            + 2.0 * (2.0 * h * 3.0 * h + h * 3.0 * h)
            + 2.0 * h * (ACTIONS as f64 + 1.0);
        (envs * self.agents) as f64 * per_agent
    }

    /// [`Policy::evaluate`] one step at a time (encoders and heads per step,
    /// as `act` runs them): the reference the batched `evaluate` is tested
    /// against.
    pub fn evaluate_stepwise<'a>(
        &self,
        t: &mut Tape<'a>,
        store: &'a ParamStore,
        seq: &SeqObs<'_>,
    ) -> Result<(Var, Var)> {
        unroll(t, seq, self.agents, self.cfg.hidden, self.spec, |t, obs, h| self.step(t, store, obs, h))
    }

    /// The configuration.
    pub fn config(&self) -> &AvNavConfig {
        &self.cfg
    }

    /// [`Policy::act`] on a no-grad tape, the reference for the tape-free
    /// step that `act` runs.
    pub fn act_on_tape(&self, obs: &StepObs<'_>, state: &mut [f32], out: &mut ActOut) -> Result<()> {
        act_once(state, obs.envs * self.agents, self.cfg.hidden, out, |t, h| {
            let (logits, values, state) = self.step(t, &self.store, obs, h)?;
            Ok((logits, values, state, ()))
        })
    }

    /// [`AvNav::step`] without a tape, on the buffers in `ws`.
    fn infer_step(
        &self,
        ws: &mut Workspace,
        obs: &StepObs<'_>,
        state: &mut [f32],
        out: &mut ActOut,
    ) -> Result<()> {
        let (bn, h, s) = (obs.envs * self.agents, self.cfg.hidden, &self.store);
        check_len("depth", bn * self.spec.depth_len(), obs.depth.len())?;
        check_len("audio", bn * self.spec.audio_len(), obs.audio.len())?;
        check_len("state", bn * h, state.len())?;
        let planar = ws.planar.take(obs.audio.len());
        planar_audio(obs.audio, self.audio.input, planar);
        let vis = ws.vis.take(bn * h);
        self.visual.infer(s, obs.depth, bn, &mut ws.cnn, vis);
        let aud = ws.aud.take(bn * h);
        self.audio.infer(s, planar, bn, &mut ws.cnn, aud);
        let feat = ws.feat.take(bn * 2 * h);
        for ((f, v), a) in feat.chunks_exact_mut(2 * h).zip(vis.chunks_exact(h)).zip(aud.chunks_exact(h)) {
            f[..h].copy_from_slice(v);
            f[h..].copy_from_slice(a);
        }
        let new_state = ws.new_state.take(bn * h);
        self.gru.infer(s, feat, state, &mut ws.gx, &mut ws.gh, new_state);
        out.logits.resize(bn * ACTIONS, 0.0);
        self.actor.infer(s, new_state, &mut out.logits);
        out.values.resize(bn, 0.0);
        self.critic.infer(s, new_state, &mut out.values);
        state.copy_from_slice(new_state);
        Ok(())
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

    /// The tape-free step (`act_on_tape` computes the same).
    fn act(&self, obs: &StepObs<'_>, state: &mut [f32], out: &mut ActOut) -> Result<()> {
        self.workspaces.with(|ws| self.infer_step(ws, obs, state, out))
    }

    /// The encoders run once over every observation of the sequence and the
    /// heads once over every state; only the GRU goes step by step. The
    /// same function as [`AvNav::evaluate_stepwise`], in fewer, larger
    /// products.
    fn evaluate<'a>(&self, t: &mut Tape<'a>, store: &'a ParamStore, seq: &SeqObs<'_>) -> Result<(Var, Var)> {
        let (h, bn) = (self.cfg.hidden, seq.envs * self.agents);
        check_len("state", bn * h, seq.state.len())?;
        check_len("dones", seq.steps * seq.envs, seq.dones.len())?;
        let feat = self.encode(t, store, seq.steps * bn, seq.depth, seq.audio)?; // [steps·bn, 2h]
        let mut state = t.constant(Tensor::from_vec(&[bn, h], seq.state.to_vec())?);
        let mut states = Vec::with_capacity(seq.steps);
        for k in 0..seq.steps {
            let x = t.narrow(feat, 0, k * bn, bn)?;
            let s = self.gru.forward(t, store, x, state)?;
            states.push(s);
            state = reset_ended(t, s, &seq.dones[k * seq.envs..(k + 1) * seq.envs], self.agents)?;
        }
        let states = t.concat(&states, 0)?; // [steps·bn, h]
        let logits = self.actor.forward(t, store, states)?;
        let values = self.critic.forward(t, store, states)?;
        Ok((logits, t.reshape(values, &[seq.steps * bn])?))
    }
}

#[cfg(test)]
mod tests {
    use mastavn_nn::{Random, Rng};

    use super::{AvNav, AvNavConfig};
    use crate::{ActOut, ObsSpec, Policy, StepObs};

    /// Smallest images the CNN stacks accept, plus one pixel of slack: the
    /// audio CNN with its small kernels (a side under 30).
    const SPEC: ObsSpec = ObsSpec { depth_rows: 37, depth_cols: 36, audio: [34, 19, 2] };
    /// The audio CNN with its large kernels (both sides 30 or more).
    const LARGE_AUDIO: ObsSpec = ObsSpec { depth_rows: 36, depth_cols: 36, audio: [36, 37, 2] };

    /// The width of the flattened features each encoder's linear layer reads.
    fn fc_inputs(spec: ObsSpec) -> (usize, usize) {
        let p = AvNav::new(AvNavConfig { hidden: 8, seed: 0 }, spec, 1).unwrap();
        let s = p.params();
        let rows = |name: &str| s.value(s.id(name).unwrap()).shape().dims()[0];
        (rows("visual.fc.w"), rows("audio.fc.w"))
    }

    /// SoundSpaces' sizes: 64×64 depth through 8×8/4, 4×4/2, 3×3/2 leaves
    /// 2×2×64; a 65×69 spectrogram (44.1 kHz) through 8×8/4, 4×4/2, 3×3/1
    /// leaves 4×5×64, a 65×26 one (16 kHz) through 5×5/2, 3×3/2, 3×3/1
    /// leaves 13×3×64.
    #[test]
    fn encoders_flatten_to_soundspaces_sizes() {
        let spec = |audio| ObsSpec { depth_rows: 64, depth_cols: 64, audio };
        assert_eq!(fc_inputs(spec([65, 69, 2])), (256, 1280));
        assert_eq!(fc_inputs(spec([65, 26, 2])), (256, 2496));
        let err = AvNav::new(AvNavConfig::default(), ObsSpec { audio: [65, 32, 2], ..spec([65, 26, 2]) }, 1)
            .err()
            .expect("a 65x32 spectrogram is too small for the large kernels");
        assert!(err.to_string().contains("too small for a 3x3 convolution"), "{err}");
    }

    #[test]
    fn act_equals_the_tape_forward() {
        let mut rng = Rng::new(3);
        let mut random = |n: usize| (0..n).map(|_| rng.normal() as f32).collect::<Vec<f32>>();
        for (agents, spec) in [(1, SPEC), (2, SPEC), (3, SPEC), (2, LARGE_AUDIO)] {
            let p = AvNav::new(AvNavConfig { hidden: 12, seed: 1 }, spec, agents).unwrap();
            for envs in [1, 3] {
                let bn = envs * agents;
                let mut state = random(bn * p.state_len());
                let mut reference = state.clone();
                let (mut out, mut want) = (ActOut::default(), ActOut::default());
                for step in 0..2 {
                    let (depth, audio) = (random(bn * spec.depth_len()), random(bn * spec.audio_len()));
                    let obs = StepObs { envs, depth: &depth, audio: &audio };
                    p.act(&obs, &mut state, &mut out).unwrap();
                    p.act_on_tape(&obs, &mut reference, &mut want).unwrap();
                    let pairs =
                        [(&out.logits, &want.logits), (&out.values, &want.values), (&state, &reference)];
                    for (a, b) in pairs {
                        assert_eq!(a.len(), b.len());
                        for (x, y) in a.iter().zip(b.iter()) {
                            assert!(
                                (x - y).abs() <= 1e-5 * (1.0 + y.abs()),
                                "{spec:?}, {agents} agents, {envs} envs, step {step}: {x} vs {y}"
                            );
                        }
                    }
                }
            }
        }
    }
}
