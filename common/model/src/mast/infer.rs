//! MAST's inference step without a tape: the function of `Mast::step` (the
//! tape forward, which stays the reference) on buffers held in a
//! [`Workspace`], so that [`crate::Policy::act`] allocates nothing once the
//! workspace has grown to the batch.
//!
//! Every product runs over the whole batch at once: the patch embeddings and
//! encoder projections over all `bn · tokens` rows of a modality, the
//! decoder's key and value projections over all tokens of all agents of all
//! environments; only the attention heads work per sequence.

use mastavn_nn::infer::{add_broadcast, gelu, AttentionShape, Buffer};

use super::Mast;
use crate::layers::Scratch;
use crate::{ActOut, Result, StepObs, ACTIONS};

/// Buffers of one inference step, grown to the largest batch seen.
#[derive(Debug, Default)]
pub(crate) struct Workspace {
    /// Depth and audio patches, `[bn, tokens, patch]`.
    vp: Buffer,
    ap: Buffer,
    /// Visual and audio tokens, `[bn, tokens, d]`.
    vis: Buffer,
    aud: Buffer,
    /// The joint sequence with agent embeddings, `[envs, agents · tokens, d]`.
    joint: Buffer,
    /// Decoder queries, block output and sub-layer output, `[bn, d]`.
    q: Buffer,
    x: Buffer,
    sub: Buffer,
    /// No-decoder ablation: hidden layer `[envs, agents · mlp_hidden]`.
    joint_hidden: Buffer,
    /// GRU pre-activations `[bn, 3d]` and new state `[bn, d]`.
    gx: Buffer,
    gh: Buffer,
    new_state: Buffer,
    layers: Scratch,
}

impl Workspace {
    /// Values held by all the buffers (constant once warm).
    #[cfg(test)]
    pub(crate) fn capacity(&self) -> usize {
        let bufs = [
            &self.vp,
            &self.ap,
            &self.vis,
            &self.aud,
            &self.joint,
            &self.q,
            &self.x,
            &self.sub,
            &self.joint_hidden,
            &self.gx,
            &self.gh,
            &self.new_state,
        ];
        bufs.iter().map(|b| b.capacity()).sum::<usize>() + self.layers.capacity()
    }
}

impl Mast {
    /// One step of the batch in `obs` from `state` (`bn × d`, replaced by the
    /// new state), logits and values into `out`.
    pub(crate) fn infer_step(
        &self,
        ws: &mut Workspace,
        obs: &StepObs<'_>,
        state: &mut [f32],
        out: &mut ActOut,
    ) -> Result<()> {
        let (n, d, envs, s) = (self.agents, self.cfg.d_model, obs.envs, &self.store);
        let bn = envs * n;
        crate::check_len("state", bn * d, state.len())?;
        let (vg, ag) = (self.vgrid, self.agrid);
        let (tv, ta) = (vg.count(), ag.count());
        let per_agent = tv + ta;
        let heads = self.cfg.heads;
        let (vp, ap) = (ws.vp.take(bn * tv * vg.len), ws.ap.take(bn * ta * ag.len));
        self.patches_into(envs, obs.depth, obs.audio, vp, ap)?;

        // Embeddings: ((patch · W + b) + position) + modality, as on the tape.
        let modality = s.value(self.modality).data();
        let vis = ws.vis.take(bn * tv * d);
        self.vis_embed.infer(s, vp, vis);
        add_broadcast(vis, s.value(self.vis_pos).data());
        add_broadcast(vis, &modality[..d]);
        let aud = ws.aud.take(bn * ta * d);
        self.aud_embed.infer(s, ap, aud);
        add_broadcast(aud, s.value(self.aud_pos).data());
        add_broadcast(aud, &modality[d..2 * d]);
        let self_attention =
            |tokens| AttentionShape { batch: bn, queries: tokens, keys: tokens, width: d, heads };
        for b in &self.vis_enc {
            b.infer(s, vis, self_attention(tv), &mut ws.layers);
        }
        for b in &self.aud_enc {
            b.infer(s, aud, self_attention(ta), &mut ws.layers);
        }

        let agent_table = s.value(self.agent_emb).data();
        let dec_out = ws.x.take(bn * d);
        if let Some((fc1, fc2)) = &self.joint_mlp {
            // Each agent's mean token (sum, then scale, as the tape's mean) plus its
            // agent embedding; the agents of an environment side by side.
            let pooled = ws.q.take(bn * d);
            let scale = 1.0 / per_agent as f32;
            for (i, p) in pooled.chunks_exact_mut(d).enumerate() {
                p.fill(0.0);
                let rows = vis[i * tv * d..][..tv * d]
                    .chunks_exact(d)
                    .chain(aud[i * ta * d..][..ta * d].chunks_exact(d));
                for row in rows {
                    p.iter_mut().zip(row).for_each(|(a, v)| *a += v);
                }
                p.iter_mut().for_each(|a| *a *= scale);
                add_broadcast(p, &agent_table[(i % n) * d..][..d]);
            }
            let hidden = ws.joint_hidden.take(envs * fc1.output(s));
            fc1.infer(s, pooled, hidden);
            gelu(hidden);
            fc2.infer(s, hidden, dec_out);
        } else {
            // The joint sequence C = (I¹, B¹, …, Iᴺ, Bᴺ) per environment, each
            // agent's tokens plus its agent embedding.
            let joint = ws.joint.take(bn * per_agent * d);
            for i in 0..bn {
                let dst = &mut joint[i * per_agent * d..][..per_agent * d];
                dst[..tv * d].copy_from_slice(&vis[i * tv * d..][..tv * d]);
                dst[tv * d..].copy_from_slice(&aud[i * ta * d..][..ta * d]);
                add_broadcast(dst, &agent_table[(i % n) * d..][..d]);
            }
            let q = ws.q.take(bn * d);
            self.query.infer(s, state, q);
            add_broadcast(q, agent_table);
            let sub = ws.sub.take(bn * d);
            let among = AttentionShape { batch: envs, queries: n, keys: n, width: d, heads };
            let cross = AttentionShape { keys: n * per_agent, ..among };
            for b in &self.decoder {
                b.self_attn.infer(s, q, q, among, &self.self_mask, &mut ws.layers, sub);
                add_broadcast(q, sub);
                b.ln1.infer(s, q);
                b.cross.infer(s, q, joint, cross, &self.cross_mask, &mut ws.layers, sub);
                add_broadcast(q, sub);
                b.ln2.infer(s, q);
                b.mlp.infer(s, q, &mut ws.joint_hidden, sub);
                add_broadcast(q, sub);
                b.ln3.infer(s, q);
            }
            dec_out.copy_from_slice(q);
        }

        let new_state = ws.new_state.take(bn * d);
        self.gru.infer(s, dec_out, state, &mut ws.gx, &mut ws.gh, new_state);
        out.logits.resize(bn * ACTIONS, 0.0);
        self.actor.infer(s, new_state, &mut out.logits);
        out.values.resize(bn, 0.0);
        self.critic.infer(s, new_state, &mut out.values);
        state.copy_from_slice(new_state);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use mastavn_nn::{Random, Rng};

    use crate::mast::{Mast, MastConfig, Variant};
    use crate::{ActOut, ObsSpec, Policy, StepObs, ACTIONS};

    /// Audio 7×5×2 in 3×2 patches: an edge row and column of zero padding.
    const SPEC: ObsSpec = ObsSpec { depth_rows: 8, depth_cols: 12, audio: [7, 5, 2] };

    fn model(variant: Variant, full_attention: bool, agents: usize) -> Mast {
        let cfg = MastConfig {
            d_model: 16,
            heads: 4,
            encoder_layers: 2,
            decoder_layers: 2,
            mlp_hidden: 24,
            depth_patch: 4,
            audio_patch: [3, 2],
            full_attention,
            variant,
            seed: 7,
        };
        Mast::new(cfg, SPEC, agents).unwrap()
    }

    fn random(n: usize, rng: &mut Rng) -> Vec<f32> {
        (0..n).map(|_| rng.normal() as f32).collect()
    }

    /// |a − b| ≤ 1e-5 (1 + |b|) elementwise.
    fn assert_close(what: &str, a: &[f32], b: &[f32]) {
        assert_eq!(a.len(), b.len(), "{what}");
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            assert!((x - y).abs() <= 1e-5 * (1.0 + y.abs()), "{what}[{i}]: {x} vs {y}");
        }
    }

    #[test]
    fn act_equals_the_tape_forward_for_every_variant_mask_batch_and_agent_count() {
        let mut rng = Rng::new(1);
        for variant in [Variant::Full, Variant::NoEncoder, Variant::NoDecoder] {
            for full in [false, true] {
                for agents in [1, 2, 3] {
                    let p = model(variant, full, agents);
                    for envs in [1, 2, 5] {
                        let bn = envs * agents;
                        let what = format!("{variant:?} full {full}, {agents} agents, {envs} envs");
                        let mut state = random(bn * p.state_len(), &mut rng);
                        let mut reference = state.clone();
                        let (mut out, mut want) = (ActOut::default(), ActOut::default());
                        // Three steps: the state carried by `act` feeds the next one.
                        for step in 0..3 {
                            let depth: Vec<f32> = random(bn * SPEC.depth_len(), &mut rng);
                            let audio: Vec<f32> = random(bn * SPEC.audio_len(), &mut rng);
                            let obs = StepObs { envs, depth: &depth, audio: &audio };
                            p.act(&obs, &mut state, &mut out).unwrap();
                            p.act_on_tape(&obs, &mut reference, &mut want).unwrap();
                            assert_close(&format!("{what}, step {step}, logits"), &out.logits, &want.logits);
                            assert_close(&format!("{what}, step {step}, values"), &out.values, &want.values);
                            assert_close(&format!("{what}, step {step}, state"), &state, &reference);
                            assert_eq!(out.logits.len(), bn * ACTIONS);
                        }
                    }
                }
            }
        }
    }

    /// The actor's parallel `act` cuts the batch into runs of environments;
    /// that is only the same function if every output of a part equals the
    /// whole batch's bit for bit. Checked at the smoke config's size (d 64,
    /// 64×64 depth, 65×69×2 spectrograms in 13×23 patches) and a small one,
    /// for the cuts 8 = 4 + 4, 3 + 3 + 2 and 1 × 8, each part on its own
    /// thread.
    #[test]
    fn act_on_parts_of_a_batch_is_act_on_the_batch_bit_for_bit() {
        let smoke = MastConfig { audio_patch: [13, 23], seed: 3, ..MastConfig::default() };
        let smoke_spec = ObsSpec { depth_rows: 64, depth_cols: 64, audio: [65, 69, 2] };
        let mut rng = Rng::new(8);
        for (p, spec) in
            [(Mast::new(smoke, smoke_spec, 2).unwrap(), smoke_spec), (model(Variant::Full, false, 2), SPEC)]
        {
            let (envs, n, sl) = (8, 2, p.state_len());
            let (dl, al) = (n * spec.depth_len(), n * spec.audio_len());
            let (depth, audio) = (random(envs * dl, &mut rng), random(envs * al, &mut rng));
            let start = random(envs * n * sl, &mut rng);
            let mut whole_state = start.clone();
            let mut whole = ActOut::default();
            p.act(&StepObs { envs, depth: &depth, audio: &audio }, &mut whole_state, &mut whole).unwrap();
            for cut in [&[4, 4][..], &[3, 3, 2], &[1; 8]] {
                let mut state = start.clone();
                let mut outs = vec![ActOut::default(); cut.len()];
                std::thread::scope(|s| {
                    let (mut rest, mut first) = (&mut state[..], 0);
                    for (&k, out) in cut.iter().zip(&mut outs) {
                        let (st, tail) = std::mem::take(&mut rest).split_at_mut(k * n * sl);
                        rest = tail;
                        let obs = StepObs {
                            envs: k,
                            depth: &depth[first * dl..(first + k) * dl],
                            audio: &audio[first * al..(first + k) * al],
                        };
                        let p = &p;
                        s.spawn(move || p.act(&obs, st, out).unwrap());
                        first += k;
                    }
                });
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                let cat =
                    |f: fn(&ActOut) -> &Vec<f32>| bits(&outs.iter().flat_map(f).copied().collect::<Vec<_>>());
                assert_eq!(cat(|o| &o.logits), bits(&whole.logits), "logits, cut {cut:?}");
                assert_eq!(cat(|o| &o.values), bits(&whole.values), "values, cut {cut:?}");
                assert_eq!(bits(&state), bits(&whole_state), "state, cut {cut:?}");
            }
        }
    }

    #[test]
    fn act_with_attention_agrees_with_act() {
        let p = model(Variant::Full, false, 3);
        let mut rng = Rng::new(4);
        let (envs, bn) = (2, 6);
        let (depth, audio) =
            (random(bn * SPEC.depth_len(), &mut rng), random(bn * SPEC.audio_len(), &mut rng));
        let obs = StepObs { envs, depth: &depth, audio: &audio };
        let mut state = random(bn * p.state_len(), &mut rng);
        let mut shown = state.clone();
        let (mut out, mut want) = (ActOut::default(), ActOut::default());
        p.act(&obs, &mut state, &mut out).unwrap();
        let w = p.act_with_attention(&obs, &mut shown, &mut want).unwrap().unwrap();
        assert_eq!(w.dims()[..3], [envs, 4, 3]);
        assert_close("logits", &out.logits, &want.logits);
        assert_close("values", &out.values, &want.values);
        assert_close("state", &state, &shown);
    }

    #[test]
    fn a_smaller_batch_after_a_larger_one_reuses_the_buffers() {
        let p = model(Variant::Full, false, 2);
        let mut rng = Rng::new(2);
        let mut run = |envs: usize| {
            let bn = envs * 2;
            let (depth, audio) =
                (random(bn * SPEC.depth_len(), &mut rng), random(bn * SPEC.audio_len(), &mut rng));
            let obs = StepObs { envs, depth: &depth, audio: &audio };
            let mut state = vec![0.1; bn * p.state_len()];
            let (mut out, mut want) = (ActOut::default(), ActOut::default());
            let mut reference = state.clone();
            p.act(&obs, &mut state, &mut out).unwrap();
            p.act_on_tape(&obs, &mut reference, &mut want).unwrap();
            assert_close("logits", &out.logits, &want.logits);
            p.act_buffer_capacity()
        };
        let warm = run(4);
        assert!(warm > 0);
        assert_eq!(run(4), warm, "a repeated batch grows nothing");
        assert_eq!(run(1), warm, "a smaller batch fits in the same buffers");
        assert!(run(6) > warm);
    }

    #[test]
    fn wrong_sizes_are_errors_not_panics() {
        let p = model(Variant::Full, false, 2);
        let (depth, audio) = (vec![0.0; 2 * SPEC.depth_len()], vec![0.0; 2 * SPEC.audio_len()]);
        let mut out = ActOut::default();
        let obs = StepObs { envs: 1, depth: &depth, audio: &audio };
        assert!(p.act(&obs, &mut [0.0; 3], &mut out).is_err());
        let short = StepObs { envs: 1, depth: &depth[1..], audio: &audio };
        assert!(p.act(&short, &mut vec![0.0; 2 * p.state_len()], &mut out).is_err());
    }
}
