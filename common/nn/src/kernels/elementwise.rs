//! Elementwise functions y = f(x) and their derivatives.

use crate::fastmath;

/// Elementwise functions y = f(x).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Unary {
    Relu,
    /// GELU, tanh approximation: 0.5 x (1 + tanh(√(2/π) (x + 0.044715 x³))).
    Gelu,
    Tanh,
    Sigmoid,
    Exp,
    Log,
    /// min(max(x, lo), hi).
    Clamp(f32, f32),
    /// s x + c.
    Affine(f32, f32),
}

impl Unary {
    pub(crate) fn apply(self, x: f32) -> f32 {
        match self {
            Unary::Relu => x.max(0.0),
            Unary::Gelu => fastmath::gelu(x),
            Unary::Tanh => fastmath::tanh(x),
            Unary::Sigmoid => fastmath::sigmoid(x),
            Unary::Exp => x.exp(),
            Unary::Log => x.ln(),
            Unary::Clamp(lo, hi) => x.clamp(lo, hi),
            Unary::Affine(s, c) => s * x + c,
        }
    }

    /// [`Unary::apply`] over a slice, into a new vector in one pass, with the match hoisted
    /// out of the loop so that each arm's loop vectorises (the transcendental ones through
    /// [`fastmath`]).
    pub(crate) fn apply_collect(self, xs: &[f32]) -> Vec<f32> {
        match self {
            Unary::Gelu => fastmath::map_collect(xs, fastmath::gelu),
            Unary::Tanh => fastmath::map_collect(xs, fastmath::tanh),
            Unary::Sigmoid => fastmath::map_collect(xs, fastmath::sigmoid),
            f => xs.iter().map(|&x| f.apply(x)).collect(),
        }
    }
}
