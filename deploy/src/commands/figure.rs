//! `mastavn figure curve|trajectories`.

use anyhow::{ensure, Result};

use mastavn_learner::plot::{read_metrics, write_curve};
use mastavn_run::build::{build_world, training_stream};
use mastavn_run::checkpoint::load_policy;
use mastavn_run::eval::NeuralPolicy;
use mastavn_sim::baseline::Policy as _;
use mastavn_sim::draw::{draw_map, Overlay};
use mastavn_sim::{Action, Env, EnvConfig, EpisodeSet, EpisodeSpec, Observations};

use crate::cli::{CurveArgs, TrajectoriesArgs};

pub fn curve(a: CurveArgs) -> Result<()> {
    let log = read_metrics(&a.metrics)?;
    write_curve(&a.out, &log)?;
    println!("learning curve of {} updates written to {}", log.len(), a.out.display());
    Ok(())
}

pub fn trajectories(a: TrajectoriesArgs) -> Result<()> {
    let (cfg, policy, _) = load_policy(&a.policy)?;
    let (split, sounds) = if a.training {
        (cfg.env.split, mastavn_sim::Sounds::Heard)
    } else {
        (a.split.into(), a.sounds.into())
    };
    let world = build_world(&cfg, &[(split, sounds)])?;
    let set = if a.training {
        training_stream(&cfg)?.set(world.store(), a.episode + 1)?
    } else {
        let spec = EpisodeSpec { set: cfg.env.set, split, sounds, seed: a.seed, agents: cfg.env.agents };
        EpisodeSet::generate(world.store(), spec, a.episode + 1)?
    };
    ensure!(a.episode < set.episodes.len(), "--episode {}: the set has {}", a.episode, set.episodes.len());
    let ep = &set.episodes[a.episode];
    let env_cfg = EnvConfig { agents: cfg.env.agents, max_steps: cfg.env.max_steps, reward: cfg.env.reward };
    let mut env = Env::new(world.clone(), env_cfg)?;
    let mut obs = Observations::new(&world, cfg.env.agents, false);
    let mut neural = if a.sample {
        NeuralPolicy::sampling(policy.as_ref(), a.seed)
    } else {
        NeuralPolicy::new(policy.as_ref())
    };
    let mut actions = vec![Action::Stop; cfg.env.agents];
    let mut rewards = vec![0.0; cfg.env.agents];
    env.reset(ep, obs.view_mut());
    neural.begin_episode(&env);
    let mut paths: Vec<Vec<u32>> = env.agents().iter().map(|ag| vec![ag.pose.node]).collect();
    while !env.outcome().done() {
        neural.act(&env, &obs, &mut actions);
        env.step(&actions, obs.view_mut(), &mut rewards);
        for (path, ag) in paths.iter_mut().zip(env.agents()) {
            if path.last() != Some(&ag.pose.node) {
                path.push(ag.pose.node);
            }
        }
    }
    let overlay = Overlay { target: Some(ep.target), starts: ep.starts.clone(), paths };
    draw_map(env.scene(), &overlay, a.px_per_cell).save(&a.out)?;
    println!(
        "episode {} in {} ({}): {:?} after {} steps; map written to {}",
        a.episode,
        ep.scene,
        if a.training { "training episodes" } else { "fresh set" },
        env.outcome(),
        env.steps(),
        a.out.display()
    );
    Ok(())
}

/// Heat colour of `w` in [0, 1] blended over grey `g` in [0, 1].
fn heat(g: f32, w: f32) -> [u8; 3] {
    let base = 40.0 + 180.0 * g.clamp(0.0, 1.0);
    let w = w.clamp(0.0, 1.0) * 0.85;
    let mix = |target: f32| ((1.0 - w) * base + w * target) as u8;
    [mix(255.0), mix(40.0), mix(20.0)]
}

pub fn attention(a: TrajectoriesArgs) -> Result<()> {
    use mastavn_model::mast::Mast;
    use mastavn_model::patches::{audio_grid, depth_grid};
    use mastavn_model::{ActOut, Policy, StepObs};

    let (cfg, _, _) = load_policy(&a.policy)?;
    ensure!(
        !matches!(
            cfg.model.kind,
            mastavn_run::config::ModelKind::AvNav | mastavn_run::config::ModelKind::MastNoDecoder
        ),
        "{}: attention figures need a MAST policy with its decoder",
        a.policy.display()
    );
    let spec = mastavn_run::checkpoint::obs_spec_for(&cfg);
    let n = cfg.env.agents;
    let mut mast = Mast::new(cfg.model.mast_config(), spec, n)?;
    mastavn_nn::checkpoint::load(&a.policy, mast.params_mut(), None)?;
    let world = build_world(&cfg, &[(a.split.into(), a.sounds.into())])?;
    let set = if a.training {
        training_stream(&cfg)?.set(world.store(), a.episode + 1)?
    } else {
        let spec = EpisodeSpec {
            set: cfg.env.set,
            split: a.split.into(),
            sounds: a.sounds.into(),
            seed: a.seed,
            agents: n,
        };
        EpisodeSet::generate(world.store(), spec, a.episode + 1)?
    };
    ensure!(a.episode < set.episodes.len(), "--episode {}: the set has {}", a.episode, set.episodes.len());
    let env_cfg = EnvConfig { agents: n, max_steps: cfg.env.max_steps, reward: cfg.env.reward };
    let mut env = Env::new(world.clone(), env_cfg)?;
    let mut obs = Observations::new(&world, n, false);
    let mut rewards = vec![0.0; n];
    let mut state = vec![0.0; n * mast.state_len()];
    let mut out = ActOut::default();
    let mut rng = mastavn_sim::rng::Rng::new(a.seed);
    env.reset(&set.episodes[a.episode], obs.view_mut());
    let mut weights = None;
    for t in 0..=a.step {
        ensure!(!env.outcome().done(), "--step {}: the episode ended after {t} steps", a.step);
        let step = StepObs { envs: 1, depth: &obs.depth, audio: &obs.audio };
        let w = mast.act_with_attention(&step, &mut state, &mut out)?;
        if t == a.step {
            weights = w;
            break;
        }
        let actions: Vec<Action> = (0..n)
            .map(|i| {
                let row = &out.logits[i * mastavn_model::ACTIONS..(i + 1) * mastavn_model::ACTIONS];
                Action::from_index(if a.sample {
                    mastavn_run::collect::sample(row, &mut rng).0
                } else {
                    mastavn_run::collect::greedy(row)
                })
            })
            .collect();
        env.step(&actions, obs.view_mut(), &mut rewards);
    }
    let w = weights.ok_or_else(|| anyhow::anyhow!("the policy returned no attention weights"))?;
    // [1, heads, agents, agents·tokens] → mean over heads.
    let heads = w.shape().dims()[1];
    let keys = w.shape().dims()[3];
    let mean: Vec<f32> = (0..n * keys)
        .map(|i| (0..heads).map(|h| w.data()[h * n * keys + i]).sum::<f32>() / heads as f32)
        .collect();
    let mc = cfg.model.mast_config();
    let dg = depth_grid(spec.depth_rows, spec.depth_cols, mc.depth_patch);
    let ag = audio_grid(spec.audio, mc.audio_patch[0], mc.audio_patch[1]);
    let per_agent = dg.count() + ag.count();
    ensure!(keys == n * per_agent, "attention over {keys} tokens, expected {}", n * per_agent);
    // Panels: depth (rows × cols, ×3) and the left-ear spectrogram
    // (frames × freq bins with low frequencies at the bottom, ×3).
    let s = 3usize;
    let (dw, dh) = (spec.depth_cols * s, spec.depth_rows * s);
    let (aw, ah) = (spec.audio[1] * s, spec.audio[0] * s);
    let gap = 12;
    let cell_w = dw + gap + aw + 2 * gap;
    let row_h = dh.max(ah) + gap;
    let (width, height) = (n * cell_w + gap, n * row_h + gap);
    let mut px = vec![255u8; width * height * 3];
    let mut put = |x: usize, y: usize, c: [u8; 3]| {
        if x < width && y < height {
            px[(y * width + x) * 3..(y * width + x) * 3 + 3].copy_from_slice(&c);
        }
    };
    let px_len = spec.depth_len();
    let al = spec.audio_len();
    for q in 0..n {
        let att = &mean[q * keys..(q + 1) * keys];
        let top = att.iter().cloned().fold(f32::MIN_POSITIVE, f32::max);
        for k in 0..n {
            let (x0, y0) = (gap + k * cell_w, gap + q * row_h);
            let tok = &att[k * per_agent..(k + 1) * per_agent];
            let depth = &obs.depth[k * px_len..(k + 1) * px_len];
            for y in 0..dh {
                for x in 0..dw {
                    let (r, c) = (y / s, x / s);
                    let patch = (r / mc.depth_patch) * dg.cols + c / mc.depth_patch;
                    put(x0 + x, y0 + y, heat(depth[r * spec.depth_cols + c], tok[patch] / top));
                }
            }
            let audio = &obs.audio[k * al..(k + 1) * al];
            let [freqs, frames, ch] = spec.audio;
            let max_a = audio.iter().cloned().fold(f32::MIN_POSITIVE, f32::max);
            for y in 0..ah {
                for x in 0..aw {
                    let (f, fr) = (freqs - 1 - y / s, x / s);
                    let patch = (f / mc.audio_patch[0]) * ag.cols + fr / mc.audio_patch[1];
                    let v = audio[(f * frames + fr) * ch] / max_a;
                    put(x0 + dw + gap + x, y0 + y, heat(v, tok[dg.count() + patch] / top));
                }
            }
        }
    }
    mastavn_sim::draw::write_png(
        &a.out,
        width as u32,
        height as u32,
        mastavn_sim::draw::PngColour::Rgb,
        &px,
    )?;
    println!(
        "attention of {n} agents' queries at step {} of episode {} written to {} (rows: query agent; \
         columns: each agent's depth and left-ear spectrogram, red = attention, scaled to each row's maximum)",
        a.step,
        a.episode,
        a.out.display()
    );
    Ok(())
}
