//! Micro-benchmark helpers for `mastavn bench model`: the single-thread GEMM peak of this
//! machine, measured through the same faer wrapper every op of the crate uses, and a timer
//! for arbitrary closures. Numbers, not assertions: never use these in timed tests.
//!
//! FLOP convention: one product of an (m×k) matrix by a (k×n) matrix counts 2·m·k·n
//! floating-point operations (one multiply and one add per term), the convention of BLAS
//! benchmarks and of `examples/bench_ops.rs`.
//!
//! ```
//! let gflops = mastavn_nn::bench::gemm_peak_gflops(64, 64, 64, 0.01);
//! assert!(gflops > 0.0);
//! ```

use std::hint::black_box;
use std::time::{Duration, Instant};

use crate::gemm::lanes::Isa;
use crate::gemm::{deep, faer_gemm, faer_matmul, gemm, small, View};
use crate::kernels::matmul::{linear_into, linear_on_faer};
use crate::tensor::Tensor;

/// Floating-point operations of one (m×k)·(k×n) product: 2·m·k·n.
pub fn gemm_flops(m: usize, k: usize, n: usize) -> f64 {
    2.0 * m as f64 * k as f64 * n as f64
}

/// Single-thread f32 GEMM throughput in GFLOP/s (10⁹ FLOP per second, FLOPs counted as in
/// [`gemm_flops`]) of C = A·B with A (m×k) and B (k×n) row-major, through the crate's faer
/// wrapper with `Par::Seq` (the path dense layers and attention take). Runs a warm-up of
/// about a tenth of `seconds` (at least one product), then products for at least `seconds`
/// of wall time. Zero-sized products return 0.
pub fn gemm_peak_gflops(m: usize, k: usize, n: usize, seconds: f64) -> f64 {
    if m == 0 || k == 0 || n == 0 {
        return 0.0;
    }
    let (a, b) = (operand(m * k, 1), operand(k * n, 5));
    let mut c = vec![0.0f32; m * n];
    let mut product = || {
        gemm(&mut c, n, false, View::new(black_box(&a), m, k), View::new(black_box(&b), k, n), 1.0);
        black_box(&mut c);
    };
    calls_per_second(seconds, &mut product) * gemm_flops(m, k, n) / 1e9
}

/// Deterministic, non-trivial operand values (no denormals, no zeros), varied by `salt`.
fn operand(len: usize, salt: usize) -> Vec<f32> {
    (0..len).map(|i| ((i * 7 + salt) % 13) as f32 / 13.0 - 0.5).collect()
}

/// GFLOP/s of a weight gradient dW += Xᵀ G (X [rows, m], G [rows, n], row-major, as a
/// dense layer's backward forms it) on operands that are not in cache: each call takes
/// the next of as many copies as fit in 64 MB (at least 2, at most 64). Returns (faer on
/// the product as written, the crate's `gemm`, which sums one over 64 rows or more in its own
/// loop or computes it as `(Gᵀ X)ᵀ`; see the `gemm` module).
pub fn weight_gradient_gflops(rows: usize, m: usize, n: usize, seconds: f64) -> (f64, f64) {
    if rows == 0 || m == 0 || n == 0 {
        return (0.0, 0.0);
    }
    let faer = weight_gradient_rate(rows, m, n, seconds, |dw, x, g| faer_gemm(dw, n, true, x, g, 1.0));
    let ours = weight_gradient_rate(rows, m, n, seconds, |dw, x, g| gemm(dw, n, true, x, g, 1.0));
    (faer, ours)
}

/// GFLOP/s of the product of [`weight_gradient_gflops`] on each build of the `gemm`
/// module's deep loop this CPU runs, narrowest first, by name (`"avx2"`, `"avx512"`): the
/// crate's path runs the last. Empty where the loop does not take the product or the CPU
/// has no build of it.
pub fn weight_gradient_builds_gflops(
    rows: usize,
    m: usize,
    n: usize,
    seconds: f64,
) -> Vec<(&'static str, f64)> {
    let isas = Isa::available();
    let probe = vec![0.0f32; rows * m.max(n)];
    let (x, g) = (View::new(&probe[..rows * m], rows, m).t(), View::new(&probe[..rows * n], rows, n));
    if isas.is_empty() || !deep::takes(&x, &g) {
        return Vec::new();
    }
    per_build(|isa| {
        weight_gradient_rate(rows, m, n, seconds, |dw, x, g| {
            deep::try_gemm_on(isa, dw, n, true, x, g, 1.0);
        })
    })
}

/// `rate(build)` for each build of the `gemm` module's loops this CPU runs, narrowest first,
/// by name.
fn per_build(mut rate: impl FnMut(Isa) -> f64) -> Vec<(&'static str, f64)> {
    Isa::available().iter().map(|&isa| (isa.name(), rate(isa))).collect()
}

/// GFLOP/s of `product(dw, x, g)` on the cold operands of [`weight_gradient_gflops`].
fn weight_gradient_rate(
    rows: usize,
    m: usize,
    n: usize,
    seconds: f64,
    mut product: impl FnMut(&mut [f32], View<'_>, View<'_>),
) -> f64 {
    let copies = ((64 << 20) / (4 * rows * (m + n))).clamp(2, 64);
    let xs: Vec<Vec<f32>> = (0..copies).map(|c| operand(rows * m, c)).collect();
    let gs: Vec<Vec<f32>> = (0..copies).map(|c| operand(rows * n, c + 3)).collect();
    let mut dw = vec![0.0f32; m * n];
    let mut c = 0;
    calls_per_second(seconds, || {
        c = (c + 1) % copies;
        product(&mut dw, View::new(&xs[c], rows, m).t(), View::new(&gs[c], rows, n));
        black_box(&mut dw);
    }) * gemm_flops(m, rows, n)
        / 1e9
}

/// GFLOP/s of a dense layer's forward product Y = bias + X·W (X [rows, k], W [k, n]) into
/// an output of rows × n that is not in cache, X not in cache either (each call takes the
/// next of as many copies of both as fit in 128 MB, at least 2): (bias rows that faer
/// accumulates the product onto, the crate's path: `kernels::matmul::linear_into`, which
/// runs the `gemm` module's dense-layer loop where it takes the product, the same bits).
pub fn dense_forward_gflops(rows: usize, k: usize, n: usize, seconds: f64) -> (f64, f64) {
    if rows == 0 || k == 0 || n == 0 {
        return (0.0, 0.0);
    }
    let faer = dense_forward_rate(rows, k, n, seconds, |y, x, w, b| linear_on_faer(x, rows, w, b, y));
    let ours = dense_forward_rate(rows, k, n, seconds, |y, x, w, b| linear_into(x, rows, w, b, y));
    (faer, ours)
}

/// GFLOP/s of `product(y, x, w, bias)` on the cold operands of [`dense_forward_gflops`].
fn dense_forward_rate(
    rows: usize,
    k: usize,
    n: usize,
    seconds: f64,
    mut product: impl FnMut(&mut [f32], &[f32], &Tensor, &[f32]),
) -> f64 {
    let copies = ((128 << 20) / (4 * rows * (k + n))).max(2);
    let xs: Vec<Vec<f32>> = (0..copies).map(|c| operand(rows * k, c)).collect();
    let mut ys: Vec<Vec<f32>> = (0..copies).map(|_| vec![0.0f32; rows * n]).collect();
    let w = Tensor::from_vec(&[k, n], operand(k * n, 5)).expect("a k × n weight");
    let bias = operand(n, 7);
    let mut c = 0;
    calls_per_second(seconds, || {
        c = (c + 1) % copies;
        product(&mut ys[c], black_box(&xs[c]), &w, &bias);
        black_box(&mut ys[c]);
    }) * gemm_flops(rows, k, n)
        / 1e9
}

/// GFLOP/s of one small product dst = a·b (m×k by k×n, row-major, each operand read as
/// stored or, with `a_trans`/`b_trans`, as the transpose of its storage, as attention's
/// per-head products read theirs), in cache, in two turns: faer itself, then the crate's
/// path (for nano-gemm's sizes and up to 32 rows and columns the `gemm` module's own loop,
/// the same bits). Returns (faer, crate). Zero-sized products return zeros.
pub fn small_product_gflops(
    m: usize,
    k: usize,
    n: usize,
    a_trans: bool,
    b_trans: bool,
    seconds: f64,
) -> (f64, f64) {
    if m == 0 || k == 0 || n == 0 {
        return (0.0, 0.0);
    }
    let faer = small_product_rate(m, k, n, a_trans, b_trans, seconds, |c, av, bv| {
        faer_matmul(c, n, false, av, bv, 1.0)
    });
    let ours = small_product_rate(m, k, n, a_trans, b_trans, seconds, |c, av, bv| {
        faer_gemm(c, n, false, av, bv, 1.0)
    });
    (faer, ours)
}

/// GFLOP/s of the product of [`small_product_gflops`] on each build of the `gemm`
/// module's small-product loop this CPU runs, narrowest first, by name (`"avx2"`,
/// `"avx512"`): the crate's path runs the last. Empty where the loop does not take the
/// product (it is faer's) or the CPU has no build of it.
pub fn small_product_builds_gflops(
    m: usize,
    k: usize,
    n: usize,
    a_trans: bool,
    b_trans: bool,
    seconds: f64,
) -> Vec<(&'static str, f64)> {
    let probe = vec![0.0f32; (m * k).max(k * n)];
    let (a, b) = (View::new(&probe[..m * k], m, k), View::new(&probe[..k * n], k, n));
    let mut out = vec![0.0f32; m * n];
    let isas = Isa::available();
    if isas.is_empty() || m == 0 || !small::try_gemm_on(isas[0], &mut out, n, false, a, b, 1.0) {
        return Vec::new();
    }
    per_build(|isa| {
        small_product_rate(m, k, n, a_trans, b_trans, seconds, |c, av, bv| {
            small::try_gemm_on(isa, c, n, false, av, bv, 1.0);
        })
    })
}

/// GFLOP/s of `product(dst, a, b)` on the operands of [`small_product_gflops`].
fn small_product_rate(
    m: usize,
    k: usize,
    n: usize,
    a_trans: bool,
    b_trans: bool,
    seconds: f64,
    mut product: impl FnMut(&mut [f32], View<'_>, View<'_>),
) -> f64 {
    let (a, b) = (operand(m * k, 1), operand(k * n, 5));
    let mut c = vec![0.0f32; m * n];
    fn view(data: &[f32], rows: usize, cols: usize, trans: bool) -> View<'_> {
        let data = black_box(data);
        if trans {
            View::new(data, cols, rows).t()
        } else {
            View::new(data, rows, cols)
        }
    }
    calls_per_second(seconds, || {
        let (av, bv) = (view(&a, m, k, a_trans), view(&b, k, n, b_trans));
        product(&mut c, av, bv);
        black_box(&mut c);
    }) * gemm_flops(m, k, n)
        / 1e9
}

/// Calls `f` repeatedly for at least `seconds` of wall time (after a warm-up of about a
/// tenth of that, and at least one call) and returns calls per second. Wrap inputs and
/// outputs of `f` in [`std::hint::black_box`] so that the work is not optimised away.
pub fn calls_per_second<F: FnMut()>(seconds: f64, mut f: F) -> f64 {
    let budget = Duration::from_secs_f64(seconds.max(0.0));
    let warm = budget / 10;
    let start = Instant::now();
    f();
    while start.elapsed() < warm {
        f();
    }
    let start = Instant::now();
    let mut calls = 0u64;
    loop {
        f();
        calls += 1;
        let elapsed = start.elapsed();
        if elapsed >= budget {
            return calls as f64 / elapsed.as_secs_f64().max(1e-12);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::cell::Cell;

    #[test]
    fn the_timer_runs_for_the_budget_and_counts_calls() {
        let calls = Cell::new(0u32);
        let start = Instant::now();
        let rate = calls_per_second(0.05, || {
            calls.set(calls.get() + 1);
            std::thread::sleep(Duration::from_millis(5));
        });
        let wall = start.elapsed().as_secs_f64();
        assert!(wall >= 0.05, "ran {wall} s");
        // 5 ms per call: at most 200 calls/s, and well above 0.
        assert!(rate > 20.0 && rate <= 200.0, "{rate} calls/s");
        assert!(calls.get() >= 2, "warm-up plus measured calls");
    }

    #[test]
    fn gemm_peak_is_positive_and_finite() {
        let g = gemm_peak_gflops(32, 16, 8, 0.01);
        assert!(g.is_finite() && g > 0.0, "{g}");
        assert_eq!(gemm_peak_gflops(0, 16, 8, 0.01), 0.0);
        assert_eq!(gemm_flops(1024, 256, 256), 134_217_728.0);
    }

    #[test]
    fn small_product_rates_are_positive_for_both_paths() {
        for (at, bt) in [(false, false), (false, true), (true, false)] {
            let (faer, ours) = small_product_gflops(16, 16, 15, at, bt, 0.01);
            assert!(faer.is_finite() && faer > 0.0 && ours.is_finite() && ours > 0.0, "{faer} {ours}");
        }
        assert_eq!(small_product_gflops(16, 0, 15, false, false, 0.01), (0.0, 0.0));
    }

    #[test]
    fn small_product_builds_are_timed_where_the_loop_takes_the_product() {
        let builds = small_product_builds_gflops(16, 16, 15, false, true, 0.01);
        assert_eq!(builds.len(), Isa::available().len());
        for (name, rate) in &builds {
            assert!(rate.is_finite() && *rate > 0.0, "{name}: {rate}");
        }
        // A side past the loop's 32 and a matrix-vector product: faer's, so no builds.
        assert!(small_product_builds_gflops(33, 16, 16, false, false, 0.01).is_empty());
        assert!(small_product_builds_gflops(1, 16, 16, false, false, 0.01).is_empty());
        assert!(small_product_builds_gflops(0, 16, 16, false, false, 0.01).is_empty());
    }

    #[test]
    fn weight_gradient_rates_are_positive_for_both_forms() {
        // 64 rows deep: the wrapper takes the deep loop.
        let (faer, wrapper) = weight_gradient_gflops(64, 400, 4, 0.01);
        assert!(faer.is_finite() && faer > 0.0 && wrapper.is_finite() && wrapper > 0.0, "{faer} {wrapper}");
        assert_eq!(weight_gradient_gflops(0, 400, 4, 0.01), (0.0, 0.0));
    }

    #[test]
    fn weight_gradient_builds_are_timed_where_the_deep_loop_takes_the_product() {
        let builds = weight_gradient_builds_gflops(64, 40, 16, 0.01);
        assert_eq!(builds.len(), Isa::available().len());
        for (name, rate) in &builds {
            assert!(rate.is_finite() && *rate > 0.0, "{name}: {rate}");
        }
        // Too shallow and too wide for the loop: no builds.
        assert!(weight_gradient_builds_gflops(63, 40, 16, 0.01).is_empty());
        assert!(weight_gradient_builds_gflops(64, 40, 257, 0.01).is_empty());
    }
}
