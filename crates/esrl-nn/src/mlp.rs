//! The multilayer perceptron: dense layers, ReLU on hidden layers, a linear or dueling head.
//!
//! All parameters live in one flat `Vec<f32>` (per layer: weight, then bias `[out]`), so Adam,
//! soft target updates, copies and checkpoints are single loops. Weights are `[out × in]`
//! row-major, as PyTorch's `nn.Linear.weight`, except the first layer of a network with hidden
//! layers and at least [`INPUT_MAJOR_MIN_INPUTS`] inputs, which is stored input-major (`[in × out]`, [`LayerSlot::input_major`]): an input that
//! differs from a reference row in a few entries (a MiniGrid grid, where only the agent and the
//! obstacles differ between states) then costs a few contiguous weight rows instead of a dense
//! product ([`Mlp::forward`] picks that path by itself). [`Mlp::weight`] and
//! [`Mlp::set_weight`] always speak PyTorch's layout. The dueling head is stored as one output
//! layer of `n_actions + 1` rows: the advantage rows, then the value row.
//!
//! A dueling network with two separate streams (the paper's eq. 13: V_β and A_α are two
//! networks, each with the configured hidden layers) is stored as one network of twice the
//! width whose weights between the streams are fixed at zero: hidden units `0..h` of every
//! layer belong to the advantage stream, `h..2h` to the value stream; both streams read the
//! whole input; the advantage rows of the head read the advantage half, the value row the
//! value half. [`Mlp::backward`] gives those cross weights zero gradient, so Adam and soft
//! updates keep them zero, and the function is exactly that of two separate networks. The
//! layers after the first are computed as two products, one per stream's block, never over
//! the zero blocks: the same bits as the product over the whole layer (adding an exact zero
//! product to a chain that never holds −0 changes nothing), at about half the work.

use crate::gemm::{gemm, gemm_gated, layer, Mat};
use crate::kernels;
use esrl_rng::Rng;

/// The output head.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Head {
    /// A linear output layer (Q-values, logits, or a state value).
    Linear,
    /// Dueling (Wang et al.): `Q = V + A − mean(A)` when `mean_subtract`, else `Q = V + A`
    /// (the paper's eq. 13 as printed).
    Dueling {
        /// Subtract the mean advantage (identifiable form, the default).
        mean_subtract: bool,
        /// Two separate streams V and A, each with all hidden layers (the paper's eq. 13),
        /// rather than one shared trunk with a two-part head.
        separate: bool,
    },
}

impl Head {
    /// Whether the network has two separate dueling streams.
    pub fn separate_streams(self) -> bool {
        matches!(self, Head::Dueling { separate: true, .. })
    }
}

/// The shape of a network.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MlpSpec {
    /// Input size.
    pub input: usize,
    /// Hidden layer sizes (ReLU after each).
    pub hidden: Vec<usize>,
    /// Output size (number of actions, or 1 for a critic).
    pub output: usize,
    /// The head.
    pub head: Head,
}

impl MlpSpec {
    /// `(in, out)` of every dense layer, the head last (dueling: `output + 1` rows; two
    /// separate streams: every hidden layer twice as wide, see the module notes).
    pub fn layer_dims(&self) -> Vec<(usize, usize)> {
        let mut dims = Vec::new();
        let mut prev = self.input;
        let k = if self.head.separate_streams() { 2 } else { 1 };
        for &h in &self.hidden {
            dims.push((prev, k * h));
            prev = k * h;
        }
        let head_out = match self.head {
            Head::Linear => self.output,
            Head::Dueling { .. } => self.output + 1,
        };
        dims.push((prev, head_out));
        dims
    }

    /// Number of stored parameters (with two streams, the zero cross weights included).
    pub fn n_params(&self) -> usize {
        self.layer_dims().iter().map(|&(i, o)| i * o + o).sum()
    }

    /// e.g. `15-64-64-9`, with `(dueling)` when so.
    pub fn describe(&self) -> String {
        let mut parts = vec![self.input.to_string()];
        parts.extend(self.hidden.iter().map(|h| h.to_string()));
        parts.push(self.output.to_string());
        let mut s = parts.join("-");
        if let Head::Dueling { mean_subtract, separate } = self.head {
            let streams = if separate { "two streams" } else { "shared trunk" };
            let agg = if mean_subtract { "mean-subtracted" } else { "plain sum" };
            s.push_str(&format!(" (dueling, {streams}, {agg})"));
        }
        s
    }
}

/// Where one layer's parameters sit in the flat vector.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LayerSlot {
    /// Inputs.
    pub n_in: usize,
    /// Outputs.
    pub n_out: usize,
    /// Offset of the weight matrix.
    pub w: usize,
    /// Offset of the bias vector.
    pub b: usize,
    /// The weight is stored `[in × out]` (input-major) rather than `[out × in]`.
    pub input_major: bool,
}

impl LayerSlot {
    /// (row, column) strides of the weight seen as `[out × in]`, whatever its storage.
    #[inline]
    pub fn weight_strides(&self) -> (usize, usize) {
        if self.input_major {
            (1, self.n_out)
        } else {
            (self.n_in, 1)
        }
    }

    /// Position in the flat vector of the weight from input `i` to output `o`.
    #[inline]
    pub fn weight_index(&self, o: usize, i: usize) -> usize {
        let (rs, cs) = self.weight_strides();
        self.w + o * rs + i * cs
    }

    /// The weight in `params` as an `[out × in]` matrix operand.
    fn weight_mat<'p>(&self, params: &'p [f32]) -> Mat<'p> {
        let (rs, cs) = self.weight_strides();
        Mat { data: &params[self.w..self.w + self.n_in * self.n_out], rs, cs }
    }
}

/// One stream's part of a two-stream layer: weight rows `o0..o0 + rows` (its outputs) read
/// inputs `i0..i0 + cols`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct StreamBlock {
    o0: usize,
    rows: usize,
    i0: usize,
    cols: usize,
}

/// The advantage and value blocks of layer `l` (see [`Mlp::stream_blocks`]): hidden layers
/// split their outputs and inputs in halves; the head's advantage rows are its first
/// `output`, its value row the last.
fn stream_blocks(spec: &MlpSpec, slots: &[LayerSlot], l: usize) -> Option<[StreamBlock; 2]> {
    if !spec.head.separate_streams() || spec.hidden.is_empty() || l == 0 {
        return None;
    }
    let s = slots[l];
    let h_in = s.n_in / 2;
    let a_rows = if l + 1 == slots.len() { spec.output } else { s.n_out / 2 };
    Some([
        StreamBlock { o0: 0, rows: a_rows, i0: 0, cols: h_in },
        StreamBlock { o0: a_rows, rows: s.n_out - a_rows, i0: h_in, cols: h_in },
    ])
}

/// A multilayer perceptron with its parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct Mlp {
    spec: MlpSpec,
    slots: Vec<LayerSlot>,
    /// All parameters, flat.
    pub params: Vec<f32>,
    /// Ranges of `params` fixed at zero (the weights between two dueling streams).
    fixed_zero: Vec<(usize, usize)>,
}

/// Buffers for one batched forward and backward pass (reused between calls).
#[derive(Clone, Debug, Default)]
pub struct Workspace {
    batch: usize,
    /// `acts[0]` the input, `acts[l]` the output of layer `l` (post-ReLU for hidden layers,
    /// raw head output for the last).
    acts: Vec<Vec<f32>>,
    /// The network output (`batch × output`).
    out: Vec<f32>,
    /// Gradient buffers of the current and next layer.
    d_cur: Vec<f32>,
    d_next: Vec<f32>,
    /// When the last forward pass took the sparse path: each row of the input as `acts[0]`
    /// (its first row, or the given base) plus these (input index, difference) entries.
    sparse: Option<SparseBatch>,
    /// The first layer's output for the base row, on the sparse path.
    base_out: Vec<f32>,
    /// A sparse batch written out densely (for a network without an input-major layer), or
    /// the dense output gradient of [`Mlp::backward_one_hot`]'s fallback.
    dense: Vec<f32>,
    /// The last pass kept its input (`forward`, not `infer`), so `backward` may follow.
    has_input: bool,
}

/// A batch as one base row and, per row, the few entries that differ from it: row `b` is the
/// base plus `val[k]` at input `idx[k]` for `k` in `start[b]..start[b + 1]` (each index at most
/// once per row). Build it with [`SparseBatch::clear`], pushes to `idx`/`val` and
/// [`SparseBatch::end_row`].
#[derive(Clone, Debug, Default)]
pub struct SparseBatch {
    /// Offsets of the rows' entries, `rows + 1` of them, the first 0.
    pub start: Vec<usize>,
    /// Input index of each entry.
    pub idx: Vec<u32>,
    /// Input value minus the base's, of each entry.
    pub val: Vec<f32>,
}

impl SparseBatch {
    /// No rows.
    pub fn clear(&mut self) {
        self.start.clear();
        self.start.push(0);
        self.idx.clear();
        self.val.clear();
    }

    /// Ends the row whose entries were pushed since the last one.
    pub fn end_row(&mut self) {
        self.start.push(self.idx.len());
    }

    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.start.len().saturating_sub(1)
    }

    /// Fills `self` with the differences of every row of `x` from row 0; `false` (and
    /// `self` unusable) once more than `budget` entries differ.
    fn build(&mut self, x: &[f32], n_in: usize, batch: usize, budget: usize) -> bool {
        let mut ok = false;
        kernels::diff_from_first_row(x, n_in, batch, budget, &mut self.start, &mut self.idx, &mut self.val, &mut ok);
        ok
    }
}

/// A forward pass's input.
#[derive(Clone, Copy)]
enum Input<'a> {
    /// `batch × input`, row-major.
    Dense(&'a [f32], usize),
    /// A base row and the rows' differences from it.
    Sparse(&'a [f32], &'a SparseBatch),
}

/// The first layer is stored input-major (and may take the sparse path) from this many
/// inputs on; smaller inputs (Racetrack's 15 features) are dense and keep PyTorch's layout.
pub const INPUT_MAJOR_MIN_INPUTS: usize = 64;

/// The sparse path is taken when at most one input entry in this many differs from row 0.
const SPARSE_RATIO: usize = 8;

impl Mlp {
    /// A network with PyTorch's default `nn.Linear` initialisation (Kaiming-uniform with
    /// a = √5): weights and biases uniform in ±1/√fan_in, from the given stream.
    /// With two dueling streams, each stream's layer is initialised as a layer of its own
    /// (fan-in of one stream) and the cross weights are zero.
    pub fn new(spec: MlpSpec, rng: &mut Rng) -> Self {
        let mut m = Mlp::zeros(spec);
        let k = if m.spec.head.separate_streams() { 2 } else { 1 };
        for (l, s) in m.slots.clone().into_iter().enumerate() {
            let fan_in = if l == 0 { s.n_in } else { s.n_in / k };
            let bound = 1.0 / (fan_in as f64).sqrt();
            let w: Vec<f32> = (0..s.n_in * s.n_out).map(|_| ((rng.uniform() * 2.0 - 1.0) * bound) as f32).collect();
            m.set_weight(l, &w);
            for p in &mut m.params[s.b..s.b + s.n_out] {
                *p = ((rng.uniform() * 2.0 - 1.0) * bound) as f32;
            }
        }
        m.zero_fixed();
        m
    }

    /// The advantage and value blocks of layer `l` of a two-stream network: the weight rows
    /// each stream's outputs use and the inputs they read (the rest of the layer is fixed at
    /// zero). None for one stream and for the first layer, which both streams read whole.
    fn stream_blocks(&self, l: usize) -> Option<[StreamBlock; 2]> {
        stream_blocks(&self.spec, &self.slots, l)
    }

    /// Sets the weights between two dueling streams to zero.
    fn zero_fixed(&mut self) {
        for &(a, b) in &self.fixed_zero {
            self.params[a..b].fill(0.0);
        }
    }

    /// The ranges of `params` that are fixed at zero (weights between two dueling streams).
    pub fn fixed_zero(&self) -> &[(usize, usize)] {
        &self.fixed_zero
    }

    /// The complement of [`Mlp::fixed_zero`]: the ranges of `params` that learn, increasing
    /// (None when nothing is fixed).
    pub fn live_ranges(&self) -> Option<Vec<(usize, usize)>> {
        if self.fixed_zero.is_empty() {
            return None;
        }
        let mut live = Vec::new();
        let mut at = 0;
        for &(a, b) in &self.fixed_zero {
            if a > at {
                live.push((at, a));
            }
            at = b;
        }
        if at < self.params.len() {
            live.push((at, self.params.len()));
        }
        Some(live)
    }

    /// A network with all parameters zero.
    pub fn zeros(spec: MlpSpec) -> Self {
        let mut slots = Vec::new();
        let mut off = 0;
        let has_hidden = !spec.hidden.is_empty();
        for (l, (n_in, n_out)) in spec.layer_dims().into_iter().enumerate() {
            let input_major = l == 0 && has_hidden && n_in >= INPUT_MAJOR_MIN_INPUTS;
            slots.push(LayerSlot { n_in, n_out, w: off, b: off + n_in * n_out, input_major });
            off += n_in * n_out + n_out;
        }
        // Two streams: every layer after the first is [out × in] row-major; each row reads its
        // own stream's half of the inputs (advantage 0..h, value h..2h; the head's value row is
        // its last), the other half is fixed at zero.
        let mut fixed_zero = Vec::new();
        for l in 1..slots.len() {
            let (Some(blocks), s) = (stream_blocks(&spec, &slots, l), slots[l]) else { continue };
            for bk in blocks {
                for o in bk.o0..bk.o0 + bk.rows {
                    let row = s.w + o * s.n_in;
                    fixed_zero.push(if bk.i0 == 0 { (row + bk.cols, row + s.n_in) } else { (row, row + bk.i0) });
                }
            }
        }
        Mlp { spec, slots, params: vec![0.0; off], fixed_zero }
    }

    /// The shape.
    pub fn spec(&self) -> &MlpSpec {
        &self.spec
    }

    /// The layers' parameter slots, head last.
    pub fn slots(&self) -> &[LayerSlot] {
        &self.slots
    }

    /// Layer `l`'s weight in PyTorch's layout (`[out × in]` row-major), whatever its storage.
    pub fn weight(&self, l: usize) -> Vec<f32> {
        let s = self.slots[l];
        let mut w = Vec::with_capacity(s.n_in * s.n_out);
        for o in 0..s.n_out {
            w.extend((0..s.n_in).map(|i| self.params[s.weight_index(o, i)]));
        }
        w
    }

    /// Sets layer `l`'s weight from PyTorch's layout (`[out × in]` row-major).
    /// Panics if `w` has the wrong length.
    pub fn set_weight(&mut self, l: usize, w: &[f32]) {
        let s = self.slots[l];
        assert_eq!(w.len(), s.n_in * s.n_out, "set_weight: wrong length for layer {l}");
        for (o, row) in w.chunks_exact(s.n_in).enumerate() {
            for (i, &v) in row.iter().enumerate() {
                self.params[s.weight_index(o, i)] = v;
            }
        }
    }

    /// Input size.
    pub fn n_in(&self) -> usize {
        self.spec.input
    }

    /// Output size.
    pub fn n_out(&self) -> usize {
        self.spec.output
    }

    /// Batched forward pass over `batch` rows of `x` (row-major `batch × input`).
    /// Returns the outputs (`batch × output`), kept in `ws` for [`Mlp::backward`].
    ///
    /// When few input entries differ from the first row (at most one in [`SPARSE_RATIO`]),
    /// the first layer is computed as `W·x₀` plus, per row, the weight rows of the entries
    /// that differ: the same function, rounded differently, and several times faster on
    /// MiniGrid grids. The choice depends on the data only, so results stay reproducible.
    pub fn forward<'w>(&self, x: &[f32], batch: usize, ws: &'w mut Workspace) -> &'w [f32] {
        self.run(Input::Dense(x, batch), ws, true)
    }

    /// [`Mlp::forward`] for inference only: the input is not kept in `ws` (a copy saved), so
    /// no [`Mlp::backward`] may follow.
    pub fn infer<'w>(&self, x: &[f32], batch: usize, ws: &'w mut Workspace) -> &'w [f32] {
        self.run(Input::Dense(x, batch), ws, false)
    }

    /// [`Mlp::forward`] of a batch given as a base row and each row's differences from it
    /// (an environment's [`SparseBatch`]): the first layer is then `W·base` once plus, per
    /// row, the weight rows of its entries, with no dense input and no search for the
    /// differences. The same function as [`Mlp::forward`] on the dense rows, rounded
    /// differently.
    pub fn forward_sparse<'w>(&self, base: &[f32], rows: &SparseBatch, ws: &'w mut Workspace) -> &'w [f32] {
        self.run(Input::Sparse(base, rows), ws, true)
    }

    /// [`Mlp::forward_sparse`] for inference only (no [`Mlp::backward`] may follow).
    pub fn infer_sparse<'w>(&self, base: &[f32], rows: &SparseBatch, ws: &'w mut Workspace) -> &'w [f32] {
        self.run(Input::Sparse(base, rows), ws, false)
    }

    fn run<'w>(&self, input: Input, ws: &'w mut Workspace, keep_input: bool) -> &'w [f32] {
        let first = self.slots[0];
        let n_in = self.spec.input;
        let mut sparse = ws.sparse.take().unwrap_or_default();
        let (x, batch, use_sparse) = match input {
            Input::Dense(x, batch) => {
                assert_eq!(x.len(), batch * n_in, "forward: input has the wrong length");
                let budget = batch * n_in / SPARSE_RATIO;
                (x, batch, first.input_major && batch > 1 && sparse.build(x, n_in, batch, budget))
            }
            Input::Sparse(base, rows) => {
                assert_eq!(base.len(), n_in, "forward: base row has the wrong length");
                let batch = rows.rows();
                assert!(rows.idx.len() == rows.val.len() && rows.start.last() == Some(&rows.idx.len()));
                assert!(rows.idx.iter().all(|&j| (j as usize) < n_in), "forward: an entry's index is out of range");
                if first.input_major {
                    // Kept for the backward pass; inference reads the caller's rows.
                    if keep_input {
                        sparse.clone_from(rows);
                    }
                    (base, batch, true)
                } else {
                    // Written out densely for a dense first layer.
                    let mut dense = std::mem::take(&mut ws.dense);
                    dense.clear();
                    for b in 0..batch {
                        dense.extend_from_slice(base);
                        let row = &mut dense[b * n_in..];
                        for k in rows.start[b]..rows.start[b + 1] {
                            row[rows.idx[k] as usize] += rows.val[k];
                        }
                    }
                    ws.sparse = Some(sparse);
                    self.run(Input::Dense(&dense, batch), ws, keep_input);
                    ws.dense = dense;
                    return &ws.out;
                }
            }
        };
        let n_layers = self.slots.len();
        ws.batch = batch;
        ws.acts.resize_with(n_layers + 1, Vec::new);
        ws.acts[0].clear();
        if keep_input {
            // On the sparse path only the first row (or the base) is needed again.
            ws.acts[0].extend_from_slice(if use_sparse { &x[..n_in] } else { x });
        }
        ws.has_input = keep_input;
        let entries = match input {
            Input::Sparse(_, rows) if !keep_input => rows,
            _ => &sparse,
        };
        for (l, s) in self.slots.iter().enumerate() {
            let (prev, rest) = ws.acts.split_at_mut(l + 1);
            let input: &[f32] = if l == 0 { x } else { &prev[l] };
            let y = &mut rest[0];
            y.resize(batch * s.n_out, 0.0);
            let bias = &self.params[s.b..s.b + s.n_out];
            let relu = l + 1 < n_layers;
            if l == 0 && use_sparse {
                // The base row (the first row, or the given base) densely from the bias,
                // skipping zero inputs, then each row from it.
                ws.base_out.clear();
                ws.base_out.extend_from_slice(bias);
                let w = &self.params[s.w..s.w + s.n_in * s.n_out];
                kernels::sparse_forward(
                    y,
                    &mut ws.base_out,
                    w,
                    &input[..s.n_in],
                    &entries.start,
                    &entries.idx,
                    &entries.val,
                );
                if relu {
                    for v in y.iter_mut() {
                        *v = v.max(0.0);
                    }
                }
            } else if let Some(blocks) = self.stream_blocks(l) {
                // Two streams: each block of Y = bias + X·Wᵀ from its own inputs and weights.
                for bk in blocks {
                    let x = Mat { data: &input[bk.i0..], rs: s.n_in, cs: 1 };
                    let w = Mat { data: &self.params[s.w + bk.o0 * s.n_in + bk.i0..s.b], rs: s.n_in, cs: 1 };
                    let bias = &bias[bk.o0..bk.o0 + bk.rows];
                    layer(batch, bk.cols, bk.rows, x, w.t(), bias, relu, &mut y[bk.o0..], s.n_out);
                }
            } else {
                // Y = bias + X · Wᵀ, through the ReLU on hidden layers.
                let x = Mat { data: input, rs: s.n_in, cs: 1 };
                layer(batch, s.n_in, s.n_out, x, s.weight_mat(&self.params).t(), bias, relu, y, s.n_out);
            }
        }
        ws.sparse = use_sparse.then_some(sparse);
        let raw = &ws.acts[n_layers];
        ws.out.resize(batch * self.spec.output, 0.0);
        combine_head(self.spec.head, self.spec.output, raw, &mut ws.out);
        &ws.out
    }

    /// Backward pass for the last [`Mlp::forward`] in `ws`: given `d_out` = ∂L/∂output
    /// (`batch × output`), writes ∂L/∂params into `grads` (overwritten, same layout as
    /// `params`).
    pub fn backward(&self, ws: &mut Workspace, d_out: &[f32], grads: &mut [f32]) {
        let batch = ws.batch;
        assert!(ws.has_input, "backward needs a forward pass (not infer) before it");
        assert_eq!(d_out.len(), batch * self.spec.output);
        assert_eq!(grads.len(), self.params.len());
        let n_layers = self.slots.len();
        // ∂L/∂(raw head output).
        let head = self.slots[n_layers - 1];
        ws.d_cur.resize(batch * head.n_out, 0.0);
        head_backward(self.spec.head, self.spec.output, d_out, &mut ws.d_cur);
        self.backward_below(ws, n_layers, grads);
    }

    /// [`Mlp::backward`] for a loss that reaches one output per row, as DQN's TD loss: row
    /// `b`'s gradient is `value[b]` at output `index[b]` and zero elsewhere. The head's
    /// weight and input gradients then cost one row of multiply-adds each instead of two
    /// products. Each element is the chain [`Mlp::backward`] computes on the dense gradient
    /// less its zero terms, which add nothing to it: the same bits (at most the sign of a
    /// zero could differ, after a product underflows below 1e-45). A dueling head, a network
    /// without hidden layers, or outputs of the forward pass that are not all finite (a
    /// zero term would then be NaN) take [`Mlp::backward`] itself.
    pub fn backward_one_hot(&self, ws: &mut Workspace, index: &[usize], value: &[f32], grads: &mut [f32]) {
        let batch = ws.batch;
        let n_layers = self.slots.len();
        let head = self.slots[n_layers - 1];
        assert!(ws.has_input, "backward needs a forward pass (not infer) before it");
        assert!(index.len() == batch && value.len() == batch, "backward_one_hot: one entry per row");
        assert!(index.iter().all(|&o| o < self.spec.output), "backward_one_hot: output index out of range");
        assert_eq!(grads.len(), self.params.len());
        // Finite outputs mean finite head inputs and weights: an infinite or NaN one would
        // have made a term of some output infinite or NaN.
        if !self.one_hot_applies(ws) {
            let mut d_out = std::mem::take(&mut ws.dense);
            d_out.clear();
            d_out.resize(batch * self.spec.output, 0.0);
            for (b, (&o, &v)) in index.iter().zip(value).enumerate() {
                d_out[b * self.spec.output + o] = v;
            }
            self.backward(ws, &d_out, grads);
            ws.dense = d_out;
            return;
        }
        let l = n_layers - 1;
        let (gw, gb) = grads[head.w..head.b + head.n_out].split_at_mut(head.n_in * head.n_out);
        ws.d_cur.resize(batch * head.n_in, 0.0);
        let w = &self.params[head.w..head.b];
        kernels::one_hot_backward(gw, gb, &mut ws.d_cur, index, value, &ws.acts[l], w);
        self.backward_below(ws, l, grads);
    }

    /// Whether [`Mlp::backward_one_hot`] may take its one-row path after the forward pass in
    /// `ws`: a linear head stored `[out × in]` above hidden layers, and finite outputs.
    pub(crate) fn one_hot_applies(&self, ws: &Workspace) -> bool {
        let head = self.slots[self.slots.len() - 1];
        self.spec.head == Head::Linear && self.slots.len() >= 2 && !head.input_major && kernels::all_finite(&ws.out)
    }

    /// The backward pass through layers `top − 1` down to 0, given ∂L/∂(output of layer
    /// `top − 1`) in `ws.d_cur`.
    fn backward_below(&self, ws: &mut Workspace, top: usize, grads: &mut [f32]) {
        let batch = ws.batch;
        for l in (0..top).rev() {
            let s = self.slots[l];
            let input = &ws.acts[l];
            let dy = &ws.d_cur;
            let (gw, gb) = grads[s.w..s.b + s.n_out].split_at_mut(s.n_in * s.n_out);
            kernels::sum_rows(gb, dy);
            match &ws.sparse {
                // dWᵀ = x₀ ⊗ Σ_b dY_b + Σ_b Σ_j Δ_bj ⊗ dY_b (input-major rows).
                Some(sp) if l == 0 && s.input_major => {
                    kernels::sparse_weight_grad(gw, gb, dy, &input[..s.n_in], &sp.start, &sp.idx, &sp.val)
                }
                // Two streams: each block's dW = dYᵀ · X over its own rows and inputs (the
                // cross entries are set to zero below).
                _ if self.stream_blocks(l).is_some() => {
                    for bk in self.stream_blocks(l).into_iter().flatten() {
                        let dyt = Mat { data: &dy[bk.o0..], rs: 1, cs: s.n_out };
                        let x = Mat { data: &input[bk.i0..], rs: s.n_in, cs: 1 };
                        gemm(bk.rows, batch, bk.cols, dyt, x, &mut gw[bk.o0 * s.n_in + bk.i0..], s.n_in, 1)
                    }
                }
                // dW = dYᵀ · X, written in the weight's own layout.
                _ => {
                    let (rs, cs) = s.weight_strides();
                    let (dyt, x) = (Mat { data: dy, rs: 1, cs: s.n_out }, Mat { data: input, rs: s.n_in, cs: 1 });
                    gemm(s.n_out, batch, s.n_in, dyt, x, gw, rs, cs)
                }
            }
            if l == 0 {
                break;
            }
            // dX = dY · W, then through the ReLU of the previous layer (per stream: each
            // block's inputs from its own rows).
            ws.d_next.resize(batch * s.n_in, 0.0);
            if let Some(blocks) = self.stream_blocks(l) {
                for bk in blocks {
                    let dym = Mat { data: &dy[bk.o0..], rs: s.n_out, cs: 1 };
                    let w = Mat { data: &self.params[s.w + bk.o0 * s.n_in + bk.i0..s.b], rs: s.n_in, cs: 1 };
                    gemm_gated(batch, bk.rows, bk.cols, dym, w, &input[bk.i0..], &mut ws.d_next[bk.i0..], s.n_in);
                }
            } else {
                let dym = Mat { data: dy, rs: s.n_out, cs: 1 };
                let w = s.weight_mat(&self.params);
                gemm_gated(batch, s.n_out, s.n_in, dym, w, input, &mut ws.d_next, s.n_in);
            }
            std::mem::swap(&mut ws.d_cur, &mut ws.d_next);
        }
        for &(a, b) in &self.fixed_zero {
            grads[a..b].fill(0.0);
        }
    }

    /// Forward pass for a single input, without GEMM packing (fast for batch 1). `scratch`
    /// is reused between calls; returns the outputs.
    pub fn forward_one<'s>(&self, x: &[f32], scratch: &'s mut Scratch) -> &'s [f32] {
        assert_eq!(x.len(), self.spec.input);
        scratch.a.clear();
        scratch.a.extend_from_slice(x);
        let n_layers = self.slots.len();
        for (l, s) in self.slots.iter().enumerate() {
            scratch.b.clear();
            let w = &self.params[s.w..s.w + s.n_in * s.n_out];
            if s.input_major {
                // Σ_j x_j · (row j of the input-major weight), skipping zero inputs; ReLU.
                scratch.b.extend_from_slice(&self.params[s.b..s.b + s.n_out]);
                kernels::input_major_matvec(&mut scratch.b, w, &scratch.a);
                if l + 1 < n_layers {
                    for v in scratch.b.iter_mut() {
                        *v = v.max(0.0);
                    }
                }
                std::mem::swap(&mut scratch.a, &mut scratch.b);
                continue;
            }
            scratch.b.resize(s.n_out, 0.0);
            let relu = l + 1 < n_layers;
            match self.stream_blocks(l) {
                // Two streams, each block from its own inputs. The dot product's eight partial
                // sums take the same elements as over the whole row exactly when a stream's
                // width is a multiple of 8 (the zero terms then add +0 to each sum), so other
                // widths keep the whole rows.
                Some(blocks) if blocks[0].cols % 8 == 0 => {
                    for bk in blocks {
                        kernels::layer_one(
                            &mut scratch.b[bk.o0..bk.o0 + bk.rows],
                            &self.params[s.w + bk.o0 * s.n_in + bk.i0..s.b],
                            s.n_in,
                            &scratch.a[bk.i0..bk.i0 + bk.cols],
                            &self.params[s.b + bk.o0..s.b + bk.o0 + bk.rows],
                            relu,
                        );
                    }
                }
                _ => kernels::layer_one(&mut scratch.b, w, s.n_in, &scratch.a, &self.params[s.b..s.b + s.n_out], relu),
            }
            std::mem::swap(&mut scratch.a, &mut scratch.b);
        }
        scratch.b.resize(self.spec.output, 0.0);
        combine_head(self.spec.head, self.spec.output, &scratch.a, &mut scratch.b);
        &scratch.b
    }

    /// The index of the largest output for one input (ties: the lowest index).
    pub fn argmax_one(&self, x: &[f32], scratch: &mut Scratch) -> usize {
        argmax(self.forward_one(x, scratch))
    }

    /// Moves this network towards `online`: θ' ← τ·θ + (1 − τ)·θ' (soft target update).
    pub fn soft_update_from(&mut self, online: &Mlp, tau: f32) {
        assert_eq!(self.params.len(), online.params.len());
        kernels::soft_update(&mut self.params, &online.params, tau);
    }
}

/// Buffers for [`Mlp::forward_one`].
#[derive(Clone, Debug, Default)]
pub struct Scratch {
    a: Vec<f32>,
    b: Vec<f32>,
}

/// Index of the maximum (first on ties; NaN never wins).
#[inline]
pub fn argmax(v: &[f32]) -> usize {
    let mut best = 0;
    for (i, &x) in v.iter().enumerate().skip(1) {
        if x > v[best] {
            best = i;
        }
    }
    best
}

/// Maps raw head outputs (`batch × head rows`) to network outputs (`batch × n`).
fn combine_head(head: Head, n: usize, raw: &[f32], out: &mut [f32]) {
    match head {
        Head::Linear => out.copy_from_slice(raw),
        Head::Dueling { mean_subtract, .. } => {
            for (r, o) in raw.chunks_exact(n + 1).zip(out.chunks_exact_mut(n)) {
                let (adv, v) = (&r[..n], r[n]);
                let mean = if mean_subtract { adv.iter().sum::<f32>() / n as f32 } else { 0.0 };
                for (q, &a) in o.iter_mut().zip(adv) {
                    *q = v + a - mean;
                }
            }
        }
    }
}

/// ∂L/∂raw from ∂L/∂out for [`combine_head`].
fn head_backward(head: Head, n: usize, d_out: &[f32], d_raw: &mut [f32]) {
    match head {
        Head::Linear => d_raw.copy_from_slice(d_out),
        Head::Dueling { mean_subtract, .. } => {
            for (dq, dr) in d_out.chunks_exact(n).zip(d_raw.chunks_exact_mut(n + 1)) {
                let sum: f32 = dq.iter().sum();
                let shift = if mean_subtract { sum / n as f32 } else { 0.0 };
                for (g, &d) in dr[..n].iter_mut().zip(dq) {
                    *g = d - shift;
                }
                dr[n] = sum;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Independent f64 reference: forward pass written from the definition.
    fn reference_forward(m: &Mlp, params: &[f64], x: &[f64]) -> Vec<f64> {
        let mut a = x.to_vec();
        let n_layers = m.slots.len();
        for (l, s) in m.slots.iter().enumerate() {
            let mut y = vec![0.0; s.n_out];
            for (o, yo) in y.iter_mut().enumerate() {
                let mut v = params[s.b + o];
                for i in 0..s.n_in {
                    v += params[s.weight_index(o, i)] * a[i];
                }
                *yo = if l + 1 < n_layers { v.max(0.0) } else { v };
            }
            a = y;
        }
        match m.spec.head {
            Head::Linear => a,
            Head::Dueling { mean_subtract, .. } => {
                let n = m.spec.output;
                let mean = if mean_subtract { a[..n].iter().sum::<f64>() / n as f64 } else { 0.0 };
                (0..n).map(|j| a[n] + a[j] - mean).collect()
            }
        }
    }

    /// A batch whose rows are a random row with at most `changes` entries altered (sparse
    /// relative to row 0), or fully random rows when `changes` is `None`.
    fn batch_rows(rng: &mut Rng, n_in: usize, batch: usize, changes: Option<usize>) -> Vec<f32> {
        let mut draw = || (rng.uniform() * 4.0 - 2.0) as f32;
        let base: Vec<f32> = (0..n_in).map(|i| if i % 3 == 0 { 0.0 } else { draw() }).collect();
        let mut x = Vec::with_capacity(batch * n_in);
        for b in 0..batch {
            match changes {
                None => x.extend((0..n_in).map(|_| draw())),
                Some(c) => {
                    let mut row = base.clone();
                    if b > 0 {
                        for k in 0..c {
                            row[(b * 7 + k * 5) % n_in] = draw();
                        }
                    }
                    x.extend(row);
                }
            }
        }
        x
    }

    fn check_gradients(head: Head, changes: Option<usize>) {
        let (n_in, batch) = if changes.is_some() { (80, 6) } else { (5, 3) };
        let spec = MlpSpec { input: n_in, hidden: vec![7, 6], output: 4, head };
        let mut rng = Rng::seed_from_u64(5);
        let m = Mlp::new(spec, &mut rng);
        let x = batch_rows(&mut rng, n_in, batch, changes);
        // Loss L = Σ c·Q with random coefficients c: ∂L/∂Q = c.
        let c: Vec<f32> = (0..batch * 4).map(|_| (rng.uniform() * 2.0 - 1.0) as f32).collect();
        let mut ws = Workspace::default();
        m.forward(&x, batch, &mut ws);
        assert_eq!(ws.sparse.is_some(), changes.is_some(), "the sparse path was (not) taken");
        let mut grads = vec![0.0; m.params.len()];
        m.backward(&mut ws, &c, &mut grads);
        let p64: Vec<f64> = m.params.iter().map(|&v| v as f64).collect();
        let loss = |p: &[f64]| -> f64 {
            (0..batch)
                .map(|b| {
                    let xb: Vec<f64> = x[b * n_in..(b + 1) * n_in].iter().map(|&v| v as f64).collect();
                    let q = reference_forward(&m, p, &xb);
                    q.iter().zip(&c[b * 4..b * 4 + 4]).map(|(q, &c)| q * c as f64).sum::<f64>()
                })
                .sum()
        };
        let h = 1e-6;
        let mut worst: f64 = 0.0;
        let fixed: Vec<bool> =
            (0..p64.len()).map(|i| m.fixed_zero().iter().any(|&(a, b)| (a..b).contains(&i))).collect();
        for i in 0..p64.len() {
            if fixed[i] {
                // Not a parameter of the model: the weights between two streams stay zero.
                assert_eq!((m.params[i], grads[i]), (0.0, 0.0), "cross-stream weight {i}");
                continue;
            }
            let mut p = p64.clone();
            p[i] += h;
            let up = loss(&p);
            p[i] -= 2.0 * h;
            let down = loss(&p);
            let fd = (up - down) / (2.0 * h);
            let err = (fd - grads[i] as f64).abs() / (1e-3 + fd.abs().max(grads[i].abs() as f64));
            worst = worst.max(err);
        }
        assert!(worst < 1e-3, "worst relative gradient error {worst} for {head:?}");
    }

    /// A shared-trunk dueling network twice as wide holds a two-stream network's parameters in
    /// the same layout (the same slots, no fixed zeros) and multiplies the zero blocks too:
    /// the computation two streams replaced.
    fn dense_twin(m: &Mlp) -> Mlp {
        let s = m.spec();
        let Head::Dueling { mean_subtract, separate: true } = s.head else { unreachable!() };
        let hidden = s.hidden.iter().map(|h| 2 * h).collect();
        let mut d = Mlp::zeros(MlpSpec {
            input: s.input,
            hidden,
            output: s.output,
            head: Head::Dueling { mean_subtract, separate: false },
        });
        assert_eq!(d.slots, m.slots);
        assert!(d.fixed_zero.is_empty());
        d.params.clone_from(&m.params);
        d
    }

    #[test]
    fn two_streams_computed_per_block_give_the_bits_of_the_product_over_zero_blocks() {
        // Forward, inference, backward (dense and one-hot), then Adam steps: the per-stream
        // products against the dense products over the zero blocks, bit for bit, for DDQN's
        // shape, odd widths and a sparse first layer, on batches at tile edges.
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for (input, hidden, output, mean_subtract, changes) in [
            (15, vec![64, 64], 9, true, None),
            (15, vec![64, 64], 9, false, None),
            (6, vec![7, 6], 3, true, None),
            (9, vec![16, 24], 5, false, None),
            (80, vec![16, 8], 4, true, Some(3)),
        ] {
            let spec = MlpSpec { input, hidden, output, head: Head::Dueling { mean_subtract, separate: true } };
            let mut rng = Rng::seed_from_u64(23);
            let mut m = Mlp::new(spec, &mut rng);
            // Dead units: some negative biases, one whole value unit.
            let slots = m.slots().to_vec();
            for s in &slots[..slots.len() - 1] {
                for o in (0..s.n_out).step_by(3) {
                    m.params[s.b + o] = -3.0;
                }
            }
            let s0 = m.slots()[1];
            m.params[s0.b + s0.n_out - 1] = -1e3;
            let mut twin = dense_twin(&m);
            let mut adam = (crate::Adam::new(m.params.len(), 1e-3), crate::Adam::new(m.params.len(), 1e-3));
            let mut target = (m.params.clone(), m.params.clone());
            for step in 0..12 {
                let batch = [64, 1, 5, 13][step % 4];
                let x = batch_rows(&mut rng, input, batch, changes);
                let (mut w1, mut w2) = (Workspace::default(), Workspace::default());
                let y1 = m.forward(&x, batch, &mut w1).to_vec();
                let y2 = twin.forward(&x, batch, &mut w2).to_vec();
                assert_eq!(bits(&y1), bits(&y2), "forward {input}-{output} batch {batch}");
                for l in 0..w1.acts.len() {
                    assert_eq!(bits(&w1.acts[l]), bits(&w2.acts[l]), "layer {l} batch {batch}");
                }
                let mut w3 = Workspace::default();
                assert_eq!(bits(m.infer(&x, batch, &mut w3)), bits(&y1), "infer batch {batch}");
                let d_out: Vec<f32> = (0..batch * output).map(|_| (rng.uniform() * 2.0 - 1.0) as f32).collect();
                let (mut g1, mut g2) = (vec![f32::NAN; m.params.len()], vec![f32::NAN; m.params.len()]);
                m.backward(&mut w1, &d_out, &mut g1);
                twin.backward(&mut w2, &d_out, &mut g2);
                // The twin computes the cross entries' gradients; the two streams fix them at 0.
                for &(a, b) in m.fixed_zero() {
                    assert!(g1[a..b].iter().all(|v| v.to_bits() == 0), "cross gradients are +0");
                    g2[a..b].fill(0.0);
                }
                assert_eq!(bits(&g1), bits(&g2), "backward {input}-{output} batch {batch}");
                let index: Vec<usize> = (0..batch).map(|b| (b * 5) % output).collect();
                let value: Vec<f32> = (0..batch).map(|b| d_out[b * output]).collect();
                let mut g3 = vec![f32::NAN; m.params.len()];
                m.forward(&x, batch, &mut w1);
                m.backward_one_hot(&mut w1, &index, &value, &mut g3);
                let mut g4 = vec![f32::NAN; m.params.len()];
                twin.forward(&x, batch, &mut w2);
                twin.backward_one_hot(&mut w2, &index, &value, &mut g4);
                for &(a, b) in m.fixed_zero() {
                    g4[a..b].fill(0.0);
                }
                assert_eq!(bits(&g3), bits(&g4), "one-hot backward batch {batch}");
                for b in 0..batch {
                    let (mut s1, mut s2) = (Scratch::default(), Scratch::default());
                    let row = &x[b * input..(b + 1) * input];
                    assert_eq!(bits(m.forward_one(row, &mut s1)), bits(twin.forward_one(row, &mut s2)));
                }
                adam.0.step_tracking(&mut m.params, &g1, &mut target.0, 0.01);
                adam.1.step_tracking(&mut twin.params, &g2, &mut target.1, 0.01);
                assert_eq!(bits(&m.params), bits(&twin.params), "parameters after step {step}");
                assert_eq!(bits(&target.0), bits(&target.1), "targets after step {step}");
                assert_eq!((bits(&adam.0.m), bits(&adam.0.v)), (bits(&adam.1.m), bits(&adam.1.v)), "moments");
            }
        }
    }

    #[test]
    fn the_one_hot_backward_pass_gives_the_bits_of_the_dense_one() {
        // DQN's shape and batch; one gradient entry per row; a linear head takes the one-hot
        // path, a dueling head and non-finite outputs the dense pass, all bit for bit.
        let heads = [Head::Linear, Head::Dueling { mean_subtract: true, separate: true }];
        for (head, poison) in [(heads[0], false), (heads[1], false), (heads[0], true)] {
            let spec = MlpSpec { input: 15, hidden: vec![64, 64], output: 9, head };
            let mut rng = Rng::seed_from_u64(11);
            let mut m = Mlp::new(spec, &mut rng);
            if poison {
                let s = m.slots()[2];
                m.params[s.w + 5] = f32::INFINITY;
            }
            let batch = 64;
            let x = batch_rows(&mut rng, 15, batch, None);
            let index: Vec<usize> = (0..batch).map(|b| (b * 7 + b / 9) % 9).collect();
            let value: Vec<f32> = (0..batch).map(|_| (rng.uniform() * 2.0 - 1.0) as f32 * 0.1).collect();
            let mut dense = vec![0.0f32; batch * 9];
            for b in 0..batch {
                dense[b * 9 + index[b]] = value[b];
            }
            let (mut ws, mut g1, mut g2) = (Workspace::default(), vec![0.0; m.params.len()], vec![1.0; m.params.len()]);
            m.forward(&x, batch, &mut ws);
            m.backward(&mut ws, &dense, &mut g1);
            m.forward(&x, batch, &mut ws);
            assert_eq!(m.one_hot_applies(&ws), head == Head::Linear && !poison, "{head:?}, poisoned {poison}: path");
            m.backward_one_hot(&mut ws, &index, &value, &mut g2);
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&g1), bits(&g2), "{head:?}, poisoned {poison}");
            assert_eq!(g1.iter().any(|v| !v.is_finite()), poison);
            // The ReLUs cut some units, and the gradient reaches every layer.
            assert!(ws.acts[1].contains(&0.0) && m.slots().iter().all(|s| g1[s.w..s.b].iter().any(|&v| v != 0.0)));
        }
    }

    #[test]
    fn gradients_match_finite_differences_linear_head() {
        check_gradients(Head::Linear, None);
    }

    #[test]
    fn gradients_match_finite_differences_on_the_sparse_path() {
        check_gradients(Head::Linear, Some(3));
        check_gradients(Head::Dueling { mean_subtract: true, separate: false }, Some(2));
    }

    #[test]
    fn sparse_batch_gradient_is_the_sum_of_dense_row_gradients() {
        // Grid-like rows: a mostly-constant encoding, a few cells and a counter that vary.
        let n_in = 73;
        let spec = MlpSpec { input: n_in, hidden: vec![32, 32], output: 3, head: Head::Linear };
        let mut rng = Rng::seed_from_u64(21);
        let m = Mlp::new(spec, &mut rng);
        let batch = 64;
        let mut x = Vec::new();
        for _ in 0..batch {
            let mut row: Vec<f32> = (0..n_in).map(|i| [1.0, 0.0, 0.0][i % 3]).collect();
            let cell = rng.index(24);
            row[cell * 3] = 10.0;
            row[cell * 3 + 2] = rng.index(4) as f32;
            row[n_in - 1] = rng.index(100) as f32;
            x.extend(row);
        }
        let c: Vec<f32> = (0..batch * 3).map(|_| (rng.uniform() * 2.0 - 1.0) as f32).collect();
        let mut ws = Workspace::default();
        let out = m.forward(&x, batch, &mut ws).to_vec();
        assert!(ws.sparse.is_some());
        let mut grads = vec![0.0; m.params.len()];
        m.backward(&mut ws, &c, &mut grads);
        let mut sum = vec![0.0f64; m.params.len()];
        let mut g1 = vec![0.0; m.params.len()];
        for b in 0..batch {
            let one = m.forward(&x[b * n_in..(b + 1) * n_in], 1, &mut ws).to_vec();
            assert!(ws.sparse.is_none());
            for j in 0..3 {
                assert!((one[j] - out[b * 3 + j]).abs() < 1e-4 * (1.0 + one[j].abs()), "row {b}");
            }
            m.backward(&mut ws, &c[b * 3..(b + 1) * 3], &mut g1);
            for (s, &g) in sum.iter_mut().zip(&g1) {
                *s += g as f64;
            }
        }
        for (i, (&g, &s)) in grads.iter().zip(&sum).enumerate() {
            assert!((g as f64 - s).abs() < 1e-3 * (1.0 + s.abs()), "parameter {i}: {g} vs {s}");
        }
    }

    #[test]
    fn a_batch_given_as_changes_from_a_base_computes_the_dense_batch() {
        // Grid-like rows as changes from a base row (every row changed, the first too):
        // outputs and gradients as for the same rows written out densely, on a network with
        // an input-major (sparse) first layer and on one without hidden layers (dense).
        let n_in = 73;
        let base: Vec<f32> = (0..n_in).map(|i| [1.0, 0.0, 0.0][i % 3]).collect();
        let mut rng = Rng::seed_from_u64(5);
        let batch = 64;
        let (mut rows, mut x) = (SparseBatch::default(), Vec::new());
        rows.clear();
        for _ in 0..batch {
            let mut row = base.clone();
            let cell = rng.index(24);
            for (i, v) in [(cell * 3, 10.0), (cell * 3 + 2, rng.index(4) as f32), (n_in - 1, rng.index(100) as f32)] {
                if v != base[i] {
                    rows.idx.push(i as u32);
                    rows.val.push(v - base[i]);
                }
                row[i] = v;
            }
            rows.end_row();
            x.extend(row);
        }
        for hidden in [vec![32, 32], vec![]] {
            let spec = MlpSpec { input: n_in, hidden: hidden.clone(), output: 3, head: Head::Linear };
            let m = Mlp::new(spec, &mut rng);
            let c: Vec<f32> = (0..batch * 3).map(|_| (rng.uniform() * 2.0 - 1.0) as f32).collect();
            let (mut ws, mut wd) = (Workspace::default(), Workspace::default());
            let sparse = m.forward_sparse(&base, &rows, &mut ws).to_vec();
            assert_eq!(ws.sparse.is_some(), !hidden.is_empty(), "the sparse path is taken when the layer allows");
            let dense = m.forward(&x, batch, &mut wd).to_vec();
            for (i, (&a, &b)) in sparse.iter().zip(&dense).enumerate() {
                assert!((a - b).abs() < 1e-4 * (1.0 + b.abs()), "output {i}: {a} vs {b}");
            }
            let (mut gs, mut gd) = (vec![0.0; m.params.len()], vec![0.0; m.params.len()]);
            m.backward(&mut ws, &c, &mut gs);
            m.backward(&mut wd, &c, &mut gd);
            for (i, (&a, &b)) in gs.iter().zip(&gd).enumerate() {
                assert!((a - b).abs() < 1e-3 * (1.0 + b.abs()), "parameter {i}: {a} vs {b}");
            }
            assert_eq!(m.infer_sparse(&base, &rows, &mut ws), &sparse[..]);
        }
    }

    #[test]
    fn sparse_and_dense_forward_agree_with_reference() {
        let spec = MlpSpec { input: 385, hidden: vec![32, 16], output: 3, head: Head::Linear };
        let mut rng = Rng::seed_from_u64(11);
        let m = Mlp::new(spec, &mut rng);
        let p64: Vec<f64> = m.params.iter().map(|&v| v as f64).collect();
        let mut sc = Scratch::default();
        for changes in [Some(20), None] {
            let batch = 17;
            let x = batch_rows(&mut rng, 385, batch, changes);
            let mut ws = Workspace::default();
            let out = m.forward(&x, batch, &mut ws).to_vec();
            assert_eq!(ws.sparse.is_some(), changes.is_some());
            for b in 0..batch {
                let xb = &x[b * 385..(b + 1) * 385];
                let r = reference_forward(&m, &p64, &xb.iter().map(|&v| v as f64).collect::<Vec<_>>());
                let one = m.forward_one(xb, &mut sc).to_vec();
                for j in 0..3 {
                    assert!((out[b * 3 + j] as f64 - r[j]).abs() < 1e-4 * (1.0 + r[j].abs()), "{changes:?} row {b}");
                    assert!((one[j] as f64 - r[j]).abs() < 1e-4 * (1.0 + r[j].abs()));
                }
            }
        }
    }

    #[test]
    fn infer_gives_the_forward_outputs_and_refuses_a_backward() {
        let spec = MlpSpec { input: 70, hidden: vec![9], output: 2, head: Head::Linear };
        let mut rng = Rng::seed_from_u64(4);
        let m = Mlp::new(spec, &mut rng);
        let x = batch_rows(&mut rng, 70, 5, Some(2));
        let mut ws = Workspace::default();
        let a = m.forward(&x, 5, &mut ws).to_vec();
        let b = m.infer(&x, 5, &mut ws).to_vec();
        assert_eq!(a, b);
        let caught = std::panic::catch_unwind(move || {
            let mut g = vec![0.0; m.params.len()];
            m.backward(&mut ws, &[0.0; 10], &mut g);
        });
        assert!(caught.is_err(), "backward after infer must refuse");
    }

    #[test]
    fn weights_round_trip_in_pytorch_layout() {
        let n = INPUT_MAJOR_MIN_INPUTS;
        let small = Mlp::zeros(MlpSpec { input: n - 1, hidden: vec![2], output: 2, head: Head::Linear });
        assert!(!small.slots[0].input_major);
        let mut m = Mlp::zeros(MlpSpec { input: n, hidden: vec![2], output: 2, head: Head::Linear });
        assert!(m.slots[0].input_major && !m.slots[1].input_major);
        // W = [[1, 2, 3, 0...], [4, 5, 6, 0...]] (out × in): y = W·x for x = (1, 10, 100, 0...).
        let mut w = vec![0.0; 2 * n];
        w[..3].copy_from_slice(&[1.0, 2.0, 3.0]);
        w[n..n + 3].copy_from_slice(&[4.0, 5.0, 6.0]);
        m.set_weight(0, &w);
        m.set_weight(1, &[1.0, 0.0, 0.0, 1.0]);
        assert_eq!(m.weight(0), w);
        let mut x = vec![0.0; n];
        x[..3].copy_from_slice(&[1.0, 10.0, 100.0]);
        let y = m.forward_one(&x, &mut Scratch::default()).to_vec();
        assert_eq!(y, vec![321.0, 654.0]);
    }

    #[test]
    fn two_stream_gradients_match_finite_differences_and_cross_weights_stay_zero() {
        for mean_subtract in [true, false] {
            check_gradients(Head::Dueling { mean_subtract, separate: true }, None);
        }
        check_gradients(Head::Dueling { mean_subtract: true, separate: true }, Some(2));
    }

    #[test]
    fn two_streams_compute_what_two_separate_networks_compute() {
        // The paper's eq. 13: V_β and A_α are two networks. Build both as plain networks from
        // the two-stream network's blocks and compare Q = V + A − mean(A).
        let (n_in, h, n) = (6, vec![5, 4], 3);
        let spec = MlpSpec {
            input: n_in,
            hidden: h.clone(),
            output: n,
            head: Head::Dueling { mean_subtract: true, separate: true },
        };
        let m = Mlp::new(spec, &mut Rng::seed_from_u64(8));
        assert_eq!(m.spec().describe(), "6-5-4-3 (dueling, two streams, mean-subtracted)");
        let stream = |value: bool| {
            let out = if value { 1 } else { n };
            let mut net = Mlp::zeros(MlpSpec { input: n_in, hidden: h.clone(), output: out, head: Head::Linear });
            let n_layers = m.slots().len();
            for l in 0..n_layers {
                let (s, t) = (m.slots()[l], net.slots()[l]);
                let w = m.weight(l);
                let rows: Vec<usize> = if l + 1 == n_layers {
                    if value {
                        vec![n]
                    } else {
                        (0..n).collect()
                    }
                } else if value {
                    (s.n_out / 2..s.n_out).collect()
                } else {
                    (0..s.n_out / 2).collect()
                };
                let cols: Vec<usize> = if l == 0 {
                    (0..s.n_in).collect()
                } else if value {
                    (s.n_in / 2..s.n_in).collect()
                } else {
                    (0..s.n_in / 2).collect()
                };
                let block: Vec<f32> = rows
                    .iter()
                    .flat_map(|&o| cols.iter().map(move |&i| (o, i)))
                    .map(|(o, i)| w[o * s.n_in + i])
                    .collect();
                net.set_weight(l, &block);
                for (k, &o) in rows.iter().enumerate() {
                    net.params[t.b + k] = m.params[s.b + o];
                }
            }
            net
        };
        let (v, a) = (stream(true), stream(false));
        let mut rng = Rng::seed_from_u64(2);
        let mut sc = Scratch::default();
        for _ in 0..20 {
            let x: Vec<f32> = (0..n_in).map(|_| (rng.uniform() * 4.0 - 2.0) as f32).collect();
            let vv = v.forward_one(&x, &mut sc)[0];
            let aa = a.forward_one(&x, &mut sc).to_vec();
            let mean = aa.iter().sum::<f32>() / n as f32;
            let q = m.forward_one(&x, &mut sc).to_vec();
            for j in 0..n {
                assert!((q[j] - (vv + aa[j] - mean)).abs() < 1e-5, "{q:?} vs V {vv} + A {aa:?}");
            }
        }
    }

    #[test]
    fn gradients_match_finite_differences_dueling_heads() {
        check_gradients(Head::Dueling { mean_subtract: true, separate: false }, None);
        check_gradients(Head::Dueling { mean_subtract: false, separate: false }, None);
    }

    #[test]
    fn batched_and_single_forward_agree_with_reference() {
        for head in [Head::Linear, Head::Dueling { mean_subtract: true, separate: false }] {
            let spec = MlpSpec { input: 15, hidden: vec![64, 64], output: 9, head };
            let mut rng = Rng::seed_from_u64(9);
            let m = Mlp::new(spec, &mut rng);
            let batch = 10;
            let x: Vec<f32> = (0..batch * 15).map(|_| (rng.uniform() * 30.0) as f32).collect();
            let mut ws = Workspace::default();
            let out = m.forward(&x, batch, &mut ws).to_vec();
            let mut sc = Scratch::default();
            let p64: Vec<f64> = m.params.iter().map(|&v| v as f64).collect();
            for b in 0..batch {
                let one = m.forward_one(&x[b * 15..b * 15 + 15], &mut sc).to_vec();
                let xb: Vec<f64> = x[b * 15..b * 15 + 15].iter().map(|&v| v as f64).collect();
                let r = reference_forward(&m, &p64, &xb);
                for j in 0..9 {
                    assert!((out[b * 9 + j] as f64 - r[j]).abs() < 1e-3 * (1.0 + r[j].abs()));
                    assert!((one[j] as f64 - r[j]).abs() < 1e-3 * (1.0 + r[j].abs()));
                }
            }
        }
    }

    #[test]
    fn init_is_seeded_and_bounded() {
        let spec = MlpSpec { input: 16, hidden: vec![64], output: 3, head: Head::Linear };
        let a = Mlp::new(spec.clone(), &mut Rng::seed_from_u64(1));
        let b = Mlp::new(spec.clone(), &mut Rng::seed_from_u64(1));
        let c = Mlp::new(spec, &mut Rng::seed_from_u64(2));
        assert_eq!(a, b);
        assert_ne!(a, c);
        let first = a.slots[0];
        assert!(a.params[first.w..first.b].iter().all(|w| w.abs() <= 0.25));
    }

    #[test]
    fn soft_update_moves_target_by_tau() {
        let spec = MlpSpec { input: 2, hidden: vec![], output: 1, head: Head::Linear };
        let mut t = Mlp::zeros(spec.clone());
        let mut o = Mlp::zeros(spec);
        o.params.fill(1.0);
        t.soft_update_from(&o, 0.001);
        assert!(t.params.iter().all(|&p| (p - 0.001).abs() < 1e-9));
    }

    #[test]
    fn dueling_mean_subtracted_q_has_value_as_mean() {
        let spec = MlpSpec {
            input: 1,
            hidden: vec![],
            output: 3,
            head: Head::Dueling { mean_subtract: true, separate: false },
        };
        let mut m = Mlp::zeros(spec);
        // head rows: A0, A1, A2, V; weights on the single input, biases zero.
        m.params[..4].copy_from_slice(&[1.0, 2.0, 6.0, 10.0]);
        let q = m.forward_one(&[1.0], &mut Scratch::default()).to_vec();
        // V = 10, A = (1, 2, 6), mean 3: Q = (8, 9, 13).
        assert_eq!(q, vec![8.0, 9.0, 13.0]);
    }
}
