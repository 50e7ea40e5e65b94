//! PNG output: top-down scene maps and rendered views.

use std::io::BufWriter;
use std::path::Path;

use crate::error::SimError;
use crate::nav::Pose;
use crate::scene::{Scene, NO_NODE};

/// Agent colours on maps, by agent index.
pub const AGENT_COLOURS: [[u8; 3]; 8] = [
    [30, 100, 220],
    [20, 160, 60],
    [230, 130, 20],
    [150, 60, 190],
    [0, 170, 170],
    [200, 40, 140],
    [120, 120, 0],
    [90, 90, 90],
];

/// What to draw on top of a map.
#[derive(Clone, Debug, Default)]
pub struct Overlay {
    /// Target node, drawn as a red disc.
    pub target: Option<u32>,
    /// Start poses, one per agent, drawn as discs with a heading tick.
    pub starts: Vec<Pose>,
    /// Paths (node sequences), one per agent.
    pub paths: Vec<Vec<u32>>,
}

/// An RGB image being drawn.
pub struct Canvas {
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Row-major RGB.
    pub pixels: Vec<u8>,
}

impl Canvas {
    fn new(width: u32, height: u32, fill: [u8; 3]) -> Self {
        let mut pixels = Vec::with_capacity((width * height * 3) as usize);
        for _ in 0..width * height {
            pixels.extend_from_slice(&fill);
        }
        Canvas { width, height, pixels }
    }

    fn put(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && x < self.width as i64 && y < self.height as i64 {
            let i = ((y as u32 * self.width + x as u32) * 3) as usize;
            self.pixels[i..i + 3].copy_from_slice(&c);
        }
    }

    fn rect(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, c: [u8; 3]) {
        for y in y0..y1 {
            for x in x0..x1 {
                self.put(x, y, c);
            }
        }
    }

    fn disc(&mut self, cx: f32, cy: f32, r: f32, c: [u8; 3]) {
        let (x0, x1) = ((cx - r).floor() as i64, (cx + r).ceil() as i64);
        let (y0, y1) = ((cy - r).floor() as i64, (cy + r).ceil() as i64);
        for y in y0..=y1 {
            for x in x0..=x1 {
                let (dx, dy) = (x as f32 + 0.5 - cx, y as f32 + 0.5 - cy);
                if dx * dx + dy * dy <= r * r {
                    self.put(x, y, c);
                }
            }
        }
    }

    fn line(&mut self, a: [f32; 2], b: [f32; 2], half_width: f32, c: [u8; 3]) {
        let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
        let n = (len * 2.0).ceil().max(1.0) as usize;
        for i in 0..=n {
            let t = i as f32 / n as f32;
            let p = [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])];
            if half_width <= 0.5 {
                self.put(p[0] as i64, p[1] as i64, c);
            } else {
                self.disc(p[0], p[1], half_width, c);
            }
        }
    }

    /// Writes the canvas as an 8-bit RGB PNG.
    pub fn save(&self, path: &Path) -> Result<(), SimError> {
        write_png(path, self.width, self.height, png::ColorType::Rgb, &self.pixels)
    }
}

/// Pixel layout of a PNG.
pub use png::ColorType as PngColour;

/// Writes 8-bit pixels as a PNG.
pub fn write_png(
    path: &Path,
    width: u32,
    height: u32,
    colour: PngColour,
    data: &[u8],
) -> Result<(), SimError> {
    let io = |cause| SimError::Write { path: path.to_path_buf(), cause };
    let file = std::fs::File::create(path).map_err(io)?;
    let mut enc = png::Encoder::new(BufWriter::new(file), width, height);
    enc.set_color(colour);
    enc.set_depth(png::BitDepth::Eight);
    let to_io = |e: png::EncodingError| match e {
        png::EncodingError::IoError(e) => e,
        other => std::io::Error::other(other.to_string()),
    };
    let mut w = enc.write_header().map_err(|e| io(to_io(e)))?;
    w.write_image_data(data).map_err(|e| io(to_io(e)))?;
    w.finish().map_err(|e| io(to_io(e)))
}

/// Writes a normalised depth image (near black, far white) as grayscale PNG.
pub fn write_depth_png(path: &Path, width: u32, height: u32, depth: &[f32]) -> Result<(), SimError> {
    let bytes: Vec<u8> = depth.iter().map(|&d| (d.clamp(0.0, 1.0) * 255.0).round() as u8).collect();
    write_png(path, width, height, png::ColorType::Grayscale, &bytes)
}

fn lighten(c: [u8; 3], k: f32) -> [u8; 3] {
    c.map(|v| (v as f32 + (255.0 - v as f32) * k) as u8)
}

/// Draws a scene from above: rooms tinted by floor material, furniture,
/// walls in black, the navigation graph in grey, and the overlay.
pub fn draw_map(scene: &Scene, overlay: &Overlay, px_per_cell: u32) -> Canvas {
    let s = px_per_cell.max(4) as i64;
    let margin = s;
    let mut c = Canvas::new(
        scene.width * s as u32 + 2 * margin as u32,
        scene.height * s as u32 + 2 * margin as u32,
        [250, 250, 250],
    );
    let at = |x: u32, y: u32| (margin + x as i64 * s, margin + y as i64 * s);
    for y in 0..scene.height {
        for x in 0..scene.width {
            let (px, py) = at(x, y);
            if let Some(r) = scene.room_at(x, y) {
                c.rect(px, py, px + s, py + s, lighten(scene.rooms[r as usize].floor.colour(), 0.6));
            } else {
                c.rect(px, py, px + s, py + s, [215, 215, 215]);
            }
            if let Some(f) = scene.furniture_index(x, y) {
                let col = scene.furniture[f as usize].colour;
                c.rect(px + 1, py + 1, px + s - 1, py + s - 1, col.map(|v| (v as f32 * 0.8) as u8));
            }
        }
    }
    let centre = |node: u32| {
        let (x, y) = scene.node_cell(node);
        [(margin + x as i64 * s) as f32 + s as f32 / 2.0, (margin + y as i64 * s) as f32 + s as f32 / 2.0]
    };
    // Navigation graph.
    for v in 0..scene.num_nodes() as u32 {
        for &u in scene.neighbours(v) {
            if u != NO_NODE && u > v {
                c.line(centre(v), centre(u), 0.5, [170, 170, 170]);
            }
        }
    }
    for v in 0..scene.num_nodes() as u32 {
        let p = centre(v);
        c.disc(p[0], p[1], (s as f32 / 10.0).max(1.0), [140, 140, 140]);
    }
    // Walls.
    let t = (s / 8).max(1);
    for y in 0..scene.height {
        for x in 0..=scene.width {
            if scene.vwall(x, y) {
                let (px, py) = at(x, y);
                c.rect(px - t, py - t, px + t, py + s + t, [20, 20, 20]);
            }
        }
    }
    for y in 0..=scene.height {
        for x in 0..scene.width {
            if scene.hwall(x, y) {
                let (px, py) = at(x, y);
                c.rect(px - t, py - t, px + s + t, py + t, [20, 20, 20]);
            }
        }
    }
    // Overlay.
    for (i, path) in overlay.paths.iter().enumerate() {
        let col = AGENT_COLOURS[i % AGENT_COLOURS.len()];
        for w in path.windows(2) {
            c.line(centre(w[0]), centre(w[1]), (s as f32 / 8.0).max(1.0), col);
        }
    }
    if let Some(t) = overlay.target {
        let p = centre(t);
        c.disc(p[0], p[1], s as f32 * 0.42, [0, 0, 0]);
        c.disc(p[0], p[1], s as f32 * 0.35, [220, 30, 30]);
    }
    for (i, pose) in overlay.starts.iter().enumerate() {
        let col = AGENT_COLOURS[i % AGENT_COLOURS.len()];
        let p = centre(pose.node);
        c.disc(p[0], p[1], s as f32 * 0.33, col);
        let (dx, dy) = pose.heading.step();
        let tip = [p[0] + dx as f32 * s as f32 * 0.5, p[1] + dy as f32 * s as f32 * 0.5];
        c.line(p, tip, (s as f32 / 10.0).max(1.0), col);
    }
    c
}
