//! Layers as plain structs holding parameter ids; each has one `forward` on the
//! tape and one `infer`, the same function without a tape on caller-owned
//! buffers (the inference path of [`crate::Policy::act`]; see
//! [`mastavn_nn::infer`]). Parameter names are the checkpoint keys
//! (`<prefix>.w`, `<prefix>.b`, …).
//!
//! Terms: *rows* are the leading dimensions of an activation flattened
//! (`[rows, width]`); *scratch* is a [`Scratch`], buffers that a layer's
//! `infer` may overwrite.

use mastavn_nn::infer::{self, AttentionShape, Buffer, GruWeights};
use mastavn_nn::init::orthogonal;
use mastavn_nn::{GruInputs, Mask, ParamId, ParamStore, Rng, Tape, Tensor, Var};

use crate::Result;

/// `y = x·W + b`, W `[in, out]`, orthogonally initialised with `gain`.
#[derive(Clone, Copy, Debug)]
pub struct Linear {
    w: ParamId,
    b: ParamId,
}

impl Linear {
    /// Registers `<name>.w` and `<name>.b`.
    pub fn new(
        store: &mut ParamStore,
        name: &str,
        input: usize,
        output: usize,
        gain: f32,
        rng: &mut Rng,
    ) -> Result<Self> {
        let w = store.insert(&format!("{name}.w"), orthogonal(&[input, output], gain, rng)?)?;
        let b = store.insert(&format!("{name}.b"), Tensor::zeros(&[output])?)?;
        Ok(Linear { w, b })
    }

    /// Applies the layer to `x` `[.., in]`.
    pub fn forward<'a>(&self, t: &mut Tape<'a>, store: &'a ParamStore, x: Var) -> Result<Var> {
        let (w, b) = (t.param(store, self.w), t.param(store, self.b));
        Ok(t.linear(x, w, b)?)
    }

    /// [`Linear::forward`] of `x` [rows, in] into `out` [rows, out].
    pub fn infer(&self, store: &ParamStore, x: &[f32], out: &mut [f32]) {
        infer::linear(x, store.value(self.w), store.value(self.b), out);
    }

    /// Output width.
    pub fn output(&self, store: &ParamStore) -> usize {
        store.value(self.b).numel()
    }
}

/// LayerNorm over the last dimension with gain and bias.
#[derive(Clone, Copy, Debug)]
pub struct LayerNorm {
    g: ParamId,
    b: ParamId,
}

impl LayerNorm {
    /// Registers `<name>.g` (ones) and `<name>.b` (zeros).
    pub fn new(store: &mut ParamStore, name: &str, dim: usize) -> Result<Self> {
        let g = store.insert(&format!("{name}.g"), Tensor::from_vec(&[dim], vec![1.0; dim])?)?;
        let b = store.insert(&format!("{name}.b"), Tensor::zeros(&[dim])?)?;
        Ok(LayerNorm { g, b })
    }

    /// Normalises `x`.
    pub fn forward<'a>(&self, t: &mut Tape<'a>, store: &'a ParamStore, x: Var) -> Result<Var> {
        let (g, b) = (t.param(store, self.g), t.param(store, self.b));
        Ok(t.layer_norm(x, g, b, 1e-5)?)
    }

    /// [`LayerNorm::forward`] in place.
    pub fn infer(&self, store: &ParamStore, x: &mut [f32]) {
        infer::layer_norm(x, store.value(self.g), store.value(self.b), 1e-5);
    }
}

/// Two linear layers with GELU between.
#[derive(Clone, Copy, Debug)]
pub struct Mlp {
    fc1: Linear,
    fc2: Linear,
}

impl Mlp {
    /// Registers `<name>.fc1`, `<name>.fc2`.
    pub fn new(store: &mut ParamStore, name: &str, dim: usize, hidden: usize, rng: &mut Rng) -> Result<Self> {
        Ok(Mlp {
            fc1: Linear::new(store, &format!("{name}.fc1"), dim, hidden, std::f32::consts::SQRT_2, rng)?,
            fc2: Linear::new(store, &format!("{name}.fc2"), hidden, dim, 1.0, rng)?,
        })
    }

    /// Applies the MLP.
    pub fn forward<'a>(&self, t: &mut Tape<'a>, store: &'a ParamStore, x: Var) -> Result<Var> {
        let h = self.fc1.forward(t, store, x)?;
        let h = t.gelu(h);
        self.fc2.forward(t, store, h)
    }

    /// [`Mlp::forward`] of `x` [rows, dim] into `out` [rows, dim], the hidden
    /// activations in `hidden`.
    pub fn infer(&self, store: &ParamStore, x: &[f32], hidden: &mut Buffer, out: &mut [f32]) {
        let h = hidden.take(x.len() / self.fc1_input(store) * self.fc1.output(store));
        self.fc1.infer(store, x, h);
        infer::gelu(h);
        self.fc2.infer(store, h, out);
    }

    fn fc1_input(&self, store: &ParamStore) -> usize {
        store.value(self.fc1.w).dims()[0]
    }
}

/// Multi-head attention with its projections: queries from one sequence,
/// keys and values from another (the same one for self-attention).
#[derive(Clone, Copy, Debug)]
pub struct Attention {
    q: Linear,
    k: Linear,
    v: Linear,
    o: Linear,
    heads: usize,
}

impl Attention {
    /// Registers `<name>.{q,k,v,o}`.
    pub fn new(store: &mut ParamStore, name: &str, dim: usize, heads: usize, rng: &mut Rng) -> Result<Self> {
        let mut lin = |s: &str, gain| Linear::new(store, &format!("{name}.{s}"), dim, dim, gain, rng);
        Ok(Attention { q: lin("q", 1.0)?, k: lin("k", 1.0)?, v: lin("v", 1.0)?, o: lin("o", 1.0)?, heads })
    }

    /// Attends from `x` `[b, tq, d]` to `ctx` `[b, tk, d]` under `mask`;
    /// returns the output and, when `keep_weights`, the weights
    /// `[b, heads, tq, tk]`.
    pub fn forward<'a>(
        &self,
        t: &mut Tape<'a>,
        store: &'a ParamStore,
        x: Var,
        ctx: Var,
        mask: &Mask,
        keep_weights: bool,
    ) -> Result<(Var, Option<Tensor>)> {
        let (k, v) = self.keys_values(t, store, ctx)?;
        self.attend(t, store, x, k, v, mask, keep_weights)
    }

    /// The key and value projections of `ctx` `[b, tk, d]`, for
    /// [`Attention::attend`] (computed once when many queries read one
    /// context).
    pub fn keys_values<'a>(&self, t: &mut Tape<'a>, store: &'a ParamStore, ctx: Var) -> Result<(Var, Var)> {
        Ok((self.k.forward(t, store, ctx)?, self.v.forward(t, store, ctx)?))
    }

    /// [`Attention::forward`] from `x` `[b, tq, d]` with keys and values
    /// already projected by [`Attention::keys_values`].
    #[allow(clippy::too_many_arguments)]
    pub fn attend<'a>(
        &self,
        t: &mut Tape<'a>,
        store: &'a ParamStore,
        x: Var,
        k: Var,
        v: Var,
        mask: &Mask,
        keep_weights: bool,
    ) -> Result<(Var, Option<Tensor>)> {
        let q = self.q.forward(t, store, x)?;
        let (a, w) = if keep_weights {
            let (a, w) = t.attention_with_weights(q, k, v, self.heads, mask)?;
            (a, Some(w))
        } else {
            (t.attention(q, k, v, self.heads, mask)?, None)
        };
        Ok((self.o.forward(t, store, a)?, w))
    }

    /// [`Attention::forward`] from `x` [batch, queries, d] to `ctx` [batch,
    /// keys, d] (the sizes in `shape`, whose width and heads must be this
    /// layer's) into `out` [batch, queries, d].
    #[allow(clippy::too_many_arguments)]
    pub fn infer(
        &self,
        store: &ParamStore,
        x: &[f32],
        ctx: &[f32],
        shape: AttentionShape,
        mask: &Mask,
        s: &mut Scratch,
        out: &mut [f32],
    ) {
        debug_assert_eq!(shape.heads, self.heads);
        let (nq, nk) = (x.len(), ctx.len());
        let (q, k, v, a) = (s.q.take(nq), s.k.take(nk), s.v.take(nk), s.a.take(nq));
        self.q.infer(store, x, q);
        self.k.infer(store, ctx, k);
        self.v.infer(store, ctx, v);
        infer::attention(q, k, v, shape, mask, s.scores.take(shape.scratch_len()), a);
        self.o.infer(store, a, out);
    }
}

/// Buffers that the layers' `infer` methods overwrite, grown to the largest
/// call and reused (one set serves every layer of a model, which run one
/// after another).
#[derive(Debug, Default)]
pub struct Scratch {
    q: Buffer,
    k: Buffer,
    v: Buffer,
    a: Buffer,
    scores: Buffer,
    o: Buffer,
    hidden: Buffer,
}

impl Scratch {
    /// Values held by all the buffers (constant once they have grown to the
    /// largest call).
    pub fn capacity(&self) -> usize {
        [&self.q, &self.k, &self.v, &self.a, &self.scores, &self.o, &self.hidden]
            .iter()
            .map(|b| b.capacity())
            .sum()
    }
}

/// A post-LN transformer encoder block (as MAT): `x = LN(x + MHSA(x));
/// x = LN(x + MLP(x))`.
#[derive(Clone, Copy, Debug)]
pub struct EncoderBlock {
    attn: Attention,
    ln1: LayerNorm,
    mlp: Mlp,
    ln2: LayerNorm,
}

impl EncoderBlock {
    /// Registers `<name>.{attn,ln1,mlp,ln2}`.
    pub fn new(
        store: &mut ParamStore,
        name: &str,
        dim: usize,
        heads: usize,
        hidden: usize,
        rng: &mut Rng,
    ) -> Result<Self> {
        Ok(EncoderBlock {
            attn: Attention::new(store, &format!("{name}.attn"), dim, heads, rng)?,
            ln1: LayerNorm::new(store, &format!("{name}.ln1"), dim)?,
            mlp: Mlp::new(store, &format!("{name}.mlp"), dim, hidden, rng)?,
            ln2: LayerNorm::new(store, &format!("{name}.ln2"), dim)?,
        })
    }

    /// Applies the block to `x` `[b, tokens, d]`.
    pub fn forward<'a>(&self, t: &mut Tape<'a>, store: &'a ParamStore, x: Var) -> Result<Var> {
        let (a, _) = self.attn.forward(t, store, x, x, &Mask::None, false)?;
        let x = t.add(x, a)?;
        let x = self.ln1.forward(t, store, x)?;
        let m = self.mlp.forward(t, store, x)?;
        let x = t.add(x, m)?;
        self.ln2.forward(t, store, x)
    }

    /// [`EncoderBlock::forward`] in place on `x` [batch, tokens, d], `shape`
    /// naming those sizes as a self-attention.
    pub fn infer(&self, store: &ParamStore, x: &mut [f32], shape: AttentionShape, s: &mut Scratch) {
        let mut o = std::mem::take(&mut s.o);
        let ob = o.take(x.len());
        self.attn.infer(store, x, x, shape, &Mask::None, s, ob);
        infer::add_broadcast(x, ob);
        self.ln1.infer(store, x);
        self.mlp.infer(store, x, &mut s.hidden, ob);
        infer::add_broadcast(x, ob);
        self.ln2.infer(store, x);
        s.o = o;
    }
}

/// A GRU cell with `<name>.{w_ih,w_hh,b_ih,b_hh}` (gate order r, z, n).
#[derive(Clone, Copy, Debug)]
pub struct Gru {
    w_ih: ParamId,
    w_hh: ParamId,
    b_ih: ParamId,
    b_hh: ParamId,
}

impl Gru {
    /// Registers the cell; orthogonal weights, zero biases.
    pub fn new(
        store: &mut ParamStore,
        name: &str,
        input: usize,
        hidden: usize,
        rng: &mut Rng,
    ) -> Result<Self> {
        Ok(Gru {
            w_ih: store.insert(&format!("{name}.w_ih"), orthogonal(&[input, 3 * hidden], 1.0, rng)?)?,
            w_hh: store.insert(&format!("{name}.w_hh"), orthogonal(&[hidden, 3 * hidden], 1.0, rng)?)?,
            b_ih: store.insert(&format!("{name}.b_ih"), Tensor::zeros(&[3 * hidden])?)?,
            b_hh: store.insert(&format!("{name}.b_hh"), Tensor::zeros(&[3 * hidden])?)?,
        })
    }

    /// New state from input `x` `[b, in]` and state `h` `[b, hidden]`.
    pub fn forward<'a>(&self, t: &mut Tape<'a>, store: &'a ParamStore, x: Var, h: Var) -> Result<Var> {
        let g = GruInputs {
            x,
            h,
            w_ih: t.param(store, self.w_ih),
            w_hh: t.param(store, self.w_hh),
            b_ih: t.param(store, self.b_ih),
            b_hh: t.param(store, self.b_hh),
        };
        Ok(t.gru_cell(g)?)
    }

    /// [`Gru::forward`] of `x` [b, in] and `h` [b, hidden] into `out`, with
    /// `gx`, `gh` for the gate pre-activations.
    pub fn infer(
        &self,
        store: &ParamStore,
        x: &[f32],
        h: &[f32],
        gx: &mut Buffer,
        gh: &mut Buffer,
        out: &mut [f32],
    ) {
        let w = GruWeights {
            w_ih: store.value(self.w_ih),
            w_hh: store.value(self.w_hh),
            b_ih: store.value(self.b_ih),
            b_hh: store.value(self.b_hh),
        };
        let len = 3 * h.len();
        infer::gru_cell(x, h, w, gx.take(len), gh.take(len), out);
    }
}
