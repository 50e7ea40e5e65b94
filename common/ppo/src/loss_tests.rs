use mastavn_nn::gradcheck::{check_gradients, randn, GradCheckConfig};
use mastavn_nn::{NnError, Tape, Tensor};

use super::*;

/// A batch of `b` rows (one env, T = b, N = 1).
struct Rows {
    actions: Vec<usize>,
    old_lp: Vec<f32>,
    adv: Vec<f32>,
    ret: Vec<f32>,
    old_v: Vec<f32>,
    active: Vec<bool>,
}

fn batch(r: Rows) -> Batch {
    Batch {
        envs: vec![0],
        steps: r.actions.len(),
        agents: 1,
        teacher: r.actions.clone(),
        actions: r.actions,
        old_log_probs: r.old_lp,
        advantages: r.adv,
        returns: r.ret,
        old_values: r.old_v,
        active: r.active,
    }
}

/// One active row of action 0 with behaviour log-prob `lp`, no advantage, return `ret` and
/// old value 0: a batch for the value terms alone.
fn value_row(lp: f32, ret: f32) -> Batch {
    batch(Rows {
        actions: vec![0],
        old_lp: vec![lp],
        adv: vec![0.0],
        ret: vec![ret],
        old_v: vec![0.0],
        active: vec![true],
    })
}

/// log softmax(logits)[row][action] per row, computed on a throw-away tape.
fn current_log_probs(logits: &Tensor, actions: &[usize]) -> Vec<f32> {
    let mut t = Tape::no_grad();
    let l = t.constant(logits.clone());
    let lp = t.categorical_log_prob(l, actions).unwrap();
    t.value(lp).data().to_vec()
}

/// Loss value and gradients w.r.t. logits and values (zeros where no gradient flows).
fn loss_and_grads(
    logits: &Tensor,
    values: &Tensor,
    b: &Batch,
    cfg: &PpoConfig,
) -> (LossStats, Tensor, Tensor) {
    let mut t = Tape::new();
    let (l, v) = (t.leaf(logits.clone()), t.leaf(values.clone()));
    let out = ppo_loss(&mut t, l, v, b, cfg).unwrap();
    let g = t.backward(out.loss).unwrap();
    let or_zero =
        |x: Option<&Tensor>, like: &Tensor| x.cloned().unwrap_or_else(|| Tensor::zeros(like.dims()).unwrap());
    (out.stats, or_zero(g.wrt(l), logits), or_zero(g.wrt(v), values))
}

#[test]
fn clipped_objective_has_zero_gradient_outside_the_clip_range_and_nonzero_inside() {
    // Only the policy term: c_v = c_e = 0. ε = 0.2, so the range is [0.8, 1.2].
    let cfg = PpoConfig { clip: 0.2, value_coef: 0.0, entropy_coef: 0.0, ..PpoConfig::default() };
    let logits = randn(&[1, 4], 3);
    let lp = current_log_probs(&logits, &[2])[0];
    // (ratio, advantage, gradient expected to vanish, loss −min(rA, clip(r)A))
    let cases = [
        (1.5, 1.0, true, -1.2),
        (0.5, -1.0, true, 0.8),
        (1.5, -1.0, false, 1.5),
        (0.5, 1.0, false, -0.5),
        (1.05, 1.0, false, -1.05),
        (1.05, -1.0, false, 1.05),
        (0.9, 2.0, false, -1.8),
        (0.9, -2.0, false, 1.8),
    ];
    for (ratio, adv, zero, want_loss) in cases {
        let b = batch(Rows {
            actions: vec![2],
            old_lp: vec![lp - f32::ln(ratio)],
            adv: vec![adv],
            ret: vec![0.0],
            old_v: vec![0.0],
            active: vec![true],
        });
        let (stats, g, _) = loss_and_grads(&logits, &Tensor::zeros(&[1]).unwrap(), &b, &cfg);
        assert!((stats.loss - want_loss).abs() < 1e-4, "r {ratio} A {adv}: loss {}", stats.loss);
        let norm = g.data().iter().map(|x| x.abs()).sum::<f32>();
        if zero {
            assert_eq!(norm, 0.0, "r {ratio} A {adv}: gradient {g:?} should vanish");
        } else {
            // d(−rA)/dz = −rA (onehot − p): of order |rA| · (1 − p_a).
            assert!(norm > 0.1, "r {ratio} A {adv}: gradient {g:?} should flow");
        }
    }
}

#[test]
fn value_loss_is_the_larger_of_clipped_and_unclipped() {
    // v = 1, v_old = 0, ε_v = 0.1, so v_clip = 0.1.
    let cfg = PpoConfig { value_clip: 0.1, value_coef: 1.0, entropy_coef: 0.0, ..PpoConfig::default() };
    let logits = Tensor::zeros(&[1, 4]).unwrap();
    let lp = current_log_probs(&logits, &[0])[0];
    for (ret, want, grad) in [
        // R = 0: ½ max(1², 0.1²) = 0.5, unclipped term: d/dv = v − R = 1.
        (0.0, 0.5, 1.0),
        // R = 2: ½ max(1², 1.9²) = 1.805, clipped term: no gradient to v.
        (2.0, 1.805, 0.0),
    ] {
        let b = value_row(lp, ret);
        let (stats, _, gv) = loss_and_grads(&logits, &Tensor::from_vec(&[1], vec![1.0]).unwrap(), &b, &cfg);
        assert!((stats.value_loss - want).abs() < 1e-5 && (stats.loss - want).abs() < 1e-5, "{stats:?}");
        assert!((gv.data()[0] - grad).abs() < 1e-5, "R {ret}: dL/dv {gv:?}");
    }
}

#[test]
fn huber_value_loss_is_quadratic_inside_delta_and_linear_beyond() {
    // δ = 1, v_old = v (no clip in play: ε_v large), v = 0.
    let cfg = PpoConfig {
        huber_delta: 1.0,
        value_clip: 100.0,
        value_coef: 1.0,
        entropy_coef: 0.0,
        ..PpoConfig::default()
    };
    let logits = Tensor::zeros(&[1, 4]).unwrap();
    let lp = current_log_probs(&logits, &[0])[0];
    for (ret, want, grad) in [
        // |e| = 0.5 ≤ δ: ½ e² = 0.125, d/dv = e = −0.5.
        (0.5, 0.125, -0.5),
        // e = −3: δ (|e| − δ/2) = 2.5, d/dv = −δ = −1.
        (3.0, 2.5, -1.0),
        // e = 4: 3.5, d/dv = δ = 1.
        (-4.0, 3.5, 1.0),
    ] {
        let b = value_row(lp, ret);
        let (stats, _, gv) = loss_and_grads(&logits, &Tensor::zeros(&[1]).unwrap(), &b, &cfg);
        assert!((stats.value_loss - want).abs() < 1e-5, "R {ret}: {stats:?}");
        assert!((gv.data()[0] - grad).abs() < 1e-5, "R {ret}: dL/dv {gv:?}");
    }
    // A huge δ is the squared loss.
    let b = value_row(lp, 3.0);
    let (huge, _, _) = loss_and_grads(
        &logits,
        &Tensor::zeros(&[1]).unwrap(),
        &b,
        &PpoConfig { huber_delta: 1e6, ..cfg.clone() },
    );
    let (squared, _, _) =
        loss_and_grads(&logits, &Tensor::zeros(&[1]).unwrap(), &b, &PpoConfig { huber_delta: 0.0, ..cfg });
    assert!((huge.value_loss - squared.value_loss).abs() < 1e-4 && (squared.value_loss - 4.5).abs() < 1e-5);
}

#[test]
fn huber_value_loss_passes_a_finite_difference_check() {
    // Errors kept ≥ 0.1 away from ±δ and the clip's kinks.
    let cfg = PpoConfig {
        huber_delta: 0.5,
        value_clip: 0.3,
        value_coef: 1.0,
        entropy_coef: 0.0,
        ..PpoConfig::default()
    };
    let logits = randn(&[6, 4], 5);
    let actions = vec![0, 1, 2, 3, 1, 0];
    let lp = current_log_probs(&logits, &actions);
    let old_v = vec![0.0, 0.5, -0.5, 1.0, 0.2, -1.0];
    let dv = [0.1, -0.1, 0.15, -0.5, 0.6, 0.0];
    let values = Tensor::from_vec(&[6], old_v.iter().zip(dv).map(|(o, d)| o + d).collect()).unwrap();
    let b = batch(Rows {
        actions,
        old_lp: lp,
        adv: vec![0.0; 6],
        ret: vec![0.3, 2.0, -0.5, -1.0, 0.0, 1.5],
        old_v,
        active: vec![true; 6],
    });
    let report = check_gradients(&[logits, values], &GradCheckConfig::default(), |t, v| {
        ppo_loss(t, v[0], v[1], &b, &cfg)
            .map(|l| l.loss)
            .map_err(|e| NnError::Invalid { op: "ppo_loss", msg: e.to_string() })
    })
    .unwrap();
    assert!(report.passed(), "{report}");
}

fn garbage_batch_and_subset() -> (Tensor, Tensor, Batch, Tensor, Tensor, Batch) {
    let logits = randn(&[6, 4], 11);
    let values = randn(&[6, 1], 12);
    let actions = vec![0, 3, 1, 2, 2, 1];
    let lp = current_log_probs(&logits, &actions);
    let keep = [0usize, 2, 3, 5];
    let ratios = [1.1, 9.0, 0.7, 1.0, 9.0, 1.3];
    let full = batch(Rows {
        actions: actions.clone(),
        // Rows 1 and 4 are frozen agents with garbage: exp(1000) overflows if not neutralised.
        old_lp: (0..6)
            .map(|i| if keep.contains(&i) { lp[i] - f32::ln(ratios[i]) } else { -1000.0 })
            .collect(),
        adv: vec![0.5, 1e6, -1.0, 2.0, -1e6, -0.3],
        ret: vec![1.0, 1e6, -0.5, 0.0, f32::MAX, 2.0],
        old_v: vec![0.9, -1e6, -0.2, 0.3, 1e6, 1.5],
        active: (0..6).map(|i| keep.contains(&i)).collect(),
    });
    let pick = |v: &[f32]| keep.iter().map(|&i| v[i]).collect::<Vec<f32>>();
    let sub = batch(Rows {
        actions: keep.iter().map(|&i| actions[i]).collect(),
        old_lp: pick(&full.old_log_probs),
        adv: pick(&full.advantages),
        ret: pick(&full.returns),
        old_v: pick(&full.old_values),
        active: vec![true; 4],
    });
    let sub_logits = Tensor::from_vec(
        &[4, 4],
        keep.iter().flat_map(|&i| logits.data()[4 * i..4 * i + 4].to_vec()).collect(),
    )
    .unwrap();
    let sub_values = Tensor::from_vec(&[4, 1], pick(values.data())).unwrap();
    (logits, values, full, sub_logits, sub_values, sub)
}

#[test]
fn inactive_rows_contribute_nothing_to_loss_or_gradient() {
    let cfg = PpoConfig { clip: 0.2, value_clip: 0.2, entropy_coef: 0.05, ..PpoConfig::default() };
    let (logits, values, full, sub_logits, sub_values, sub) = garbage_batch_and_subset();
    let (s_full, gl_full, gv_full) = loss_and_grads(&logits, &values, &full, &cfg);
    let (s_sub, gl_sub, gv_sub) = loss_and_grads(&sub_logits, &sub_values, &sub, &cfg);
    assert!(s_full.loss.is_finite() && (s_full.loss - s_sub.loss).abs() < 1e-5, "{s_full:?} vs {s_sub:?}");
    for (a, b) in [
        (s_full.policy_loss, s_sub.policy_loss),
        (s_full.value_loss, s_sub.value_loss),
        (s_full.entropy, s_sub.entropy),
        (s_full.approx_kl, s_sub.approx_kl),
        (s_full.clip_fraction, s_sub.clip_fraction),
        (s_full.explained_variance, s_sub.explained_variance),
    ] {
        assert!((a - b).abs() < 1e-5, "{s_full:?} vs {s_sub:?}");
    }
    assert_eq!((s_full.active, s_sub.active), (4, 4));
    for (j, i) in [0usize, 2, 3, 5].into_iter().enumerate() {
        for k in 0..4 {
            assert!((gl_full.data()[4 * i + k] - gl_sub.data()[4 * j + k]).abs() < 1e-6);
        }
        assert!((gv_full.data()[i] - gv_sub.data()[j]).abs() < 1e-6);
    }
    for i in [1usize, 4] {
        assert!(gl_full.data()[4 * i..4 * i + 4].iter().all(|&g| g == 0.0), "{gl_full:?}");
        assert_eq!(gv_full.data()[i], 0.0);
    }
    // And the comparison is not vacuous: the active rows do get gradients.
    assert!(gl_sub.data().iter().any(|g| g.abs() > 1e-3) && gv_sub.data().iter().any(|g| g.abs() > 1e-3));
}

#[test]
fn whole_loss_passes_a_finite_difference_check() {
    // Ratios and value moves kept ≥ 0.1 away from the kinks (1 ± ε, ±ε_v, the max switch):
    // a δ = 1e-2 step on a logit moves a log-prob by < 1e-2.
    let cfg = PpoConfig { clip: 0.2, value_clip: 0.2, entropy_coef: 0.05, ..PpoConfig::default() };
    let logits = randn(&[8, 4], 21);
    let actions = vec![0, 1, 2, 3, 3, 2, 1, 0];
    let lp = current_log_probs(&logits, &actions);
    let ratios = [0.5, 0.9, 1.0, 1.1, 1.5, 0.6, 1.05, 1.4];
    let old_v = vec![0.0, 0.5, -0.5, 1.0, 0.2, -1.0, 0.0, 0.3];
    let dv = [0.5, -0.05, 0.05, -0.5, 0.4, 0.0, 0.1, -0.6];
    let values = Tensor::from_vec(&[8], old_v.iter().zip(dv).map(|(o, d)| o + d).collect()).unwrap();
    let b = batch(Rows {
        actions,
        old_lp: lp.iter().zip(ratios).map(|(l, r)| l - f32::ln(r)).collect(),
        adv: vec![1.0, -0.5, 0.8, -1.2, -0.7, 0.9, 1.5, 0.4],
        ret: vec![1.5, 0.0, 1.0, -2.0, -0.5, 1.0, 2.0, 1.0],
        old_v,
        active: vec![true, true, true, true, true, false, true, true],
    });
    let report = check_gradients(&[logits, values], &GradCheckConfig::default(), |t, v| {
        ppo_loss(t, v[0], v[1], &b, &cfg)
            .map(|l| l.loss)
            .map_err(|e| NnError::Invalid { op: "ppo_loss", msg: e.to_string() })
    })
    .unwrap();
    assert!(report.passed(), "{report}");
    assert_eq!(report.checked, 8 * 4 + 8);
}

#[test]
fn statistics_match_hand_values() {
    // Two active rows with ratios 1.5 and 1.0 and one inactive row, ε = 0.2:
    // approx_kl = ((1.5 − 1 − ln 1.5) + 0) / 2 = 0.047267, clip fraction 1/2.
    let cfg = PpoConfig { clip: 0.2, ..PpoConfig::default() };
    let logits = randn(&[3, 4], 5);
    let lp = current_log_probs(&logits, &[1, 1, 1]);
    let b = batch(Rows {
        actions: vec![1, 1, 1],
        old_lp: vec![lp[0] - 1.5f32.ln(), lp[1], lp[2] - 5.0],
        adv: vec![1.0, 1.0, 1.0],
        ret: vec![0.0; 3],
        old_v: vec![0.0; 3],
        active: vec![true, true, false],
    });
    let (s, _, _) = loss_and_grads(&logits, &Tensor::zeros(&[3]).unwrap(), &b, &cfg);
    assert!((s.approx_kl - 0.047_267).abs() < 1e-5, "{s:?}");
    assert_eq!((s.clip_fraction, s.active), (0.5, 2));
    // −min(rA, clip(r)A) = −1.2 and −1.0.
    assert!((s.policy_loss + 1.1).abs() < 1e-5, "{s:?}");
}

#[test]
fn mismatched_shapes_are_refused_with_the_input_named() {
    let cfg = PpoConfig::default();
    let b = batch(Rows {
        actions: vec![0, 1],
        old_lp: vec![0.0; 2],
        adv: vec![0.0; 2],
        ret: vec![0.0; 2],
        old_v: vec![0.0; 2],
        active: vec![true; 2],
    });
    let mut t = Tape::new();
    let l3 = t.leaf(Tensor::zeros(&[3, 4]).unwrap());
    let l2 = t.leaf(Tensor::zeros(&[2, 4]).unwrap());
    let v2 = t.leaf(Tensor::zeros(&[2, 1]).unwrap());
    let v3 = t.leaf(Tensor::zeros(&[2, 3]).unwrap());
    assert!(matches!(ppo_loss(&mut t, l3, v2, &b, &cfg), Err(PpoError::Shape { what: "logits", .. })));
    assert!(matches!(ppo_loss(&mut t, l2, v3, &b, &cfg), Err(PpoError::Shape { what: "values", .. })));
    let short = Batch { returns: vec![0.0], ..b.clone() };
    assert!(matches!(
        ppo_loss(&mut t, l2, v2, &short, &cfg),
        Err(PpoError::Shape { what: "batch.returns", .. })
    ));
    assert!(ppo_loss(&mut t, l2, v2, &b, &cfg).is_ok());
}

/// The imitation loss and its gradients w.r.t. logits and values.
fn imitation_and_grads(logits: &Tensor, values: &Tensor, b: &Batch, cfg: &PpoConfig) -> (LossStats, Tensor) {
    let mut t = Tape::new();
    let (l, v) = (t.leaf(logits.clone()), t.leaf(values.clone()));
    let out = imitation_loss(&mut t, l, v, b, cfg).unwrap();
    let g = t.backward(out.loss).unwrap();
    (out.stats, g.wrt(l).cloned().unwrap_or_else(|| Tensor::zeros(logits.dims()).unwrap()))
}

#[test]
fn imitation_is_the_cross_entropy_against_the_teacher_over_active_rows() {
    // Only the actor term: the mean over active rows of −log softmax(z)[a*], whatever the
    // actions taken, advantages and behaviour log-probs say.
    let cfg = PpoConfig { value_coef: 0.0, entropy_coef: 0.0, ..PpoConfig::default() };
    let logits = randn(&[4, 4], 31);
    let teacher = vec![2, 0, 3, 1];
    let lp = current_log_probs(&logits, &teacher);
    let b = Batch {
        teacher: teacher.clone(),
        ..batch(Rows {
            actions: vec![0, 1, 1, 3],
            old_lp: vec![-1000.0, 0.0, -3.0, 5.0],
            adv: vec![1e6, -1.0, 2.0, 0.0],
            ret: vec![0.0; 4],
            old_v: vec![0.0; 4],
            active: vec![true, false, true, true],
        })
    };
    let (s, g) = imitation_and_grads(&logits, &Tensor::zeros(&[4]).unwrap(), &b, &cfg);
    let want = -(lp[0] + lp[2] + lp[3]) / 3.0;
    assert!((s.loss - want).abs() < 1e-5 && (s.policy_loss - want).abs() < 1e-5, "{s:?} vs {want}");
    assert_eq!(s.active, 3);
    // d/dz of −log p[a*] / 3 is (p − onehot(a*)) / 3 on active rows, nothing on the frozen one.
    let mut tape = Tape::no_grad();
    let l = tape.constant(logits.clone());
    let lse: Vec<f32> = (0..4)
        .map(|r| {
            let row = &tape.value(l).data()[4 * r..4 * r + 4];
            let m = row.iter().fold(f32::NEG_INFINITY, |m, &x| m.max(x));
            m + row.iter().map(|x| (x - m).exp()).sum::<f32>().ln()
        })
        .collect();
    for r in 0..4 {
        for k in 0..4 {
            let want = if r == 1 {
                0.0
            } else {
                ((logits.data()[4 * r + k] - lse[r]).exp() - f32::from(u8::from(k == teacher[r]))) / 3.0
            };
            assert!(
                (g.data()[4 * r + k] - want).abs() < 1e-5,
                "row {r} action {k}: {} vs {want}",
                g.data()[4 * r + k]
            );
        }
    }
}

#[test]
fn imitation_loss_passes_a_finite_difference_check() {
    let cfg = PpoConfig { value_clip: 0.2, entropy_coef: 0.05, ..PpoConfig::default() };
    let logits = randn(&[6, 4], 41);
    let old_v = vec![0.0, 0.5, -0.5, 1.0, 0.2, -1.0];
    let dv = [0.5, -0.05, 0.05, -0.5, 0.4, 0.1];
    let values = Tensor::from_vec(&[6], old_v.iter().zip(dv).map(|(o, d)| o + d).collect()).unwrap();
    let b = Batch {
        teacher: vec![3, 1, 0, 2, 2, 1],
        ..batch(Rows {
            actions: vec![0, 1, 2, 3, 3, 2],
            old_lp: vec![-1.0; 6],
            adv: vec![0.0; 6],
            ret: vec![1.5, 0.0, 1.0, -2.0, -0.5, 1.0],
            old_v,
            active: vec![true, true, false, true, true, true],
        })
    };
    let report = check_gradients(&[logits, values], &GradCheckConfig::default(), |t, v| {
        imitation_loss(t, v[0], v[1], &b, &cfg)
            .map(|l| l.loss)
            .map_err(|e| NnError::Invalid { op: "imitation_loss", msg: e.to_string() })
    })
    .unwrap();
    assert!(report.passed(), "{report}");
    assert_eq!(report.checked, 6 * 4 + 6);
}

#[test]
fn teacher_agreement_counts_active_rows_whose_greedy_action_is_the_label() {
    // Rows' greedy actions 1, 2, 0 (a tie between 0 and 3 goes to 0), 3; labels 1, 0, 0, 3;
    // the last row is inactive: 2 of 3 active rows agree.
    let logits =
        Tensor::from_vec(&[4, 4], vec![0., 2., 1., 0., 0., 1., 3., 0., 5., 1., 1., 5., 0., 0., 0., 1.])
            .unwrap();
    let rows = || Rows {
        actions: vec![0; 4],
        old_lp: vec![0.0; 4],
        adv: vec![0.0; 4],
        ret: vec![0.0; 4],
        old_v: vec![0.0; 4],
        active: vec![true, true, true, false],
    };
    let b = Batch { teacher: vec![1, 0, 0, 3], ..batch(rows()) };
    let cfg = PpoConfig::default();
    let (s, _) = imitation_and_grads(&logits, &Tensor::zeros(&[4]).unwrap(), &b, &cfg);
    assert!((s.teacher_agreement - 2.0 / 3.0).abs() < 1e-6, "{s:?}");
    let (p, _, _) = loss_and_grads(&logits, &Tensor::zeros(&[4]).unwrap(), &b, &cfg);
    assert_eq!(p.teacher_agreement, s.teacher_agreement, "PPO reports the same statistic");
    assert_eq!(greedy(&[5.0, 1.0, 1.0, 5.0]), 0);
    let short = Batch { teacher: vec![0], ..b };
    let mut t = Tape::new();
    let (l, v) = (t.leaf(logits), t.leaf(Tensor::zeros(&[4]).unwrap()));
    assert!(matches!(
        imitation_loss(&mut t, l, v, &short, &cfg),
        Err(PpoError::Shape { what: "batch.teacher", .. })
    ));
}
