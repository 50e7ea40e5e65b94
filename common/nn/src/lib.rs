//! Neural-network core of MASTAVN: a reverse-mode tape over f32 tensors on faer matrix
//! kernels, the ops the models need, a parameter store, Adam and initialisation.
//!
//! Layers, bottom up: [`Tensor`] (shape + row-major data) → `kernels` (each op's arithmetic
//! over slices: forward and backward, on GEMM and the fast maths, knowing nothing of the
//! tape) → `op` (the recorded operations and [`Var`]) → `backprop` (the rules, reading the
//! graph through one trait) → [`Tape`] (records ops whose inputs need gradients;
//! [`Tape::backward`] applies the rules) → [`ops`] (the forward passes as methods on
//! [`Tape`], one module per concept) → [`ParamStore`] (named parameters, the checkpoint keys)
//! → [`optim`] (Adam, gradient clipping) and [`init`] (orthogonal). [`checkpoint`] saves and
//! loads stores and Adam state as safetensors files; [`bench`](mod@bench) measures the GEMM
//! peak and times closures. [`infer`] runs the same kernels without a tape, on caller-owned
//! buffers (the allocation-free inference path). No module imports one above it.
//!
//! ```
//! use mastavn_nn::{ParamStore, Tape, Tensor};
//! let mut store = ParamStore::new();
//! let w = store.insert("head.w", Tensor::from_vec(&[2, 1], vec![1.0, -2.0]).unwrap()).unwrap();
//! let mut tape = Tape::new();
//! let x = tape.constant(Tensor::from_vec(&[1, 2], vec![3.0, 4.0]).unwrap());
//! let wv = tape.param(&store, w);
//! let y = tape.matmul(x, wv).unwrap();
//! let loss = tape.sum(y);
//! let grads = tape.backward(loss).unwrap();
//! drop(tape);
//! grads.accumulate_into(&mut store);
//! assert_eq!(store.grad(w).data(), &[3.0, 4.0]); // d(x·w)/dw = xᵀ
//! ```

#![warn(missing_docs)]

mod backprop;
pub mod bench;
pub mod checkpoint;
pub mod error;
mod fastmath;
mod gemm;
pub mod gradcheck;
pub mod infer;
pub mod init;
mod kernels;
mod op;
pub mod ops;
pub mod optim;
pub mod params;
pub mod rng;
pub mod shape;
pub mod tape;
pub mod tensor;

pub use checkpoint::CheckpointError;
pub use error::{NnError, Result};
pub use kernels::attention::Mask;
pub use kernels::categorical::{argmax_rows, sample_categorical};
pub use kernels::conv::Conv2dConfig;
pub use ops::attention::attention_naive;
pub use ops::gru::{gru_cell_naive, GruInputs};
pub use params::{ParamId, ParamStore};
pub use rng::{Random, Rng};
pub use shape::{Shape, MAX_RANK};
pub use tape::{Gradients, Tape, Var};
pub use tensor::Tensor;
