//! `mastavn scenes list|draw|cue`.

use std::sync::Arc;

use anyhow::{bail, Context, Result};
use serde::Serialize;

use mastavn_acoustics::cue;
use mastavn_acoustics::hearing::{Acoustics, CacheConfig};
use mastavn_acoustics::scene::SceneAcoustics;
use mastavn_acoustics::survey::{self, RoomReport, Spread};
use mastavn_acoustics::RirConfig;
use mastavn_audio::SoundLibrary;
use mastavn_sim::draw::{draw_map, Overlay};
use mastavn_sim::set::SceneStore;
use mastavn_sim::{EpisodeSet, SceneSet, Sounds, Split};

use crate::cli::{AcousticsArgs, CueArgs, DrawArgs, ListArgs, ProbeArgs};

#[derive(Serialize)]
struct SceneRow {
    name: String,
    split: Split,
    grid_m: f32,
    width_m: f32,
    depth_m: f32,
    rooms: usize,
    doors: usize,
    furniture: usize,
    nodes: usize,
    edges: usize,
}

pub fn list(a: ListArgs) -> Result<()> {
    let set: SceneSet = a.set.into();
    let split: Option<Split> = a.split.map(Into::into);
    let store = SceneStore::new(set);
    let rows: Vec<SceneRow> = (0..set.len())
        .filter(|&i| split.is_none_or(|s| set.split_of(i) == s))
        .map(|i| {
            let s = store.get(i);
            let [width_m, depth_m] = s.extent_m();
            SceneRow {
                name: s.name.clone(),
                split: set.split_of(i),
                grid_m: s.grid,
                width_m,
                depth_m,
                rooms: s.rooms.len(),
                doors: s.openings.len(),
                furniture: s.furniture.len(),
                nodes: s.num_nodes(),
                edges: s.num_edges(),
            }
        })
        .collect();
    if a.json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
        return Ok(());
    }
    println!(
        "{:<16} {:<5} {:>5} {:>11} {:>5} {:>5} {:>9} {:>5} {:>5}",
        "scene", "split", "grid", "size (m)", "rooms", "doors", "furniture", "nodes", "edges"
    );
    for r in &rows {
        println!(
            "{:<16} {:<5} {:>5.1} {:>5.1}x{:<5.1} {:>5} {:>5} {:>9} {:>5} {:>5}",
            r.name,
            r.split.name(),
            r.grid_m,
            r.width_m,
            r.depth_m,
            r.rooms,
            r.doors,
            r.furniture,
            r.nodes,
            r.edges
        );
    }
    println!("{} scenes", rows.len());
    Ok(())
}

pub fn draw(a: DrawArgs) -> Result<()> {
    let set: SceneSet = a.set.into();
    let index = set.scene_index(&a.scene)?;
    let store = SceneStore::new(set);
    let scene = store.get(index);
    let mut overlay = Overlay::default();
    if let Some(path) = &a.episodes {
        let eps = EpisodeSet::load(path, SceneStore::new)?;
        if eps.spec.set != set {
            bail!("{} holds {} episodes, not {set}", path.display(), eps.spec.set);
        }
        let ep = match a.episode {
            Some(id) => eps
                .episodes
                .iter()
                .find(|e| e.id == id)
                .with_context(|| format!("no episode with id {id} in {}", path.display()))?,
            None => eps
                .episodes
                .iter()
                .find(|e| e.scene == scene.name)
                .with_context(|| format!("no episode in scene {} in {}", scene.name, path.display()))?,
        };
        if ep.scene != scene.name {
            bail!("episode {} is in scene {}, not {}", ep.id, ep.scene, scene.name);
        }
        overlay.target = Some(ep.target);
        overlay.starts = ep.starts.clone();
    }
    draw_map(scene, &overlay, a.px_per_cell).save(&a.out)?;
    println!("wrote {}", a.out.display());
    Ok(())
}

pub fn cue(a: CueArgs) -> Result<()> {
    if a.samples < 4 {
        bail!("--samples {}: the survey needs at least 4 samples", a.samples);
    }
    let set: SceneSet = a.set.into();
    let split: Split = a.split.into();
    let fs = a.sample_rate.unwrap_or(set.sample_rate());
    let rir = RirConfig::for_rate(fs);
    rir.validate()?;
    // The split's heard sounds (the training sounds); the rest stay silent
    // and are never drawn.
    let lib = SoundLibrary::procedural();
    let pool: Vec<u32> = Sounds::Heard.pool(Split::Train)?.collect();
    let sounds: Vec<Arc<[f32]>> = (0..lib.len() as u32)
        .map(|id| if pool.contains(&id) { lib.samples(id as usize, fs).into() } else { vec![0.0f32].into() })
        .collect();
    let engine = Acoustics::new(rir, set.len(), sounds, CacheConfig::default());
    let store = SceneStore::new(set);
    let samples = cue::sample(&engine, &store, &set.scenes_in(split), &pool, a.samples, a.seed);
    let summary = cue::summarise(&samples);
    if a.json {
        println!("{}", serde_json::to_string(&summary)?);
        return Ok(());
    }
    println!(
        "{set} {split}: {} samples at {fs} Hz, {} with line of sight",
        summary.samples, summary.line_of_sight
    );
    println!("  correlation of ILD (≥ 1 kHz, dB) with sin(azimuth)   {:.3}", summary.ild_correlation);
    println!("  mean |ILD| of sources clearly to one side (dB)       {:.2}", summary.lateral_mean_abs_ild_db);
    println!(
        "  left/right from the ILD's sign, |sin az| ≥ 0.5 (%)   {:.1} (line of sight {:.1}, occluded {:.1})",
        summary.sign_accuracy, summary.sign_accuracy_line_of_sight, summary.sign_accuracy_occluded
    );
    println!(
        "  linear probe on octave-band ILDs, held out: left/right {:.1}%, R² {:.3}",
        summary.probe_accuracy, summary.probe_r2
    );
    Ok(())
}

/// The kebab-case name a value serialises to.
fn name(m: &impl Serialize) -> String {
    serde_json::to_value(m).ok().and_then(|v| v.as_str().map(str::to_owned)).unwrap_or_default()
}

pub fn acoustics(a: AcousticsArgs) -> Result<()> {
    let set: SceneSet = a.set.into();
    let fs = a.sample_rate.unwrap_or(set.sample_rate());
    RirConfig::for_rate(fs).validate()?;
    let indices: Vec<usize> = match (&a.scene, a.split) {
        (Some(name), _) => vec![set.scene_index(name)?],
        (None, Some(split)) => set.scenes_in(split.into()),
        (None, None) => (0..set.len()).collect(),
    };
    let store = SceneStore::new(set);
    let mut reports: Vec<RoomReport> = Vec::new();
    for &i in &indices {
        let scene = store.get(i);
        reports.extend(survey::rooms(scene, &SceneAcoustics::new(scene), fs, !a.no_measure));
    }
    let summary = survey::summarise(&reports);
    if a.json {
        println!(
            "{}",
            serde_json::to_string(
                &serde_json::json!({ "set": set, "sample_rate": fs, "rooms": reports, "summary": summary })
            )?
        );
        return Ok(());
    }
    println!(
        "{:<16} {:>2} {:<10} {:>14} {:>5} {:<14} {:<11} {:<12} {:>3} {:>4} {:>4} {:>4} {:>5} {:>29} {:>5} {:>4} {:>5}",
        "scene", "#", "kind", "size (m)", "V m³", "wall", "floor", "ceiling", "fur", "rug", "curt", "text", "A_obj",
        "Eyring RT60 125…4k Hz (s)", "T30", "r_c", "cut"
    );
    for r in &reports {
        let rt: Vec<String> = r.rt60_s.iter().map(|t| format!("{t:.2}")).collect();
        println!(
            "{:<16} {:>2} {:<10} {:>4.1}x{:<4.1}x{:<4.1} {:>5.0} {:<14} {:<11} {:<12} {:>3} {:>4.1} {:>4.1} {:>4.1} {:>5.1} {:>29} {:>5} {:>4.2} {:>5.0}",
            r.scene,
            r.room,
            name(&r.kind),
            r.size_m[0],
            r.size_m[1],
            r.size_m[2],
            r.volume_m3,
            name(&r.wall),
            name(&r.floor),
            name(&r.ceiling),
            r.furniture,
            r.rug_m2,
            r.curtain_m2,
            r.textile_m2,
            (r.objects_m2[2] + r.objects_m2[3]) / 2.0,
            rt.join(" "),
            r.mid_t30_s.map_or("-".to_string(), |t| format!("{t:.2}")),
            r.critical_distance_m,
            r.tail_cut_db
        );
    }
    let spread = |s: Option<Spread>| {
        s.map_or("-".to_string(), |s| {
            format!("median {:.2} s (p10 {:.2}, p90 {:.2}; {} rooms)", s.median, s.p10, s.p90, s.count)
        })
    };
    println!();
    println!(
        "mid-band (500 Hz, 1 kHz) RT60 of {} rooms in {} scenes of {set}:",
        summary.rooms,
        indices.len()
    );
    println!("  Eyring         {}", spread(summary.eyring_mid_s));
    println!("  measured T30   {}", spread(summary.t30_mid_s));
    for (kind, s) in &summary.by_kind {
        println!("  {:<13}  {}", name(kind), spread(Some(*s)));
    }
    println!("(A_obj: furniture and textiles' absorption area at mid band, m²; r_c: critical distance at mid band;");
    println!(
        " cut: where a {} s training response cuts the mid-band tail, dB)",
        survey::TRAINING_RIR_SECONDS
    );
    Ok(())
}

pub fn probe(a: ProbeArgs) -> Result<()> {
    if a.samples < 10 || a.val_samples < 10 {
        bail!("--samples {} --val-samples {}: the probe needs at least 10 of each", a.samples, a.val_samples);
    }
    let set: SceneSet = a.set.into();
    // The observations a run of the default config sees on this set.
    let mut cfg = mastavn_run::config::TrainConfig::default();
    cfg.env.set = set;
    let world = mastavn_run::build::build_world(&cfg, &[])?;
    let sounds: Vec<u32> = Sounds::Heard.pool(Split::Train)?.collect();
    let fs = cfg.sample_rate();
    let train = mastavn_learner::probe::sample(&world, fs, Split::Train, &sounds, a.samples, a.seed);
    let val = mastavn_learner::probe::sample(&world, fs, Split::Val, &sounds, a.val_samples, a.seed ^ 0x5eed);
    let r = mastavn_learner::probe::report(&train, &val);
    if a.json {
        println!("{}", serde_json::to_string(&r)?);
        return Ok(());
    }
    let [s, f, l, rt] = r.val_actions;
    println!(
        "{set}: fitted on {} samples of the train scenes, scored on {} of the val scenes",
        r.train_samples, r.val_samples
    );
    println!("  teacher actions on val: STOP {s:.1}%, FORWARD {f:.1}%, LEFT {l:.1}%, RIGHT {rt:.1}%");
    println!("  majority class                      {:>5.1}%", r.majority);
    for (what, p) in [("depth + audio", r.both), ("depth only", r.depth), ("audio only", r.audio)] {
        let [ps, pf, pl, pr] = p.per_action;
        println!(
            "  probe, {what:<14}              {:>5.1}%   (per action: STOP {ps:.0}, FORWARD {pf:.0}, LEFT {pl:.0}, RIGHT {pr:.0})",
            p.accuracy
        );
    }
    Ok(())
}
