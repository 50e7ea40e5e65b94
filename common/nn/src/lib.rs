//! Neural-network core of MASTAVN: a reverse-mode tape over f32 tensors on
//! faer matrix kernels. (Being written.)
