//! Categorical distributions over rows of logits: entropy, sampling, argmax.

use crate::kernels::softmax::log_softmax_row;
use crate::rng::{Random, Rng};
use crate::tensor::Tensor;

/// −Σ p log p from log-probabilities (terms with p = 0 contribute 0).
pub(crate) fn entropy_of(logp: &[f32]) -> f32 {
    -logp.iter().filter(|l| l.is_finite()).map(|&l| l.exp() * l).sum::<f32>()
}

/// One action per row of `logits` [.., A], drawn from softmax(logits) with `rng`.
pub fn sample_categorical(logits: &Tensor, rng: &mut Rng) -> Vec<usize> {
    let a = logits.shape().last().max(1);
    let mut lp = vec![0.0; a];
    logits
        .data()
        .chunks_exact(a)
        .map(|row| {
            log_softmax_row(row, &mut lp);
            let u = rng.unit() as f32;
            let mut acc = 0.0;
            for (i, l) in lp.iter().enumerate() {
                acc += l.exp();
                if u < acc {
                    return i;
                }
            }
            // Rounding left Σ p slightly below u: take the last action with p > 0.
            lp.iter().rposition(|l| l.is_finite()).unwrap_or(a - 1)
        })
        .collect()
}

/// The most probable action per row (first on ties).
pub fn argmax_rows(logits: &Tensor) -> Vec<usize> {
    let a = logits.shape().last().max(1);
    logits
        .data()
        .chunks_exact(a)
        .map(|row| row.iter().enumerate().fold(0, |best, (i, &v)| if v > row[best] { i } else { best }))
        .collect()
}
