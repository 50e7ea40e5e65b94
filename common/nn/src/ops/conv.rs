//! 2-D convolution by im2col + GEMM. Layout NCHW: x [b, c, h, w], weight [o, c, kh, kw],
//! optional bias [o], output [b, o, ho, wo] with ho = (h + 2·pad_h − kh) / stride_h + 1.
//! *im2col* unfolds one image into a [c·kh·kw, ho·wo] matrix whose column p holds the input
//! patch under output pixel p (zeros in the padding), so that the convolution of image i is
//! the product weight [o, c·kh·kw] · cols; *col2im* folds such a matrix back, summing overlaps.
//!
//! Images go in groups ([`Geometry::group`]): a group's im2col matrices sit side by side in
//! one [k, G·p] matrix, so that one product W · cols covers G images. The per-image products
//! of small layers (the AV-Nav encoders' 4×4 and 6×6 outputs) are too thin for the GEMM to
//! reach its speed; a group's are not.

use crate::error::{NnError, Result};
use crate::kernels::conv::*;
use crate::op::Op;
use crate::shape::Shape;
use crate::tape::{Tape, Var};
use crate::tensor::Tensor;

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
        let mut scratch = vec![0.0; g.scratch_len()];
        let mut out = vec![0.0; g.b * g.o * g.p()];
        conv2d_forward(g, xv, wv, b.map(|b| self.value(b).data()), &mut scratch, &mut out);
        let y = Tensor::from_parts(Shape::new(&[g.b, g.o, g.ho, g.wo])?, out);
        let inputs: Vec<Var> = [x, w].into_iter().chain(b).collect();
        Ok(self.push(y, &inputs, || Op::Conv2d { x, w, b, cfg }))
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

    /// A batch that spans several groups (2 + 2 + 1 images here) computes what each image
    /// convolved alone does, in the output and in every gradient (dW and db summed).
    #[test]
    fn grouped_batch_matches_images_one_at_a_time() {
        let cfg = Conv2dConfig { stride: (1, 1), padding: (1, 0) };
        let (b, c, h, w) = (5, 2, 148, 160);
        let (x, wt, bias) = (randn(&[b, c, h, w], 7), randn(&[3, c, 3, 3], 8), randn(&[3], 9));
        let g = Geometry::new(x.shape(), wt.shape(), cfg).unwrap();
        assert_eq!(g.group(), 2, "the geometry must split the batch into groups");
        let dy = randn(&[b, 3, g.ho, g.wo], 10);
        let run = |x: Tensor, dy: Tensor| {
            let mut t = Tape::new();
            let (xv, wv, bv) = (t.leaf(x), t.leaf(wt.clone()), t.leaf(bias.clone()));
            let y = t.conv2d(xv, wv, Some(bv), cfg).unwrap();
            let dy = t.constant(dy);
            let l = t.mul(y, dy).unwrap();
            let l = t.sum(l);
            let grads = t.backward(l).unwrap();
            let d = |v| grads.wrt(v).unwrap().data().to_vec();
            (t.value(y).data().to_vec(), d(xv), d(wv), d(bv))
        };
        let (y, dx, dw, db) = run(x.clone(), dy.clone());
        let (img, out) = (c * h * w, 3 * g.p());
        let (mut y1, mut dx1) = (Vec::new(), Vec::new());
        let (mut dw1, mut db1) = (vec![0.0; dw.len()], vec![0.0; db.len()]);
        for i in 0..b {
            let xi = Tensor::from_vec(&[1, c, h, w], x.data()[i * img..(i + 1) * img].to_vec()).unwrap();
            let dyi =
                Tensor::from_vec(&[1, 3, g.ho, g.wo], dy.data()[i * out..(i + 1) * out].to_vec()).unwrap();
            let (yi, dxi, dwi, dbi) = run(xi, dyi);
            y1.extend(yi);
            dx1.extend(dxi);
            dw1.iter_mut().zip(dwi).for_each(|(a, v)| *a += v);
            db1.iter_mut().zip(dbi).for_each(|(a, v)| *a += v);
        }
        for (what, a, e) in [("y", &y, &y1), ("dx", &dx, &dx1), ("dw", &dw, &dw1), ("db", &db, &db1)] {
            assert_eq!(a.len(), e.len(), "{what}");
            let worst = a.iter().zip(e).map(|(u, v)| (u - v).abs() / (1.0 + v.abs())).fold(0.0, f32::max);
            assert!(worst < 1e-4, "{what}: relative difference {worst}");
        }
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
