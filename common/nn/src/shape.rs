//! Tensor shapes: up to [`MAX_RANK`] dimensions, row-major (the last dimension is
//! contiguous). A *row* of a tensor is one run along its last dimension; `rows()` counts them.

use crate::error::{NnError, Result};

/// Largest supported rank.
pub const MAX_RANK: usize = 4;

/// The dimensions of a tensor; `Copy`, no allocation.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct Shape {
    dims: [usize; MAX_RANK],
    rank: usize,
}

impl Shape {
    /// A shape from its dimensions; fails beyond [`MAX_RANK`] dimensions.
    pub fn new(dims: &[usize]) -> Result<Self> {
        if dims.len() > MAX_RANK {
            return Err(NnError::RankTooLarge(dims.to_vec()));
        }
        let mut d = [1; MAX_RANK];
        d[..dims.len()].copy_from_slice(dims);
        Ok(Shape { dims: d, rank: dims.len() })
    }

    /// The shape of a scalar (rank 0, one element).
    pub fn scalar() -> Self {
        Shape { dims: [1; MAX_RANK], rank: 0 }
    }

    /// The dimensions.
    pub fn dims(&self) -> &[usize] {
        &self.dims[..self.rank]
    }

    /// Number of dimensions.
    pub fn rank(&self) -> usize {
        self.rank
    }

    /// Number of elements (1 for a scalar).
    pub fn numel(&self) -> usize {
        self.dims().iter().product()
    }

    /// Size of the last dimension (1 for a scalar).
    pub fn last(&self) -> usize {
        if self.rank == 0 {
            1
        } else {
            self.dims[self.rank - 1]
        }
    }

    /// Number of rows: the product of all dimensions but the last.
    pub fn rows(&self) -> usize {
        self.numel() / self.last().max(1)
    }

    /// Whether `suffix` equals the trailing dimensions of `self` (the broadcast rule of
    /// `add`/`mul`).
    pub fn ends_with(&self, suffix: &Shape) -> bool {
        self.dims().ends_with(suffix.dims())
    }

    /// The dimensions as an owned vector, for error messages.
    pub fn to_vec(&self) -> Vec<usize> {
        self.dims().to_vec()
    }

    /// Product of the dimensions before `axis`, the size of `axis`, and the product after it.
    pub(crate) fn split_at_axis(&self, axis: usize) -> (usize, usize, usize) {
        let d = self.dims();
        (d[..axis].iter().product(), d[axis], d[axis + 1..].iter().product())
    }
}

impl std::fmt::Debug for Shape {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:?}", self.dims())
    }
}
