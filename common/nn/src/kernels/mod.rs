//! The ops' arithmetic as plain functions over slices and tensors, one module per concept:
//! what both the tape's forward passes ([`crate::ops`]), its backward rules
//! ([`crate::backprop`]) and the tape-free inference path ([`crate::infer`]) compute.
//! Kernels know nothing of the tape: they depend on tensors, shapes, GEMM and the fast
//! maths only.

pub mod attention;

pub mod categorical;

pub mod conv;

pub mod elementwise;

pub mod gru;

pub mod layout;

pub mod matmul;

pub mod norm;

pub mod softmax;
