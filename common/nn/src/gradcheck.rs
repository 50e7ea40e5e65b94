//! Finite-difference gradient checking, public so that model crates can check their layers
//! the same way. A function f(inputs) → y is reduced to the scalar L = Σ w ⊙ y with fixed
//! random weights w (so every output element matters, with different weights); the tape's
//! ∂L/∂input is compared with central differences (L(x + δ) − L(x − δ)) / 2δ per element.
//!
//! Precision argument for the default tolerances. The ops compute in f32, so a difference
//! quotient carries rounding error ≈ ulp(L)·n_terms / 2δ; L itself is accumulated in f64
//! from the f32 outputs, which leaves the f32 error of each output, ~1e-7 relative. With
//! inputs and weights O(1), outputs O(1) and up to ~10³ outputs, that is ≲ 1e-7·10³/(2·1e-2)
//! = 5e-3 in the worst case and ~1e-4 typically (errors are random in sign). The
//! truncation error δ²/6·|f'''| is ~2e-5 for δ = 1e-2 and smooth ops. Hence δ = 1e-2,
//! atol = 2e-3, rtol = 1e-2: an error of a wrong rule (a missing factor, a wrong sign, a
//! transposed index) is O(|grad|) and far outside.

use crate::error::Result;
use crate::rng::{Random, Rng};
use crate::tape::{Tape, Var};
use crate::tensor::Tensor;

/// Step and tolerances of a check.
#[derive(Clone, Copy, Debug)]
pub struct GradCheckConfig {
    /// Half-width δ of the central difference.
    pub eps: f32,
    /// Absolute tolerance.
    pub atol: f64,
    /// Relative tolerance, against the larger of the two gradients.
    pub rtol: f64,
    /// Seed of the output weights w.
    pub seed: u64,
}

impl Default for GradCheckConfig {
    fn default() -> Self {
        GradCheckConfig { eps: 1e-2, atol: 2e-3, rtol: 1e-2, seed: 0x5eed }
    }
}

/// The worst element of a check.
#[derive(Clone, Debug, PartialEq)]
pub struct Worst {
    /// Which input.
    pub input: usize,
    /// Which element of it.
    pub index: usize,
    /// Gradient from the tape.
    pub analytic: f64,
    /// Gradient from finite differences.
    pub numeric: f64,
    /// |analytic − numeric| / (atol + rtol · max(|analytic|, |numeric|)); ≤ 1 passes.
    pub ratio: f64,
}

/// Outcome of [`check_gradients`].
#[derive(Clone, Debug)]
pub struct GradCheckReport {
    /// Number of elements compared.
    pub checked: usize,
    /// The element with the largest tolerance ratio.
    pub worst: Option<Worst>,
}

impl GradCheckReport {
    /// Whether every element is within tolerance (and at least one was checked).
    pub fn passed(&self) -> bool {
        self.checked > 0 && self.worst.as_ref().is_none_or(|w| w.ratio <= 1.0)
    }
}

impl std::fmt::Display for GradCheckReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.worst {
            None => write!(f, "{} elements checked", self.checked),
            Some(w) => write!(
                f,
                "{} elements checked; worst input {} element {}: analytic {:.6} numeric {:.6} (ratio {:.3})",
                self.checked, w.input, w.index, w.analytic, w.numeric, w.ratio
            ),
        }
    }
}

/// L = Σ w y in f64 on a tape that records nothing.
fn eval<F>(inputs: &[Tensor], w: &[f32], f: &F) -> Result<f64>
where
    F: Fn(&mut Tape<'_>, &[Var]) -> Result<Var>,
{
    let mut t = Tape::no_grad();
    let vars: Vec<Var> = inputs.iter().map(|x| t.constant(x.clone())).collect();
    let y = f(&mut t, &vars)?;
    Ok(t.value(y).data().iter().zip(w).map(|(&a, &b)| a as f64 * b as f64).sum())
}

/// Compares the tape's gradients of `f` at `inputs` with central differences.
pub fn check_gradients<F>(inputs: &[Tensor], cfg: &GradCheckConfig, f: F) -> Result<GradCheckReport>
where
    F: Fn(&mut Tape<'_>, &[Var]) -> Result<Var>,
{
    let mut t = Tape::new();
    let vars: Vec<Var> = inputs.iter().map(|x| t.leaf(x.clone())).collect();
    let y = f(&mut t, &vars)?;
    let mut rng = Rng::new(cfg.seed);
    let wdata: Vec<f32> = (0..t.value(y).numel()).map(|_| rng.normal() as f32).collect();
    let w = t.constant(Tensor::from_vec(t.value(y).dims(), wdata.clone())?);
    let wy = t.mul(y, w)?;
    let loss = t.sum(wy);
    let grads = t.backward(loss)?;

    let mut report = GradCheckReport { checked: 0, worst: None };
    let mut xs = inputs.to_vec();
    for (i, &v) in vars.iter().enumerate() {
        let analytic =
            grads.wrt(v).map(|g| g.data().to_vec()).unwrap_or_else(|| vec![0.0; inputs[i].numel()]);
        for (j, &a) in analytic.iter().enumerate() {
            let x0 = inputs[i].data()[j];
            let (xp, xm) = (x0 + cfg.eps, x0 - cfg.eps);
            xs[i].data_mut()[j] = xp;
            let lp = eval(&xs, &wdata, &f)?;
            xs[i].data_mut()[j] = xm;
            let lm = eval(&xs, &wdata, &f)?;
            xs[i].data_mut()[j] = x0;
            // The f32 step actually taken, which differs from 2·eps by rounding.
            let numeric = (lp - lm) / (xp as f64 - xm as f64);
            let a = a as f64;
            let ratio = (a - numeric).abs() / (cfg.atol + cfg.rtol * a.abs().max(numeric.abs()));
            report.checked += 1;
            if report.worst.as_ref().is_none_or(|w| ratio > w.ratio) {
                report.worst = Some(Worst { input: i, index: j, analytic: a, numeric, ratio });
            }
        }
    }
    Ok(report)
}

/// A tensor of N(0, 1) values with a seed (test inputs).
pub fn randn(dims: &[usize], seed: u64) -> Tensor {
    let mut rng = Rng::new(seed);
    let n: usize = dims.iter().product();
    Tensor::from_vec(dims, (0..n).map(|_| rng.normal() as f32).collect()).expect("valid test shape")
}

/// Largest differences between two implementations of one function (a fused kernel and
/// its reference): (max |f(x) − g(x)|, max |∇f − ∇g|) over outputs and the gradients of
/// L = Σ w ⊙ y for every input.
pub fn compare_implementations<F, G>(inputs: &[Tensor], seed: u64, f: F, g: G) -> Result<(f32, f32)>
where
    F: Fn(&mut Tape<'_>, &[Var]) -> Result<Var>,
    G: Fn(&mut Tape<'_>, &[Var]) -> Result<Var>,
{
    let run = |h: &dyn Fn(&mut Tape<'_>, &[Var]) -> Result<Var>| -> Result<(Tensor, Vec<Tensor>)> {
        let mut t = Tape::new();
        let vars: Vec<Var> = inputs.iter().map(|x| t.leaf(x.clone())).collect();
        let y = h(&mut t, &vars)?;
        let w = t.constant(randn(t.value(y).dims(), seed));
        let wy = t.mul(y, w)?;
        let loss = t.sum(wy);
        let grads = t.backward(loss)?;
        let gs = vars
            .iter()
            .zip(inputs)
            .map(|(&v, x)| grads.wrt(v).cloned().unwrap_or_else(|| Tensor::zeros_of(x.shape())))
            .collect();
        Ok((t.value(y).clone(), gs))
    };
    let (yf, gf) = run(&f)?;
    let (yg, gg) = run(&g)?;
    let grad_diff = gf.iter().zip(&gg).map(|(a, b)| a.max_abs_diff(b)).fold(0.0, f32::max);
    Ok((yf.max_abs_diff(&yg), grad_diff))
}

/// Proptest settings for this crate's tests: a fixed seed, so that CI runs the same cases
/// every time (gradient checks have tolerances; a flaky case must be reproducible), and no
/// regression files written into the source tree.
#[cfg(test)]
pub(crate) fn prop_config(cases: u32) -> proptest::test_runner::Config {
    proptest::test_runner::Config {
        cases,
        rng_seed: proptest::test_runner::RngSeed::Fixed(0x6d61_7374),
        failure_persistence: None,
        ..Default::default()
    }
}

/// Panics with the report unless `f`'s gradients at `inputs` pass the default check.
#[cfg(test)]
pub(crate) fn assert_grads<F>(inputs: &[Tensor], f: F)
where
    F: Fn(&mut Tape<'_>, &[Var]) -> Result<Var>,
{
    let report = check_gradients(inputs, &GradCheckConfig::default(), f).expect("graph builds");
    assert!(report.passed(), "gradient check failed: {report}");
}

/// `randn` pushed at least `margin` away from zero, for ops with a kink at 0.
#[cfg(test)]
pub(crate) fn randn_away_from_zero(dims: &[usize], seed: u64, margin: f32) -> Tensor {
    let mut t = randn(dims, seed);
    t.data_mut().iter_mut().for_each(|x| *x = x.signum() * (x.abs() + margin));
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_wrong_gradient_is_caught() {
        // exp's rule is right; feeding the check a function whose tape gradient is wrong
        // (the detach hides x from the tape) must fail, or the check proves nothing.
        let x = randn(&[5], 1);
        let report = check_gradients(&[x], &GradCheckConfig::default(), |t, v| {
            let d = t.detach(v[0]);
            let e = t.exp(d);
            t.add(e, v[0])
        })
        .unwrap();
        assert!(!report.passed(), "{report}");
        let w = report.worst.unwrap();
        assert!((w.analytic - w.numeric).abs() > 0.1);
    }
}
