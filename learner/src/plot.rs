//! Learning curves as PNG: success rate (and SPL) of the recent training
//! episodes against environment steps, drawn into an RGB buffer with a tiny
//! built-in 5×7 pixel font for the axis labels (no font files needed).

use std::path::Path;

use mastavn_sim::draw::{write_png, PngColour};
use mastavn_sim::SimError;

use mastavn_run::log::UpdateLog;

const W: usize = 720;
const H: usize = 420;
const LEFT: usize = 70;
const RIGHT: usize = 20;
const TOP: usize = 30;
const BOTTOM: usize = 50;

/// 5×7 glyphs, one byte per row (low 5 bits, leftmost pixel = bit 4).
fn glyph(c: char) -> [u8; 7] {
    match c {
        '0' => [0x0E, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0E],
        '1' => [0x04, 0x0C, 0x04, 0x04, 0x04, 0x04, 0x0E],
        '2' => [0x0E, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1F],
        '3' => [0x1F, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0E],
        '4' => [0x02, 0x06, 0x0A, 0x12, 0x1F, 0x02, 0x02],
        '5' => [0x1F, 0x10, 0x1E, 0x01, 0x01, 0x11, 0x0E],
        '6' => [0x06, 0x08, 0x10, 0x1E, 0x11, 0x11, 0x0E],
        '7' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08],
        '8' => [0x0E, 0x11, 0x11, 0x0E, 0x11, 0x11, 0x0E],
        '9' => [0x0E, 0x11, 0x11, 0x0F, 0x01, 0x02, 0x0C],
        '.' => [0, 0, 0, 0, 0, 0x0C, 0x0C],
        '%' => [0x18, 0x19, 0x02, 0x04, 0x08, 0x13, 0x03],
        '(' => [0x02, 0x04, 0x08, 0x08, 0x08, 0x04, 0x02],
        ')' => [0x08, 0x04, 0x02, 0x02, 0x02, 0x04, 0x08],
        'k' => [0x10, 0x10, 0x12, 0x14, 0x18, 0x14, 0x12],
        'S' => [0x0F, 0x10, 0x10, 0x0E, 0x01, 0x01, 0x1E],
        'R' => [0x1E, 0x11, 0x11, 0x1E, 0x14, 0x12, 0x11],
        'P' => [0x1E, 0x11, 0x11, 0x1E, 0x10, 0x10, 0x10],
        'L' => [0x10, 0x10, 0x10, 0x10, 0x10, 0x10, 0x1F],
        'V' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x0A, 0x04],
        'A' => [0x0E, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'e' => [0, 0, 0x0E, 0x11, 0x1F, 0x10, 0x0E],
        'n' => [0, 0, 0x16, 0x19, 0x11, 0x11, 0x11],
        'v' => [0, 0, 0x11, 0x11, 0x11, 0x0A, 0x04],
        's' => [0, 0, 0x0F, 0x10, 0x0E, 0x01, 0x1E],
        't' => [0x08, 0x08, 0x1C, 0x08, 0x08, 0x09, 0x06],
        'p' => [0, 0, 0x1E, 0x11, 0x1E, 0x10, 0x10],
        '/' => [0x01, 0x01, 0x02, 0x04, 0x08, 0x10, 0x10],
        _ => [0; 7],
    }
}

struct Canvas {
    px: Vec<u8>,
}

impl Canvas {
    fn new() -> Canvas {
        Canvas { px: vec![255; W * H * 3] }
    }

    fn set(&mut self, x: usize, y: usize, c: [u8; 3]) {
        if x < W && y < H {
            let i = (y * W + x) * 3;
            self.px[i..i + 3].copy_from_slice(&c);
        }
    }

    /// `text` at (x, y) (top left), each font pixel drawn `scale`² large.
    fn text(&mut self, x: usize, y: usize, text: &str, scale: usize) {
        for (k, c) in text.chars().enumerate() {
            let g = glyph(c);
            for (row, bits) in g.iter().enumerate() {
                for col in 0..5 {
                    if bits & (0x10 >> col) != 0 {
                        for dy in 0..scale {
                            for dx in 0..scale {
                                self.set(x + (k * 6 + col) * scale + dx, y + row * scale + dy, [0, 0, 0]);
                            }
                        }
                    }
                }
            }
        }
    }

    fn text_width(text: &str, scale: usize) -> usize {
        text.chars().count() * 6 * scale
    }

    /// A line from (x0, y0) to (x1, y1), `thick` pixels wide.
    fn line(&mut self, (x0, y0): (f64, f64), (x1, y1): (f64, f64), c: [u8; 3], thick: usize) {
        let n = ((x1 - x0).abs().max((y1 - y0).abs()).ceil() as usize).max(1);
        for i in 0..=n {
            let t = i as f64 / n as f64;
            let (x, y) = (x0 + t * (x1 - x0), y0 + t * (y1 - y0));
            for d in 0..thick {
                for e in 0..thick {
                    self.set(
                        (x as usize + d).saturating_sub(thick / 2),
                        (y as usize + e).saturating_sub(thick / 2),
                        c,
                    );
                }
            }
        }
    }
}

/// Writes the learning curve of `log` (SR and SPL over the recent training
/// episodes, %, against env steps, and the greedy validation SR where the
/// log has validations) to `path`.
pub fn write_curve(path: &Path, log: &[UpdateLog]) -> Result<(), SimError> {
    let mut c = Canvas::new();
    let (pw, ph) = ((W - LEFT - RIGHT) as f64, (H - TOP - BOTTOM) as f64);
    let max_x = log.last().map_or(1, |l| l.env_steps).max(1) as f64;
    let to_px = |steps: f64, pct: f64| {
        (LEFT as f64 + pw * steps / max_x, TOP as f64 + ph * (1.0 - pct.clamp(0.0, 100.0) / 100.0))
    };
    let grey = [220, 220, 220];
    for k in 0..=5 {
        let pct = k as f64 * 20.0;
        let (_, y) = to_px(0.0, pct);
        c.line((LEFT as f64, y), ((W - RIGHT) as f64, y), grey, 1);
        let label = format!("{pct:.0}");
        c.text(LEFT - 8 - Canvas::text_width(&label, 2), y as usize - 7, &label, 2);
    }
    let step = nice_step(max_x / 5.0);
    let mut x = 0.0;
    while x <= max_x * 1.0001 {
        let (px, _) = to_px(x, 0.0);
        c.line((px, TOP as f64), (px, (H - BOTTOM) as f64), grey, 1);
        let label = if step >= 1000.0 { format!("{:.0}k", x / 1000.0) } else { format!("{x:.0}") };
        c.text(px as usize - Canvas::text_width(&label, 2) / 2, H - BOTTOM + 8, &label, 2);
        x += step;
    }
    let black = [0, 0, 0];
    c.line((LEFT as f64, TOP as f64), (LEFT as f64, (H - BOTTOM) as f64), black, 2);
    c.line((LEFT as f64, (H - BOTTOM) as f64), ((W - RIGHT) as f64, (H - BOTTOM) as f64), black, 2);
    let (sr_colour, spl_colour) = ([31, 119, 180], [255, 127, 14]);
    for (pick, colour) in [(0, spl_colour), (1, sr_colour)] {
        for w in log.windows(2) {
            let v = |l: &UpdateLog| if pick == 1 { l.sr } else { l.spl };
            c.line(to_px(w[0].env_steps as f64, v(&w[0])), to_px(w[1].env_steps as f64, v(&w[1])), colour, 2);
        }
    }
    let val_colour = [44, 160, 44];
    let vals: Vec<(f64, f64)> =
        log.iter().filter_map(|l| l.val.map(|v| (l.env_steps as f64, v.sr))).collect();
    for w in vals.windows(2) {
        c.line(to_px(w[0].0, w[0].1), to_px(w[1].0, w[1].1), val_colour, 2);
    }
    for &(x, y) in &vals {
        let (px, py) = to_px(x, y);
        c.line((px - 3.0, py), (px + 3.0, py), val_colour, 6);
    }
    if !vals.is_empty() {
        // After "(%)", which ends at LEFT + 185 + 3 glyphs.
        let at = LEFT + 185 + Canvas::text_width("(%)", 2) + 16;
        c.text(at, 8, "VAL SR", 2);
        let end = (at + Canvas::text_width("VAL SR", 2) + 8) as f64;
        c.line((end, 15.0), (end + 30.0, 15.0), val_colour, 3);
    }
    c.text(LEFT + 10, 8, "SR", 2);
    c.line(((LEFT + 40) as f64, 15.0), ((LEFT + 70) as f64, 15.0), sr_colour, 3);
    c.text(LEFT + 90, 8, "SPL", 2);
    c.line(((LEFT + 135) as f64, 15.0), ((LEFT + 165) as f64, 15.0), spl_colour, 3);
    c.text(LEFT + 185, 8, "(%)", 2);
    let xlabel = "env steps";
    c.text(LEFT + (W - LEFT - RIGHT - Canvas::text_width(xlabel, 2)) / 2, H - 20, xlabel, 2);
    write_png(path, W as u32, H as u32, PngColour::Rgb, &c.px)
}

/// Reads a `metrics.jsonl` training log (one [`UpdateLog`] per line).
pub fn read_metrics(path: &Path) -> Result<Vec<UpdateLog>, SimError> {
    let bad =
        |reason: String| SimError::Read { path: path.to_path_buf(), cause: std::io::Error::other(reason) };
    let text =
        std::fs::read_to_string(path).map_err(|cause| SimError::Read { path: path.to_path_buf(), cause })?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| serde_json::from_str(l).map_err(|e| bad(format!("line {}: {e}", i + 1))))
        .collect()
}

/// Cuts a `metrics.jsonl` back to the updates a checkpoint holds (`update ≤
/// last_update`), for `--resume`: the lines a stopped run wrote after its last
/// checkpoint are of updates the resumed run trains again, and would otherwise
/// be in the log twice. A torn last line (the run killed mid-write, no final
/// newline) goes too; any other line that is not a log line is an error and
/// the file is left as it was. Returns the lines kept; a missing file keeps 0.
pub fn keep_metrics_through(path: &Path, last_update: u64) -> Result<usize, SimError> {
    #[derive(serde::Deserialize)]
    struct Line {
        update: u64,
    }
    let read = |cause| SimError::Read { path: path.to_path_buf(), cause };
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(0),
        Err(e) => return Err(read(e)),
    };
    let torn = !text.is_empty() && !text.ends_with('\n');
    let lines: Vec<&str> = text.lines().collect();
    let mut kept = String::with_capacity(text.len());
    let mut count = 0;
    for (i, l) in lines.iter().enumerate() {
        if l.trim().is_empty() {
            continue;
        }
        let update = match serde_json::from_str::<Line>(l) {
            Ok(line) => line.update,
            Err(_) if torn && i + 1 == lines.len() => break,
            Err(e) => return Err(read(std::io::Error::other(format!("line {}: {e}", i + 1)))),
        };
        if update <= last_update {
            kept.push_str(l);
            kept.push('\n');
            count += 1;
        }
    }
    let tmp = path.with_extension("jsonl.tmp");
    let write = |p: &Path, cause| SimError::Write { path: p.to_path_buf(), cause };
    std::fs::write(&tmp, kept).map_err(|e| write(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| write(path, e))?;
    Ok(count)
}

/// 1, 2 or 5 × 10ⁿ at or above `raw`.
fn nice_step(raw: f64) -> f64 {
    let p = 10f64.powf(raw.max(1.0).log10().floor());
    [1.0, 2.0, 5.0, 10.0].iter().map(|m| m * p).find(|&s| s >= raw).unwrap_or(10.0 * p)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resume_keeps_the_metrics_through_the_checkpoint() {
        let dir = std::env::temp_dir().join(format!("mastavn-keep-metrics-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("metrics.jsonl");
        let line = |u: u64| format!("{{\"update\":{u},\"env_steps\":{}}}\n", u * 10);
        let lines: String = (1..=5).map(line).collect();
        // A torn last line (killed mid-write) goes with the updates after 3.
        std::fs::write(&path, format!("{lines}{{\"update\":6,\"env_")).unwrap();
        assert_eq!(keep_metrics_through(&path, 3).unwrap(), 3);
        assert_eq!(std::fs::read_to_string(&path).unwrap(), (1..=3).map(line).collect::<String>());
        // A line that is no log line in the middle: an error, the file untouched.
        let bad = format!("{}not json\n{}", line(1), line(2));
        std::fs::write(&path, &bad).unwrap();
        let err = keep_metrics_through(&path, 1).unwrap_err().to_string();
        assert!(err.contains("line 2"), "{err}");
        assert_eq!(std::fs::read_to_string(&path).unwrap(), bad);
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(keep_metrics_through(&path, 1).unwrap(), 0, "a missing log keeps nothing");
    }

    #[test]
    fn steps_are_round() {
        assert_eq!(nice_step(3800.0), 5000.0);
        assert_eq!(nice_step(40_000.0), 50_000.0);
        assert_eq!(nice_step(1.0), 1.0);
        assert_eq!(nice_step(19.0), 20.0);
    }

    /// The curve is a PNG of the documented size whose plot area holds the
    /// SR colour where the curve runs.
    #[test]
    fn curve_is_a_png_with_the_curve_in_it() {
        let log: Vec<UpdateLog> = (0..20)
            .map(|i| UpdateLog {
                update: i + 1,
                env_steps: (i + 1) * 100,
                env_steps_per_s: 1.0,
                episodes: 1,
                sr: i as f64 * 5.0,
                spl: i as f64 * 2.0,
                max_policy_lag: 0,
                beta: 0.0,
                rollout_s: 0.0,
                learn_s: 0.0,
                ppo: Default::default(),
                val: (i % 5 == 4).then_some(mastavn_run::log::ValStats {
                    episodes: 2,
                    sr: 50.0,
                    spl: 40.0,
                    sna: 30.0,
                    sampled_sr: 50.0,
                    sampled_spl: 40.0,
                    sampled_sna: 30.0,
                    agreement: 40.0,
                    sampled_agreement: 35.0,
                    seconds: 1.0,
                }),
            })
            .collect();
        let path = std::env::temp_dir().join(format!("mastavn-curve-{}.png", std::process::id()));
        write_curve(&path, &log).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert!(bytes.starts_with(b"\x89PNG\r\n\x1a\n"));
        let decoder = png::Decoder::new(std::io::Cursor::new(bytes));
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (W as u32, H as u32));
        let blue = buf.chunks(3).filter(|p| p == &[31, 119, 180]).count();
        assert!(blue > 200, "the SR curve is drawn ({blue} pixels)");
        let green = buf.chunks(3).filter(|p| p == &[44, 160, 44]).count();
        assert!(green > 100, "the validation SR is drawn ({green} pixels)");
        std::fs::remove_file(&path).unwrap();
    }
}
