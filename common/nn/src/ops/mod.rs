//! Forward passes of the ops, as methods on [`crate::Tape`], grouped by concept, with the
//! fused kernels they share with [`crate::backprop`].

pub mod attention;
pub mod categorical;
pub mod conv;
pub mod elementwise;
pub mod gru;
pub mod layout;
pub mod matmul;
pub mod norm;
pub mod reduce;
pub mod softmax;
