//! `mastavn rir`, `mastavn spectrogram`, `mastavn sounds list|export`.

use anyhow::{bail, Context, Result};
use serde::Serialize;

use mastavn_acoustics::convolve::convolve_full;
use mastavn_acoustics::npy::write_npy;
use mastavn_acoustics::rir::Ears;
use mastavn_acoustics::scene::SceneAcoustics;
use mastavn_acoustics::spectrogram::{shape, Spectrogram};
use mastavn_acoustics::synth::{check_shoebox, scene_rir, shoebox_rir};
use mastavn_acoustics::{AcousticsError, RirConfig};
use mastavn_audio::{read_wav, write_wav, SoundLibrary, SoundSplit};
use mastavn_sim::set::SceneStore;
use mastavn_sim::vision::pose_from_user;
use mastavn_sim::{Heading, SceneSet};

use crate::cli::{RirArgs, SoundsExportArgs, SoundsListArgs, SpectrogramArgs, SplitArg};

fn triple(flag: &str, text: &str) -> Result<[f32; 3]> {
    let parts: Vec<&str> = text.split(',').collect();
    let parse = |s: &str| s.trim().parse::<f32>().ok().filter(|v| v.is_finite());
    match parts.as_slice() {
        [a, b, c] => match (parse(a), parse(b), parse(c)) {
            (Some(a), Some(b), Some(c)) => Ok([a, b, c]),
            _ => bail!("--{flag} `{text}`: expected three numbers X,Y,Z"),
        },
        _ => bail!("--{flag} `{text}`: expected three comma-separated numbers X,Y,Z"),
    }
}

fn node(flag: &str, text: &str) -> Result<i64> {
    text.trim().parse::<i64>().with_context(|| format!("--{flag} `{text}`: expected a grid node index"))
}

pub fn rir(a: RirArgs) -> Result<()> {
    let heading = Heading::from_degrees(a.heading).ok_or(mastavn_sim::SimError::BadHeading(a.heading))?;
    let (rate, rir) = if let Some(size) = &a.shoebox {
        let size = triple("shoebox", size)?;
        let alpha = a.absorption.context("--shoebox needs --absorption A (0 < A < 1)")?;
        let (src, rcv) = (triple("source", &a.source)?, triple("receiver", &a.receiver)?);
        check_shoebox(size, alpha, src, rcv)?;
        if !(a.furniture_m2 >= 0.0 && a.furniture_m2.is_finite()) {
            bail!("--furniture-m2 {}: expected an absorption area ≥ 0 m²", a.furniture_m2);
        }
        let cfg = RirConfig {
            seconds: a.seconds,
            max_order: a.order,
            ..RirConfig::for_rate(a.sample_rate.unwrap_or(16_000))
        };
        cfg.validate()?;
        let (dx, dy) = heading.left().step();
        let ears = if a.omni { Ears::Omni } else { Ears::Binaural { left: [dx as f32, dy as f32, 0.0] } };
        (cfg.sample_rate, shoebox_rir(size, alpha, a.furniture_m2, src, rcv, ears, &cfg))
    } else {
        let set: SceneSet = a.set.expect("clap requires --set").into();
        let name = a.scene.as_deref().expect("clap requires --scene");
        let index = set.scene_index(name)?;
        let store = SceneStore::new(set);
        let scene = store.get(index);
        let source = pose_from_user(scene, node("source", &a.source)?, 0)?.node;
        let pose = pose_from_user(scene, node("receiver", &a.receiver)?, a.heading)?;
        let cfg = RirConfig {
            seconds: a.seconds,
            max_order: a.order,
            ..RirConfig::for_rate(a.sample_rate.unwrap_or(set.sample_rate()))
        };
        cfg.validate()?;
        (cfg.sample_rate, scene_rir(scene, &SceneAcoustics::new(scene), source, pose, &cfg))
    };
    let channels: Vec<&[f32]> = (0..rir.channels).map(|c| rir.channel(c)).collect();
    write_wav(&a.out, &channels, rate)?;
    println!("wrote {} ({} channel(s), {} samples at {rate} Hz)", a.out.display(), rir.channels, rir.len);
    Ok(())
}

pub fn spectrogram(a: SpectrogramArgs) -> Result<()> {
    let input = read_wav(&a.input)?;
    let (rate, signals) = match &a.rir {
        Some(path) => {
            let rir = read_wav(path)?;
            let mono = mastavn_audio::resample(&input.to_mono(), input.sample_rate, rir.sample_rate);
            (rir.sample_rate, rir.channels.iter().map(|h| convolve_full(&mono, h)).collect::<Vec<_>>())
        }
        None => (input.sample_rate, input.channels.clone()),
    };
    if signals[0].is_empty() {
        return Err(AcousticsError::Empty(a.input.display().to_string()).into());
    }
    let views: Vec<&[f32]> = signals.iter().map(Vec::as_slice).collect();
    let dims = shape(views[0].len(), views.len());
    let mut out = vec![0.0; dims.iter().product()];
    Spectrogram::new().compute(&views, &mut out);
    write_npy(&a.out, &dims, &out)?;
    println!("wrote {} (shape {dims:?}, {rate} Hz)", a.out.display());
    Ok(())
}

#[derive(Serialize)]
struct SoundRow {
    id: usize,
    name: String,
    family: Option<String>,
    split: &'static str,
}

fn sound_split(s: SplitArg) -> SoundSplit {
    match s {
        SplitArg::Train => SoundSplit::Train,
        SplitArg::Val => SoundSplit::Val,
        SplitArg::Test => SoundSplit::Test,
    }
}

pub fn sounds_list(a: SoundsListArgs) -> Result<()> {
    let lib = match &a.folder {
        Some(dir) => SoundLibrary::from_folder(dir)?,
        None => SoundLibrary::procedural(),
    };
    let rows: Vec<SoundRow> = (0..lib.len())
        .filter(|&id| a.split.is_none_or(|s| lib.split(id) == sound_split(s)))
        .map(|id| SoundRow {
            id,
            name: lib.name(id),
            family: lib.family(id).map(|f| f.as_str().to_string()),
            split: lib.split(id).as_str(),
        })
        .collect();
    if a.json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
        return Ok(());
    }
    println!("{:>4}  {:<28} {:<16} split", "id", "name", "family");
    for r in &rows {
        println!("{:>4}  {:<28} {:<16} {}", r.id, r.name, r.family.as_deref().unwrap_or("-"), r.split);
    }
    println!("{} sounds", rows.len());
    Ok(())
}

pub fn sounds_export(a: SoundsExportArgs) -> Result<()> {
    let lib = SoundLibrary::procedural();
    if a.id >= lib.len() {
        bail!(
            "sound id {} is out of range: the library has {} sounds (0..={})",
            a.id,
            lib.len(),
            lib.len() - 1
        );
    }
    if !(1000..=192_000).contains(&a.sample_rate) {
        return Err(AcousticsError::SampleRate(a.sample_rate).into());
    }
    let samples = lib.samples(a.id, a.sample_rate);
    write_wav(&a.out, &[&samples], a.sample_rate)?;
    println!(
        "wrote {} ({}, {:.2} s at {} Hz)",
        a.out.display(),
        lib.name(a.id),
        samples.len() as f64 / a.sample_rate as f64,
        a.sample_rate
    );
    Ok(())
}
