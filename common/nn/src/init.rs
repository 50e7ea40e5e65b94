//! Parameter initialisation. *Orthogonal* initialisation (Saxe et al. 2014, the PPO
//! default) draws a seeded Gaussian matrix and orthonormalises it; for a tensor of shape
//! [d0, d1, ..] the matrix is [d0, d1·d2·..] (as PyTorch's `orthogonal_`), with orthonormal
//! rows if d0 ≤ rest, orthonormal columns otherwise, all scaled by `gain`.

use crate::error::Result;
use crate::rng::{Random, Rng};
use crate::tensor::Tensor;

/// An orthogonal tensor of shape `dims` (rank ≥ 1), deterministic for a given `rng` state.
pub fn orthogonal(dims: &[usize], gain: f32, rng: &mut Rng) -> Result<Tensor> {
    let rows = dims.first().copied().unwrap_or(1);
    let cols: usize = dims.iter().skip(1).product();
    let (tall, thin) = (rows.max(cols), rows.min(cols));
    // Columns of a [tall, thin] Gaussian matrix, orthonormalised by modified Gram–Schmidt
    // in f64, twice over ("twice is enough", Giraud et al. 2005). The R factor's diagonal is
    // the positive norm, so this Q is the sign-fixed QR factor PyTorch uses.
    let mut q: Vec<Vec<f64>> = (0..thin).map(|_| (0..tall).map(|_| rng.normal()).collect()).collect();
    for j in 0..thin {
        let (done, rest) = q.split_at_mut(j);
        let v = &mut rest[0];
        for _ in 0..2 {
            for u in done.iter() {
                let dot: f64 = u.iter().zip(v.iter()).map(|(a, b)| a * b).sum();
                v.iter_mut().zip(u).for_each(|(x, a)| *x -= dot * a);
            }
        }
        let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        v.iter_mut().for_each(|x| *x /= norm);
    }
    let mut data = vec![0.0f32; rows * cols];
    for r in 0..rows {
        for c in 0..cols {
            // q[j][i] is element (i, j) of the [tall, thin] factor.
            let x = if rows >= cols { q[c][r] } else { q[r][c] };
            data[r * cols + c] = gain * x as f32;
        }
    }
    Tensor::from_vec(dims, data)
}

/// A tensor of N(0, std²) values.
pub fn normal(dims: &[usize], std: f32, rng: &mut Rng) -> Result<Tensor> {
    let n: usize = dims.iter().product();
    Tensor::from_vec(dims, (0..n).map(|_| std * rng.normal() as f32).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Max |M Mᵀ − gain² I| over the rows (`by_rows`) or columns of a [r, c] matrix.
    fn gram_error(t: &Tensor, gain: f32, by_rows: bool) -> f32 {
        let (r, c) = (t.dims()[0], t.numel() / t.dims()[0]);
        let d = t.data();
        let at = |i: usize, j: usize| if by_rows { d[i * c + j] } else { d[j * c + i] };
        let (n, len) = if by_rows { (r, c) } else { (c, r) };
        let mut worst = 0.0f32;
        for i in 0..n {
            for j in 0..n {
                let dot: f32 = (0..len).map(|k| at(i, k) * at(j, k)).sum();
                let want = if i == j { gain * gain } else { 0.0 };
                worst = worst.max((dot - want).abs());
            }
        }
        worst
    }

    #[test]
    fn orthogonal_rows_or_columns_are_orthonormal_times_gain() {
        let g = 2f32.sqrt();
        let wide = orthogonal(&[3, 8], g, &mut Rng::new(1)).unwrap();
        assert!(gram_error(&wide, g, true) < 1e-5);
        let tall = orthogonal(&[8, 3], g, &mut Rng::new(1)).unwrap();
        assert!(gram_error(&tall, g, false) < 1e-5);
        let conv = orthogonal(&[4, 2, 3, 3], 1.0, &mut Rng::new(2)).unwrap();
        assert!(gram_error(&conv, 1.0, true) < 1e-5);
        let square = orthogonal(&[16, 16], 0.01, &mut Rng::new(3)).unwrap();
        assert!(gram_error(&square, 0.01, true) < 1e-7 && gram_error(&square, 0.01, false) < 1e-7);
    }

    #[test]
    fn orthogonal_is_deterministic_for_a_seed() {
        let a = orthogonal(&[5, 7], 1.0, &mut Rng::new(42)).unwrap();
        let b = orthogonal(&[5, 7], 1.0, &mut Rng::new(42)).unwrap();
        let c = orthogonal(&[5, 7], 1.0, &mut Rng::new(43)).unwrap();
        assert_eq!(a, b);
        assert_ne!(a, c);
    }
}
