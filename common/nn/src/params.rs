//! The parameter store: every trainable tensor of a model under its checkpoint key
//! (a dotted path such as `"encoder.visual.block0.attn.wq"`), each with a gradient buffer of
//! the same shape. Keys keep insertion order, so iteration (and checkpoints) are stable.

use std::collections::HashMap;

use crate::error::{NnError, Result};
use crate::tensor::Tensor;

/// Index of a parameter in its [`ParamStore`]; cheap to copy, valid only for that store.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ParamId(pub(crate) usize);

impl ParamId {
    /// Position in insertion order.
    pub fn index(self) -> usize {
        self.0
    }
}

/// Named parameters and their accumulated gradients.
#[derive(Clone, Debug, Default)]
pub struct ParamStore {
    names: Vec<String>,
    values: Vec<Tensor>,
    grads: Vec<Tensor>,
    by_name: HashMap<String, ParamId>,
}

impl ParamStore {
    /// An empty store.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a parameter under a new name; its gradient starts at zero.
    pub fn insert(&mut self, name: &str, value: Tensor) -> Result<ParamId> {
        if self.by_name.contains_key(name) {
            return Err(NnError::DuplicateParam(name.to_string()));
        }
        let id = ParamId(self.values.len());
        self.names.push(name.to_string());
        self.grads.push(Tensor::zeros_of(value.shape()));
        self.values.push(value);
        self.by_name.insert(name.to_string(), id);
        Ok(id)
    }

    /// The id of a named parameter.
    pub fn id(&self, name: &str) -> Result<ParamId> {
        self.by_name.get(name).copied().ok_or_else(|| NnError::UnknownParam(name.to_string()))
    }

    /// Number of parameters (tensors, not elements).
    pub fn len(&self) -> usize {
        self.values.len()
    }

    /// Whether the store holds no parameter.
    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    /// Total number of scalar elements over all parameters.
    pub fn numel(&self) -> usize {
        self.values.iter().map(Tensor::numel).sum()
    }

    /// All ids, in insertion order.
    pub fn ids(&self) -> impl Iterator<Item = ParamId> {
        (0..self.values.len()).map(ParamId)
    }

    /// The name (checkpoint key) of a parameter.
    pub fn name(&self, id: ParamId) -> &str {
        &self.names[id.0]
    }

    /// The value of a parameter.
    pub fn value(&self, id: ParamId) -> &Tensor {
        &self.values[id.0]
    }

    /// The value, mutable (loading checkpoints, optimiser steps).
    pub fn value_mut(&mut self, id: ParamId) -> &mut Tensor {
        &mut self.values[id.0]
    }

    /// Replaces a value by one of the same shape (checkpoint loading).
    pub fn set_value(&mut self, id: ParamId, value: Tensor) -> Result<()> {
        let old = &self.values[id.0];
        if old.shape() != value.shape() {
            return Err(NnError::ShapeMismatch {
                op: "ParamStore::set_value",
                lhs: old.dims().to_vec(),
                rhs: value.dims().to_vec(),
            });
        }
        self.values[id.0] = value;
        Ok(())
    }

    /// The accumulated gradient of a parameter.
    pub fn grad(&self, id: ParamId) -> &Tensor {
        &self.grads[id.0]
    }

    /// The gradient, mutable (clipping, tests).
    pub fn grad_mut(&mut self, id: ParamId) -> &mut Tensor {
        &mut self.grads[id.0]
    }

    /// Value and gradient together, the value mutable (what an optimiser needs).
    pub fn value_and_grad_mut(&mut self, id: ParamId) -> (&mut Tensor, &Tensor) {
        (&mut self.values[id.0], &self.grads[id.0])
    }

    /// Sets every gradient to zero, keeping the buffers.
    pub fn zero_grad(&mut self) {
        for g in &mut self.grads {
            g.fill_zero();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_unique_and_ordered() {
        let mut s = ParamStore::new();
        let a = s.insert("enc.w", Tensor::zeros(&[2, 3]).unwrap()).unwrap();
        let b = s.insert("enc.b", Tensor::zeros(&[3]).unwrap()).unwrap();
        assert_eq!(s.insert("enc.w", Tensor::scalar(1.0)), Err(NnError::DuplicateParam("enc.w".into())));
        assert_eq!(s.id("enc.b").unwrap(), b);
        assert_eq!(s.ids().collect::<Vec<_>>(), vec![a, b]);
        assert_eq!(s.numel(), 9);
        assert_eq!(s.grad(a).dims(), &[2, 3]);
        assert!(matches!(s.id("nope"), Err(NnError::UnknownParam(_))));
    }
}
