//! Optimisation: Adam with bias correction (Kingma & Ba 2015, PyTorch's formulation) and
//! global gradient-norm clipping. Optimiser *state* (step count, first and second moments
//! per parameter) is exposed for checkpoints.

use mastavn_simd::simd_dispatch;

use crate::error::{NnError, Result};
use crate::params::ParamStore;

/// Adam hyper-parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdamConfig {
    /// Learning rate.
    pub lr: f32,
    /// Decay of the first moment.
    pub beta1: f32,
    /// Decay of the second moment.
    pub beta2: f32,
    /// Added to √v̂ in the denominator.
    pub eps: f32,
}

impl Default for AdamConfig {
    fn default() -> Self {
        AdamConfig { lr: 1e-4, beta1: 0.9, beta2: 0.999, eps: 1e-5 }
    }
}

/// Adam over every parameter of a [`ParamStore`].
#[derive(Clone, Debug)]
pub struct Adam {
    /// Hyper-parameters; `lr` may be changed between steps (decay schedules).
    pub config: AdamConfig,
    step: u64,
    m: Vec<Vec<f32>>,
    v: Vec<Vec<f32>>,
}

impl Adam {
    /// Zero moments sized for `store`.
    pub fn new(config: AdamConfig, store: &ParamStore) -> Self {
        let zeros = || store.ids().map(|id| vec![0.0; store.value(id).numel()]).collect();
        Adam { config, step: 0, m: zeros(), v: zeros() }
    }

    /// Number of steps taken.
    pub fn steps(&self) -> u64 {
        self.step
    }

    /// First and second moments, per parameter in store order.
    pub fn moments(&self) -> (&[Vec<f32>], &[Vec<f32>]) {
        (&self.m, &self.v)
    }

    /// Restores state saved from [`Adam::steps`] and [`Adam::moments`].
    pub fn load_state(&mut self, step: u64, m: Vec<Vec<f32>>, v: Vec<Vec<f32>>) -> Result<()> {
        let fits = |x: &[Vec<f32>]| {
            x.len() == self.m.len() && x.iter().zip(&self.m).all(|(a, b)| a.len() == b.len())
        };
        if !fits(&m) || !fits(&v) {
            return Err(NnError::Invalid {
                op: "Adam::load_state",
                msg: "moments do not fit the parameters".into(),
            });
        }
        (self.step, self.m, self.v) = (step, m, v);
        Ok(())
    }

    /// One update from the gradients in `store`:
    /// m ← β₁m + (1−β₁)g, v ← β₂v + (1−β₂)g², p ← p − lr · m̂ / (√v̂ + ε) with
    /// m̂ = m / (1 − β₁ᵗ), v̂ = v / (1 − β₂ᵗ).
    pub fn step(&mut self, store: &mut ParamStore) -> Result<()> {
        if store.len() != self.m.len() {
            return Err(NnError::Invalid { op: "Adam::step", msg: "store changed since Adam::new".into() });
        }
        self.step += 1;
        let AdamConfig { lr, beta1: b1, beta2: b2, eps } = self.config;
        let t = self.step as i32;
        let c1 = (1.0 - (b1 as f64).powi(t)) as f32;
        let c2 = (1.0 - (b2 as f64).powi(t)) as f32;
        let step_size = lr / c1;
        let c2_sqrt = c2.sqrt();
        let k = AdamStep { b1, b2, step_size, c2_sqrt, eps };
        for id in store.ids() {
            let (p, g) = store.value_and_grad_mut(id);
            adam_update(p.data_mut(), g.data(), &mut self.m[id.index()], &mut self.v[id.index()], k);
        }
        Ok(())
    }
}

/// The constants of one Adam step.
#[derive(Clone, Copy)]
struct AdamStep {
    b1: f32,
    b2: f32,
    step_size: f32,
    c2_sqrt: f32,
    eps: f32,
}

simd_dispatch! {
    /// One parameter tensor's Adam update, elementwise, in an AVX2 build when the CPU has
    /// it (square root and division are correctly rounded in both: bit-identical).
    fn adam_update(p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32], k: AdamStep) => adam_update_body
}

#[inline(always)]
fn adam_update_body(p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32], k: AdamStep) {
    let AdamStep { b1, b2, step_size, c2_sqrt, eps } = k;
    for (((p, &g), m), v) in p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
        *m = b1 * *m + (1.0 - b1) * g;
        *v = b2 * *v + (1.0 - b2) * g * g;
        *p -= step_size * *m / (v.sqrt() / c2_sqrt + eps);
    }
}

/// Scales all gradients so that their global L2 norm is at most `max_norm`; returns the
/// norm before clipping (as PyTorch's `clip_grad_norm_`, coefficient max_norm/(norm + 1e-6)).
pub fn clip_grad_norm(store: &mut ParamStore, max_norm: f32) -> f32 {
    let sq: f64 = store.ids().map(|id| sum_of_squares(store.grad(id).data())).sum();
    let norm = sq.sqrt() as f32;
    let coef = max_norm / (norm + 1e-6);
    if coef < 1.0 {
        for id in store.ids().collect::<Vec<_>>() {
            store.grad_mut(id).data_mut().iter_mut().for_each(|g| *g *= coef);
        }
    }
    norm
}

simd_dispatch! {
    /// Σ x² in f64 over eight partial sums (lane l takes the indices ≡ l mod 8) added in
    /// order, then the tail: a vector build when the CPU has AVX2, with the same bits.
    fn sum_of_squares(xs: &[f32]) -> f64 => sum_of_squares_body
}

#[inline(always)]
fn sum_of_squares_body(xs: &[f32]) -> f64 {
    let mut acc = [0.0f64; 8];
    let chunks = xs.chunks_exact(8);
    let tail: f64 = chunks.remainder().iter().map(|&x| x as f64 * x as f64).sum();
    for c in chunks {
        for l in 0..8 {
            acc[l] += c[l] as f64 * c[l] as f64;
        }
    }
    acc.iter().sum::<f64>() + tail
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tensor::Tensor;

    #[test]
    fn first_adam_step_moves_each_weight_by_lr_against_the_gradient_sign() {
        // After one step m̂ = g and v̂ = g², so Δp = −lr · g / (|g| + ε) ≈ −lr · sign(g).
        let mut s = ParamStore::new();
        let id = s.insert("w", Tensor::from_vec(&[3], vec![1.0, 1.0, 1.0]).unwrap()).unwrap();
        s.grad_mut(id).data_mut().copy_from_slice(&[0.5, -2.0, 0.0]);
        let mut adam = Adam::new(AdamConfig { lr: 0.1, ..Default::default() }, &s);
        adam.step(&mut s).unwrap();
        let p = s.value(id).data();
        assert!((p[0] - (1.0 - 0.1 * 0.5 / (0.5 + 1e-5))).abs() < 1e-6);
        assert!((p[1] - (1.0 + 0.1 * 2.0 / (2.0 + 1e-5))).abs() < 1e-6);
        assert_eq!(p[2], 1.0);
        assert_eq!(adam.steps(), 1);
    }

    #[test]
    fn adam_minimises_a_quadratic() {
        // f(p) = Σ (p − 3)², ∇f = 2 (p − 3).
        let mut s = ParamStore::new();
        let id = s.insert("p", Tensor::from_vec(&[2], vec![0.0, 10.0]).unwrap()).unwrap();
        let mut adam = Adam::new(AdamConfig { lr: 0.1, ..Default::default() }, &s);
        for _ in 0..500 {
            let g: Vec<f32> = s.value(id).data().iter().map(|p| 2.0 * (p - 3.0)).collect();
            s.grad_mut(id).data_mut().copy_from_slice(&g);
            adam.step(&mut s).unwrap();
        }
        assert!(s.value(id).data().iter().all(|p| (p - 3.0).abs() < 1e-2), "{:?}", s.value(id));
    }

    #[test]
    fn adam_state_round_trips() {
        let mut s = ParamStore::new();
        let id = s.insert("w", Tensor::from_vec(&[2], vec![1.0, 2.0]).unwrap()).unwrap();
        s.grad_mut(id).data_mut().copy_from_slice(&[1.0, -1.0]);
        let mut a = Adam::new(AdamConfig::default(), &s);
        a.step(&mut s).unwrap();
        let mut b = Adam::new(AdamConfig::default(), &s);
        let (m, v) = a.moments();
        b.load_state(a.steps(), m.to_vec(), v.to_vec()).unwrap();
        let mut s2 = s.clone();
        a.step(&mut s).unwrap();
        b.step(&mut s2).unwrap();
        assert_eq!(s.value(id), s2.value(id));
        assert!(b.load_state(0, vec![], vec![]).is_err());
    }

    #[test]
    fn clipping_returns_the_pre_clip_norm_and_scales_to_max() {
        let mut s = ParamStore::new();
        let a = s.insert("a", Tensor::zeros(&[2]).unwrap()).unwrap();
        let b = s.insert("b", Tensor::zeros(&[1]).unwrap()).unwrap();
        s.grad_mut(a).data_mut().copy_from_slice(&[3.0, 0.0]);
        s.grad_mut(b).data_mut().copy_from_slice(&[4.0]);
        assert!((clip_grad_norm(&mut s, 1.0) - 5.0).abs() < 1e-6); // √(3² + 4²)
        assert!((s.grad(a).data()[0] - 0.6).abs() < 1e-5 && (s.grad(b).data()[0] - 0.8).abs() < 1e-5);
        // Below the threshold nothing changes.
        assert!((clip_grad_norm(&mut s, 10.0) - 1.0).abs() < 1e-5);
        assert!((s.grad(b).data()[0] - 0.8).abs() < 1e-5);
        s.zero_grad();
        assert_eq!(clip_grad_norm(&mut s, 1.0), 0.0);
    }

    #[test]
    fn vector_builds_of_the_adam_update_and_the_norm_are_bit_identical_to_the_baseline() {
        // Lengths with and without a tail past the last multiple of eight.
        for len in [1, 7, 8, 61, 4099] {
            let val = |i: usize, salt: usize| ((i * 2654435761 + salt) % 2001) as f32 / 1000.0 - 1.0;
            let g: Vec<f32> = (0..len).map(|i| val(i, 3) * 1e-2).collect();
            let start: Vec<Vec<f32>> = (0..3).map(|s| (0..len).map(|i| val(i, s).abs()).collect()).collect();
            let k = AdamStep { b1: 0.9, b2: 0.999, step_size: 3e-4 / 0.19, c2_sqrt: 0.0447, eps: 1e-5 };
            let [mut p1, mut m1, mut v1] = start.clone().try_into().unwrap();
            let [mut p2, mut m2, mut v2] = start.try_into().unwrap();
            adam_update(&mut p1, &g, &mut m1, &mut v1, k);
            adam_update_body(&mut p2, &g, &mut m2, &mut v2, k);
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!((bits(&p1), bits(&m1), bits(&v1)), (bits(&p2), bits(&m2), bits(&v2)), "len {len}");
            assert_eq!(sum_of_squares(&g).to_bits(), sum_of_squares_body(&g).to_bits(), "len {len}");
            let plain: f64 = g.iter().map(|&x| x as f64 * x as f64).sum();
            assert!((sum_of_squares(&g) - plain).abs() <= 1e-12 * plain, "len {len}");
        }
    }
}
