//! Every backward rule, in one place. For a node y = op(inputs) with upstream gradient
//! g = ∂L/∂y, each arm adds ∂L/∂input into the input's buffer (only for inputs that require
//! grad). The fused ops' kernels are in [`crate::kernels`], shared with the forward passes.

use crate::fastmath;
use crate::gemm::{gemm, View};
use crate::kernels::attention::{self, Dims, Mask};
use crate::kernels::conv::{conv2d_backward, Geometry};
use crate::kernels::gru::{gru_backward, GruGrads};
use crate::kernels::layout::transpose_last2_into;
use crate::kernels::matmul::batch_dims;
use crate::kernels::norm::layer_norm_backward;
use crate::kernels::softmax::log_softmax_row;
use crate::op::{Graph, Op, Unary, Var};
use crate::tensor::Tensor;

impl Unary {
    /// dy/dx given x and y = f(x).
    fn deriv(self, x: f32, y: f32) -> f32 {
        match self {
            // 1 where x > 0 (0 at the kink).
            Unary::Relu => (x > 0.0) as u8 as f32,
            // y = ½x(1 + t), t = tanh(u), u = c(x + a x³):
            // y' = ½(1 + t) + ½x(1 − t²) c (1 + 3a x²) (computed through σ(2u) = ½(1 + t)).
            Unary::Gelu => fastmath::gelu_deriv(x),
            // tanh' = 1 − y².
            Unary::Tanh => 1.0 - y * y,
            // σ' = y (1 − y).
            Unary::Sigmoid => y * (1.0 - y),
            // (eˣ)' = y.
            Unary::Exp => y,
            // (ln x)' = 1/x.
            Unary::Log => 1.0 / x,
            // 1 strictly inside [lo, hi], 0 where clamped.
            Unary::Clamp(lo, hi) => (x > lo && x < hi) as u8 as f32,
            // (s x + c)' = s.
            Unary::Affine(s, _) => s,
        }
    }
}

impl Unary {
    /// dx += g ⊙ f'(x, y), with the match hoisted out of the loop so that each arm's loop
    /// vectorises (GELU's through [`fastmath`], in its AVX2 build).
    fn accumulate_grad(self, dx: &mut [f32], g: &[f32], x: &[f32], y: &[f32]) {
        match self {
            Unary::Gelu => fastmath::accumulate_in_place(dx, g, x, y, |g, x, _| g * fastmath::gelu_deriv(x)),
            f => {
                for (((d, &g), &x), &y) in dx.iter_mut().zip(g).zip(x).zip(y) {
                    *d += g * f.deriv(x, y);
                }
            }
        }
    }

    /// g ← g ⊙ f'(x, y) in place: [`Unary::accumulate_grad`]'s terms, for a buffer made
    /// of the upstream gradient.
    fn grad_in_place(self, g: &mut [f32], x: &[f32], y: &[f32]) {
        match self {
            Unary::Gelu => fastmath::transform_in_place(g, x, y, |g, x, _| g * fastmath::gelu_deriv(x)),
            f => {
                for ((g, &x), &y) in g.iter_mut().zip(x).zip(y) {
                    *g *= f.deriv(x, y);
                }
            }
        }
    }
}

/// Adds `scale · Σ_reps g` (g viewed as [reps, dst.len()]) into `dst`: the adjoint of
/// suffix broadcasting.
fn add_reduced(dst: &mut [f32], g: &[f32], scale: f32) {
    for chunk in g.chunks_exact(dst.len().max(1)) {
        dst.iter_mut().zip(chunk).for_each(|(d, v)| *d += scale * v);
    }
}

/// `dst += Σ_broadcast g ⊙ a`: the product rule's gradient for an operand of `dst.len()`
/// elements broadcast over `a`'s rows, row after row (per row slices, not an index modulo
/// the row length per element).
fn add_reduced_product(dst: &mut [f32], g: &[f32], a: &[f32]) {
    let n = dst.len().max(1);
    for (gr, ar) in g.chunks_exact(n).zip(a.chunks_exact(n)) {
        dst.iter_mut().zip(gr).zip(ar).for_each(|((d, &gi), &ai)| *d += gi * ai);
    }
}

/// Propagates `g` = ∂L/∂`out` through `op` into `slots`. Where an input's gradient is g
/// itself or g transformed elementwise and its buffer does not exist yet, g's buffer
/// becomes that gradient ([`GradSlots::is_fresh`]): no zeroed buffer, no extra pass, and
/// the same values as adding onto zeros (up to the sign of a zero, which no parameter
/// update can see).
pub(crate) fn backward<G: Graph + ?Sized>(
    t: &G,
    op: &Op,
    out: Var,
    mut g: Tensor,
    slots: &mut GradSlots<'_, G>,
) {
    let val = |v: Var| t.value(v).data();
    // Rules that can take g whole: g is handed on instead of being read.
    match op {
        // dx = g ⊙ f'(x, y)
        Op::Unary { x, f } if slots.is_fresh(*x) => {
            f.grad_in_place(g.data_mut(), val(*x), val(out));
            return slots.give(*x, Some(g));
        }
        // da = g (a has the output's shape); db = Σ_broadcast g (negated for sub).
        Op::Add { a, b } | Op::Sub { a, b } if slots.is_fresh(*a) => {
            let sign = if matches!(op, Op::Sub { .. }) { -1.0 } else { 1.0 };
            if let Some(db) = slots.get(*b) {
                add_reduced(db.data_mut(), g.data(), sign);
            }
            return slots.give(*a, Some(g));
        }
        // da = g ⊙ b; db = Σ_broadcast g ⊙ a (read first: g becomes da).
        Op::Mul { a, b } if slots.is_fresh(*a) => {
            let (av, bv) = (val(*a), val(*b));
            if let Some(db) = slots.get(*b) {
                add_reduced_product(db.data_mut(), g.data(), av);
            }
            for gr in g.data_mut().chunks_exact_mut(bv.len().max(1)) {
                gr.iter_mut().zip(bv).for_each(|(gi, &bi)| *gi *= bi);
            }
            return slots.give(*a, Some(g));
        }
        // Same elements: dx = g.
        Op::Reshape { x } if slots.is_fresh(*x) => {
            let g = g.reshape(t.shape(*x).dims()).expect("a reshape keeps the element count");
            return slots.give(*x, Some(g));
        }
        _ => {}
    }
    let g = &g;
    let gv = g.data();
    match op {
        // dx = g ⊙ f'(x, y)
        Op::Unary { x, f } => {
            if let Some(dx) = slots.get(*x) {
                f.accumulate_grad(dx.data_mut(), gv, val(*x), val(out));
            }
        }
        // da = g; db = Σ_broadcast g  (negated for sub)
        Op::Add { a, b } | Op::Sub { a, b } => {
            let sign = if matches!(op, Op::Sub { .. }) { -1.0 } else { 1.0 };
            if let Some(da) = slots.get(*a) {
                add_reduced(da.data_mut(), gv, 1.0);
            }
            if let Some(db) = slots.get(*b) {
                add_reduced(db.data_mut(), gv, sign);
            }
        }
        // da = g ⊙ b; db = Σ_broadcast g ⊙ a
        Op::Mul { a, b } => {
            let (av, bv) = (val(*a), val(*b));
            if let Some(da) = slots.get(*a) {
                let rows =
                    da.data_mut().chunks_exact_mut(bv.len().max(1)).zip(gv.chunks_exact(bv.len().max(1)));
                for (dr, gr) in rows {
                    dr.iter_mut().zip(gr).zip(bv).for_each(|((d, &gi), &bi)| *d += gi * bi);
                }
            }
            if let Some(db) = slots.get(*b) {
                add_reduced_product(db.data_mut(), gv, av);
            }
        }
        // The selected operand takes g (a on ties).
        Op::Minimum { a, b } | Op::Maximum { a, b } => {
            let is_min = matches!(op, Op::Minimum { .. });
            let (av, bv) = (val(*a), val(*b));
            let pick_a = |i: usize| if is_min { av[i] <= bv[i] } else { av[i] >= bv[i] };
            if let Some(da) = slots.get(*a) {
                da.data_mut()
                    .iter_mut()
                    .enumerate()
                    .filter(|(i, _)| pick_a(*i))
                    .for_each(|(i, d)| *d += gv[i]);
            }
            if let Some(db) = slots.get(*b) {
                db.data_mut()
                    .iter_mut()
                    .enumerate()
                    .filter(|(i, _)| !pick_a(*i))
                    .for_each(|(i, d)| *d += gv[i]);
            }
        }
        // Y = A B: dA = G Bᵀ, dB = Aᵀ G (A viewed as [rows, k]).
        Op::MatMul { a, b } => {
            let sa = t.shape(*a);
            let (m, k, n) = (sa.rows(), sa.last(), t.shape(*b).dims()[1]);
            let gm = View::new(gv, m, n);
            if let Some(da) = slots.get(*a) {
                gemm(da.data_mut(), k, true, gm, View::new(val(*b), k, n).t(), 1.0);
            }
            if let Some(db) = slots.get(*b) {
                gemm(db.data_mut(), n, true, View::new(val(*a), m, k).t(), gm, 1.0);
            }
        }
        // dX = G Wᵀ, dW = Xᵀ G, db = Σ_rows G.
        Op::Linear { x, w, b } => {
            let sx = t.shape(*x);
            let (m, k, n) = (sx.rows(), sx.last(), t.shape(*w).dims()[1]);
            let gm = View::new(gv, m, n);
            if let Some(dx) = slots.get(*x) {
                gemm(dx.data_mut(), k, true, gm, View::new(val(*w), k, n).t(), 1.0);
            }
            if let Some(dw) = slots.get(*w) {
                gemm(dw.data_mut(), n, true, View::new(val(*x), m, k).t(), gm, 1.0);
            }
            if let Some(db) = slots.get(*b) {
                add_reduced(db.data_mut(), gv, 1.0);
            }
        }
        // Per batch index: dA_i = G_i B_iᵀ, dB_i = A_iᵀ G_i.
        Op::BatchMatMul { a, b } => {
            let (batch, m, k) = batch_dims(t.shape(*a));
            let n = t.shape(*b).last();
            let (av, bv) = (val(*a), val(*b));
            let (mut da, mut db) = (slots.take(*a), slots.take(*b));
            for i in 0..batch {
                let gm = View::new(&gv[i * m * n..][..m * n], m, n);
                if let Some(da) = da.as_mut() {
                    let bi = View::new(&bv[i * k * n..][..k * n], k, n);
                    gemm(&mut da.data_mut()[i * m * k..][..m * k], k, true, gm, bi.t(), 1.0);
                }
                if let Some(db) = db.as_mut() {
                    let ai = View::new(&av[i * m * k..][..m * k], m, k);
                    gemm(&mut db.data_mut()[i * k * n..][..k * n], n, true, ai.t(), gm, 1.0);
                }
            }
            slots.give(*a, da);
            slots.give(*b, db);
        }
        // x̂ = (x − μ) rstd, y = γ x̂ + β: dβ = Σ g, dγ = Σ g x̂,
        // dx = rstd (ĝ − mean ĝ − x̂ mean(ĝ x̂)) with ĝ = g γ (per row).
        Op::LayerNorm { x, gain, bias, stats } => {
            let (mut dx, mut dg, mut db) = (slots.take(*x), slots.take(*gain), slots.take(*bias));
            layer_norm_backward(
                val(*x),
                val(*gain),
                stats,
                gv,
                dx.as_mut().map(|d| d.data_mut()),
                dg.as_mut().map(|d| d.data_mut()),
                db.as_mut().map(|d| d.data_mut()),
            );
            slots.give(*x, dx);
            slots.give(*gain, dg);
            slots.give(*bias, db);
        }
        // dx = y ⊙ (g − Σ_row g ⊙ y)
        Op::Softmax { x } => {
            if let Some(dx) = slots.get(*x) {
                let d = t.shape(*x).last();
                let rows = val(out).chunks_exact(d).zip(gv.chunks_exact(d));
                for ((yr, gr), dxr) in rows.zip(dx.data_mut().chunks_exact_mut(d)) {
                    let dot: f32 = yr.iter().zip(gr).map(|(y, g)| y * g).sum();
                    for j in 0..d {
                        dxr[j] += yr[j] * (gr[j] - dot);
                    }
                }
            }
        }
        // y = x − lse(x): dx = g − softmax(x) Σ_row g, softmax(x) = eʸ.
        Op::LogSoftmax { x } => {
            if let Some(dx) = slots.get(*x) {
                let d = t.shape(*x).last();
                let rows = val(out).chunks_exact(d).zip(gv.chunks_exact(d));
                for ((yr, gr), dxr) in rows.zip(dx.data_mut().chunks_exact_mut(d)) {
                    let s: f32 = gr.iter().sum();
                    for j in 0..d {
                        dxr[j] += gr[j] - yr[j].exp() * s;
                    }
                }
            }
        }
        // Per head: dV = Pᵀ dO; dP = dO Vᵀ; dS = P ⊙ (dP − rowsum(dP ⊙ P));
        // dQ = dS K / √dh; dK = dSᵀ Q / √dh.
        Op::Attention { q, k, v, heads, probs } => {
            let dims = Dims::check(t.shape(*q), t.shape(*k), t.shape(*v), *heads, &Mask::None)
                .expect("checked in forward");
            let (mut dq, mut dk, mut dv) = (slots.take(*q), slots.take(*k), slots.take(*v));
            attention::backward(
                val(*q),
                val(*k),
                val(*v),
                probs,
                gv,
                dims,
                dq.as_mut().map(|d| d.data_mut()),
                dk.as_mut().map(|d| d.data_mut()),
                dv.as_mut().map(|d| d.data_mut()),
            );
            slots.give(*q, dq);
            slots.give(*k, dk);
            slots.give(*v, dv);
        }
        // Per image, Y = W cols + b: dW = Σ dY colsᵀ, db = Σ dY, dX = col2im(Wᵀ dY).
        Op::Conv2d { x, w, b, cfg } => {
            let geo = Geometry::new(t.shape(*x), t.shape(*w), *cfg).expect("checked in forward");
            let (mut dx, mut dw) = (slots.take(*x), slots.take(*w));
            let mut db = b.and_then(|b| slots.take(b));
            conv2d_backward(
                geo,
                val(*x),
                val(*w),
                gv,
                dx.as_mut().map(|d| d.data_mut()),
                dw.as_mut().map(|d| d.data_mut()),
                db.as_mut().map(|d| d.data_mut()),
            );
            slots.give(*x, dx);
            slots.give(*w, dw);
            if let Some(b) = b {
                slots.give(*b, db);
            }
        }
        // h' = (1 − z) n + z h, n = tanh(a_n), a_n = gx_n + r ghn:
        // da_n = g (1 − z)(1 − n²); da_z = g (h − n) z (1 − z); da_r = da_n ghn r (1 − r);
        // dgx = (da_r, da_z, da_n), dgh = (da_r, da_z, da_n r);
        // dx = dgx W_ihᵀ, dW_ih = xᵀ dgx, db_ih = Σ dgx; dh = g z + dgh W_hhᵀ, likewise W_hh, b_hh.
        Op::Gru { x, h, w_ih, w_hh, b_ih, b_hh, gates } => {
            // (batch, input width, hidden width), checked in forward.
            let (sx, sh) = (t.shape(*x), t.shape(*h));
            let dims = (sx.dims()[0], sx.dims()[1], sh.dims()[1]);
            let vars = [*x, *h, *w_ih, *w_hh, *b_ih, *b_hh];
            let mut taken: Vec<Option<Tensor>> = vars.iter().map(|&v| slots.take(v)).collect();
            let mut it = taken.iter_mut().map(|d| d.as_mut().map(|d| d.data_mut()));
            let mut next = || it.next().expect("six inputs");
            let d = GruGrads { x: next(), h: next(), w_ih: next(), w_hh: next(), b_ih: next(), b_hh: next() };
            gru_backward(dims, val(*x), val(*h), val(*w_ih), val(*w_hh), gates, gv, d);
            for (v, g) in vars.into_iter().zip(taken) {
                slots.give(v, g);
            }
        }
        // Each input takes its slice of g.
        Op::Concat { inputs, axis } => {
            let (outer, total, inner) = g.shape().split_at_axis(*axis);
            let mut offset = 0;
            for &x in inputs {
                let len = t.shape(x).dims()[*axis];
                if let Some(dx) = slots.get(x) {
                    let chunk = len * inner;
                    for o in 0..outer {
                        let src = &gv[(o * total + offset) * inner..][..chunk];
                        dx.data_mut()[o * chunk..(o + 1) * chunk]
                            .iter_mut()
                            .zip(src)
                            .for_each(|(d, s)| *d += s);
                    }
                }
                offset += len;
            }
        }
        // g lands in the narrowed window, zero elsewhere.
        Op::Narrow { x, axis, start } => {
            if let Some(dx) = slots.get(*x) {
                let (outer, n, inner) = t.shape(*x).split_at_axis(*axis);
                let len = g.dims()[*axis];
                for o in 0..outer {
                    let dst = &mut dx.data_mut()[(o * n + start) * inner..][..len * inner];
                    let src = &gv[o * len * inner..][..len * inner];
                    dst.iter_mut().zip(src).for_each(|(d, s)| *d += s);
                }
            }
        }
        // Same elements: dx = g.
        Op::Reshape { x } => {
            if let Some(dx) = slots.get(*x) {
                dx.data_mut().iter_mut().zip(gv).for_each(|(d, s)| *d += s);
            }
        }
        // dx = gᵀ (last two dims).
        Op::TransposeLast2 { x } => {
            if let Some(dx) = slots.get(*x) {
                let r = g.shape().rank();
                let (m, n) = (g.dims()[r - 2], g.dims()[r - 1]);
                transpose_last2_into(gv, dx.data_mut(), m, n, true);
            }
        }
        // y = s Σ x: dx = s g everywhere.
        Op::Sum { x, scale } => {
            if let Some(dx) = slots.get(*x) {
                let s = scale * gv[0];
                dx.data_mut().iter_mut().for_each(|d| *d += s);
            }
        }
        // y[o, i] = s Σ_a x[o, a, i]: dx[o, a, i] = s g[o, i].
        Op::SumAxis { x, axis, scale } => {
            if let Some(dx) = slots.get(*x) {
                let (outer, n, inner) = t.shape(*x).split_at_axis(*axis);
                for o in 0..outer {
                    let src = &gv[o * inner..][..inner];
                    for a in 0..n {
                        let dst = &mut dx.data_mut()[(o * n + a) * inner..][..inner];
                        dst.iter_mut().zip(src).for_each(|(d, s)| *d += scale * s);
                    }
                }
            }
        }
        // lp = z_a − lse(z): dz = g (onehot(a) − softmax(z)).
        Op::CategoricalLogProb { logits, actions } => {
            if let Some(dz) = slots.get(*logits) {
                let a = t.shape(*logits).last();
                let mut lp = vec![0.0; a];
                let rows = val(*logits).chunks_exact(a).zip(dz.data_mut().chunks_exact_mut(a));
                for (r, (zr, dzr)) in rows.enumerate() {
                    log_softmax_row(zr, &mut lp);
                    for j in 0..a {
                        dzr[j] -= gv[r] * lp[j].exp();
                    }
                    dzr[actions[r]] += gv[r];
                }
            }
        }
        // H = −Σ p l, l = log p: dH/dz_i = −p_i (l_i + H).
        Op::CategoricalEntropy { logits } => {
            if let Some(dz) = slots.get(*logits) {
                let a = t.shape(*logits).last();
                let mut lp = vec![0.0; a];
                let rows = val(*logits).chunks_exact(a).zip(dz.data_mut().chunks_exact_mut(a));
                for (r, (zr, dzr)) in rows.enumerate() {
                    log_softmax_row(zr, &mut lp);
                    let h = val(out)[r];
                    for j in 0..a {
                        let p = lp[j].exp();
                        if p > 0.0 {
                            dzr[j] -= gv[r] * p * (lp[j] + h);
                        }
                    }
                }
            }
        }
        // dtable[idx[i]] += g[i].
        Op::GatherRows { table, idx } => {
            if let Some(dt) = slots.get(*table) {
                let d = t.shape(*table).last();
                for (i, &row) in idx.iter().enumerate() {
                    let dst = &mut dt.data_mut()[row * d..][..d];
                    dst.iter_mut().zip(&gv[i * d..][..d]).for_each(|(a, s)| *a += s);
                }
            }
        }
    }
}

/// The gradient buffers of the nodes below the one being differentiated; a slot is created
/// (zeroed) on first use and only for nodes that require grad.
pub(crate) struct GradSlots<'t, G: Graph + ?Sized> {
    graph: &'t G,
    slots: &'t mut [Option<Tensor>],
}

impl<'t, G: Graph + ?Sized> GradSlots<'t, G> {
    /// The slots `slots` of the nodes of `graph` below the one being differentiated.
    pub fn new(graph: &'t G, slots: &'t mut [Option<Tensor>]) -> Self {
        GradSlots { graph, slots }
    }

    /// The gradient buffer of `v`, or `None` when no gradient flows to `v`.
    pub fn get(&mut self, v: Var) -> Option<&mut Tensor> {
        if !self.graph.requires_grad(v) {
            return None;
        }
        let shape = self.graph.shape(v);
        Some(self.slots[v.0].get_or_insert_with(|| Tensor::zeros_of(shape)))
    }

    /// Takes the gradient buffer of `v` out (a zeroed one if absent) so that a rule can
    /// hold several inputs' buffers at once; pair with [`GradSlots::give`]. If the same
    /// node is taken twice (attention of x with itself), the second take is a fresh buffer
    /// and `give` sums the two.
    pub fn take(&mut self, v: Var) -> Option<Tensor> {
        if !self.graph.requires_grad(v) {
            return None;
        }
        let shape = self.graph.shape(v);
        Some(self.slots[v.0].take().unwrap_or_else(|| Tensor::zeros_of(shape)))
    }

    /// Whether `v`'s gradient buffer does not exist yet (and one would be made for it):
    /// a rule may then build the buffer out of the upstream gradient it owns and
    /// [`GradSlots::give`] it, instead of adding into a zeroed one.
    pub fn is_fresh(&self, v: Var) -> bool {
        self.graph.requires_grad(v) && self.slots[v.0].is_none()
    }

    /// Returns a buffer from [`GradSlots::take`].
    pub fn give(&mut self, v: Var, g: Option<Tensor>) {
        let Some(g) = g else { return };
        match &mut self.slots[v.0] {
            Some(existing) => existing.data_mut().iter_mut().zip(g.data()).for_each(|(e, x)| *e += x),
            slot => *slot = Some(g),
        }
    }
}
