//! Conformance and gradient tests run against every policy.

use mastavn_model::avnav::{AvNav, AvNavConfig};
use mastavn_model::mast::{Mast, MastConfig, Variant};
use mastavn_model::{ActOut, ObsSpec, Policy, SegmentInputs, SeqObs, StepObs, ACTIONS};
use mastavn_nn::{ParamStore, Random, Rng, Tape, Tensor, Var};

const SPEC: ObsSpec = ObsSpec { depth_rows: 8, depth_cols: 8, audio: [5, 4, 2] };
/// Smallest images the AV-Nav CNN stacks accept (depth 8×8/4, 4×4/2, 3×3/2; audio with a
/// side under 30: 5×5/2, 3×3/2, 3×3/1).
const AVNAV_SPEC: ObsSpec = ObsSpec { depth_rows: 36, depth_cols: 36, audio: [33, 19, 2] };

fn tiny(variant: Variant, full: bool) -> Mast {
    let cfg = MastConfig {
        d_model: 8,
        heads: 2,
        encoder_layers: 1,
        decoder_layers: 1,
        mlp_hidden: 8,
        depth_patch: 4,
        audio_patch: [5, 2],
        full_attention: full,
        variant,
        seed: 3,
    };
    Mast::new(cfg, SPEC, 2).unwrap()
}

fn policies() -> Vec<(&'static str, Box<dyn Policy>)> {
    vec![
        ("mast", Box::new(tiny(Variant::Full, false))),
        ("mast-full-mask", Box::new(tiny(Variant::Full, true))),
        ("mast-no-encoder", Box::new(tiny(Variant::NoEncoder, false))),
        ("mast-no-decoder", Box::new(tiny(Variant::NoDecoder, false))),
        ("av-nav", Box::new(AvNav::new(AvNavConfig { hidden: 6, seed: 2 }, AVNAV_SPEC, 2).unwrap())),
    ]
}

fn random(n: usize, rng: &mut Rng) -> Vec<f32> {
    (0..n).map(|_| rng.normal() as f32).collect()
}

struct Seq {
    steps: usize,
    envs: usize,
    depth: Vec<f32>,
    audio: Vec<f32>,
    state: Vec<f32>,
    dones: Vec<u8>,
}

fn seq(p: &dyn Policy, steps: usize, envs: usize, seed: u64) -> Seq {
    let mut rng = Rng::new(seed);
    let bn = envs * p.agents();
    let spec = p.obs_spec();
    let mut dones = vec![0u8; steps * envs];
    dones[0] = 1; // env 0's episode ends after step 0
    Seq {
        steps,
        envs,
        depth: random(steps * bn * spec.depth_len(), &mut rng).iter().map(|v| v.abs().min(1.0)).collect(),
        audio: random(steps * bn * spec.audio_len(), &mut rng).iter().map(|v| v.abs()).collect(),
        state: random(bn * p.state_len(), &mut rng).iter().map(|v| v * 0.5).collect(),
        dones,
    }
}

fn view(s: &Seq) -> SeqObs<'_> {
    SeqObs {
        steps: s.steps,
        envs: s.envs,
        depth: &s.depth,
        audio: &s.audio,
        state: &s.state,
        dones: &s.dones,
    }
}

/// Σ w·logits + Σ u·values on a no-grad tape (f64 accumulation).
fn loss_value(p: &dyn Policy, s: &Seq, w: &[f32], u: &[f32]) -> f64 {
    let mut t = Tape::no_grad();
    let (lg, v) = p.evaluate(&mut t, p.params(), &view(s)).unwrap();
    let a: f64 = t.value(lg).data().iter().zip(w).map(|(&x, &y)| x as f64 * y as f64).sum();
    let b: f64 = t.value(v).data().iter().zip(u).map(|(&x, &y)| x as f64 * y as f64).sum();
    a + b
}

/// Whole-model finite-difference check: backward through BPTT against
/// central differences on a sample of every parameter's elements. Post-LN
/// blocks over 8-wide tokens make the loss strongly curved, so plain central
/// differences in f32 drift with the step; Richardson extrapolation of steps
/// 8e-3 and 4e-3 cancels the O(eps^2) term, leaving O(eps^4) truncation and
/// rounding of about 1e-7 |L| / eps (1e-4 for losses of order 10); atol 3e-3
/// plus rtol 3e-2 covers both.
#[test]
fn whole_model_gradients_match_finite_differences() {
    for (name, mut p) in policies() {
        let s = seq(p.as_ref(), 3, 2, 11);
        let rows = s.steps * s.envs * p.agents();
        let mut rng = Rng::new(5);
        let w = random(rows * ACTIONS, &mut rng);
        let u = random(rows, &mut rng);
        let (_, _, analytic) =
            outputs_and_gradients(p.as_ref(), &w, &u, |t, store| p.evaluate(t, store, &view(&s)));
        let ids: Vec<_> = p.params().ids().collect();
        // AV-Nav is piecewise linear (ReLU): its loss has kinks close to any
        // point, so it needs a tiny plain central step (rounding ≈ 1e-7·|L|/eps
        // ≈ 5e-4 for |L| < 1). MAST is smooth but strongly curved: larger
        // steps with extrapolation.
        let relu = name == "av-nav";
        let eps = if relu { 2e-4f32 } else { 8e-3f32 };
        let mut checked = 0;
        for (k, &id) in ids.iter().enumerate() {
            let numel = p.params().value(id).numel();
            for j in [0, numel / 2, numel - 1] {
                let x0 = p.params().value(id).data()[j];
                p.params_mut().value_mut(id).data_mut()[j] = x0 + eps;
                let lp = loss_value(p.as_ref(), &s, &w, &u);
                p.params_mut().value_mut(id).data_mut()[j] = x0 - eps;
                let lm = loss_value(p.as_ref(), &s, &w, &u);
                p.params_mut().value_mut(id).data_mut()[j] = x0;
                let d1 = (lp - lm) / (2.0 * eps as f64);
                let half = eps / 2.0;
                p.params_mut().value_mut(id).data_mut()[j] = x0 + half;
                let lp2 = loss_value(p.as_ref(), &s, &w, &u);
                p.params_mut().value_mut(id).data_mut()[j] = x0 - half;
                let lm2 = loss_value(p.as_ref(), &s, &w, &u);
                p.params_mut().value_mut(id).data_mut()[j] = x0;
                let d2 = (lp2 - lm2) / (2.0 * half as f64);
                // Richardson: the O(eps^2) truncation terms cancel.
                let numeric = if relu { d1 } else { (4.0 * d2 - d1) / 3.0 };
                let a = analytic[k].data()[j] as f64;
                let tol = 3e-3 + 3e-2 * a.abs().max(numeric.abs());
                assert!(
                    (a - numeric).abs() <= tol,
                    "{name}: {} [{j}]: analytic {a:.6} numeric {numeric:.6}",
                    p.params().name(id)
                );
                checked += 1;
            }
        }
        assert!(checked > 30, "{name}: only {checked} checked");
    }
}

#[test]
fn act_matches_the_first_step_of_evaluate() {
    for (name, p) in policies() {
        let s = seq(p.as_ref(), 2, 3, 7);
        let mut t = Tape::no_grad();
        let (lg, v) = p.evaluate(&mut t, p.params(), &view(&s)).unwrap();
        let bn = s.envs * p.agents();
        let mut state = s.state.clone();
        let mut out = ActOut::default();
        let spec = p.obs_spec();
        let (dl, al) = (bn * spec.depth_len(), bn * spec.audio_len());
        let obs = StepObs { envs: s.envs, depth: &s.depth[..dl], audio: &s.audio[..al] };
        p.act(&obs, &mut state, &mut out).unwrap();
        for (a, b) in out.logits.iter().zip(&t.value(lg).data()[..bn * ACTIONS]) {
            assert!((a - b).abs() < 1e-5, "{name}");
        }
        for (a, b) in out.values.iter().zip(&t.value(v).data()[..bn]) {
            assert!((a - b).abs() < 1e-5, "{name}");
        }
        assert!(state.iter().zip(&s.state).any(|(a, b)| a != b), "{name}: state must change");
    }
}

/// Under the agent-causal mask agent 0 sees only itself: changing agent 1's
/// observation leaves agent 0's outputs unchanged but changes agent 1's.
/// With the full mask agent 0's outputs change too.
#[test]
fn causal_mask_hides_later_agents() {
    for (full, expect_agent0_changes) in [(false, false), (true, true)] {
        let p = tiny(Variant::Full, full);
        let s = seq(&p, 1, 1, 9);
        let run = |depth: &[f32], audio: &[f32]| {
            let mut state = s.state.clone();
            let mut out = ActOut::default();
            p.act(&StepObs { envs: 1, depth, audio }, &mut state, &mut out).unwrap();
            out
        };
        let base = run(&s.depth, &s.audio);
        let mut depth = s.depth.clone();
        let mut audio = s.audio.clone();
        for v in &mut depth[SPEC.depth_len()..] {
            *v = 1.0 - *v;
        }
        for v in &mut audio[SPEC.audio_len()..] {
            *v += 1.0;
        }
        let changed = run(&depth, &audio);
        let differs = |a: &[f32], b: &[f32]| a.iter().zip(b).any(|(x, y)| (x - y).abs() > 1e-6);
        assert_eq!(
            differs(&base.logits[..ACTIONS], &changed.logits[..ACTIONS]),
            expect_agent0_changes,
            "full = {full}"
        );
        assert_eq!(differs(&base.values[..1], &changed.values[..1]), expect_agent0_changes);
        assert!(
            differs(&base.logits[ACTIONS..], &changed.logits[ACTIONS..]),
            "agent 1 sees its own observation"
        );
    }
}

#[test]
fn bad_configs_are_rejected() {
    let cfg = MastConfig { heads: 3, ..MastConfig::default() };
    let spec = ObsSpec { depth_rows: 64, depth_cols: 64, audio: [65, 26, 2] };
    let err = Mast::new(cfg, spec, 2).err().unwrap().to_string();
    assert!(err.contains("heads = 3 must divide d_model = 64"), "{err}");
    assert!(Mast::new(MastConfig::default(), spec, 0).is_err());
    assert!(Mast::new(MastConfig::default(), spec, 9).is_err());
    let cfg = MastConfig { depth_patch: 7, ..MastConfig::default() };
    assert!(Mast::new(cfg, spec, 2).is_err());
    assert!(Mast::new(MastConfig::default(), spec, 8).is_ok());
}

/// `evaluate` of `p` matches its one-step-at-a-time reference `stepwise` in
/// outputs and gradients, across episode ends (env 0 after step 0, env 1
/// after step 2).
fn assert_batched_matches_stepwise(
    name: &str,
    p: &dyn Policy,
    stepwise: impl for<'a> Fn(&mut Tape<'a>, &'a ParamStore, &SeqObs<'_>) -> mastavn_model::Result<(Var, Var)>,
) {
    let mut s = seq(p, 4, 3, 13);
    s.dones[2 * s.envs + 1] = 1;
    let rows = s.steps * s.envs * p.agents();
    let mut rng = Rng::new(17);
    let w = random(rows * ACTIONS, &mut rng);
    let u = random(rows, &mut rng);
    let (lg_b, v_b, g_b) = outputs_and_gradients(p, &w, &u, |t, store| p.evaluate(t, store, &view(&s)));
    let (lg_s, v_s, g_s) = outputs_and_gradients(p, &w, &u, |t, store| stepwise(t, store, &view(&s)));
    let close = |a: &[f32], b: &[f32], what: &str| {
        assert_eq!(a.len(), b.len(), "{name} {what}");
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            assert!((x - y).abs() <= 1e-5 + 1e-4 * y.abs(), "{name} {what}[{i}]: {x} vs {y}");
        }
    };
    assert_eq!(lg_b.dims(), lg_s.dims());
    assert_eq!(v_b.dims(), v_s.dims());
    close(lg_b.data(), lg_s.data(), "logits");
    close(v_b.data(), v_s.data(), "values");
    for (k, (a, b)) in g_b.iter().zip(&g_s).enumerate() {
        close(a.data(), b.data(), &format!("grad of {}", p.params().name(p.params().ids().nth(k).unwrap())));
    }
    assert!(g_b.iter().any(|g| g.data().iter().any(|&x| x != 0.0)), "{name}: gradients must flow");
}

/// MAST's `evaluate` batches everything that does not depend on the state
/// over all steps; it must compute the same outputs and gradients as
/// running the whole model one step at a time.
#[test]
fn batched_mast_evaluate_matches_the_stepwise_unroll() {
    let variants = [
        (Variant::Full, false),
        (Variant::Full, true),
        (Variant::NoEncoder, false),
        (Variant::NoDecoder, false),
    ];
    for (variant, full) in variants {
        let p = tiny(variant, full);
        assert_batched_matches_stepwise(&format!("{variant:?} full={full}"), &p, |t, store, s| {
            p.evaluate_stepwise(t, store, s)
        });
    }
}

/// AV-Nav's `evaluate` runs the encoders and heads once over the whole
/// sequence; it must compute what the step-by-step unroll does.
#[test]
fn batched_avnav_evaluate_matches_the_stepwise_unroll() {
    for agents in [1, 2] {
        let p = AvNav::new(AvNavConfig { hidden: 6, seed: 2 }, AVNAV_SPEC, agents).unwrap();
        assert_batched_matches_stepwise(&format!("av-nav, {agents} agents"), &p, |t, store, s| {
            p.evaluate_stepwise(t, store, s)
        });
    }
}

/// `evaluate_envs` on a whole segment is `evaluate` of the environments
/// copied out, bit for bit, in outputs and gradients: for one environment
/// (MAST reads its cached patches in place), for several in any order (MAST
/// gathers their rows), with the cache filled on first use or by `prepare`.
#[test]
fn evaluate_envs_equals_evaluate_of_the_selected_environments() {
    for (name, p) in policies() {
        let mut s = seq(p.as_ref(), 3, 4, 21);
        s.dones[s.envs + 3] = 1; // env 3 ends after step 1
        let make =
            || SegmentInputs::new(s.steps, s.envs, &s.depth, &s.audio, &s.state, s.dones.clone()).unwrap();
        let (lazy, prepared, on_four, partly) = (make(), make(), make(), make());
        p.prepare(&prepared, 2).unwrap();
        p.prepare(&on_four, 4).unwrap();
        // One environment read before `prepare` fills the others on one thread.
        let mut t = Tape::new();
        p.evaluate_envs(&mut t, p.params(), &partly, &[1]).unwrap();
        p.prepare(&partly, 1).unwrap();
        for inputs in [&lazy, &prepared, &on_four, &partly] {
            for envs in [vec![2], vec![3, 0], vec![1, 2, 3], vec![2]] {
                let rows = s.steps * envs.len() * p.agents();
                let mut rng = Rng::new(envs.len() as u64);
                let (w, u) = (random(rows * ACTIONS, &mut rng), random(rows, &mut rng));
                let selected = inputs.select(&envs);
                let want = outputs_and_gradients(p.as_ref(), &w, &u, |t, store| {
                    p.evaluate(t, store, &selected.view())
                });
                let got = outputs_and_gradients(p.as_ref(), &w, &u, |t, store| {
                    p.evaluate_envs(t, store, inputs, &envs)
                });
                assert!(want == got, "{name} envs {envs:?}");
            }
        }
        let mut t = Tape::new();
        assert!(p.evaluate_envs(&mut t, p.params(), &lazy, &[1, 4]).is_err(), "{name}: env 4 of 4");
    }
}

/// The outputs `(logits, values)` of `forward` and the gradient of
/// Σ w·logits + Σ u·values with respect to every parameter (in store order).
#[allow(clippy::type_complexity)]
fn outputs_and_gradients(
    p: &dyn Policy,
    w: &[f32],
    u: &[f32],
    forward: impl for<'a> FnOnce(&mut Tape<'a>, &'a ParamStore) -> mastavn_model::Result<(Var, Var)>,
) -> (Tensor, Tensor, Vec<Tensor>) {
    let mut t = Tape::new();
    let (lg, v) = forward(&mut t, p.params()).unwrap();
    let wc = t.constant(Tensor::from_vec(&[u.len(), ACTIONS], w.to_vec()).unwrap());
    let uc = t.constant(Tensor::from_vec(&[u.len()], u.to_vec()).unwrap());
    let (a, b) = (t.mul(lg, wc).unwrap(), t.mul(v, uc).unwrap());
    let (a, b) = (t.sum(a), t.sum(b));
    let l = t.add(a, b).unwrap();
    let grads = t.backward(l).unwrap();
    let mut store = p.params().clone();
    store.zero_grad();
    grads.accumulate_into(&mut store);
    (t.value(lg).clone(), t.value(v).clone(), store.ids().map(|id| store.grad(id).clone()).collect())
}
