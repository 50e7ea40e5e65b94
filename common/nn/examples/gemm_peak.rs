//! Single-thread f32 GEMM peak through the crate's faer wrapper
//! ([`mastavn_nn::bench::gemm_peak_gflops`]), for 1024×256×256 (the bench's reference) and three narrow products, then the
//! weight gradients Xᵀ G of MAST's patch embeddings (audio 598 wide in the smoke config,
//! 338 in the default's, visual 256) and of a 64-wide layer on operands not in cache
//! ([`mastavn_nn::bench::weight_gradient_gflops`]): faer on the product as written
//! against the wrapper's choice, and each build of the deep loop that takes them; then
//! the dense layers' forward products ([`mastavn_nn::bench::dense_forward_gflops`]).
//!
//! Run: `cargo run --release -p mastavn-nn --example gemm_peak [seconds]`.

fn main() {
    let seconds: f64 = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(1.0);
    for (m, k, n) in [(1024, 256, 256), (8192, 64, 64), (128, 64, 192), (64, 64, 64)] {
        let g = mastavn_nn::bench::gemm_peak_gflops(m, k, n, seconds);
        println!("gemm {m}x{k}x{n}: {g:.1} GFLOP/s");
    }
    for (rows, m, n) in [(960, 598, 64), (7680, 338, 64), (1024, 256, 64), (1024, 64, 64), (11776, 64, 64)] {
        let (faer, wrapper) = mastavn_nn::bench::weight_gradient_gflops(rows, m, n, seconds);
        let builds: Vec<String> = mastavn_nn::bench::weight_gradient_builds_gflops(rows, m, n, seconds)
            .iter()
            .map(|(build, g)| format!("{build} {g:.1}"))
            .collect();
        println!(
            "weight gradient X^T G, X {rows}x{m}, G {rows}x{n}, cold: faer as written {faer:.1}, gemm {wrapper:.1} GFLOP/s (its loop's builds: {})",
            builds.join(", ")
        );
    }
    // The encoders' dense layers over one replica learner thread's minibatch part (1,024
    // agent-steps: 30,720 audio and 16,384 visual tokens), the MLP's first layer and a
    // projection: bias rows faer accumulates onto against the crate's path.
    for (rows, k, n) in [(30_720, 64, 256), (30_720, 64, 64), (16_384, 64, 64)] {
        let (faer, ours) = mastavn_nn::bench::dense_forward_gflops(rows, k, n, seconds);
        println!("dense forward bias + X W, X {rows}x{k}, W {k}x{n}, cold: faer onto bias rows {faer:.1}, gemm {ours:.1} GFLOP/s");
    }
    // Attention's per-head products at MAST's encoder sizes (16 visual tokens, 15 or 30
    // audio tokens, heads of 16) and its decoder's (2 agent queries, 62 keys): scores Q Kᵀ,
    // P V, and backward's Pᵀ dO, dO Vᵀ, dS K, dSᵀ Q, each as attention reads its operands.
    for (name, m, k, n, at, bt) in [
        ("Q K^T", 16, 16, 16, false, true),
        ("P V", 16, 16, 16, false, false),
        ("P^T dO", 16, 16, 16, true, false),
        ("dS^T Q", 16, 16, 16, true, false),
        ("Q K^T", 15, 16, 15, false, true),
        ("P V", 15, 15, 16, false, false),
        ("Q K^T", 30, 16, 30, false, true),
        ("P V", 30, 30, 16, false, false),
        ("P^T dO", 30, 30, 16, true, false),
        ("Q K^T", 2, 16, 62, false, true),
        ("P V", 2, 62, 16, false, false),
    ] {
        let (faer, ours) = mastavn_nn::bench::small_product_gflops(m, k, n, at, bt, seconds);
        let builds: Vec<String> = mastavn_nn::bench::small_product_builds_gflops(m, k, n, at, bt, seconds)
            .iter()
            .map(|(build, g)| format!("{build} {g:.1}"))
            .collect();
        println!(
            "small {name} {m}x{k}x{n}: faer {faer:.1}, gemm {ours:.1} GFLOP/s (its loop's builds: {})",
            builds.join(", ")
        );
    }
}
