//! The recorded operations. Each variant holds the input nodes and whatever the forward pass
//! saved for backward (statistics, probabilities, gates); the rules that consume them are
//! all in [`crate::backprop`]. Broadcasting, where allowed, is *suffix* broadcasting: the
//! second operand's shape equals the trailing dimensions of the first (bias `[n]` over
//! `[.., n]`, position embedding `[t, d]` over `[b, t, d]`, scalar over anything).

use crate::kernels::conv::Conv2dConfig;
pub(crate) use crate::kernels::elementwise::Unary;
use crate::shape::Shape;
use crate::tensor::Tensor;

/// Handle to a node of one [`crate::Tape`]. Using a `Var` on another tape is a logic error
/// (it panics or reads the wrong node).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Var(pub(crate) usize);

/// What the backward rules read of a recorded graph: each node's value and whether
/// gradients flow to it. The tape implements it; the rules see nothing else of the tape.
pub(crate) trait Graph {
    /// The value of node `v`.
    fn value(&self, v: Var) -> &Tensor;

    /// Whether gradients flow to `v`.
    fn requires_grad(&self, v: Var) -> bool;

    /// The shape of node `v`.
    fn shape(&self, v: Var) -> Shape {
        self.value(v).shape()
    }
}

/// One recorded operation.
pub(crate) enum Op {
    Unary {
        x: Var,
        f: Unary,
    },
    /// a + b, b suffix-broadcast.
    Add {
        a: Var,
        b: Var,
    },
    /// a - b, b suffix-broadcast.
    Sub {
        a: Var,
        b: Var,
    },
    /// a ⊙ b, b suffix-broadcast.
    Mul {
        a: Var,
        b: Var,
    },
    /// Elementwise min / max of equal shapes.
    Minimum {
        a: Var,
        b: Var,
    },
    Maximum {
        a: Var,
        b: Var,
    },
    /// a [.., k] · b [k, n].
    MatMul {
        a: Var,
        b: Var,
    },
    /// x [.., k] · w [k, n] + b [n], fused (the dense layer).
    Linear {
        x: Var,
        w: Var,
        b: Var,
    },
    /// a [.., m, k] · b [.., m, k] per leading index.
    BatchMatMul {
        a: Var,
        b: Var,
    },
    /// Over the last dim; `stats` holds (mean, 1/std) per row.
    LayerNorm {
        x: Var,
        gain: Var,
        bias: Var,
        stats: Vec<f32>,
    },
    Softmax {
        x: Var,
    },
    LogSoftmax {
        x: Var,
    },
    /// Fused multi-head attention; `probs` is [batch, heads, tq, tk].
    Attention {
        q: Var,
        k: Var,
        v: Var,
        heads: usize,
        probs: Vec<f32>,
    },
    Conv2d {
        x: Var,
        w: Var,
        b: Option<Var>,
        cfg: Conv2dConfig,
    },
    /// GRU cell; `gates` holds (r, z, n, W_hn h + b_hn) per batch row, 4·hidden wide.
    Gru {
        x: Var,
        h: Var,
        w_ih: Var,
        w_hh: Var,
        b_ih: Var,
        b_hh: Var,
        gates: Vec<f32>,
    },
    Concat {
        inputs: Vec<Var>,
        axis: usize,
    },
    Narrow {
        x: Var,
        axis: usize,
        start: usize,
    },
    Reshape {
        x: Var,
    },
    TransposeLast2 {
        x: Var,
    },
    /// scale · Σ x (scale = 1/n for the mean).
    Sum {
        x: Var,
        scale: f32,
    },
    /// scale · Σ over `axis` (removed).
    SumAxis {
        x: Var,
        axis: usize,
        scale: f32,
    },
    /// log p(action) under softmax(logits) per row.
    CategoricalLogProb {
        logits: Var,
        actions: Vec<usize>,
    },
    /// −Σ p log p per row.
    CategoricalEntropy {
        logits: Var,
    },
    /// Rows `idx` of a [v, d] table (embedding lookup).
    GatherRows {
        table: Var,
        idx: Vec<usize>,
    },
}
