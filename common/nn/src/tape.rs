//! The reverse-mode tape. A *node* is one tensor produced during the forward pass; a
//! [`Var`] names a node. A node *requires grad* when it is a trainable leaf (a parameter or
//! an input marked with [`Tape::leaf`]) or was computed from one; only such nodes record the
//! [`Op`] that made them, so constant sub-graphs (observations, masks) cost no memory for
//! backward. [`Tape::backward`] walks the nodes in reverse, applying the rules in
//! [`crate::backprop`], and returns the gradients of the leaves.

use std::sync::Arc;

use crate::backprop::{self, GradSlots};
use crate::error::{NnError, Result};
use crate::op::{Graph, Op};
use crate::params::{ParamId, ParamStore};
use crate::shape::Shape;
use crate::tensor::Tensor;

pub use crate::op::Var;

enum Value<'a> {
    Owned(Tensor),
    /// Parameters are read from the store in place: no copy per forward pass.
    Param(&'a Tensor),
    /// A constant several tapes read without copying it (inputs computed once for many
    /// forward passes).
    Shared(Arc<Tensor>),
}

struct Node<'a> {
    value: Value<'a>,
    op: Option<Op>,
    requires_grad: bool,
    param: Option<ParamId>,
}

/// A forward computation recorded for differentiation. `'a` is the borrow of the
/// [`ParamStore`] whose parameters the graph reads.
pub struct Tape<'a> {
    nodes: Vec<Node<'a>>,
    recording: bool,
    /// The node of each parameter read so far, by [`ParamId`] index: a parameter read many
    /// times (a recurrent layer unrolled over steps) is one node, so its gradient builds
    /// up in one buffer instead of one zeroed buffer per read summed at the end.
    param_nodes: Vec<Option<Var>>,
}

impl Default for Tape<'_> {
    fn default() -> Self {
        Self::new()
    }
}

impl<'a> Tape<'a> {
    /// A tape that records ops for [`Tape::backward`].
    pub fn new() -> Self {
        Tape { nodes: Vec::new(), recording: true, param_nodes: Vec::new() }
    }

    /// A tape for inference: nothing requires grad, no op is recorded.
    pub fn no_grad() -> Self {
        Tape { nodes: Vec::new(), recording: false, param_nodes: Vec::new() }
    }

    /// Whether this tape records ops.
    pub fn is_recording(&self) -> bool {
        self.recording
    }

    /// Number of nodes so far.
    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    /// Whether no node has been added.
    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

    /// A tensor that needs no gradient (an observation, a mask, a target).
    pub fn constant(&mut self, value: Tensor) -> Var {
        self.push_leaf(Value::Owned(value), false, None)
    }

    /// A constant shared with other tapes (and threads): read in place, not copied.
    pub fn constant_shared(&mut self, value: Arc<Tensor>) -> Var {
        self.push_leaf(Value::Shared(value), false, None)
    }

    /// An input whose gradient [`Tape::backward`] should return (tests, probes).
    pub fn leaf(&mut self, value: Tensor) -> Var {
        let rg = self.recording;
        self.push_leaf(Value::Owned(value), rg, None)
    }

    /// A parameter of `store`, read in place; its gradient goes back to the store through
    /// [`Gradients::accumulate_into`]. Reading the same parameter again returns the same
    /// node.
    pub fn param(&mut self, store: &'a ParamStore, id: ParamId) -> Var {
        let value = store.value(id);
        if let Some(Some(v)) = self.param_nodes.get(id.0) {
            // The same store (the tape could in principle read two).
            if matches!(self.nodes[v.0].value, Value::Param(t) if std::ptr::eq(t, value)) {
                return *v;
            }
        }
        let rg = self.recording;
        let v = self.push_leaf(Value::Param(value), rg, Some(id));
        if self.param_nodes.len() <= id.0 {
            self.param_nodes.resize(id.0 + 1, None);
        }
        self.param_nodes[id.0] = Some(v);
        v
    }

    /// A named parameter of `store`.
    pub fn param_named(&mut self, store: &'a ParamStore, name: &str) -> Result<Var> {
        Ok(self.param(store, store.id(name)?))
    }

    /// A copy of `v` cut from the graph: no gradient flows through it.
    pub fn detach(&mut self, v: Var) -> Var {
        let t = self.value(v).clone();
        self.constant(t)
    }

    /// The tensor of a node.
    pub fn value(&self, v: Var) -> &Tensor {
        match &self.nodes[v.0].value {
            Value::Owned(t) => t,
            Value::Param(t) => t,
            Value::Shared(t) => t,
        }
    }

    /// The shape of a node.
    pub fn shape(&self, v: Var) -> Shape {
        self.value(v).shape()
    }

    /// Whether gradients flow to `v`.
    pub fn requires_grad(&self, v: Var) -> bool {
        self.nodes[v.0].requires_grad
    }

    fn push_leaf(&mut self, value: Value<'a>, requires_grad: bool, param: Option<ParamId>) -> Var {
        self.nodes.push(Node { value, op: None, requires_grad, param });
        Var(self.nodes.len() - 1)
    }

    /// Whether an op on `inputs` would be recorded (so its saved tensors are needed).
    pub(crate) fn would_record(&self, inputs: &[Var]) -> bool {
        self.recording && inputs.iter().any(|v| self.nodes[v.0].requires_grad)
    }

    /// Adds the result of an op. `op` is only built (and its saved tensors only kept) when
    /// one of `inputs` requires grad.
    pub(crate) fn push(&mut self, value: Tensor, inputs: &[Var], op: impl FnOnce() -> Op) -> Var {
        let requires_grad = self.would_record(inputs);
        let op = if requires_grad { Some(op()) } else { None };
        self.nodes.push(Node { value: Value::Owned(value), op, requires_grad, param: None });
        Var(self.nodes.len() - 1)
    }

    /// Reverse-mode differentiation of the one-element node `loss`: d loss / d leaf for
    /// every leaf that requires grad and that `loss` depends on.
    pub fn backward(&self, loss: Var) -> Result<Gradients> {
        let shape = self.shape(loss);
        if shape.numel() != 1 {
            return Err(NnError::Rank {
                op: "backward",
                expected: "a one-element loss",
                got: shape.to_vec(),
            });
        }
        let mut grads: Vec<Option<Tensor>> = (0..=loss.0).map(|_| None).collect();
        if self.nodes[loss.0].requires_grad {
            grads[loss.0] = Some(Tensor::from_parts(shape, vec![1.0]));
        }
        for i in (0..=loss.0).rev() {
            let Some(op) = &self.nodes[i].op else { continue };
            let (lower, upper) = grads.split_at_mut(i);
            // Intermediate gradients are dropped as soon as they are propagated.
            let Some(g) = upper[0].take() else { continue };
            backprop::backward(self, op, Var(i), g, &mut GradSlots::new(self, lower));
        }
        let params = (0..=loss.0).filter_map(|i| self.nodes[i].param.map(|p| (p, i))).collect();
        Ok(Gradients { grads, params })
    }
}

impl Graph for Tape<'_> {
    fn value(&self, v: Var) -> &Tensor {
        Tape::value(self, v)
    }

    fn requires_grad(&self, v: Var) -> bool {
        Tape::requires_grad(self, v)
    }
}

/// The result of [`Tape::backward`]: gradients of the leaves.
#[derive(Debug)]
pub struct Gradients {
    grads: Vec<Option<Tensor>>,
    params: Vec<(ParamId, usize)>,
}

impl Gradients {
    /// d loss / d `v` for a leaf `v`; `None` if `v` is not a leaf that requires grad or the
    /// loss does not depend on it.
    pub fn wrt(&self, v: Var) -> Option<&Tensor> {
        self.grads.get(v.0).and_then(Option::as_ref)
    }

    /// Adds the parameter gradients into `store`'s gradient buffers (which accumulate until
    /// [`ParamStore::zero_grad`]). `store` must be the store the tape read.
    pub fn accumulate_into(&self, store: &mut ParamStore) {
        for &(id, node) in &self.params {
            if let Some(g) = &self.grads[node] {
                let dst = store.grad_mut(id);
                assert_eq!(dst.shape(), g.shape(), "gradient of {id:?} does not fit its store");
                for (d, s) in dst.data_mut().iter_mut().zip(g.data()) {
                    *d += s;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(v: &[f32]) -> Tensor {
        Tensor::from_vec(&[v.len()], v.to_vec()).unwrap()
    }

    #[test]
    fn fan_out_accumulates_gradients() {
        // L = Σ (x⊙x + 3x): dL/dx = 2x + 3.
        let mut tape = Tape::new();
        let x = tape.leaf(t(&[1.0, -1.0]));
        let sq = tape.mul(x, x).unwrap();
        let lin = tape.scale(x, 3.0);
        let s = tape.add(sq, lin).unwrap();
        let l = tape.sum(s);
        let g = tape.backward(l).unwrap();
        assert_eq!(g.wrt(x).unwrap().data(), &[5.0, 1.0]);
    }

    /// The rules that make an input's fresh gradient buffer out of the upstream gradient
    /// (unary functions, add, sub, mul, reshape) give the values that adding onto an
    /// existing buffer gives: the same op once with x's buffer fresh, once with x read
    /// again later (x ⊙ 0 in the loss), so that x's buffer exists when the op's rule runs.
    #[test]
    fn gradients_built_from_the_upstream_buffer_equal_those_added_onto_zeros() {
        type Op = fn(&mut Tape<'_>, Var, Var) -> Var;
        let ops: [(&str, Op); 9] = [
            ("gelu", |t, x, _| t.gelu(x)),
            ("tanh", |t, x, _| t.tanh(x)),
            ("relu", |t, x, _| t.relu(x)),
            ("sigmoid", |t, x, _| t.sigmoid(x)),
            ("exp", |t, x, _| t.exp(x)),
            ("add", |t, x, b| t.add(x, b).unwrap()),
            ("sub", |t, x, b| t.sub(x, b).unwrap()),
            ("mul", |t, x, b| t.mul(x, b).unwrap()),
            ("reshape", |t, x, _| t.reshape(x, &[3, 2]).unwrap()),
        ];
        let xs = [0.7, -1.3, 0.0, 2.2, -0.4, 1.1];
        let bs = [0.5, -2.0];
        let ws = [1.5, -0.25, 3.0, 0.75, -1.0, 2.0];
        for (name, op) in ops {
            let grads = |read_again: bool| {
                let mut tape = Tape::new();
                let x = tape.leaf(Tensor::from_vec(&[3, 2], xs.to_vec()).unwrap());
                let b = tape.leaf(t(&bs));
                let y = op(&mut tape, x, b);
                let w = tape.constant(Tensor::from_vec(tape.shape(y).dims(), ws.to_vec()).unwrap());
                let wy = tape.mul(y, w).unwrap();
                let mut l = tape.sum(wy);
                if read_again {
                    let zero = tape.constant(Tensor::zeros(&[3, 2]).unwrap());
                    let z = tape.mul(x, zero).unwrap();
                    let z = tape.sum(z);
                    l = tape.add(l, z).unwrap();
                }
                let g = tape.backward(l).unwrap();
                let b_grad = g.wrt(b).map(|t| t.data().to_vec());
                (g.wrt(x).unwrap().data().to_vec(), b_grad)
            };
            let (fresh, added) = (grads(false), grads(true));
            assert_eq!(fresh, added, "{name}");
            assert!(fresh.0.iter().any(|&v| v != 0.0), "{name}: a gradient flows");
        }
    }

    #[test]
    fn shared_constants_are_read_in_place_and_take_no_gradient() {
        // L = Σ (x ⊙ c) on two tapes reading one shared c: dL/dx = c, and c is not copied.
        let c = Arc::new(t(&[2.0, -3.0]));
        for x0 in [1.0, 5.0] {
            let mut tape = Tape::new();
            let x = tape.leaf(t(&[x0, x0]));
            let cv = tape.constant_shared(Arc::clone(&c));
            assert!(std::ptr::eq(tape.value(cv).data().as_ptr(), c.data().as_ptr()));
            assert!(!tape.requires_grad(cv));
            let y = tape.mul(x, cv).unwrap();
            let l = tape.sum(y);
            assert_eq!(tape.value(l).data(), &[-x0]);
            let g = tape.backward(l).unwrap();
            assert_eq!(g.wrt(x).unwrap().data(), &[2.0, -3.0]);
            assert!(g.wrt(cv).is_none());
        }
        assert_eq!(Arc::strong_count(&c), 1, "the tapes let go of it");
    }

    #[test]
    fn parameter_gradients_accumulate_until_zero_grad() {
        let mut store = ParamStore::new();
        let w = store.insert("w", t(&[2.0])).unwrap();
        for _ in 0..2 {
            let mut tape = Tape::new();
            let wv = tape.param(&store, w);
            // d/dw w² = 2w = 4
            let sq = tape.mul(wv, wv).unwrap();
            let l = tape.sum(sq);
            let g = tape.backward(l).unwrap();
            drop(tape);
            g.accumulate_into(&mut store);
        }
        assert_eq!(store.grad(w).data(), &[8.0]);
        store.zero_grad();
        assert_eq!(store.grad(w).data(), &[0.0]);
    }

    #[test]
    fn a_parameter_read_twice_is_one_node_with_the_summed_gradient() {
        let mut store = ParamStore::new();
        let w = store.insert("w", t(&[3.0, -1.0])).unwrap();
        let mut tape = Tape::new();
        let (w1, w2) = (tape.param(&store, w), tape.param(&store, w));
        assert_eq!(w1, w2);
        // L = Σ (2w) + Σ (w ⊙ w): dL/dw = 2 + 2w.
        let a = tape.scale(w1, 2.0);
        let b = tape.mul(w2, w2).unwrap();
        let (sa, sb) = (tape.sum(a), tape.sum(b));
        let l = tape.add(sa, sb).unwrap();
        let g = tape.backward(l).unwrap();
        assert_eq!(g.wrt(w1).unwrap().data(), &[8.0, 0.0]);
        drop(tape);
        g.accumulate_into(&mut store);
        assert_eq!(store.grad(w).data(), &[8.0, 0.0]);

        // The same id in another store is another parameter.
        let mut other = ParamStore::new();
        let w_other = other.insert("w", t(&[3.0, -1.0])).unwrap();
        let mut tape = Tape::new();
        let (a, b) = (tape.param(&store, w), tape.param(&other, w_other));
        assert_ne!(a, b);
    }

    #[test]
    fn no_grad_tape_and_detach_record_nothing() {
        let store = {
            let mut s = ParamStore::new();
            s.insert("w", t(&[1.0])).unwrap();
            s
        };
        let mut tape = Tape::no_grad();
        let w = tape.param_named(&store, "w").unwrap();
        let y = tape.exp(w);
        assert!(!tape.requires_grad(y));
        assert!(tape.backward(y).unwrap().wrt(w).is_none());

        let mut tape = Tape::new();
        let x = tape.leaf(t(&[1.0]));
        let d = tape.detach(x);
        let y = tape.mul(x, d).unwrap();
        let g = tape.backward(y).unwrap();
        // y = x · stop(x): dy/dx = stop(x) = 1, not 2x.
        assert_eq!(g.wrt(x).unwrap().data(), &[1.0]);
    }

    #[test]
    fn backward_needs_a_one_element_loss() {
        let mut tape = Tape::new();
        let x = tape.leaf(t(&[1.0, 2.0]));
        assert!(matches!(tape.backward(x), Err(NnError::Rank { op: "backward", .. })));
    }
}
