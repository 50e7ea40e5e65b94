//! How far apart two checkpoints' weights are: for each f32 tensor of the first, the
//! largest |a − b| over its largest |a|; prints the worst tensor and how many values differ
//! at all. Adam's state (`__adam.*`) is left out, and so are attention's key biases
//! (`*.k.b`): softmax ignores a bias shared by a query's keys, so their gradient is zero up
//! to rounding, and Adam turns that rounding into steps of the learning rate's size.
//!
//! For changes that round differently (the `gemm` module's own loops): train the same
//! short config with the old and the new build and compare.
//!
//! Run: `cargo run --release -p mastavn-nn --example checkpoint_diff A.safetensors B.safetensors`.

use std::process::ExitCode;

use safetensors::{Dtype, SafeTensors};

fn main() -> ExitCode {
    let paths: Vec<String> = std::env::args().skip(1).collect();
    let [a, b] = paths.as_slice() else {
        eprintln!("usage: checkpoint_diff A.safetensors B.safetensors");
        return ExitCode::from(2);
    };
    match diff(a, b) {
        Ok(line) => {
            println!("{line}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("checkpoint_diff: {e}");
            ExitCode::FAILURE
        }
    }
}

fn diff(a_path: &str, b_path: &str) -> Result<String, String> {
    let read = |p: &str| std::fs::read(p).map_err(|e| format!("{p}: {e}"));
    let (a_bytes, b_bytes) = (read(a_path)?, read(b_path)?);
    let parse = |bytes, p: &str| SafeTensors::deserialize(bytes).map_err(|e| format!("{p}: {e}"));
    let (a, b) = (parse(&a_bytes, a_path)?, parse(&b_bytes, b_path)?);
    let (mut tensors, mut values, mut differ) = (0usize, 0usize, 0usize);
    let mut worst = (0.0f64, String::new());
    let mut names: Vec<&str> = a.names();
    names.sort();
    for name in names.iter().filter(|n| !n.starts_with("__adam") && !n.ends_with(".k.b")) {
        let x = a.tensor(name).map_err(|e| format!("{a_path}: {name}: {e}"))?;
        if x.dtype() != Dtype::F32 {
            continue;
        }
        let y = b.tensor(name).map_err(|e| format!("{b_path}: {name}: {e}"))?;
        if y.dtype() != Dtype::F32 || y.shape() != x.shape() {
            return Err(format!(
                "{name}: {:?} {:?} against {:?} {:?}",
                x.dtype(),
                x.shape(),
                y.dtype(),
                y.shape()
            ));
        }
        let floats = |d: &[u8]| -> Vec<f32> {
            d.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()
        };
        let (xs, ys) = (floats(x.data()), floats(y.data()));
        let largest = xs.iter().fold(0.0f64, |m, &v| m.max(v.abs() as f64));
        let gap = xs.iter().zip(&ys).fold(0.0f64, |m, (&u, &v)| m.max((u as f64 - v as f64).abs()));
        let relative = if largest > 0.0 { gap / largest } else { gap };
        if relative > worst.0 {
            worst = (relative, name.to_string());
        }
        tensors += 1;
        values += xs.len();
        differ += xs.iter().zip(&ys).filter(|(u, v)| u.to_bits() != v.to_bits()).count();
    }
    if tensors == 0 {
        return Err(format!("{a_path}: no f32 weight tensors"));
    }
    Ok(format!(
        "{tensors} weight tensors, {values} values, {differ} differ; largest difference relative to its \
         tensor's largest value: {:.1e} ({})",
        worst.0,
        if worst.1.is_empty() { "none" } else { &worst.1 }
    ))
}
