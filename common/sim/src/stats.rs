//! Small statistics for the diagnostics that read what observations carry
//! (`mastavn scenes cue`, `mastavn scenes probe`): Pearson correlation and
//! ridge regression by Cholesky.

/// Pearson correlation of `x` and `y` (0 when either is constant).
pub fn correlation(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len() as f64;
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (a, b) in x.iter().zip(y) {
        sxy += (a - mx) * (b - my);
        sxx += (a - mx) * (a - mx);
        syy += (b - my) * (b - my);
    }
    sxy / (sxx * syy).sqrt().max(1e-300)
}

/// Solves `a x = b` in place for a symmetric positive definite `a`
/// (`n × n`, row-major, overwritten by its Cholesky factor) and every
/// right-hand side in `bs`.
fn solve_spd(a: &mut [f64], bs: &mut [Vec<f64>], n: usize) {
    for j in 0..n {
        let d = (a[j * n + j] - (0..j).map(|k| a[j * n + k] * a[j * n + k]).sum::<f64>()).sqrt();
        a[j * n + j] = d;
        for i in j + 1..n {
            let s = a[i * n + j] - (0..j).map(|k| a[i * n + k] * a[j * n + k]).sum::<f64>();
            a[i * n + j] = s / d;
        }
    }
    for b in bs {
        for i in 0..n {
            b[i] = (b[i] - (0..i).map(|k| a[i * n + k] * b[k]).sum::<f64>()) / a[i * n + i];
        }
        for i in (0..n).rev() {
            b[i] = (b[i] - (i + 1..n).map(|k| a[k * n + i] * b[k]).sum::<f64>()) / a[i * n + i];
        }
    }
}

/// Ridge regression of each target in `ys` (one value per row of `x`) on
/// the rows of `x`, penalty `lambda` on the weights and none on the bias:
/// per target, the weights with the bias last.
pub fn ridge(x: &[&[f32]], ys: &[&[f64]], lambda: f64) -> Vec<Vec<f64>> {
    let d = x.first().map_or(0, |r| r.len()) + 1;
    let mut a = vec![0.0f64; d * d];
    let mut bs = vec![vec![0.0f64; d]; ys.len()];
    let mut f = vec![0.0f64; d];
    for (r, row) in x.iter().enumerate() {
        for (fi, &v) in f.iter_mut().zip(row.iter()) {
            *fi = f64::from(v);
        }
        f[d - 1] = 1.0;
        for i in 0..d {
            for j in 0..d {
                a[i * d + j] += f[i] * f[j];
            }
        }
        for (b, y) in bs.iter_mut().zip(ys) {
            for i in 0..d {
                b[i] += f[i] * y[r];
            }
        }
    }
    for i in 0..d - 1 {
        a[i * d + i] += lambda;
    }
    a[d * d - 1] += 1e-9;
    solve_spd(&mut a, &mut bs, d);
    bs
}

/// `w · row + bias` for weights from [`ridge`].
pub fn predict(w: &[f64], row: &[f32]) -> f64 {
    w[w.len() - 1] + row.iter().zip(w).map(|(&v, &k)| f64::from(v) * k).sum::<f64>()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_spd_solver_solves() {
        // [[4, 2], [2, 3]] x = [2, 1]  →  x = [0.5, 0].
        let mut a = vec![4.0, 2.0, 2.0, 3.0];
        let mut b = vec![vec![2.0, 1.0]];
        solve_spd(&mut a, &mut b, 2);
        assert!((b[0][0] - 0.5).abs() < 1e-12 && b[0][1].abs() < 1e-12, "{b:?}");
    }

    #[test]
    fn ridge_recovers_linear_maps() {
        let rows: Vec<Vec<f32>> = (0..50).map(|i| vec![i as f32 * 0.1, ((i * 7) % 11) as f32]).collect();
        let y1: Vec<f64> = rows.iter().map(|r| 2.0 * f64::from(r[0]) - 0.5 * f64::from(r[1]) + 3.0).collect();
        let y2: Vec<f64> = rows.iter().map(|r| f64::from(r[1])).collect();
        let x: Vec<&[f32]> = rows.iter().map(Vec::as_slice).collect();
        let w = ridge(&x, &[&y1, &y2], 1e-9);
        assert!(
            (w[0][0] - 2.0).abs() < 1e-5 && (w[0][1] + 0.5).abs() < 1e-5 && (w[0][2] - 3.0).abs() < 1e-4,
            "{w:?}"
        );
        assert!((predict(&w[1], &rows[7]) - y2[7]).abs() < 1e-6);
        assert!((correlation(&y2, &y2) - 1.0).abs() < 1e-12);
        assert!((correlation(&y2, &y2.iter().map(|v| -v).collect::<Vec<_>>()) + 1.0).abs() < 1e-12);
    }
}
