//! 2-D convolution by im2col and GEMM: its geometry, forward and backward.

use crate::error::{NnError, Result};
use crate::gemm::{gemm, View};
use crate::shape::Shape;

/// Stride and zero padding of a convolution, (rows, columns).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Conv2dConfig {
    /// Step between output pixels, (vertical, horizontal); both ≥ 1.
    pub stride: (usize, usize),
    /// Zeros added on each side, (vertical, horizontal).
    pub padding: (usize, usize),
}

impl Default for Conv2dConfig {
    fn default() -> Self {
        Conv2dConfig { stride: (1, 1), padding: (0, 0) }
    }
}

/// Checked sizes of one convolution.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Geometry {
    pub b: usize,
    pub c: usize,
    pub h: usize,
    pub w: usize,
    pub o: usize,
    pub kh: usize,
    pub kw: usize,
    pub ho: usize,
    pub wo: usize,
    pub cfg: Conv2dConfig,
}

impl Geometry {
    pub fn new(x: Shape, wt: Shape, cfg: Conv2dConfig) -> Result<Geometry> {
        let mismatch = || NnError::ShapeMismatch { op: "conv2d", lhs: x.to_vec(), rhs: wt.to_vec() };
        if x.rank() != 4 || wt.rank() != 4 || x.dims()[1] != wt.dims()[1] {
            return Err(mismatch());
        }
        if cfg.stride.0 == 0 || cfg.stride.1 == 0 {
            return Err(NnError::Invalid { op: "conv2d", msg: "stride must be >= 1".into() });
        }
        let (&[b, c, h, w], &[o, _, kh, kw]) = (x.dims(), wt.dims()) else { unreachable!("rank 4") };
        let (ph, pw) = cfg.padding;
        if h + 2 * ph < kh || w + 2 * pw < kw {
            return Err(mismatch());
        }
        let ho = (h + 2 * ph - kh) / cfg.stride.0 + 1;
        let wo = (w + 2 * pw - kw) / cfg.stride.1 + 1;
        Ok(Geometry { b, c, h, w, o, kh, kw, ho, wo, cfg })
    }

    /// Rows of the im2col matrix.
    pub fn k(&self) -> usize {
        self.c * self.kh * self.kw
    }

    /// Columns of the im2col matrix (output pixels per image).
    pub fn p(&self) -> usize {
        self.ho * self.wo
    }

    /// For kernel row `ki` and output row `oi`, the input row, or `None` in the padding.
    fn in_row(&self, oi: usize, ki: usize) -> Option<usize> {
        (oi * self.cfg.stride.0 + ki).checked_sub(self.cfg.padding.0).filter(|&r| r < self.h)
    }

    /// For kernel column `kj`, the output columns `lo..hi` whose input column
    /// `oj·stride + kj − pad` lies in the image (the rest read padding).
    fn valid_cols(&self, kj: usize) -> (usize, usize) {
        let (s, pad) = (self.cfg.stride.1, self.cfg.padding.1);
        let lo = pad.saturating_sub(kj).div_ceil(s).min(self.wo);
        let hi = if self.w + pad > kj { ((self.w + pad - kj - 1) / s + 1).min(self.wo) } else { 0 };
        (lo, hi.max(lo))
    }

    /// Images per product: as many as keep a group's im2col matrix [k, G·p] within
    /// [`GROUP_COLS`] values, at least one, at most the batch.
    pub fn group(&self) -> usize {
        (GROUP_COLS / (self.k() * self.p())).clamp(1, self.b.max(1))
    }

    /// Values of the scratch [`conv2d_forward`] needs: a group's im2col matrix [k, G·p]
    /// and its output [o, G·p].
    pub fn scratch_len(&self) -> usize {
        (self.k() + self.o) * self.group() * self.p()
    }

    /// Unfolds one image [c, h, w] into the [k, p] block of `cols` whose rows are `ld`
    /// apart (`ld ≥ p`: the block is a column slice of a group's matrix).
    pub fn im2col(&self, img: &[f32], cols: &mut [f32], ld: usize) {
        let p = self.p();
        for c in 0..self.c {
            for ki in 0..self.kh {
                for kj in 0..self.kw {
                    let row = &mut cols[((c * self.kh + ki) * self.kw + kj) * ld..][..p];
                    let (lo, hi) = self.valid_cols(kj);
                    let s = self.cfg.stride.1;
                    for oi in 0..self.ho {
                        let dst = &mut row[oi * self.wo..(oi + 1) * self.wo];
                        let Some(r) = self.in_row(oi, ki) else {
                            dst.fill(0.0);
                            continue;
                        };
                        dst[..lo].fill(0.0);
                        dst[hi..].fill(0.0);
                        if lo == hi {
                            continue;
                        }
                        // Input column of output column lo.
                        let first = lo * s + kj - self.cfg.padding.1;
                        let src = &img[(c * self.h + r) * self.w + first..];
                        if s == 1 {
                            dst[lo..hi].copy_from_slice(&src[..hi - lo]);
                        } else {
                            for (d, &v) in dst[lo..hi].iter_mut().zip(src.iter().step_by(s)) {
                                *d = v;
                            }
                        }
                    }
                }
            }
        }
    }

    /// Folds the [k, p] block of `cols` (rows `ld` apart) back onto one image [c, h, w],
    /// adding.
    pub fn col2im_add(&self, cols: &[f32], ld: usize, img: &mut [f32]) {
        let p = self.p();
        for c in 0..self.c {
            for ki in 0..self.kh {
                for kj in 0..self.kw {
                    let row = &cols[((c * self.kh + ki) * self.kw + kj) * ld..][..p];
                    let (lo, hi) = self.valid_cols(kj);
                    if lo == hi {
                        continue;
                    }
                    let s = self.cfg.stride.1;
                    let first = lo * s + kj - self.cfg.padding.1;
                    for oi in 0..self.ho {
                        let Some(r) = self.in_row(oi, ki) else { continue };
                        let dst = &mut img[(c * self.h + r) * self.w + first..];
                        let src = &row[oi * self.wo + lo..oi * self.wo + hi];
                        for (d, &v) in dst.iter_mut().step_by(s).zip(src) {
                            *d += v;
                        }
                    }
                }
            }
        }
    }
}

/// Upper bound on the values of one group's im2col matrix (4 MiB): large enough that the
/// product of a group is wide, small enough to stay in the last-level cache.
pub(crate) const GROUP_COLS: usize = 1 << 20;

/// The forward of [`Tape::conv2d`] (and of its inference twin) a group of G images at a
/// time: im2col into cols [k, G·p], Y = W · cols [o, G·p], then each image's [o, p]
/// block into `out` (+ b per output channel). `scratch` holds
/// [`Geometry::scratch_len`] values.
pub(crate) fn conv2d_forward(
    g: Geometry,
    x: &[f32],
    w: &[f32],
    bias: Option<&[f32]>,
    scratch: &mut [f32],
    out: &mut [f32],
) {
    let (k, p, img, group) = (g.k(), g.p(), g.c * g.h * g.w, g.group());
    let (cols, y) = scratch[..g.scratch_len()].split_at_mut(k * group * p);
    for first in (0..g.b).step_by(group) {
        let n = group.min(g.b - first);
        let ld = n * p;
        for j in 0..n {
            g.im2col(&x[(first + j) * img..][..img], &mut cols[j * p..], ld);
        }
        gemm(y, ld, false, View::new(w, g.o, k), View::strided(cols, k, ld, ld), 1.0);
        for j in 0..n {
            let dst = &mut out[(first + j) * g.o * p..][..g.o * p];
            for (o, row) in dst.chunks_exact_mut(p).enumerate() {
                row.copy_from_slice(&y[o * ld + j * p..][..p]);
                if let Some(bias) = bias {
                    row.iter_mut().for_each(|v| *v += bias[o]);
                }
            }
        }
    }
}

/// Backward of [`Tape::conv2d`] a group of images at a time (cols recomputed rather than
/// stored), with dY_G [o, G·p] the group's output gradients side by side:
/// dW += dY_G colsᵀ; db += Σ_pixels dY; dX_i += col2im(Wᵀ dY_G) of image i's block.
#[allow(clippy::too_many_arguments)]
pub(crate) fn conv2d_backward(
    g: Geometry,
    x: &[f32],
    w: &[f32],
    dy: &[f32],
    mut dx: Option<&mut [f32]>,
    mut dw: Option<&mut [f32]>,
    mut db: Option<&mut [f32]>,
) {
    let (k, p, img, group) = (g.k(), g.p(), g.c * g.h * g.w, g.group());
    let mut cols = vec![0.0; k * group * p];
    let mut dyg = vec![0.0; g.o * group * p];
    for first in (0..g.b).step_by(group) {
        let n = group.min(g.b - first);
        let ld = n * p;
        for j in 0..n {
            let dyi = &dy[(first + j) * g.o * p..][..g.o * p];
            for (o, row) in dyi.chunks_exact(p).enumerate() {
                dyg[o * ld + j * p..][..p].copy_from_slice(row);
            }
            if let Some(db) = db.as_deref_mut() {
                for (d, row) in db.iter_mut().zip(dyi.chunks_exact(p)) {
                    *d += row.iter().sum::<f32>();
                }
            }
        }
        let dyg = View::strided(&dyg, g.o, ld, ld);
        if let Some(dw) = dw.as_deref_mut() {
            for j in 0..n {
                g.im2col(&x[(first + j) * img..][..img], &mut cols[j * p..], ld);
            }
            gemm(dw, k, true, dyg, View::strided(&cols, k, ld, ld).t(), 1.0);
        }
        if let Some(dx) = dx.as_deref_mut() {
            gemm(&mut cols, ld, false, View::new(w, g.o, k).t(), dyg, 1.0);
            for j in 0..n {
                g.col2im_add(&cols[j * p..], ld, &mut dx[(first + j) * img..][..img]);
            }
        }
    }
}
