//! 2-D convolution by im2col + GEMM. Layout NCHW: x [b, c, h, w], weight [o, c, kh, kw],
//! optional bias [o], output [b, o, ho, wo] with ho = (h + 2·pad_h − kh) / stride_h + 1.
//! *im2col* unfolds one image into a [c·kh·kw, ho·wo] matrix whose column p holds the input
//! patch under output pixel p (zeros in the padding), so that the convolution of image i is
//! the product weight [o, c·kh·kw] · cols; *col2im* folds such a matrix back, summing overlaps.

use crate::error::{NnError, Result};
use crate::gemm::{gemm, View};
use crate::op::Op;
use crate::shape::Shape;
use crate::tape::{Tape, Var};
use crate::tensor::Tensor;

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

    fn in_col(&self, oj: usize, kj: usize) -> Option<usize> {
        (oj * self.cfg.stride.1 + kj).checked_sub(self.cfg.padding.1).filter(|&c| c < self.w)
    }

    /// Unfolds one image [c, h, w] into `cols` [k, p].
    pub fn im2col(&self, img: &[f32], cols: &mut [f32]) {
        let p = self.p();
        for c in 0..self.c {
            for ki in 0..self.kh {
                for kj in 0..self.kw {
                    let row = &mut cols[((c * self.kh + ki) * self.kw + kj) * p..][..p];
                    for oi in 0..self.ho {
                        let dst = &mut row[oi * self.wo..(oi + 1) * self.wo];
                        let Some(r) = self.in_row(oi, ki) else {
                            dst.fill(0.0);
                            continue;
                        };
                        let src = &img[(c * self.h + r) * self.w..][..self.w];
                        for (oj, d) in dst.iter_mut().enumerate() {
                            *d = self.in_col(oj, kj).map_or(0.0, |cc| src[cc]);
                        }
                    }
                }
            }
        }
    }

    /// Folds `cols` [k, p] back onto one image [c, h, w], adding.
    pub fn col2im_add(&self, cols: &[f32], img: &mut [f32]) {
        let p = self.p();
        for c in 0..self.c {
            for ki in 0..self.kh {
                for kj in 0..self.kw {
                    let row = &cols[((c * self.kh + ki) * self.kw + kj) * p..][..p];
                    for oi in 0..self.ho {
                        let Some(r) = self.in_row(oi, ki) else { continue };
                        let dst = &mut img[(c * self.h + r) * self.w..][..self.w];
                        for (oj, &v) in row[oi * self.wo..(oi + 1) * self.wo].iter().enumerate() {
                            if let Some(cc) = self.in_col(oj, kj) {
                                dst[cc] += v;
                            }
                        }
                    }
                }
            }
        }
    }
}

impl Tape<'_> {
    /// Convolution of x [b, c, h, w] with weight [o, c, kh, kw] and optional bias [o].
    pub fn conv2d(&mut self, x: Var, w: Var, b: Option<Var>, cfg: Conv2dConfig) -> Result<Var> {
        let g = Geometry::new(self.shape(x), self.shape(w), cfg)?;
        if let Some(b) = b {
            if self.shape(b).dims() != [g.o] {
                return Err(NnError::ShapeMismatch {
                    op: "conv2d bias",
                    lhs: self.shape(w).to_vec(),
                    rhs: self.shape(b).to_vec(),
                });
            }
        }
        let (xv, wv) = (self.value(x).data(), self.value(w).data());
        let mut cols = vec![0.0; g.k() * g.p()];
        let mut out = vec![0.0; g.b * g.o * g.p()];
        conv2d_forward(g, xv, wv, b.map(|b| self.value(b).data()), &mut cols, &mut out);
        let y = Tensor::from_parts(Shape::new(&[g.b, g.o, g.ho, g.wo])?, out);
        let inputs: Vec<Var> = [x, w].into_iter().chain(b).collect();
        Ok(self.push(y, &inputs, || Op::Conv2d { x, w, b, cfg }))
    }
}

/// The forward of [`Tape::conv2d`] (and of its inference twin), image by image: im2col into
/// `cols` [k, p], then out_i = W · cols (+ b per output channel).
pub(crate) fn conv2d_forward(
    g: Geometry,
    x: &[f32],
    w: &[f32],
    bias: Option<&[f32]>,
    cols: &mut [f32],
    out: &mut [f32],
) {
    let (k, p) = (g.k(), g.p());
    for i in 0..g.b {
        g.im2col(&x[i * g.c * g.h * g.w..][..g.c * g.h * g.w], cols);
        let dst = &mut out[i * g.o * p..][..g.o * p];
        gemm(dst, p, false, View::new(w, g.o, k), View::new(cols, k, p), 1.0);
        if let Some(bias) = bias {
            for (row, &b) in dst.chunks_exact_mut(p).zip(bias) {
                row.iter_mut().for_each(|v| *v += b);
            }
        }
    }
}

/// Backward of [`Tape::conv2d`] per image i (cols recomputed rather than stored):
/// dW += dY_i colsᵀ; db += Σ_pixels dY_i; dX_i += col2im(Wᵀ dY_i).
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
    let (k, p, img) = (g.k(), g.p(), g.c * g.h * g.w);
    let mut cols = vec![0.0; k * p];
    for i in 0..g.b {
        let dyi = &dy[i * g.o * p..][..g.o * p];
        if let Some(dw) = dw.as_deref_mut() {
            g.im2col(&x[i * img..][..img], &mut cols);
            gemm(dw, k, true, View::new(dyi, g.o, p), View::new(&cols, k, p).t(), 1.0);
        }
        if let Some(db) = db.as_deref_mut() {
            for (d, row) in db.iter_mut().zip(dyi.chunks_exact(p)) {
                *d += row.iter().sum::<f32>();
            }
        }
        if let Some(dx) = dx.as_deref_mut() {
            gemm(&mut cols, p, false, View::new(w, g.o, k).t(), View::new(dyi, g.o, p), 1.0);
            g.col2im_add(&cols, &mut dx[i * img..][..img]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gradcheck::{assert_grads, randn};
    use proptest::prelude::*;

    /// Direct convolution by its definition, the reference for im2col + GEMM.
    fn direct(x: &Tensor, w: &Tensor, b: &[f32], cfg: Conv2dConfig) -> Tensor {
        let g = Geometry::new(x.shape(), w.shape(), cfg).unwrap();
        let mut out = vec![0.0; g.b * g.o * g.ho * g.wo];
        for n in 0..g.b {
            for o in 0..g.o {
                for oi in 0..g.ho {
                    for oj in 0..g.wo {
                        let mut s = b[o];
                        for c in 0..g.c {
                            for ki in 0..g.kh {
                                for kj in 0..g.kw {
                                    let r = (oi * cfg.stride.0 + ki) as isize - cfg.padding.0 as isize;
                                    let q = (oj * cfg.stride.1 + kj) as isize - cfg.padding.1 as isize;
                                    if r >= 0 && q >= 0 && (r as usize) < g.h && (q as usize) < g.w {
                                        s += x.data()[((n * g.c + c) * g.h + r as usize) * g.w + q as usize]
                                            * w.data()[((o * g.c + c) * g.kh + ki) * g.kw + kj];
                                    }
                                }
                            }
                        }
                        out[((n * g.o + o) * g.ho + oi) * g.wo + oj] = s;
                    }
                }
            }
        }
        Tensor::from_vec(&[g.b, g.o, g.ho, g.wo], out).unwrap()
    }

    #[test]
    fn conv2d_gradcheck_with_stride_padding_and_bias() {
        let cfg = Conv2dConfig { stride: (2, 1), padding: (1, 1) };
        let inputs = [randn(&[2, 2, 5, 4], 1), randn(&[3, 2, 3, 2], 2), randn(&[3], 3)];
        assert_grads(&inputs, |t, v| t.conv2d(v[0], v[1], Some(v[2]), cfg));
        let inputs = [randn(&[1, 1, 4, 4], 4), randn(&[2, 1, 2, 2], 5)];
        assert_grads(&inputs, |t, v| t.conv2d(v[0], v[1], None, Conv2dConfig::default()));
    }

    #[test]
    fn hand_derived_conv_gradient() {
        // A 1x1 convolution with weight 2 on one channel is y = 2x: dL/dx = 2, dL/dw = Σ x.
        let mut t = Tape::new();
        let x = t.leaf(Tensor::from_vec(&[1, 1, 2, 2], vec![1., 2., 3., 4.]).unwrap());
        let w = t.leaf(Tensor::from_vec(&[1, 1, 1, 1], vec![2.]).unwrap());
        let y = t.conv2d(x, w, None, Conv2dConfig::default()).unwrap();
        let l = t.sum(y);
        let g = t.backward(l).unwrap();
        assert_eq!(g.wrt(x).unwrap().data(), &[2.; 4]);
        assert_eq!(g.wrt(w).unwrap().data(), &[10.]);
    }

    #[test]
    fn bad_geometry_is_refused() {
        let mut t = Tape::new();
        let x = t.constant(randn(&[1, 2, 3, 3], 1));
        let w = t.constant(randn(&[1, 3, 2, 2], 2));
        assert!(matches!(t.conv2d(x, w, None, Conv2dConfig::default()), Err(NnError::ShapeMismatch { .. })));
        let w = t.constant(randn(&[1, 2, 5, 2], 2));
        assert!(t.conv2d(x, w, None, Conv2dConfig::default()).is_err());
        let w = t.constant(randn(&[1, 2, 2, 2], 2));
        let stride0 = Conv2dConfig { stride: (0, 1), padding: (0, 0) };
        assert!(matches!(t.conv2d(x, w, None, stride0), Err(NnError::Invalid { .. })));
    }

    proptest! {
        #![proptest_config(crate::gradcheck::prop_config(24))]
        #[test]
        fn prop_im2col_gemm_matches_direct(
            c in 1usize..3, o in 1usize..4, h in 3usize..9, w in 3usize..9, kh in 1usize..4, kw in 1usize..4,
            s in 1usize..3, p in 0usize..2, seed in 0u64..1000,
        ) {
            let cfg = Conv2dConfig { stride: (s, s), padding: (p, p) };
            let (x, wt, b) = (randn(&[2, c, h, w], seed), randn(&[o, c, kh, kw], seed + 1), randn(&[o], seed + 2));
            let mut t = Tape::no_grad();
            let (xv, wv, bv) = (t.constant(x.clone()), t.constant(wt.clone()), t.constant(b.clone()));
            let y = t.conv2d(xv, wv, Some(bv), cfg).unwrap();
            let want = direct(&x, &wt, b.data(), cfg);
            prop_assert!(t.value(y).max_abs_diff(&want) < 1e-4);
        }

        #[test]
        fn prop_conv2d_gradcheck(h in 2usize..5, k in 1usize..3, s in 1usize..3, p in 0usize..2, seed in 0u64..1000) {
            let cfg = Conv2dConfig { stride: (s, s), padding: (p, p) };
            let inputs = [randn(&[1, 2, h, h + 1], seed), randn(&[2, 2, k, k], seed + 1), randn(&[2], seed + 2)];
            assert_grads(&inputs, |t, v| t.conv2d(v[0], v[1], Some(v[2]), cfg));
        }
    }
}
