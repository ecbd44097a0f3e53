//! A multilayer perceptron with ReLU hidden layers, a linear output layer and a
//! hand-written backward pass: the alpha-net's body (the paper uses two hidden layers of
//! 100, the default here).
//!
//! With layer sizes `s_0 (input), s_1, ..., s_L (output)` and `a_0 = input`,
//!
//! ```text
//! z_l = W_l a_{l-1} + b_l,   a_l = ReLU(z_l) for l < L,   o = a_L = z_L,
//! ```
//!
//! `W_l` is `s_l x s_{l-1}`. All parameters live in **one flat `Vec<f64>`**, layer after
//! layer, each layer's `W_l` row-major (`W_l[j][k]` at `offset_l + j * s_{l-1} + k`) then
//! its `b_l`. Gradients use the same layout, so an optimiser, a finite-difference check
//! along a random direction or a file format only ever see one slice.
//!
//! Backward (reverse mode, `δ_L = dL/do`):
//!
//! ```text
//! dL/dW_l += δ_l a_{l-1}^T,   dL/db_l += δ_l,   δ_{l-1} = (W_l^T δ_l) ⊙ 1[z_{l-1} > 0].
//! ```
//!
//! Convention at the ReLU kink: `ReLU'(0) = 0` (PyTorch's choice, so the paper's training
//! sees the same one-sided derivative). Since `a = max(z, 0)`, `z > 0` exactly when
//! `a > 0`, so the backward reads the mask from the stored activations.
//!
//! Forward and backward never allocate: they work in a caller-owned [`MlpWorkspace`],
//! allocated once per architecture and reused. The backward *accumulates* into the
//! caller's gradient slice, so a trainer can sum episodes in a fixed order.
//!
//! Initialisation (the paper initialises with positive random numbers): every weight and
//! bias uniform in `(0, init_scale)` (open interval, default `0.04`), drawn in flat-layout
//! order from a `Xoshiro256PlusPlus` seeded with `seed_from_u64(seed)`, so a seed fixes the
//! network on every platform.
//!
//! Sizes are bounded ([`crate::limits`]): every layer at most
//! [`MAX_LAYER_SIZE`], at most [`MAX_LAYERS`] affine layers and
//! [`MAX_PARAMS`] parameters, checked (with exact arithmetic) before anything is
//! allocated, by the constructors and on load.

use std::ops::Range;

use rand::SeedableRng;
use rand::distr::Open01;
use rand::rngs::Xoshiro256PlusPlus;
use rand::{Rng, RngExt};
use serde::ser::Error as _;
use serde::{Deserialize, Serialize, Serializer};

use crate::error::{AlphaNetError, Result, check_finite, check_len, check_limit};
use crate::limits::{MAX_LAYER_SIZE, MAX_LAYERS, MAX_PARAMS};
use crate::persist::{MlpRecord, MlpRecordRef};

/// Default hidden layer sizes (the paper's two layers of 100).
pub const DEFAULT_HIDDEN: [usize; 2] = [100, 100];
/// Default initialisation scale: parameters uniform in `(0, 0.04)`.
pub const DEFAULT_INIT_SCALE: f64 = 0.04;

/// Architecture and initialisation choices of an [`Mlp`] (input and output dimensions are
/// fixed by the problem and passed separately).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MlpConfig {
    /// Sizes of the hidden layers, input side first; each in `1..=MAX_LAYER_SIZE`, at most
    /// `MAX_LAYERS - 1` of them ([`crate::limits`]). May be empty (a single affine layer).
    pub hidden: Vec<usize>,
    /// Weights and biases are drawn uniform in `(0, init_scale)`; must be finite and
    /// positive.
    pub init_scale: f64,
}

impl Default for MlpConfig {
    fn default() -> Self {
        Self {
            hidden: DEFAULT_HIDDEN.to_vec(),
            init_scale: DEFAULT_INIT_SCALE,
        }
    }
}

/// A ReLU MLP with a linear output layer and all parameters in one flat vector (layout in
/// the [module docs](self)).
///
/// Serde (de)serialises it as the payload that [`Mlp::save_json`] writes,
/// `{"input_dim", "hidden", "output_dim", "params"}`, validated on the way in (a legacy
/// version-1 record with `format` / `format_version` tags is accepted too), so it can be
/// embedded in a checkpoint. Serialising a network with a non-finite parameter is an
/// error (JSON has no NaN; it would otherwise become `null`).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(try_from = "MlpRecord")]
pub struct Mlp {
    /// `[s_0, s_1, ..., s_L]`; always at least two entries, all in `1..=MAX_LAYER_SIZE`,
    /// at most `MAX_LAYERS + 1` of them (checked by the constructors), which the indexing
    /// below relies on.
    sizes: Vec<usize>,
    /// `offsets[l]` is where layer `l`'s block (`W` then `b`) starts; `offsets[L]` is the
    /// total parameter count.
    offsets: Vec<usize>,
    params: Vec<f64>,
}

impl Mlp {
    /// A network `input_dim -> config.hidden... -> output_dim` with parameters drawn
    /// uniform in `(0, config.init_scale)` from `Xoshiro256PlusPlus::seed_from_u64(seed)`.
    ///
    /// # Errors
    /// [`AlphaNetError::ZeroDimension`] if any layer size is 0, the size errors of
    /// [`Mlp::param_count`] above the [limits](crate::limits),
    /// [`AlphaNetError::InvalidInitScale`] if the scale is not finite and positive.
    ///
    /// # Example
    /// ```
    /// use alphanet::{Mlp, MlpConfig};
    /// let net = Mlp::new(9, 2, &MlpConfig::default(), 7)?;
    /// assert_eq!(net.layer_sizes(), &[9, 100, 100, 2]);
    /// assert_eq!(net.num_params(), (9 * 100 + 100) + (100 * 100 + 100) + (100 * 2 + 2));
    /// assert!(net.params().iter().all(|&w| w > 0.0 && w < 0.04));
    /// # Ok::<(), alphanet::AlphaNetError>(())
    /// ```
    pub fn new(input_dim: usize, output_dim: usize, config: &MlpConfig, seed: u64) -> Result<Self> {
        let scale = config.init_scale;
        if !(scale.is_finite() && scale > 0.0) {
            return Err(AlphaNetError::InvalidInitScale(scale));
        }
        let (sizes, offsets) = architecture(input_dim, &config.hidden, output_dim)?;
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let params = (0..offsets[offsets.len() - 1])
            .map(|_| scale * uniform_open01(&mut rng))
            .collect();
        Ok(Self {
            sizes,
            offsets,
            params,
        })
    }

    /// A network with the given architecture and flat parameter vector (layout in the
    /// [module docs](self)).
    ///
    /// # Errors
    /// [`AlphaNetError::ZeroDimension`] if a layer size is 0, the size errors of
    /// [`Mlp::param_count`], [`AlphaNetError::LengthMismatch`] if `params` does not have
    /// the architecture's length, [`AlphaNetError::NonFinite`] if an entry is NaN/infinite.
    ///
    /// # Example
    /// ```
    /// use alphanet::Mlp;
    /// // 2 -> 1: o = 3 x_0 - x_1 + 0.5
    /// let net = Mlp::from_params(2, &[], 1, vec![3.0, -1.0, 0.5])?;
    /// let mut ws = net.workspace();
    /// assert_eq!(net.forward(&[1.0, 2.0], &mut ws)?, &[1.5]);
    /// # Ok::<(), alphanet::AlphaNetError>(())
    /// ```
    pub fn from_params(
        input_dim: usize,
        hidden: &[usize],
        output_dim: usize,
        params: Vec<f64>,
    ) -> Result<Self> {
        let (sizes, offsets) = architecture(input_dim, hidden, output_dim)?;
        check_len("params", offsets[offsets.len() - 1], params.len())?;
        check_finite("params", &params)?;
        Ok(Self {
            sizes,
            offsets,
            params,
        })
    }

    /// The number of parameters of the architecture `input_dim -> hidden... -> output_dim`,
    /// `sum_l s_l (s_{l-1} + 1)`, after checking every size against the
    /// [limits](crate::limits); allocates nothing proportional to the sizes, so a caller can
    /// validate a configuration before building anything.
    ///
    /// # Errors
    /// [`AlphaNetError::ZeroDimension`] for a zero size, [`AlphaNetError::TooLarge`] for a
    /// layer above [`MAX_LAYER_SIZE`] or more than [`MAX_LAYERS`] layers,
    /// [`AlphaNetError::TooManyParameters`] above [`MAX_PARAMS`].
    ///
    /// # Example
    /// ```
    /// use alphanet::{AlphaNetError, Mlp};
    /// assert_eq!(Mlp::param_count(9, &[100, 100], 2)?, 11_302);
    /// let err = Mlp::param_count(9, &[1 << 40], 2).unwrap_err();
    /// assert_eq!(err.to_string(), "hidden[0] = 1099511627776 exceeds the limit 65536");
    /// # Ok::<(), AlphaNetError>(())
    /// ```
    pub fn param_count(input_dim: usize, hidden: &[usize], output_dim: usize) -> Result<usize> {
        let (_, offsets) = architecture(input_dim, hidden, output_dim)?;
        Ok(offsets[offsets.len() - 1])
    }

    /// A workspace sized for this architecture, to pass to [`Mlp::forward`] and
    /// [`Mlp::backward`]. Allocate once and reuse.
    #[must_use]
    pub fn workspace(&self) -> MlpWorkspace {
        MlpWorkspace::new(self)
    }

    /// Input dimension `s_0`.
    #[must_use]
    pub fn input_dim(&self) -> usize {
        self.sizes[0]
    }

    /// Output dimension `s_L`.
    #[must_use]
    pub fn output_dim(&self) -> usize {
        self.sizes[self.sizes.len() - 1]
    }

    /// Hidden layer sizes `s_1..s_{L-1}`.
    #[must_use]
    pub fn hidden_sizes(&self) -> &[usize] {
        &self.sizes[1..self.sizes.len() - 1]
    }

    /// All layer sizes `[s_0, ..., s_L]`.
    #[must_use]
    pub fn layer_sizes(&self) -> &[usize] {
        &self.sizes
    }

    /// Number of affine layers `L` (hidden layers + 1).
    #[must_use]
    pub fn num_layers(&self) -> usize {
        self.sizes.len() - 1
    }

    /// Total number of parameters.
    #[must_use]
    pub fn num_params(&self) -> usize {
        self.params.len()
    }

    /// The flat parameter vector.
    #[must_use]
    pub fn params(&self) -> &[f64] {
        &self.params
    }

    /// The flat parameter vector, mutably (for an optimiser step). Non-finite values
    /// written here make the next forward fail with [`AlphaNetError::NonFinite`] on the
    /// output, and [`Mlp::save_json`] refuse to save.
    pub fn params_mut(&mut self) -> &mut [f64] {
        &mut self.params
    }

    /// Range of `W_layer` (0-based layer index) in the flat vector, or `None` if
    /// `layer >= num_layers()`.
    #[must_use]
    pub fn weight_range(&self, layer: usize) -> Option<Range<usize>> {
        let start = *self.offsets.get(layer)?;
        let len = self.sizes.get(layer + 1)? * self.sizes[layer];
        Some(start..start + len)
    }

    /// Range of `b_layer` (0-based layer index) in the flat vector, or `None` if
    /// `layer >= num_layers()`.
    #[must_use]
    pub fn bias_range(&self, layer: usize) -> Option<Range<usize>> {
        let w = self.weight_range(layer)?;
        Some(w.end..self.offsets[layer + 1])
    }

    /// Forward pass: fills `ws` with every layer's activation and returns the output `o`.
    /// Allocation-free.
    ///
    /// # Errors
    /// [`AlphaNetError::WorkspaceMismatch`] if `ws` was built for another architecture,
    /// [`AlphaNetError::LengthMismatch`] / [`AlphaNetError::NonFinite`] for a bad `input`,
    /// [`AlphaNetError::NonFinite`] (`what = "output"`) if the output overflows or the
    /// parameters are not finite. After an error (other than a workspace mismatch) the
    /// workspace holds no forward pass.
    pub fn forward<'w>(&self, input: &[f64], ws: &'w mut MlpWorkspace) -> Result<&'w [f64]> {
        self.check_workspace(ws)?;
        ws.filled = false;
        check_len("input", self.input_dim(), input.len())?;
        check_finite("input", input)?;
        let n_layers = self.num_layers();
        ws.acts[..input.len()].copy_from_slice(input);
        for l in 0..n_layers {
            let (n_in, n_out) = (self.sizes[l], self.sizes[l + 1]);
            let (w, b) = self.layer_params(l);
            let (before, after) = ws.acts.split_at_mut(ws.act_offsets[l + 1]);
            let a_in = &before[ws.act_offsets[l]..];
            let a_out = &mut after[..n_out];
            let hidden = l + 1 < n_layers;
            let act = |z: f64| if hidden { relu(z) } else { z };
            // Four rows at a time: four independent sets of accumulators keep the adder
            // busy where one row's chain would wait on each addition. Each row's sum is
            // still exactly `dot(row, a_in)` (same terms, same order).
            let blocks = w.chunks_exact(4 * n_in);
            let tail = blocks.remainder();
            let mut j = 0;
            for block in blocks {
                let z = dot4(block, a_in);
                for k in 0..4 {
                    a_out[j + k] = act(b[j + k] + z[k]);
                }
                j += 4;
            }
            for row in tail.chunks_exact(n_in) {
                a_out[j] = act(b[j] + dot(row, a_in));
                j += 1;
            }
        }
        check_finite("output", ws.output())?;
        ws.filled = true;
        Ok(ws.output())
    }

    /// A bound on every output for every input in the box `|input_k| <= input_bound`:
    /// with `B_0 = input_bound` and, layer by layer,
    /// `B_l = max_j (sum_k |W_l[j][k]| B_{l-1} + |b_l[j]|)` (ReLU never increases a
    /// magnitude), `|o_j| <= B_L`. Every partial sum of the forward is bounded by the same
    /// terms, so a bound far below `f64::MAX` proves that the forward cannot overflow (the
    /// bound itself is computed in floating point, to within a relative `n 2^-53` for
    /// rows of length `n`). One pass over the parameters, no allocation; non-finite
    /// parameters or `input_bound` give a non-finite bound.
    ///
    /// # Example
    /// ```
    /// use alphanet::mlp::{Mlp, MlpConfig};
    /// let config = MlpConfig { hidden: vec![3], ..MlpConfig::default() };
    /// let net = Mlp::new(2, 1, &config, 0)?;
    /// let bound = net.output_bound(10.0);
    /// let mut ws = net.workspace();
    /// let o = net.forward(&[10.0, -10.0], &mut ws)?[0];
    /// assert!(o.abs() <= bound && bound < 1.0);
    /// # Ok::<(), alphanet::AlphaNetError>(())
    /// ```
    #[must_use]
    pub fn output_bound(&self, input_bound: f64) -> f64 {
        let mut bound = input_bound.abs();
        for l in 0..self.num_layers() {
            let n_in = self.sizes[l];
            let (w, b) = self.layer_params(l);
            let mut next = 0.0_f64;
            for (row, &b_j) in w.chunks_exact(n_in).zip(b) {
                let mut sum = [0.0; 4];
                let chunks = row.chunks_exact(4);
                let tail: f64 = chunks.remainder().iter().map(|v| v.abs()).sum();
                for c in chunks {
                    for i in 0..4 {
                        sum[i] += c[i].abs();
                    }
                }
                let row_sum = (sum[0] + sum[1]) + (sum[2] + sum[3]) + tail;
                // `max` would drop a NaN; a non-finite row must make the bound non-finite.
                let candidate = row_sum * bound + b_j.abs();
                next = if candidate > next || candidate.is_nan() {
                    candidate
                } else {
                    next
                };
            }
            bound = next;
        }
        bound
    }

    /// Backward pass of the last [`Mlp::forward`] held in `ws`: given `o_bar = dL/do`,
    /// **adds** `dL/dparams` to `grad` (flat layout, length [`Mlp::num_params`]) and, if
    /// given, **adds** `dL/dinput` to `input_bar`. Allocation-free; `ws` keeps its forward
    /// pass, so the backward may be repeated.
    ///
    /// # Errors
    /// [`AlphaNetError::WorkspaceMismatch`], [`AlphaNetError::BackwardBeforeForward`],
    /// [`AlphaNetError::LengthMismatch`] for `o_bar`, `grad` or `input_bar`,
    /// [`AlphaNetError::NonFinite`] for `o_bar`. Nothing is written on error.
    pub fn backward(
        &self,
        ws: &mut MlpWorkspace,
        o_bar: &[f64],
        grad: &mut [f64],
        input_bar: Option<&mut [f64]>,
    ) -> Result<()> {
        self.check_workspace(ws)?;
        if !ws.filled {
            return Err(AlphaNetError::BackwardBeforeForward("MLP workspace"));
        }
        check_len("o_bar", self.output_dim(), o_bar.len())?;
        check_finite("o_bar", o_bar)?;
        check_len("grad", self.num_params(), grad.len())?;
        if let Some(ib) = &input_bar {
            check_len("input_bar", self.input_dim(), ib.len())?;
        }
        let want_input = input_bar.is_some();
        ws.delta[..o_bar.len()].copy_from_slice(o_bar);
        for l in (0..self.num_layers()).rev() {
            let (n_in, n_out) = (self.sizes[l], self.sizes[l + 1]);
            let (w, _) = self.layer_params(l);
            let a_in = &ws.acts[ws.act_offsets[l]..ws.act_offsets[l + 1]];
            let (g_w, g_b) = grad[self.offsets[l]..self.offsets[l + 1]].split_at_mut(n_in * n_out);
            let delta = &ws.delta[..n_out];
            for ((g_row, g_bj), &d) in g_w.chunks_exact_mut(n_in).zip(g_b).zip(delta) {
                *g_bj += d;
                // Rows with a zero sensitivity (ReLU off) contribute nothing; skipping
                // them halves the work of a typical backward.
                if d != 0.0 {
                    axpy(g_row, d, a_in);
                }
            }
            if l == 0 && !want_input {
                break;
            }
            let prev = &mut ws.delta_prev[..n_in];
            prev.fill(0.0);
            // The rows with a non-zero sensitivity, four at a time: `prev` is read and
            // written once per four rows, and every entry still adds the rows' terms one
            // by one in row order (the same sums as one `axpy` per row).
            let mut group = [0usize; 4];
            let mut filled = 0;
            for (j, &d) in delta.iter().enumerate() {
                if d == 0.0 {
                    continue;
                }
                group[filled] = j;
                filled += 1;
                if filled == 4 {
                    let row = |k: usize| &w[group[k] * n_in..(group[k] + 1) * n_in];
                    let ds = group.map(|j| delta[j]);
                    axpy4(prev, ds, [row(0), row(1), row(2), row(3)]);
                    filled = 0;
                }
            }
            for &j in &group[..filled] {
                axpy(prev, delta[j], &w[j * n_in..(j + 1) * n_in]);
            }
            if l > 0 {
                for (p, &a) in prev.iter_mut().zip(a_in) {
                    if a <= 0.0 {
                        *p = 0.0;
                    }
                }
            }
            std::mem::swap(&mut ws.delta, &mut ws.delta_prev);
        }
        if let Some(ib) = input_bar {
            for (x, &d) in ib.iter_mut().zip(&ws.delta[..self.input_dim()]) {
                *x += d;
            }
        }
        Ok(())
    }

    /// `(W_l, b_l)` of layer `l`.
    fn layer_params(&self, l: usize) -> (&[f64], &[f64]) {
        let block = &self.params[self.offsets[l]..self.offsets[l + 1]];
        block.split_at(self.sizes[l] * self.sizes[l + 1])
    }

    fn check_workspace(&self, ws: &MlpWorkspace) -> Result<()> {
        if ws.sizes == self.sizes {
            Ok(())
        } else {
            Err(AlphaNetError::WorkspaceMismatch {
                workspace: ws.sizes.clone(),
                network: self.sizes.clone(),
            })
        }
    }

    /// The borrowed serialisation record.
    pub(crate) fn record(&self) -> MlpRecordRef<'_> {
        MlpRecordRef {
            input_dim: self.input_dim(),
            hidden: self.hidden_sizes(),
            output_dim: self.output_dim(),
            params: &self.params,
        }
    }
}

impl Serialize for Mlp {
    fn serialize<S: Serializer>(&self, serializer: S) -> std::result::Result<S::Ok, S::Error> {
        check_finite("params", &self.params).map_err(S::Error::custom)?;
        self.record().serialize(serializer)
    }
}

/// Caller-owned buffers for one forward/backward of an [`Mlp`]: every layer's activation
/// and two sensitivity vectors. Build with [`Mlp::workspace`]; reuse across calls.
#[derive(Clone, Debug)]
pub struct MlpWorkspace {
    sizes: Vec<usize>,
    /// `a_0, a_1, ..., a_L` back to back.
    acts: Vec<f64>,
    /// Start of `a_l` in `acts`, plus the total length at the end.
    act_offsets: Vec<usize>,
    delta: Vec<f64>,
    delta_prev: Vec<f64>,
    filled: bool,
}

impl MlpWorkspace {
    /// A workspace for `mlp`'s architecture (same as [`Mlp::workspace`]).
    ///
    /// # Example
    /// ```
    /// use alphanet::{Mlp, MlpConfig, MlpWorkspace};
    /// let net = Mlp::new(3, 1, &MlpConfig::default(), 0)?;
    /// let mut ws = MlpWorkspace::new(&net);
    /// let o = net.forward(&[0.1, 0.2, 0.3], &mut ws)?[0];
    /// assert_eq!(ws.output(), &[o]);
    /// # Ok::<(), alphanet::AlphaNetError>(())
    /// ```
    #[must_use]
    pub fn new(mlp: &Mlp) -> Self {
        let sizes = mlp.sizes.clone();
        // Plain sums cannot overflow: the constructors bound every size by MAX_LAYER_SIZE
        // and their number by MAX_LAYERS + 1.
        let mut act_offsets = Vec::with_capacity(sizes.len() + 1);
        let mut total = 0;
        for &s in &sizes {
            act_offsets.push(total);
            total += s;
        }
        act_offsets.push(total);
        let widest = sizes.iter().copied().max().unwrap_or(0);
        Self {
            sizes,
            acts: vec![0.0; total],
            act_offsets,
            delta: vec![0.0; widest],
            delta_prev: vec![0.0; widest],
            filled: false,
        }
    }

    /// The output `o` of the last successful forward (zeros before the first one).
    #[must_use]
    pub fn output(&self) -> &[f64] {
        let n = self.act_offsets.len();
        &self.acts[self.act_offsets[n - 2]..self.act_offsets[n - 1]]
    }

    /// Activation `a_layer` of the last forward: `layer = 0` is the input, `1..L-1` the
    /// hidden layers after ReLU, `L` the output. `None` if `layer > L`.
    #[must_use]
    pub fn activation(&self, layer: usize) -> Option<&[f64]> {
        let start = *self.act_offsets.get(layer)?;
        let end = *self.act_offsets.get(layer + 1)?;
        Some(&self.acts[start..end])
    }

    /// Layer sizes `[s_0, ..., s_L]` this workspace was built for.
    #[must_use]
    pub fn layer_sizes(&self) -> &[usize] {
        &self.sizes
    }

    /// Whether the workspace holds a forward pass that a backward can use.
    #[must_use]
    pub fn has_forward(&self) -> bool {
        self.filled
    }
}

/// The layer sizes `[input_dim, hidden..., output_dim]` and the start of each layer's
/// `(W, b)` block (plus the total count at the end), after checking every size against
/// the limits. Nothing proportional to a size is allocated before the checks pass.
fn architecture(
    input_dim: usize,
    hidden: &[usize],
    output_dim: usize,
) -> Result<(Vec<usize>, Vec<usize>)> {
    let check = |what: &dyn Fn() -> String, s: usize| {
        if s == 0 {
            return Err(AlphaNetError::ZeroDimension { what: what() });
        }
        check_limit(what, s, MAX_LAYER_SIZE)
    };
    check(&|| "input_dim".into(), input_dim)?;
    check_limit(
        || "number of layers (hidden.len() + 1)".into(),
        hidden.len().saturating_add(1),
        MAX_LAYERS,
    )?;
    for (i, &h) in hidden.iter().enumerate() {
        check(&|| format!("hidden[{i}]"), h)?;
    }
    check(&|| "output_dim".into(), output_dim)?;
    let sizes: Vec<usize> = std::iter::once(input_dim)
        .chain(hidden.iter().copied())
        .chain(std::iter::once(output_dim))
        .collect();
    // Exact in u64: at most MAX_LAYERS terms of at most MAX_LAYER_SIZE * (MAX_LAYER_SIZE + 1)
    // is below 2^39; saturation would only make an impossible overflow a rejection.
    let count = sizes.windows(2).fold(0u64, |acc, w| {
        let (n_in, n_out) = (w[0] as u64, w[1] as u64);
        acc.saturating_add(n_out.saturating_mul(n_in.saturating_add(1)))
    });
    if count > MAX_PARAMS as u64 {
        return Err(AlphaNetError::TooManyParameters {
            sizes,
            count,
            limit: MAX_PARAMS,
        });
    }
    // Every partial sum is at most `count <= MAX_PARAMS`, so the usize arithmetic is exact.
    let mut offsets = Vec::with_capacity(sizes.len());
    let mut total = 0;
    offsets.push(0);
    for pair in sizes.windows(2) {
        total += pair[1] * (pair[0] + 1);
        offsets.push(total);
    }
    Ok((sizes, offsets))
}

fn uniform_open01<R: Rng>(rng: &mut R) -> f64 {
    rng.sample::<f64, _>(Open01)
}

#[inline]
fn relu(z: f64) -> f64 {
    if z > 0.0 { z } else { 0.0 }
}

/// `sum_k a_k b_k` with four independent accumulators (fixed order, so deterministic).
#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    let mut acc = [0.0; 4];
    for (x, y) in ca.zip(cb) {
        for i in 0..4 {
            acc[i] += x[i] * y[i];
        }
    }
    let mut s = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}

/// `dot(row_k, x)` of the four consecutive rows `rows = [row_0, .., row_3]` (each of
/// length `x.len()`), every one summed in exactly the order [`dot`] uses.
#[inline]
fn dot4(rows: &[f64], x: &[f64]) -> [f64; 4] {
    let n = x.len();
    let (r0, rest) = rows.split_at(n);
    let (r1, rest) = rest.split_at(n);
    let (r2, r3) = rest.split_at(n);
    let chunks = n / 4;
    let mut acc = [[0.0; 4]; 4];
    for c in 0..chunks {
        let xs = &x[4 * c..4 * c + 4];
        for (k, row) in [r0, r1, r2, r3].into_iter().enumerate() {
            let ys = &row[4 * c..4 * c + 4];
            for i in 0..4 {
                acc[k][i] += ys[i] * xs[i];
            }
        }
    }
    let mut out = [0.0; 4];
    for (k, row) in [r0, r1, r2, r3].into_iter().enumerate() {
        let a = &acc[k];
        let mut s = (a[0] + a[1]) + (a[2] + a[3]);
        for i in 4 * chunks..n {
            s += row[i] * x[i];
        }
        out[k] = s;
    }
    out
}

/// `y += alpha_0 x_0; y += alpha_1 x_1; ...` entry by entry, in that order.
#[inline]
fn axpy4(y: &mut [f64], alpha: [f64; 4], x: [&[f64]; 4]) {
    let n = y.len();
    let [x0, x1, x2, x3] = x.map(|r| &r[..n]);
    for i in 0..n {
        let mut v = y[i];
        v += alpha[0] * x0[i];
        v += alpha[1] * x1[i];
        v += alpha[2] * x2[i];
        v += alpha[3] * x3[i];
        y[i] = v;
    }
}

/// `y += alpha x`.
#[inline]
fn axpy(y: &mut [f64], alpha: f64, x: &[f64]) {
    for (yi, &xi) in y.iter_mut().zip(x) {
        *yi += alpha * xi;
    }
}
