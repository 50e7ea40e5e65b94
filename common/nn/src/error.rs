//! The one error type of the crate. Every fallible operation names itself (`op`) so that a
//! shape mismatch deep inside a model reads like "matmul: [4, 3] vs [5, 2]".

use thiserror::Error;

/// Everything that can go wrong when building or differentiating a graph.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum NnError {
    /// Two operands whose shapes do not fit together.
    #[error("{op}: shape mismatch between {lhs:?} and {rhs:?}")]
    ShapeMismatch {
        /// The operation that refused the shapes.
        op: &'static str,
        /// Shape of the first operand.
        lhs: Vec<usize>,
        /// Shape of the second operand (or the expected shape).
        rhs: Vec<usize>,
    },
    /// An operand of the wrong rank.
    #[error("{op}: expected {expected}, got shape {got:?}")]
    Rank {
        /// The operation that refused the operand.
        op: &'static str,
        /// What was expected, in words ("rank 2", "rank >= 1").
        expected: &'static str,
        /// The shape that was given.
        got: Vec<usize>,
    },
    /// A shape with more than [`crate::MAX_RANK`] dimensions.
    #[error("shape {0:?} has more than 4 dimensions")]
    RankTooLarge(Vec<usize>),
    /// A data buffer whose length is not the product of the shape.
    #[error("data of length {len} does not fill shape {shape:?}")]
    DataLength {
        /// The requested shape.
        shape: Vec<usize>,
        /// The length of the buffer given.
        len: usize,
    },
    /// An axis, range or index outside an operand.
    #[error("{op}: {what} out of range for shape {shape:?}")]
    OutOfRange {
        /// The operation that refused the index.
        op: &'static str,
        /// The offending axis, range or index, in words.
        what: String,
        /// The shape it was applied to.
        shape: Vec<usize>,
    },
    /// An argument that is invalid for a reason other than shape.
    #[error("{op}: {msg}")]
    Invalid {
        /// The operation that refused the argument.
        op: &'static str,
        /// Why.
        msg: String,
    },
    /// A parameter name inserted twice into a [`crate::ParamStore`].
    #[error("parameter {0:?} already exists")]
    DuplicateParam(String),
    /// A parameter name that a [`crate::ParamStore`] does not hold.
    #[error("unknown parameter {0:?}")]
    UnknownParam(String),
}

/// Result alias used throughout the crate.
pub type Result<T, E = NnError> = std::result::Result<T, E>;
