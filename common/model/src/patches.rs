//! Cutting observations into patches (plain data rearrangement before the
//! tape: observations need no gradient).
//!
//! - depth `[rows][cols]` → `(rows/p)·(cols/p)` patches of `p·p` pixels,
//!   row-major over the patch grid (rows and cols must be multiples of p).
//! - spectrogram `[freq][frames][ch]` → patches of `pf × pt × ch`, over a grid
//!   `ceil(freq/pf) × ceil(frames/pt)`; cells past the edge are zero.

/// Patch geometry of one modality.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PatchGrid {
    /// Patches along the first axis.
    pub rows: usize,
    /// Patches along the second axis.
    pub cols: usize,
    /// Values per patch.
    pub len: usize,
}

impl PatchGrid {
    /// Patches per observation.
    pub fn count(&self) -> usize {
        self.rows * self.cols
    }
}

/// The grid of depth patches of side `p`.
pub fn depth_grid(rows: usize, cols: usize, p: usize) -> PatchGrid {
    PatchGrid { rows: rows / p, cols: cols / p, len: p * p }
}

/// The grid of audio patches `pf × pt` over `[freq, frames, ch]`.
pub fn audio_grid(shape: [usize; 3], pf: usize, pt: usize) -> PatchGrid {
    PatchGrid { rows: shape[0].div_ceil(pf), cols: shape[1].div_ceil(pt), len: pf * pt * shape[2] }
}

/// Where patches are written, in their order: runs of copied values and of
/// zeros. A slice ([`SliceSink`]) is filled from its start; a `Vec` grows,
/// so a buffer made with its capacity is written once, with no zeroing pass.
pub trait PatchSink {
    /// Appends `src`.
    fn copy(&mut self, src: &[f32]);
    /// Appends `n` zeros.
    fn zeros(&mut self, n: usize);
}

impl PatchSink for Vec<f32> {
    fn copy(&mut self, src: &[f32]) {
        self.extend_from_slice(src);
    }

    fn zeros(&mut self, n: usize) {
        self.resize(self.len() + n, 0.0);
    }
}

/// A slice written from its start.
pub struct SliceSink<'a> {
    out: &'a mut [f32],
    at: usize,
}

impl<'a> SliceSink<'a> {
    /// Writes `out` from its first element on.
    pub fn new(out: &'a mut [f32]) -> Self {
        SliceSink { out, at: 0 }
    }
}

impl PatchSink for SliceSink<'_> {
    fn copy(&mut self, src: &[f32]) {
        self.out[self.at..self.at + src.len()].copy_from_slice(src);
        self.at += src.len();
    }

    fn zeros(&mut self, n: usize) {
        self.out[self.at..self.at + n].fill(0.0);
        self.at += n;
    }
}

/// Appends the depth patches of one image to `out` (`count × len` values).
pub fn cut_depth(img: &[f32], cols: usize, p: usize, grid: PatchGrid, out: &mut impl PatchSink) {
    for gr in 0..grid.rows {
        for gc in 0..grid.cols {
            for r in 0..p {
                out.copy(&img[(gr * p + r) * cols + gc * p..][..p]);
            }
        }
    }
}

/// Appends the audio patches of one spectrogram to `out` (`count × len`
/// values). Within a patch row (one frequency bin) the frames and channels
/// are contiguous in both the spectrogram and the patch, so each row is one
/// copy of the frames inside the image and zeros for those past its edge.
pub fn cut_audio(
    spec: &[f32],
    shape: [usize; 3],
    pf: usize,
    pt: usize,
    grid: PatchGrid,
    out: &mut impl PatchSink,
) {
    let [freq, frames, ch] = shape;
    for gr in 0..grid.rows {
        for gc in 0..grid.cols {
            let t0 = gc * pt;
            let inside = frames.saturating_sub(t0).min(pt) * ch;
            for f in 0..pf {
                let ff = gr * pf + f;
                if ff < freq {
                    out.copy(&spec[(ff * frames + t0) * ch..][..inside]);
                    out.zeros(pt * ch - inside);
                } else {
                    out.zeros(pt * ch);
                }
            }
        }
    }
}

/// The element-by-element definition of [`cut_audio`], the reference
/// for its test.
#[cfg(test)]
fn audio_patches_naive(
    spec: &[f32],
    shape: [usize; 3],
    pf: usize,
    pt: usize,
    grid: PatchGrid,
    out: &mut [f32],
) {
    let [freq, frames, ch] = shape;
    for gr in 0..grid.rows {
        for gc in 0..grid.cols {
            let dst = &mut out[(gr * grid.cols + gc) * grid.len..][..grid.len];
            for f in 0..pf {
                for t in 0..pt {
                    let (ff, tt) = (gr * pf + f, gc * pt + t);
                    for c in 0..ch {
                        dst[(f * pt + t) * ch + c] =
                            if ff < freq && tt < frames { spec[(ff * frames + tt) * ch + c] } else { 0.0 };
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn depth_patches_tile_the_image() {
        let img: Vec<f32> = (0..16).map(|v| v as f32).collect(); // 4×4
        let g = depth_grid(4, 4, 2);
        let mut out = vec![0.0; g.count() * g.len];
        cut_depth(&img, 4, 2, g, &mut SliceSink::new(&mut out));
        // Patch (0,1) holds pixels (0,2),(0,3),(1,2),(1,3) = 2,3,6,7.
        assert_eq!(&out[4..8], &[2.0, 3.0, 6.0, 7.0]);
        let mut grown = Vec::new();
        cut_depth(&img, 4, 2, g, &mut grown);
        assert_eq!(grown, out);
    }

    #[test]
    fn audio_patches_zero_pad_the_edges() {
        let shape = [3, 3, 2];
        let spec: Vec<f32> = (1..=18).map(|v| v as f32).collect();
        let g = audio_grid(shape, 2, 2);
        assert_eq!((g.rows, g.cols, g.len), (2, 2, 8));
        let mut out = vec![-1.0; g.count() * g.len];
        cut_audio(&spec, shape, 2, 2, g, &mut SliceSink::new(&mut out));
        // Last patch covers freq 2..4, frames 2..4: only (2,2) exists.
        assert_eq!(&out[24..32], &[17.0, 18.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    }

    #[test]
    fn row_copies_equal_the_elementwise_definition() {
        for (shape, pf, pt) in
            [([65, 26, 2], 13, 13), ([7, 5, 2], 3, 2), ([5, 4, 1], 5, 3), ([3, 3, 2], 4, 4)]
        {
            let spec: Vec<f32> = (0..shape.iter().product::<usize>()).map(|v| v as f32 + 1.0).collect();
            let g = audio_grid(shape, pf, pt);
            let (mut fast, mut naive) = (vec![-1.0; g.count() * g.len], vec![-2.0; g.count() * g.len]);
            cut_audio(&spec, shape, pf, pt, g, &mut SliceSink::new(&mut fast));
            audio_patches_naive(&spec, shape, pf, pt, g, &mut naive);
            assert_eq!(fast, naive, "{shape:?} in {pf}x{pt}");
            let mut grown = Vec::with_capacity(g.count() * g.len);
            cut_audio(&spec, shape, pf, pt, g, &mut grown);
            assert_eq!((grown.len(), grown.capacity()), (g.count() * g.len, g.count() * g.len));
            assert_eq!(grown, naive, "{shape:?} in {pf}x{pt}, grown");
        }
    }
}
