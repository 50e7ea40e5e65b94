//! Single-thread f32 GEMM peak through the crate's faer wrapper
//! ([`mastavn_nn::bench::gemm_peak_gflops`]), for the shapes NOTES.md quotes, then the
//! weight gradients Xᵀ G of the default model's patch embeddings (audio 598 wide, visual
//! 256) and of a 64-wide layer on operands not in cache
//! ([`mastavn_nn::bench::weight_gradient_gflops`]): faer on the product as written
//! against the wrapper's choice.
//!
//! Run: `cargo run --release -p mastavn-nn --example gemm_peak [seconds]`.

fn main() {
    let seconds: f64 = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(1.0);
    for (m, k, n) in [(1024, 256, 256), (8192, 64, 64), (128, 64, 192), (64, 64, 64)] {
        let g = mastavn_nn::bench::gemm_peak_gflops(m, k, n, seconds);
        println!("gemm {m}x{k}x{n}: {g:.1} GFLOP/s");
    }
    for (rows, m, n) in [(960, 598, 64), (1024, 256, 64), (1024, 64, 64)] {
        let (faer, wrapper) = mastavn_nn::bench::weight_gradient_gflops(rows, m, n, seconds);
        println!("weight gradient X^T G, X {rows}x{m}, G {rows}x{n}, cold: faer as written {faer:.1}, gemm {wrapper:.1} GFLOP/s");
    }
}
