//! How far apart two builds' acoustics are: two directories holding the same file names,
//! RIRs written by `mastavn rir` (`.wav`) and spectrograms by `mastavn spectrogram`
//! (`.npy`). Prints, over the RIRs, the largest |a − b| over the RIR's peak |a|, and over
//! the spectrograms how many values differ, the largest |a − b|, and the largest
//! |a − b| / a among values of at least 0.01 (smaller ones are far below the observation's
//! range, where a relative figure says nothing).
//!
//! For changes that compute observations differently: write the same RIRs and
//! spectrograms with the old and the new build (BENCHMARKS, "Bit-identity anchors") and
//! compare.
//!
//! Run: `cargo run --release -p mastavn-acoustics --example observation_diff OLD_DIR NEW_DIR`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use mastavn_acoustics::npy::read_npy;
use mastavn_audio::wav::read_wav;

fn main() -> ExitCode {
    let dirs: Vec<String> = std::env::args().skip(1).collect();
    let [a, b] = dirs.as_slice() else {
        eprintln!("usage: observation_diff OLD_DIR NEW_DIR");
        return ExitCode::from(2);
    };
    match diff(Path::new(a), Path::new(b)) {
        Ok(lines) => {
            lines.iter().for_each(|l| println!("{l}"));
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("observation_diff: {e}");
            ExitCode::FAILURE
        }
    }
}

/// The files of `dir` ending in `ext`, sorted.
fn files(dir: &Path, ext: &str) -> Result<Vec<PathBuf>, String> {
    let entries = std::fs::read_dir(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let mut out: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == ext))
        .collect();
    out.sort();
    Ok(out)
}

/// The file of `b` with `a`'s name.
fn twin(a: &Path, b: &Path) -> PathBuf {
    b.join(a.file_name().expect("a file"))
}

fn diff(a: &Path, b: &Path) -> Result<Vec<String>, String> {
    let wavs = files(a, "wav")?;
    let npys = files(a, "npy")?;
    if wavs.is_empty() && npys.is_empty() {
        return Err(format!("{}: no .wav or .npy files", a.display()));
    }
    let mut lines = Vec::new();
    let mut rir_worst = 0.0f64;
    for p in &wavs {
        let q = twin(p, b);
        let (x, y) = (read_wav(p).map_err(|e| e.to_string())?, read_wav(&q).map_err(|e| e.to_string())?);
        if x.channels.len() != y.channels.len() || x.channels[0].len() != y.channels[0].len() {
            return Err(format!("{} and {}: different shapes", p.display(), q.display()));
        }
        let peak = x.channels.iter().flatten().fold(0.0f64, |m, &v| m.max(v.abs() as f64));
        let worst = x
            .channels
            .iter()
            .flatten()
            .zip(y.channels.iter().flatten())
            .fold(0.0f64, |m, (&u, &v)| m.max((u as f64 - v as f64).abs()));
        rir_worst = rir_worst.max(if peak > 0.0 { worst / peak } else { worst });
    }
    if !wavs.is_empty() {
        lines.push(format!("{} RIRs: largest |a - b| over the RIR's peak {rir_worst:.2e}", wavs.len()));
    }
    let (mut values, mut differ, mut largest, mut relative) = (0usize, 0usize, 0.0f64, 0.0f64);
    for p in &npys {
        let q = twin(p, b);
        let npy = |p: &Path| read_npy(p).map_err(|e| e.to_string());
        let ((sx, x), (sy, y)) = (npy(p)?, npy(&q)?);
        if sx != sy {
            return Err(format!("{} and {}: different shapes", p.display(), q.display()));
        }
        values += x.len();
        for (&u, &v) in x.iter().zip(&y) {
            if u.to_bits() != v.to_bits() {
                differ += 1;
                let d = (u as f64 - v as f64).abs();
                largest = largest.max(d);
                if u >= 0.01 {
                    relative = relative.max(d / u as f64);
                }
            }
        }
    }
    if !npys.is_empty() {
        lines.push(format!(
            "{} spectrograms: {differ} of {values} values differ, largest |a - b| {largest:.2e}, \
             largest |a - b| / a over values >= 0.01 {relative:.2e}",
            npys.len()
        ));
    }
    Ok(lines)
}
