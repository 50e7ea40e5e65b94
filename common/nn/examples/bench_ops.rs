//! Throughput of the kernels that dominate MAST training and inference, against the
//! single-core faer GEMM peak measured in the same run.
//!
//! Run: `cargo run -p mastavn-nn --example bench_ops` (dev profile: dependencies at
//! opt-level 3, this crate at 1; `--release` for the numbers that matter).
//! GFLOP/s counts 2·m·k·n per product.
//!
//! The numbers this prints drift 2–4× between machines and with load: compare builds
//! only within one run of interleaved invocations. Attention at head width 32 is bound by
//! softmax and per-head GEMM overhead, not flops; the broadcast add is bound by allocation
//! and zeroing, not lanes.

use std::time::Instant;

use mastavn_nn::gradcheck::randn;
use mastavn_nn::{attention_naive, Conv2dConfig, Mask, Tape};

fn time<F: FnMut()>(mut f: F) -> f64 {
    f(); // warm-up
    let reps = 5;
    let start = Instant::now();
    for _ in 0..reps {
        f();
    }
    start.elapsed().as_secs_f64() / reps as f64
}

fn main() {
    // Peak: one 1024x256x256 product (tape forward of a constant graph is a single GEMM
    // plus one output allocation).
    let (m, k, n) = (1024, 256, 256);
    let (a, b) = (randn(&[m, k], 1), randn(&[k, n], 2));
    let secs = time(|| {
        let mut t = Tape::no_grad();
        let (av, bv) = (t.constant(a.clone()), t.constant(b.clone()));
        t.matmul(av, bv).unwrap();
    });
    let peak = 2.0 * (m * k * n) as f64 / secs / 1e9;
    println!("matmul fwd {m}x{k}x{n}: {peak:.1} GFLOP/s (reference peak)");

    // Training: dense layer forward + backward (3 GEMMs).
    let secs = time(|| {
        let mut t = Tape::new();
        let (av, bv) = (t.leaf(a.clone()), t.leaf(b.clone()));
        let y = t.matmul(av, bv).unwrap();
        let l = t.sum(y);
        t.backward(l).unwrap();
    });
    let g = 6.0 * (m * k * n) as f64 / secs / 1e9;
    println!("matmul fwd+bwd: {g:.1} GFLOP/s ({:.0}% of peak)", 100.0 * g / peak);

    // Attention: b = 64 sequences of 64 tokens, d = 128, 4 heads, causal mask; then MAST's
    // encoder self-attention as the learner runs it (a minibatch part of 32 steps × 2 agents,
    // 15 audio tokens (smoke), 16 visual or 30 audio (replica), d = 64, 4 heads of 16, no
    // mask), fused only.
    for (bt, tk, d, heads, mask, naive_too) in [
        (64, 64, 128, 4, Mask::causal(64), true),
        (64, 15, 64, 4, Mask::None, false),
        (64, 16, 64, 4, Mask::None, false),
        (64, 30, 64, 4, Mask::None, false),
    ] {
        attention_rows(bt, tk, d, heads, &mask, naive_too);
    }

    // Convolution: 32 depth images 64x64, 1 -> 32 channels 8x8 stride 4, then 32 -> 64 4x4 stride 2.
    let x = randn(&[32, 1, 64, 64], 6);
    let (w1, w2) = (randn(&[32, 1, 8, 8], 7), randn(&[64, 32, 4, 4], 8));
    let (c1, c2) =
        (Conv2dConfig { stride: (4, 4), padding: (0, 0) }, Conv2dConfig { stride: (2, 2), padding: (0, 0) });
    let flops = 2.0 * (32 * 32 * 15 * 15 * 64) as f64 + 2.0 * (32 * 64 * 6 * 6 * 32 * 16) as f64;
    let secs = time(|| {
        let mut t = Tape::new();
        let (xv, w1v, w2v) = (t.constant(x.clone()), t.leaf(w1.clone()), t.leaf(w2.clone()));
        let h = t.conv2d(xv, w1v, None, c1).unwrap();
        let h = t.relu(h);
        let y = t.conv2d(h, w2v, None, c2).unwrap();
        let l = t.sum(y);
        t.backward(l).unwrap();
    });
    println!("conv stack fwd+bwd: {:.1} GFLOP/s (approx. 3x forward flops)", 3.0 * flops / secs / 1e9);

    // Broadcast adds as MAST training runs them: position embeddings [46, 64] and a bias
    // [64] over 64 sequences of 46 tokens, forward and backward (gradients to both sides).
    let x = randn(&[64, 46, 64], 9);
    let (pos, bias) = (randn(&[46, 64], 10), randn(&[64], 11));
    let secs = time(|| {
        for _ in 0..20 {
            let mut t = Tape::new();
            let (xv, pv, bv) = (t.leaf(x.clone()), t.leaf(pos.clone()), t.leaf(bias.clone()));
            let y = t.add(xv, pv).unwrap();
            let y = t.add(y, bv).unwrap();
            let l = t.sum(y);
            t.backward(l).unwrap();
        }
    });
    let bytes = 20.0 * 2.0 * 4.0 * x.numel() as f64;
    println!(
        "broadcast add fwd+bwd [64,46,64] + [46,64] + [64]: {:.2} ms per 20 ({:.1} GB/s of outputs)",
        secs * 1e3,
        bytes / secs / 1e9
    );

    // The encoder's elementwise passes over a minibatch part (32 steps × 2 agents × 16
    // tokens = 1024 rows): GELU on the MLP's hidden layer [1024, 256], LayerNorm on [1024,
    // 64]. Forward alone, and forward + backward of their sum (whose backward hands down a
    // gradient of ones).
    let x = randn(&[1024, 256], 12);
    let (fwd, train) = elementwise_rows(&x, |t, x| t.gelu(x));
    println!("gelu [1024,256]: fwd {:.0} us, fwd+bwd {:.0} us per pass", fwd * 1e6, train * 1e6);
    let x = randn(&[1024, 64], 13);
    let (gain, bias) = (randn(&[64], 14), randn(&[64], 15));
    let (fwd, train) = elementwise_rows(&x, |t, x| {
        let (g, b) = (t.leaf(gain.clone()), t.leaf(bias.clone()));
        t.layer_norm(x, g, b, 1e-5).unwrap()
    });
    println!("layer norm [1024,64]: fwd {:.0} us, fwd+bwd {:.0} us per pass", fwd * 1e6, train * 1e6);
}

/// Seconds per pass of `op` on `x` forward (no gradients) and forward + backward of the
/// output's sum, best of three rounds of 20 passes.
fn elementwise_rows(
    x: &mastavn_nn::Tensor,
    op: impl for<'t> Fn(&mut Tape<'t>, mastavn_nn::Var) -> mastavn_nn::Var,
) -> (f64, f64) {
    let best =
        |f: &dyn Fn()| (0..3).map(|_| time(|| (0..20).for_each(|_| f())) / 20.0).fold(f64::MAX, f64::min);
    let fwd = best(&|| {
        let mut t = Tape::no_grad();
        let xv = t.constant(x.clone());
        op(&mut t, xv);
    });
    let train = best(&|| {
        let mut t = Tape::new();
        let xv = t.leaf(x.clone());
        let y = op(&mut t, xv);
        let l = t.sum(y);
        t.backward(l).unwrap();
    });
    (fwd, train)
}

/// Attention forward and forward + backward throughput at one shape (GFLOP/s of the QKᵀ and
/// PV products), fused and, with `naive_too`, built from primitive ops.
fn attention_rows(bt: usize, tk: usize, d: usize, heads: usize, mask: &Mask, naive_too: bool) {
    let (q, kk, v) = (randn(&[bt, tk, d], 3), randn(&[bt, tk, d], 4), randn(&[bt, tk, d], 5));
    let flops = 4.0 * (bt * tk * tk * d) as f64;
    let kinds: &[(&str, bool)] =
        if naive_too { &[("fused", true), ("naive", false)] } else { &[("fused", true)] };
    for &(name, fused) in kinds {
        let fwd = time(|| {
            let mut t = Tape::no_grad();
            let (qv, kv, vv) = (t.constant(q.clone()), t.constant(kk.clone()), t.constant(v.clone()));
            if fused {
                t.attention(qv, kv, vv, heads, mask).unwrap();
            } else {
                attention_naive(&mut t, qv, kv, vv, heads, mask).unwrap();
            }
        });
        let train = time(|| {
            let mut t = Tape::new();
            let (qv, kv, vv) = (t.leaf(q.clone()), t.leaf(kk.clone()), t.leaf(v.clone()));
            let y = if fused {
                t.attention(qv, kv, vv, heads, mask).unwrap()
            } else {
                attention_naive(&mut t, qv, kv, vv, heads, mask).unwrap()
            };
            let l = t.sum(y);
            t.backward(l).unwrap();
        });
        println!(
            "attention {name} [{bt},{tk},{d}] h{heads}: fwd {:.1} GFLOP/s, fwd+bwd {:.1} GFLOP/s",
            flops / fwd / 1e9,
            3.0 * flops / train / 1e9
        );
    }
}
