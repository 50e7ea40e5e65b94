//! Learning curves as PNG: success rate (and SPL) of the recent training
//! episodes against environment steps, with the validations' greedy and
//! sampled success rates where the log has them, drawn by `plotters` into an
//! RGB buffer (DejaVu Sans, embedded by the `dejavu` crate, for the text).

use std::path::Path;
use std::sync::OnceLock;

use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};

use mastavn_sim::draw::{write_png, PngColour};
use mastavn_sim::SimError;

use mastavn_run::log::UpdateLog;

const W: u32 = 720;
const H: u32 = 420;
/// The training window's SR.
const SR: RGBColor = RGBColor(31, 119, 180);
/// The training window's SPL.
const SPL: RGBColor = RGBColor(255, 127, 14);
/// The greedy validation SR.
const VAL: RGBColor = RGBColor(44, 160, 44);
/// The sampled validation SR.
const VAL_SAMPLED: RGBColor = RGBColor(148, 103, 189);

/// Registers the embedded font as plotters' "sans-serif", once per process.
fn font() -> Result<(), String> {
    static REGISTERED: OnceLock<Result<(), String>> = OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular())
                .map_err(|_| "the embedded DejaVu Sans font does not parse".to_string())
        })
        .clone()
}

/// Writes the learning curve of `log` (SR and SPL over the recent training
/// episodes, %, against env steps, and the greedy and sampled validation SR
/// where the log has validations) to `path`.
pub fn write_curve(path: &Path, log: &[UpdateLog]) -> Result<(), SimError> {
    let mut px = vec![255u8; (W * H * 3) as usize];
    draw_curve(&mut px, log).map_err(|reason| SimError::Write {
        path: path.to_path_buf(),
        cause: std::io::Error::other(format!("drawing the curve: {reason}")),
    })?;
    write_png(path, W, H, PngColour::Rgb, &px)
}

fn draw_curve(px: &mut [u8], log: &[UpdateLog]) -> Result<(), String> {
    font()?;
    let err = |e: DrawingAreaErrorKind<_>| e.to_string();
    let root = BitMapBackend::with_buffer(px, (W, H)).into_drawing_area();
    let max_x = log.last().map_or(1, |l| l.env_steps).max(1) as f64;
    let mut chart = ChartBuilder::on(&root)
        .margin(12)
        .x_label_area_size(44)
        .y_label_area_size(52)
        .build_cartesian_2d(0.0..max_x, 0.0..100.0)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("env steps")
        .y_desc("%")
        .x_labels(6)
        .y_labels(6)
        .x_label_formatter(&|&x| match x {
            0.0 => "0".into(),
            x if max_x >= 10_000.0 => format!("{:.0}k", x / 1000.0),
            x => format!("{x:.0}"),
        })
        .y_label_formatter(&|y| format!("{y:.0}"))
        .label_style(("sans-serif", 15))
        .light_line_style(WHITE)
        .draw()
        .map_err(err)?;
    let series = |pick: fn(&UpdateLog) -> f64| {
        log.iter().map(move |l| (l.env_steps as f64, pick(l).clamp(0.0, 100.0)))
    };
    chart
        .draw_series(LineSeries::new(series(|l| l.spl), SPL.stroke_width(2)))
        .map_err(err)?
        .label("SPL")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 24, y)], SPL.stroke_width(3)));
    chart
        .draw_series(LineSeries::new(series(|l| l.sr), SR.stroke_width(2)))
        .map_err(err)?
        .label("SR (training window)")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 24, y)], SR.stroke_width(3)));
    let vals: Vec<(f64, f64, f64)> =
        log.iter().filter_map(|l| l.val.map(|v| (l.env_steps as f64, v.sr, v.sampled_sr))).collect();
    if !vals.is_empty() {
        for (colour, label, pick) in [
            (VAL_SAMPLED, "val SR, sampled", (|v: &(f64, f64, f64)| v.2) as fn(&(f64, f64, f64)) -> f64),
            (VAL, "val SR, greedy", |v| v.1),
        ] {
            let points: Vec<(f64, f64)> = vals.iter().map(|v| (v.0, pick(v))).collect();
            chart
                .draw_series(LineSeries::new(points.iter().copied(), colour.stroke_width(2)))
                .map_err(err)?
                .label(label)
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 24, y)], colour.stroke_width(3)));
            chart.draw_series(points.iter().map(|&p| Circle::new(p, 3, colour.filled()))).map_err(err)?;
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(err)?;
    root.present().map_err(err)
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
                    sampled_sr: 70.0,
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
        assert_eq!((info.width, info.height), (W, H));
        let blue = buf.chunks(3).filter(|p| p == &[31, 119, 180]).count();
        assert!(blue > 200, "the SR curve is drawn ({blue} pixels)");
        let green = buf.chunks(3).filter(|p| p == &[44, 160, 44]).count();
        assert!(green > 100, "the greedy validation SR is drawn ({green} pixels)");
        let purple = buf.chunks(3).filter(|p| p == &[148, 103, 189]).count();
        assert!(purple > 100, "the sampled validation SR is drawn ({purple} pixels)");
        // Text: dark pixels left of the plot area (the y labels) and below it.
        let dark = |x0: usize, x1: usize, y0: usize, y1: usize| {
            (y0..y1)
                .flat_map(|y| (x0..x1).map(move |x| (y * W as usize + x) * 3))
                .filter(|&i| buf[i] < 100)
                .count()
        };
        assert!(dark(0, 50, 20, 380) > 100, "the y axis is labelled");
        assert!(dark(60, 700, 385, 420) > 100, "the x axis is labelled");
        std::fs::remove_file(&path).unwrap();
    }
}
