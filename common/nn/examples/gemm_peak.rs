//! Single-thread f32 GEMM peak through the crate's faer wrapper
//! ([`mastavn_nn::bench::gemm_peak_gflops`]), for the shapes NOTES.md quotes.
//!
//! Run: `cargo run --release -p mastavn-nn --example gemm_peak [seconds]`.

fn main() {
    let seconds: f64 = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(1.0);
    for (m, k, n) in [(1024, 256, 256), (8192, 64, 64), (128, 64, 192), (64, 64, 64)] {
        let g = mastavn_nn::bench::gemm_peak_gflops(m, k, n, seconds);
        println!("gemm {m}x{k}x{n}: {g:.1} GFLOP/s");
    }
}
