//! MAST, the multi-agent scalable transformer (paper §3.1–3.2),
//! and its ablations.
//!
//! Per step, for each agent j:
//! 1. depth and spectrogram are cut into patches and linearly embedded, plus
//!    learned position embeddings and a modality embedding;
//! 2. a visual and an audio encoder (separate weights, shared by agents; L
//!    post-LN blocks of MHSA + MLP) give the sequences Iʲ and Bʲ;
//! 3. the joint sequence C = (I¹, B¹, …, Iᴺ, Bᴺ) gets an agent embedding;
//! 4. the decoder's query for agent j is its previous temporal state
//!    (projected) plus its agent embedding; queries attend to each other
//!    agent-causally (j sees ≤ j) and cross-attend to C (j sees the tokens of
//!    agents ≤ j, or all of them with `full_attention`), then an MLP; all
//!    post-LN with residuals;
//! 5. a GRU cell turns the decoder output and the previous state into the new
//!    temporal state sʲ_t;
//! 6. linear actor (4 logits) and critic (1 value) heads read sʲ_t; their
//!    weights are shared by the agents, which the agent embedding tells apart.
//!
//! Ablations (paper §4.5): `NoEncoder` feeds the embeddings straight to the
//! decoder; `NoDecoder` replaces the decoder by an MLP from the joint
//! observation (each agent's mean token, concatenated) to per-agent inputs.

use std::sync::Arc;

use mastavn_nn::{Mask, ParamId, ParamStore, Rng, Tape, Tensor, Var};
use serde::{Deserialize, Serialize};

mod infer;

use infer::Workspace;

use crate::layers::{Attention, EncoderBlock, Gru, LayerNorm, Linear, Mlp};
use crate::patches::{audio_grid, cut_audio, cut_depth, depth_grid, PatchGrid, PatchSink, SliceSink};
use crate::{
    act_once, check_len, reset_ended, unroll, ActOut, ModelError, ObsSpec, Policy, Result, SegmentInputs,
    SeqObs, StepObs, WorkspacePool, ACTIONS,
};

/// One environment's depth and audio patch values over a segment, being cut.
type PatchBuffers = (Vec<f32>, Vec<f32>);

/// Which MAST.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Variant {
    /// Encoders and decoder.
    Full,
    /// w/o EN: no encoder blocks.
    NoEncoder,
    /// w/o DE: an MLP instead of the attention decoder.
    NoDecoder,
}

/// MAST hyper-parameters.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MastConfig {
    /// Token width.
    pub d_model: usize,
    /// Attention heads (divides `d_model`).
    pub heads: usize,
    /// Blocks per encoder.
    pub encoder_layers: usize,
    /// Decoder blocks.
    pub decoder_layers: usize,
    /// MLP hidden width.
    pub mlp_hidden: usize,
    /// Side of a depth patch in pixels (divides the image size).
    pub depth_patch: usize,
    /// Audio patch (frequency bins, frames).
    pub audio_patch: [usize; 2],
    /// Let every agent's query see every agent's tokens (no agent-causal mask).
    pub full_attention: bool,
    /// Full model or an ablation.
    pub variant: Variant,
    /// Seed of the initialisation.
    pub seed: u64,
}

impl Default for MastConfig {
    fn default() -> Self {
        MastConfig {
            d_model: 64,
            heads: 4,
            encoder_layers: 1,
            decoder_layers: 1,
            mlp_hidden: 128,
            depth_patch: 16,
            audio_patch: [13, 13],
            full_attention: false,
            variant: Variant::Full,
            seed: 0,
        }
    }
}

#[derive(Clone, Copy, Debug)]
struct DecoderBlock {
    self_attn: Attention,
    ln1: LayerNorm,
    cross: Attention,
    ln2: LayerNorm,
    mlp: Mlp,
    ln3: LayerNorm,
}

/// The MAST policy.
pub struct Mast {
    cfg: MastConfig,
    spec: ObsSpec,
    agents: usize,
    store: ParamStore,
    vgrid: PatchGrid,
    agrid: PatchGrid,
    vis_embed: Linear,
    aud_embed: Linear,
    vis_pos: ParamId,
    aud_pos: ParamId,
    modality: ParamId,
    agent_emb: ParamId,
    vis_enc: Vec<EncoderBlock>,
    aud_enc: Vec<EncoderBlock>,
    query: Linear,
    decoder: Vec<DecoderBlock>,
    joint_mlp: Option<(Linear, Linear)>,
    gru: Gru,
    actor: Linear,
    critic: Linear,
    self_mask: Mask,
    cross_mask: Mask,
    token_agent: Vec<usize>,
    /// Buffers of [`Policy::act`]'s tape-free step, one per thread acting at
    /// once.
    workspaces: WorkspacePool<Workspace>,
}

impl Mast {
    /// A freshly initialised model for `agents` agents observing `spec`.
    pub fn new(cfg: MastConfig, spec: ObsSpec, agents: usize) -> Result<Mast> {
        let bad = |m: String| Err(ModelError::Config(m));
        if !(1..=8).contains(&agents) {
            return bad(format!("agents = {agents} is outside 1..=8"));
        }
        if cfg.d_model == 0 || cfg.heads == 0 || !cfg.d_model.is_multiple_of(cfg.heads) {
            return bad(format!("heads = {} must divide d_model = {}", cfg.heads, cfg.d_model));
        }
        let p = cfg.depth_patch;
        if p == 0 || !spec.depth_rows.is_multiple_of(p) || !spec.depth_cols.is_multiple_of(p) {
            return bad(format!(
                "depth_patch = {p} must divide the {}x{} image",
                spec.depth_rows, spec.depth_cols
            ));
        }
        if cfg.audio_patch.contains(&0) {
            return bad("audio_patch sides must be positive".into());
        }
        let d = cfg.d_model;
        let vgrid = depth_grid(spec.depth_rows, spec.depth_cols, p);
        let agrid = audio_grid(spec.audio, cfg.audio_patch[0], cfg.audio_patch[1]);
        let mut rng = Rng::new(cfg.seed);
        let mut store = ParamStore::new();
        let s = &mut store;
        let sqrt2 = std::f32::consts::SQRT_2;
        let vis_embed = Linear::new(s, "embed.visual", vgrid.len, d, sqrt2, &mut rng)?;
        let aud_embed = Linear::new(s, "embed.audio", agrid.len, d, sqrt2, &mut rng)?;
        let small = |dims: &[usize], rng: &mut Rng| mastavn_nn::init::normal(dims, 0.02, rng);
        let vis_pos = s.insert("embed.visual_pos", small(&[vgrid.count(), d], &mut rng)?)?;
        let aud_pos = s.insert("embed.audio_pos", small(&[agrid.count(), d], &mut rng)?)?;
        let modality = s.insert("embed.modality", small(&[2, d], &mut rng)?)?;
        let agent_emb = s.insert("embed.agent", small(&[agents, d], &mut rng)?)?;
        let encoders = if cfg.variant == Variant::NoEncoder { 0 } else { cfg.encoder_layers };
        let mut vis_enc = Vec::new();
        let mut aud_enc = Vec::new();
        for l in 0..encoders {
            vis_enc.push(EncoderBlock::new(
                s,
                &format!("encoder.visual.block{l}"),
                d,
                cfg.heads,
                cfg.mlp_hidden,
                &mut rng,
            )?);
            aud_enc.push(EncoderBlock::new(
                s,
                &format!("encoder.audio.block{l}"),
                d,
                cfg.heads,
                cfg.mlp_hidden,
                &mut rng,
            )?);
        }
        let query = Linear::new(s, "decoder.query", d, d, 1.0, &mut rng)?;
        let mut decoder = Vec::new();
        let mut joint_mlp = None;
        if cfg.variant == Variant::NoDecoder {
            joint_mlp = Some((
                Linear::new(s, "joint.fc1", agents * d, cfg.mlp_hidden * agents, sqrt2, &mut rng)?,
                Linear::new(s, "joint.fc2", cfg.mlp_hidden * agents, agents * d, 1.0, &mut rng)?,
            ));
        } else {
            for l in 0..cfg.decoder_layers {
                let name = format!("decoder.block{l}");
                decoder.push(DecoderBlock {
                    self_attn: Attention::new(s, &format!("{name}.self_attn"), d, cfg.heads, &mut rng)?,
                    ln1: LayerNorm::new(s, &format!("{name}.ln1"), d)?,
                    cross: Attention::new(s, &format!("{name}.cross_attn"), d, cfg.heads, &mut rng)?,
                    ln2: LayerNorm::new(s, &format!("{name}.ln2"), d)?,
                    mlp: Mlp::new(s, &format!("{name}.mlp"), d, cfg.mlp_hidden, &mut rng)?,
                    ln3: LayerNorm::new(s, &format!("{name}.ln3"), d)?,
                });
            }
        }
        let gru = Gru::new(s, "temporal.gru", d, d, &mut rng)?;
        let actor = Linear::new(s, "head.actor", d, ACTIONS, 0.01, &mut rng)?;
        let critic = Linear::new(s, "head.critic", d, 1, 1.0, &mut rng)?;
        let per_agent = vgrid.count() + agrid.count();
        let token_agent: Vec<usize> = (0..agents * per_agent).map(|i| i / per_agent).collect();
        let allowed: Vec<bool> = (0..agents)
            .flat_map(|j| token_agent.iter().map(move |&a| cfg.full_attention || a <= j))
            .collect();
        let cross_mask = Mask::from_bool(&allowed, &[agents, agents * per_agent])?;
        let self_mask = if cfg.full_attention { Mask::None } else { Mask::causal(agents) };
        Ok(Mast {
            cfg,
            spec,
            agents,
            store,
            vgrid,
            agrid,
            vis_embed,
            aud_embed,
            vis_pos,
            aud_pos,
            modality,
            agent_emb,
            vis_enc,
            aud_enc,
            query,
            decoder,
            joint_mlp,
            gru,
            actor,
            critic,
            self_mask,
            cross_mask,
            token_agent,
            workspaces: WorkspacePool::default(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &MastConfig {
        &self.cfg
    }

    /// Visual plus audio tokens of one agent's observation.
    pub fn tokens_per_agent(&self) -> usize {
        self.vgrid.count() + self.agrid.count()
    }

    /// Floating-point operations of one forward step for `envs`
    /// environments, counting 2 per multiply-add of every matrix product
    /// (projections, attention scores and mixing, MLPs, GRU, heads);
    /// elementwise work (norms, softmax, activations) is left out.
    pub fn flops_per_step(&self, envs: usize) -> f64 {
        let (n, d, h) = (self.agents as f64, self.cfg.d_model as f64, self.cfg.mlp_hidden as f64);
        let (tv, ta) = (self.vgrid.count() as f64, self.agrid.count() as f64);
        let block = |t: f64| 2.0 * (4.0 * t * d * d + 2.0 * t * t * d + 2.0 * t * d * h);
        let layers = self.vis_enc.len() as f64;
        let per_agent = 2.0 * (tv * self.vgrid.len as f64 * d + ta * self.agrid.len as f64 * d)
            + layers * (block(tv) + block(ta))
            + 2.0 * (6.0 * d * d)
            + 2.0 * d * (ACTIONS as f64 + 1.0);
        let tokens = n * (tv + ta);
        let per_env = if self.joint_mlp.is_some() {
            2.0 * 2.0 * (n * d) * (n * h)
        } else {
            let dec = 2.0 * (4.0 * n * d * d + 2.0 * n * n * d)
                + 2.0 * (2.0 * n * d * d + 2.0 * tokens * d * d + 2.0 * n * tokens * d)
                + 2.0 * 2.0 * n * d * h;
            2.0 * n * d * d + self.decoder.len() as f64 * dec
        };
        envs as f64 * (n * per_agent + per_env)
    }

    fn patches(&self, envs: usize, depth: &[f32], audio: &[f32]) -> Result<(Tensor, Tensor)> {
        let bn = envs * self.agents;
        let (vg, ag) = (self.vgrid, self.agrid);
        let mut vp = Vec::with_capacity(bn * vg.count() * vg.len);
        let mut ap = Vec::with_capacity(bn * ag.count() * ag.len);
        self.cut_patches(envs, depth, audio, &mut vp, &mut ap)?;
        Ok((
            Tensor::from_vec(&[bn, vg.count(), vg.len], vp)?,
            Tensor::from_vec(&[bn, ag.count(), ag.len], ap)?,
        ))
    }

    /// Cuts the batch's observations into depth patches `vp` `[bn, visual
    /// tokens, patch]` and audio patches `ap` `[bn, audio tokens, patch]`.
    fn patches_into(
        &self,
        envs: usize,
        depth: &[f32],
        audio: &[f32],
        vp: &mut [f32],
        ap: &mut [f32],
    ) -> Result<()> {
        self.cut_patches(envs, depth, audio, &mut SliceSink::new(vp), &mut SliceSink::new(ap))
    }

    /// [`Mast::patches_into`] appending to any sinks.
    fn cut_patches(
        &self,
        envs: usize,
        depth: &[f32],
        audio: &[f32],
        vp: &mut impl PatchSink,
        ap: &mut impl PatchSink,
    ) -> Result<()> {
        let bn = envs * self.agents;
        check_len("depth", bn * self.spec.depth_len(), depth.len())?;
        check_len("audio", bn * self.spec.audio_len(), audio.len())?;
        let (vg, ag) = (self.vgrid, self.agrid);
        let [pf, pt] = self.cfg.audio_patch;
        let (dl, al) = (self.spec.depth_len(), self.spec.audio_len());
        for i in 0..bn {
            cut_depth(&depth[i * dl..][..dl], self.spec.depth_cols, self.cfg.depth_patch, vg, vp);
            cut_audio(&audio[i * al..][..al], self.spec.audio, pf, pt, ag, ap);
        }
        Ok(())
    }

    /// Embeddings and encoders of a batch of `envs` environments' agents:
    /// tokens `[bn, per_agent, d]`, each agent's visual tokens then its
    /// audio tokens. Depends on the observations only, so training runs it
    /// once for all steps of a sequence.
    fn encode<'a>(
        &self,
        t: &mut Tape<'a>,
        s: &'a ParamStore,
        envs: usize,
        depth: &[f32],
        audio: &[f32],
    ) -> Result<Var> {
        let (vp, ap) = self.patches(envs, depth, audio)?;
        let (vp, ap) = (t.constant(vp), t.constant(ap));
        self.encode_patches(t, s, vp, ap)
    }

    /// [`Mast::encode`] from the patch matrices `vp` `[bn, visual tokens,
    /// patch]` and `ap` `[bn, audio tokens, patch]`.
    fn encode_patches<'a>(&self, t: &mut Tape<'a>, s: &'a ParamStore, vp: Var, ap: Var) -> Result<Var> {
        let d = self.cfg.d_model;
        let embed = |t: &mut Tape<'a>, lin: &Linear, x: Var, pos: ParamId, modality: usize| -> Result<Var> {
            let e = lin.forward(t, s, x)?;
            let p = t.param(s, pos);
            let e = t.add(e, p)?;
            let table = t.param(s, self.modality);
            let m = t.gather_rows(table, &[modality])?;
            let m = t.reshape(m, &[d])?;
            Ok(t.add(e, m)?)
        };
        let mut vis = embed(t, &self.vis_embed, vp, self.vis_pos, 0)?;
        let mut aud = embed(t, &self.aud_embed, ap, self.aud_pos, 1)?;
        for b in &self.vis_enc {
            vis = b.forward(t, s, vis)?;
        }
        for b in &self.aud_enc {
            aud = b.forward(t, s, aud)?;
        }
        Ok(t.concat(&[vis, aud], 1)?)
    }

    /// Environment `env`'s patch matrices over the whole segment of
    /// `inputs`, rows `[step][agent]`: `[depth, audio]` as
    /// [`Mast::patches`] cuts them.
    fn segment_patches(&self, inputs: &SegmentInputs<'_>, env: usize) -> Result<Vec<Arc<Tensor>>> {
        let mut bufs = self.segment_patch_buffers(inputs);
        self.cut_segment_patches(inputs, env, &mut bufs)?;
        self.segment_patch_tensors(inputs, bufs)
    }

    /// Empty buffers with room for one environment's [`Mast::segment_patches`].
    fn segment_patch_buffers(&self, inputs: &SegmentInputs<'_>) -> PatchBuffers {
        let rows = inputs.steps() * self.agents;
        let (vg, ag) = (self.vgrid, self.agrid);
        (Vec::with_capacity(rows * vg.count() * vg.len), Vec::with_capacity(rows * ag.count() * ag.len))
    }

    /// Appends environment `env`'s patches to `bufs` (depth, audio).
    fn cut_segment_patches(
        &self,
        inputs: &SegmentInputs<'_>,
        env: usize,
        (vp, ap): &mut PatchBuffers,
    ) -> Result<()> {
        for k in 0..inputs.steps() {
            self.cut_patches(1, inputs.depth_at(k, env), inputs.audio_at(k, env), vp, ap)?;
        }
        Ok(())
    }

    fn segment_patch_tensors(
        &self,
        inputs: &SegmentInputs<'_>,
        (vp, ap): PatchBuffers,
    ) -> Result<Vec<Arc<Tensor>>> {
        let rows = inputs.steps() * self.agents;
        let (vg, ag) = (self.vgrid, self.agrid);
        Ok(vec![
            Arc::new(Tensor::from_vec(&[rows, vg.count(), vg.len], vp)?),
            Arc::new(Tensor::from_vec(&[rows, ag.count(), ag.len], ap)?),
        ])
    }

    /// The logits `[steps·bn, 4]` and values `[steps·bn]` of a sequence of
    /// `envs` environments from its patch matrices (rows `[step][env][agent]`),
    /// its start state `[bn, d]` and its dones `[step][env]`.
    #[allow(clippy::too_many_arguments)]
    fn evaluate_patches<'a>(
        &self,
        t: &mut Tape<'a>,
        store: &'a ParamStore,
        vp: Var,
        ap: Var,
        steps: usize,
        envs: usize,
        state: Vec<f32>,
        dones: &[u8],
    ) -> Result<(Var, Var)> {
        let (n, d) = (self.agents, self.cfg.d_model);
        let bn = envs * n;
        check_len("state", bn * d, state.len())?;
        check_len("dones", steps * envs, dones.len())?;
        let tokens = self.encode_patches(t, store, vp, ap)?;
        let ctx = self.context(t, store, tokens, steps * envs)?;
        let mut state = t.constant(Tensor::from_vec(&[bn, d], state)?);
        let mut states = Vec::with_capacity(steps);
        for k in 0..steps {
            let ctx_k = ctx.narrow(t, k, envs, n)?;
            let (s, _) = self.recur(t, store, &ctx_k, envs, state, false)?;
            states.push(s);
            state = reset_ended(t, s, &dones[k * envs..(k + 1) * envs], n)?;
        }
        let states = t.concat(&states, 0)?; // [steps·bn, d]
        let logits = self.actor.forward(t, store, states)?;
        let values = self.critic.forward(t, store, states)?;
        Ok((logits, t.reshape(values, &[steps * bn])?))
    }

    /// The part of the decoder that reads only the tokens `[bn, per_agent,
    /// d]` of `envs` environments: the joint sequence with its agent
    /// embedding and every block's cross-attention keys and values (or, for
    /// the no-decoder ablation, its whole output).
    fn context<'a>(&self, t: &mut Tape<'a>, s: &'a ParamStore, tokens: Var, envs: usize) -> Result<Context> {
        let (n, d) = (self.agents, self.cfg.d_model);
        let bn = envs * n;
        let agent_table = t.param(s, self.agent_emb);
        if let Some((fc1, fc2)) = &self.joint_mlp {
            let pooled = t.mean_axis(tokens, 1)?; // [bn, d]
            let ids: Vec<usize> = (0..bn).map(|i| i % n).collect();
            let ae = t.gather_rows(agent_table, &ids)?;
            let pooled = t.add(pooled, ae)?;
            let joint = t.reshape(pooled, &[envs, n * d])?;
            let h = fc1.forward(t, s, joint)?;
            let h = t.gelu(h);
            let out = fc2.forward(t, s, h)?;
            return Ok(Context::Joint(t.reshape(out, &[bn, d])?));
        }
        let per_agent = self.vgrid.count() + self.agrid.count();
        let joint = t.reshape(tokens, &[envs, n * per_agent, d])?;
        let ae = t.gather_rows(agent_table, &self.token_agent)?; // [n·per_agent, d]
        let joint = t.add(joint, ae)?;
        let kv = self.decoder.iter().map(|b| b.cross.keys_values(t, s, joint)).collect::<Result<_>>()?;
        Ok(Context::Decoder(kv))
    }

    /// The state-dependent rest of one step from `ctx` (one step's context
    /// of `envs` environments) and `state` `[bn, d]`: the new state `[bn,
    /// d]` (the heads read it) and the last decoder block's cross-attention
    /// weights when asked.
    #[allow(clippy::type_complexity)]
    fn recur<'a>(
        &self,
        t: &mut Tape<'a>,
        s: &'a ParamStore,
        ctx: &Context,
        envs: usize,
        state: Var,
        keep_weights: bool,
    ) -> Result<(Var, Option<Tensor>)> {
        let (n, d) = (self.agents, self.cfg.d_model);
        let bn = envs * n;
        let mut weights = None;
        let dec_out = match ctx {
            Context::Joint(out) => *out,
            Context::Decoder(kv) => {
                let agent_table = t.param(s, self.agent_emb);
                let q = self.query.forward(t, s, state)?;
                let q = t.reshape(q, &[envs, n, d])?;
                let mut q = t.add(q, agent_table)?;
                let last = self.decoder.len().saturating_sub(1);
                for (l, (b, &(k, v))) in self.decoder.iter().zip(kv).enumerate() {
                    let (a, _) = b.self_attn.forward(t, s, q, q, &self.self_mask, false)?;
                    let x = t.add(q, a)?;
                    let x = b.ln1.forward(t, s, x)?;
                    let (c, w) =
                        b.cross.attend(t, s, x, k, v, &self.cross_mask, keep_weights && l == last)?;
                    if w.is_some() {
                        weights = w;
                    }
                    let x = t.add(x, c)?;
                    let x = b.ln2.forward(t, s, x)?;
                    let m = b.mlp.forward(t, s, x)?;
                    let x = t.add(x, m)?;
                    q = b.ln3.forward(t, s, x)?;
                }
                t.reshape(q, &[bn, d])?
            }
        };
        Ok((self.gru.forward(t, s, dec_out, state)?, weights))
    }

    /// One step: logits `[bn, 4]`, values `[bn, 1]`, new state `[bn, d]`,
    /// and the last decoder block's cross-attention weights when asked.
    #[allow(clippy::type_complexity)]
    fn step<'a>(
        &self,
        t: &mut Tape<'a>,
        s: &'a ParamStore,
        obs: &StepObs<'_>,
        state: Var,
        keep_weights: bool,
    ) -> Result<(Var, Var, Var, Option<Tensor>)> {
        let tokens = self.encode(t, s, obs.envs, obs.depth, obs.audio)?;
        let ctx = self.context(t, s, tokens, obs.envs)?;
        let (new_state, weights) = self.recur(t, s, &ctx, obs.envs, state, keep_weights)?;
        let logits = self.actor.forward(t, s, new_state)?;
        let values = self.critic.forward(t, s, new_state)?;
        Ok((logits, values, new_state, weights))
    }

    /// [`Policy::evaluate`] one step at a time (embeddings, encoders and
    /// heads per step, as `act` runs them): the reference the batched
    /// `evaluate` is tested against.
    pub fn evaluate_stepwise<'a>(
        &self,
        t: &mut Tape<'a>,
        store: &'a ParamStore,
        seq: &SeqObs<'_>,
    ) -> Result<(Var, Var)> {
        unroll(t, seq, self.agents, self.cfg.d_model, self.spec, |t, obs, h| {
            let (logits, values, state, _) = self.step(t, store, obs, h, false)?;
            Ok((logits, values, state))
        })
    }

    /// [`Policy::act`] on a no-grad tape: the same function as the tape-free
    /// step `act` runs, computed by the training forward (the reference that
    /// the tests hold `act` to).
    pub fn act_on_tape(&self, obs: &StepObs<'_>, state: &mut [f32], out: &mut ActOut) -> Result<()> {
        act_once(state, obs.envs * self.agents, self.cfg.d_model, out, |t, h| {
            self.step(t, &self.store, obs, h, false)
        })
        .map(|_| ())
    }

    /// Values held by `act`'s buffers (constant once they have grown to the
    /// batch).
    #[cfg(test)]
    pub(crate) fn act_buffer_capacity(&self) -> usize {
        self.workspaces.sum(Workspace::capacity)
    }

    /// Like [`Policy::act`], also returning the last decoder block's
    /// cross-attention weights `[envs, heads, agents, agents·tokens]` (for
    /// the attention figure; `None` for the no-decoder ablation).
    pub fn act_with_attention(
        &self,
        obs: &StepObs<'_>,
        state: &mut [f32],
        out: &mut ActOut,
    ) -> Result<Option<Tensor>> {
        act_once(state, obs.envs * self.agents, self.cfg.d_model, out, |t, h| {
            self.step(t, &self.store, obs, h, true)
        })
    }
}

impl Policy for Mast {
    fn agents(&self) -> usize {
        self.agents
    }

    fn obs_spec(&self) -> ObsSpec {
        self.spec
    }

    fn state_len(&self) -> usize {
        self.cfg.d_model
    }

    fn params(&self) -> &ParamStore {
        &self.store
    }

    fn params_mut(&mut self) -> &mut ParamStore {
        &mut self.store
    }

    /// The tape-free step of `mast::infer` (`act_on_tape` computes the same).
    fn act(&self, obs: &StepObs<'_>, state: &mut [f32], out: &mut ActOut) -> Result<()> {
        self.workspaces.with(|ws| self.infer_step(ws, obs, state, out))
    }

    /// Everything that does not depend on the temporal state (patches,
    /// embeddings, encoders, the decoder's joint sequence and cross-attention
    /// keys and values, the heads) runs once over all `steps × envs` of the
    /// sequence as one batch; only the query, decoder and GRU run step by
    /// step. The same function as [`Mast::evaluate_stepwise`].
    fn evaluate<'a>(&self, t: &mut Tape<'a>, store: &'a ParamStore, seq: &SeqObs<'_>) -> Result<(Var, Var)> {
        let (vp, ap) = self.patches(seq.steps * seq.envs, seq.depth, seq.audio)?;
        let (vp, ap) = (t.constant(vp), t.constant(ap));
        self.evaluate_patches(t, store, vp, ap, seq.steps, seq.envs, seq.state.to_vec(), seq.dones)
    }

    /// Cuts every environment's patches not cut yet: the buffers are made on
    /// this thread (see [`SegmentInputs`]) and filled on `threads` threads
    /// at once, each a contiguous run of environments (the first on this
    /// thread; a segment of the training presets is tens of MB, milliseconds of
    /// copying on one thread).
    fn prepare(&self, inputs: &SegmentInputs<'_>, threads: usize) -> Result<()> {
        let mut work: Vec<(usize, PatchBuffers)> = (0..inputs.envs())
            .filter(|&e| !inputs.is_cached(e))
            .map(|e| (e, self.segment_patch_buffers(inputs)))
            .collect();
        let share = work.len().div_ceil(threads.max(1)).max(1);
        let cut = |run: &mut [(usize, PatchBuffers)]| -> Result<()> {
            run.iter_mut().try_for_each(|(env, b)| self.cut_segment_patches(inputs, *env, b))
        };
        std::thread::scope(|s| {
            let mut runs = work.chunks_mut(share);
            let mine = runs.next();
            let others: Vec<_> = runs.map(|run| s.spawn(move || cut(run))).collect();
            let first = mine.map_or(Ok(()), cut);
            others.into_iter().map(|h| h.join().expect("patch thread")).fold(first, Result::and)
        })?;
        for (env, b) in work {
            inputs.cached(env, || self.segment_patch_tensors(inputs, b))?;
        }
        Ok(())
    }

    /// Each environment's patches are cut once per `inputs` (by
    /// [`Policy::prepare`], or else by the first epoch that reads it) and
    /// read in place by the later ones; a part of several environments
    /// gathers their rows.
    fn evaluate_envs<'a>(
        &self,
        t: &mut Tape<'a>,
        store: &'a ParamStore,
        inputs: &SegmentInputs<'_>,
        envs: &[usize],
    ) -> Result<(Var, Var)> {
        inputs.check_envs(envs)?;
        if envs.is_empty() {
            return Err(ModelError::Config("a minibatch part needs at least one environment".into()));
        }
        let per_env: Vec<&[Arc<Tensor>]> = envs
            .iter()
            .map(|&e| inputs.cached(e, || self.segment_patches(inputs, e)))
            .collect::<Result<_>>()?;
        let (steps, rows) = (inputs.steps(), envs.len() * self.agents);
        let input = |t: &mut Tape<'a>, which: usize| -> Result<Var> {
            if let [one] = per_env[..] {
                return Ok(t.constant_shared(Arc::clone(&one[which])));
            }
            let dims = per_env[0][which].dims();
            let block = dims[1] * dims[2] * self.agents; // one step of one environment
            let mut data = Vec::with_capacity(steps * rows * dims[1] * dims[2]);
            for k in 0..steps {
                for p in &per_env {
                    data.extend_from_slice(&p[which].data()[k * block..][..block]);
                }
            }
            Ok(t.constant(Tensor::from_vec(&[steps * rows, dims[1], dims[2]], data)?))
        };
        let (vp, ap) = (input(t, 0)?, input(t, 1)?);
        let (state, dones) = (inputs.states_of(envs), inputs.dones_of(envs));
        self.evaluate_patches(t, store, vp, ap, steps, envs.len(), state, &dones)
    }
}

/// What [`Mast::context`] computes from the tokens for the state-dependent
/// part of a step.
enum Context {
    /// Each decoder block's cross-attention keys and values `[envs, n ·
    /// per_agent, d]`.
    Decoder(Vec<(Var, Var)>),
    /// The no-decoder ablation's output `[bn, d]`.
    Joint(Var),
}

impl Context {
    /// Step `k`'s part of a context computed for `steps × envs`
    /// environments (`n` agents each), rows in `[step][env]` order.
    fn narrow(&self, t: &mut Tape<'_>, k: usize, envs: usize, n: usize) -> Result<Context> {
        Ok(match self {
            Context::Decoder(kv) => Context::Decoder(
                kv.iter()
                    .map(|&(key, value)| {
                        Ok((t.narrow(key, 0, k * envs, envs)?, t.narrow(value, 0, k * envs, envs)?))
                    })
                    .collect::<Result<_>>()?,
            ),
            Context::Joint(out) => Context::Joint(t.narrow(*out, 0, k * envs * n, envs * n)?),
        })
    }
}
