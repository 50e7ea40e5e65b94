//! Forward passes of the ops, as methods on [`crate::Tape`] that record them, grouped by
//! concept; their arithmetic is in the crate's `kernels` module, shared with the backward rules.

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
