//! The alpha-net: the normalised input, the [`Mlp`], and the bounded [head](crate::head),
//!
//! ```text
//! l_0 = [e, x_0, c],   u = (l_0 - offset) .* scale,   o = MLP(u),   p = head(o, eta0),
//! ```
//!
//! and its backward from `dL/dp` to `dL/dparams` and, optionally, to the raw inputs `e`,
//! `x_0`, `c` and to `eta0`:
//!
//! ```text
//! ō = head_backward(p̄),   (θ̄, ū) = MLP_backward(ō),   l̄_0 = ū .* scale,
//! ```
//!
//! plus `dL/deta0` through the validity bounds of the head. Layout and normalisation are
//! described in [`crate::layout`]; the output dimension is the system order `r`
//! (`1 <= r <= MAX_ORDER`).
//!
//! The net is evaluated once per episode and per obstacle (the same net for every
//! obstacle, as in the paper's multi-obstacle test). The caller computes
//! `eta0 = [h, h', ..., h^(r-1)]` at `x_0` from the obstacle's barrier and chains
//! `eta0_bar` back through it if it needs gradients in `e` or `x_0` beyond the network's
//! direct ones.

use serde::ser::Error as _;
use serde::{Deserialize, Serialize, Serializer};

use crate::error::{AlphaNetError, Result, check_finite, check_len, check_limit};
use crate::head::{HeadTape, head_backward, head_forward};
use crate::layout::{ELLIPSE_ENV_DIM, InputLayout};
use crate::limits::MAX_ORDER;
use crate::mlp::{Mlp, MlpConfig, MlpWorkspace};
use crate::persist::{AlphaNetRecord, AlphaNetRecordRef};

/// The alpha-net: input layout, input normalisation, an [`Mlp`] with input
/// `env_dim + state_dim + context_dim` and output `r`, and the bounded head.
///
/// Serde (de)serialises it as the payload of [`AlphaNet::save_json`] (layout, hidden
/// sizes, order, normalisation, flat parameters), validated on the way in; serialising a
/// net with a non-finite parameter is an error.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(try_from = "AlphaNetRecord")]
pub struct AlphaNet {
    /// What the net was trained for (free text set by the trainer; empty if unknown).
    task: String,
    layout: InputLayout,
    mlp: Mlp,
    /// `offset` of `u = (l_0 - offset) .* scale`, length `input_dim`, finite.
    offset: Vec<f64>,
    /// `scale`, length `input_dim`, finite and non-zero.
    scale: Vec<f64>,
}

/// Where [`AlphaNet::poles_backward`] adds the gradients with respect to the raw inputs:
/// `dL/de`, `dL/dx_0`, `dL/dc` (the network's direct dependence, through the
/// normalisation) and `dL/deta0` (through the validity bounds).
#[derive(Debug)]
pub struct PolesInputBar<'a> {
    /// `dL/de`, accumulated (length `env_dim`).
    pub e_bar: &'a mut [f64],
    /// `dL/dx_0` through the network input, accumulated (length `state_dim`).
    pub x0_bar: &'a mut [f64],
    /// `dL/dc`, accumulated (length `context_dim`, possibly empty).
    pub context_bar: &'a mut [f64],
    /// `dL/deta0` through the bounds, accumulated (length `r`).
    pub eta0_bar: &'a mut [f64],
}

impl AlphaNet {
    /// A seeded alpha-net with input layout `layout`, `order` poles (the system order
    /// `r`), hidden layers `config.hidden` (default `[100, 100]`), parameters uniform in
    /// `(0, config.init_scale)` from `Xoshiro256PlusPlus::seed_from_u64(seed)` and the
    /// identity normalisation.
    ///
    /// # Errors
    /// Those of [`InputLayout::input_dim`]; [`AlphaNetError::ZeroDimension`] /
    /// [`AlphaNetError::TooLarge`] for `order` outside `1..=MAX_ORDER`; those of
    /// [`Mlp::new`].
    ///
    /// # Example
    /// ```
    /// use alphanet::{AlphaNet, InputLayout, MlpConfig};
    /// // Double integrator, one ellipse e = [c_x, c_y, l1, l2, theta], no context.
    /// let net = AlphaNet::new(InputLayout::single_ellipse(4), 2, &MlpConfig::default(), 0)?;
    /// assert_eq!((net.input_dim(), net.order(), net.num_params()), (9, 2, 11_302));
    /// let mut ws = net.workspace();
    /// let e = [0.0, 0.0, 6.0, 6.0, 0.0];
    /// let x0 = [-1.0, 0.0, 0.0, 0.0];
    /// // eta0 = [h, h'] at x0 for the circle h = 6 |y|^2 - 1 at rest: [5, 0].
    /// let mut p = [0.0; 2];
    /// net.poles(&e, &x0, &[], &[5.0, 0.0], 0.1, &mut ws, &mut p)?;
    /// assert!(p[0] >= 0.1 && p[1] >= 0.1);
    /// # Ok::<(), alphanet::AlphaNetError>(())
    /// ```
    pub fn new(layout: InputLayout, order: usize, config: &MlpConfig, seed: u64) -> Result<Self> {
        let input_dim = layout.input_dim()?;
        check_order(order)?;
        Ok(Self::identity(
            layout,
            Mlp::new(input_dim, order, config, seed)?,
        ))
    }

    /// Wraps an existing network whose input dimension is `layout`'s and whose output
    /// dimension is the order, with the identity normalisation.
    ///
    /// # Errors
    /// Those of [`InputLayout::input_dim`], [`AlphaNetError::LayoutMismatch`] if the
    /// network's input dimension differs, [`AlphaNetError::TooLarge`] if its output
    /// dimension exceeds [`MAX_ORDER`].
    ///
    /// # Example
    /// ```
    /// use alphanet::{AlphaNet, InputLayout, Mlp, MlpConfig};
    /// // Quadruple integrator (n = 8, r = 4) seeing a 5-entry ellipse and 2 context values.
    /// let layout = InputLayout { env_dim: 5, state_dim: 8, context_dim: 2 };
    /// let net = AlphaNet::from_mlp(layout, Mlp::new(15, 4, &MlpConfig::default(), 0)?)?;
    /// assert_eq!((net.layout(), net.order()), (layout, 4));
    /// # Ok::<(), alphanet::AlphaNetError>(())
    /// ```
    pub fn from_mlp(layout: InputLayout, mlp: Mlp) -> Result<Self> {
        let expected = layout.input_dim()?;
        if mlp.input_dim() != expected {
            return Err(AlphaNetError::LayoutMismatch {
                layout,
                expected,
                input_dim: mlp.input_dim(),
            });
        }
        check_order(mlp.output_dim())?;
        Ok(Self::identity(layout, mlp))
    }

    /// The version-1 reading of a bare network: input `[e, x_0]` with the 5-entry ellipse
    /// `e` ([`InputLayout::single_ellipse`]), no context, identity normalisation. This is
    /// how files and checkpoints written before the layout existed are interpreted.
    ///
    /// # Errors
    /// [`AlphaNetError::NotAnAlphaNet`] if `mlp.input_dim() <= 5`, and those of
    /// [`AlphaNet::from_mlp`].
    ///
    /// # Example
    /// ```
    /// use alphanet::{AlphaNet, InputLayout, Mlp, MlpConfig};
    /// let net = AlphaNet::from_legacy_mlp(Mlp::new(9, 2, &MlpConfig::default(), 0)?)?;
    /// assert_eq!(net.layout(), InputLayout::single_ellipse(4));
    /// # Ok::<(), alphanet::AlphaNetError>(())
    /// ```
    pub fn from_legacy_mlp(mlp: Mlp) -> Result<Self> {
        if mlp.input_dim() <= ELLIPSE_ENV_DIM {
            return Err(AlphaNetError::NotAnAlphaNet(mlp.input_dim()));
        }
        let layout = InputLayout::single_ellipse(mlp.input_dim() - ELLIPSE_ENV_DIM);
        Self::from_mlp(layout, mlp)
    }

    /// The same net with the input normalisation `u = (l_0 - offset) .* scale`
    /// (entrywise, both of length `input_dim`; see [`crate::layout`]).
    ///
    /// # Errors
    /// [`AlphaNetError::LengthMismatch`] (`input_offset`, `input_scale`),
    /// [`AlphaNetError::NonFinite`] for a non-finite offset,
    /// [`AlphaNetError::InvalidScale`] for a zero or non-finite scale.
    ///
    /// # Example
    /// ```
    /// use alphanet::{AlphaNet, InputLayout, MlpConfig};
    /// let cfg = MlpConfig { hidden: vec![8], ..MlpConfig::default() };
    /// let layout = InputLayout { env_dim: 1, state_dim: 1, context_dim: 0 };
    /// // Centre e on 6 and x_0 on -1; divide e by 2.
    /// let net = AlphaNet::new(layout, 1, &cfg, 3)?.with_normalization(vec![6.0, -1.0], vec![0.5, 1.0])?;
    /// assert_eq!((net.input_offset(), net.input_scale()), (&[6.0, -1.0][..], &[0.5, 1.0][..]));
    /// # Ok::<(), alphanet::AlphaNetError>(())
    /// ```
    pub fn with_normalization(mut self, offset: Vec<f64>, scale: Vec<f64>) -> Result<Self> {
        let n = self.input_dim();
        check_len("input_offset", n, offset.len())?;
        check_len("input_scale", n, scale.len())?;
        check_finite("input_offset", &offset)?;
        if let Some(index) = scale.iter().position(|s| !(s.is_finite() && *s != 0.0)) {
            return Err(AlphaNetError::InvalidScale {
                index,
                value: scale[index],
            });
        }
        self.offset = offset;
        self.scale = scale;
        Ok(self)
    }

    fn identity(layout: InputLayout, mlp: Mlp) -> Self {
        let n = mlp.input_dim();
        Self {
            task: String::new(),
            layout,
            mlp,
            offset: vec![0.0; n],
            scale: vec![1.0; n],
        }
    }

    /// The input layout.
    #[must_use]
    pub fn layout(&self) -> InputLayout {
        self.layout
    }

    /// Length of the barrier parameter vector `e` (`layout().env_dim`).
    #[must_use]
    pub fn env_dim(&self) -> usize {
        self.layout.env_dim
    }

    /// State dimension `n` (`layout().state_dim`).
    #[must_use]
    pub fn state_dim(&self) -> usize {
        self.layout.state_dim
    }

    /// Length of the context vector (`layout().context_dim`, possibly 0).
    #[must_use]
    pub fn context_dim(&self) -> usize {
        self.layout.context_dim
    }

    /// `input_dim = env_dim + state_dim + context_dim`.
    #[must_use]
    pub fn input_dim(&self) -> usize {
        self.mlp.input_dim()
    }

    /// The normalisation's `offset` (length `input_dim`).
    #[must_use]
    pub fn input_offset(&self) -> &[f64] {
        &self.offset
    }

    /// The normalisation's `scale` (length `input_dim`).
    #[must_use]
    pub fn input_scale(&self) -> &[f64] {
        &self.scale
    }

    /// The underlying network.
    #[must_use]
    pub fn mlp(&self) -> &Mlp {
        &self.mlp
    }

    /// The underlying network's parameters as one flat slice (layout in [`crate::mlp`]).
    #[must_use]
    pub fn params(&self) -> &[f64] {
        self.mlp.params()
    }

    /// The flat parameters, mutably (for an optimiser step).
    pub fn params_mut(&mut self) -> &mut [f64] {
        self.mlp.params_mut()
    }

    /// Number of parameters.
    #[must_use]
    pub fn num_params(&self) -> usize {
        self.mlp.num_params()
    }

    /// System order `r` (number of poles).
    #[must_use]
    pub fn order(&self) -> usize {
        self.mlp.output_dim()
    }

    /// Buffers for [`AlphaNet::poles`] / [`AlphaNet::poles_backward`]; allocate once.
    #[must_use]
    pub fn workspace(&self) -> AlphaNetWorkspace {
        let r = self.order();
        AlphaNetWorkspace {
            mlp: self.mlp.workspace(),
            input: vec![0.0; self.input_dim()],
            input_bar: vec![0.0; self.input_dim()],
            tape: HeadTape::alloc(r),
            o_bar: vec![0.0; r],
            eta0_bar: vec![0.0; r],
            filled: false,
        }
    }

    /// The MLP's input `u = (l_0 - offset) .* scale`, `l_0 = [e, x0, context]`, into `out`
    /// (length [`AlphaNet::input_dim`]), as [`AlphaNet::poles`] computes it.
    ///
    /// # Errors
    /// [`AlphaNetError::LengthMismatch`] for `e`, `x0`, `context` or `out`,
    /// [`AlphaNetError::NonFinite`] for a non-finite `e`, `x0`, `context` or
    /// `normalized input` (an overflow of the normalisation).
    pub fn normalized_input(
        &self,
        e: &[f64],
        x0: &[f64],
        context: &[f64],
        out: &mut [f64],
    ) -> Result<()> {
        let l = self.layout;
        check_len("e", l.env_dim, e.len())?;
        check_len("x0", l.state_dim, x0.len())?;
        check_len("context", l.context_dim, context.len())?;
        check_len("out", self.input_dim(), out.len())?;
        check_finite("e", e)?;
        check_finite("x0", x0)?;
        check_finite("context", context)?;
        for (range, raw) in [
            (l.env_range(), e),
            (l.state_range(), x0),
            (l.context_range(), context),
        ] {
            let (offset, scale) = (&self.offset[range.clone()], &self.scale[range.clone()]);
            for (((u, &x), &a), &s) in out[range].iter_mut().zip(raw).zip(offset).zip(scale) {
                *u = (x - a) * s;
            }
        }
        check_finite("normalized input", out)
    }

    /// Poles `p = head(MLP((l_0 - offset) .* scale), eta0)`, `l_0 = [e, x0, context]`, for
    /// one obstacle, written to `p_out` (length `r`); `eps` is the head's margin.
    /// Allocation-free. On any error the workspace holds no forward pass and a backward
    /// is refused.
    ///
    /// # Errors
    /// [`AlphaNetError::WorkspaceMismatch`], [`AlphaNetError::LengthMismatch`] for `e`,
    /// `x0`, `context` (then `eta0`, `p_out`), [`AlphaNetError::NonFinite`] for a
    /// non-finite `e`, `x0`, `context` or `normalized input` (an overflow of the
    /// normalisation), and the head's errors ([`head_forward`]).
    #[allow(clippy::too_many_arguments)] // one slice per input part, as the math reads
    pub fn poles(
        &self,
        e: &[f64],
        x0: &[f64],
        context: &[f64],
        eta0: &[f64],
        eps: f64,
        ws: &mut AlphaNetWorkspace,
        p_out: &mut [f64],
    ) -> Result<()> {
        self.check_workspace(ws)?;
        ws.filled = false;
        self.normalized_input(e, x0, context, &mut ws.input)?;
        let o = self.mlp.forward(&ws.input, &mut ws.mlp)?;
        head_forward(o, eta0, eps, p_out, &mut ws.tape)?;
        ws.filled = true;
        Ok(())
    }

    /// Backward of the last [`AlphaNet::poles`] in `ws`: given `p_bar = dL/dp`, **adds**
    /// `dL/dparams` to `grad` (flat layout, length [`AlphaNet::num_params`]) and, if
    /// `inputs` is given, **adds** the gradients with respect to the raw (unnormalised)
    /// inputs and `eta0` to its slices. Allocation-free; nothing is written on error; `ws`
    /// keeps its forward pass, so the backward may be repeated.
    ///
    /// # Errors
    /// [`AlphaNetError::WorkspaceMismatch`], [`AlphaNetError::BackwardBeforeForward`],
    /// [`AlphaNetError::LengthMismatch`] (`grad`, `p_bar`, `e_bar`, `x0_bar`,
    /// `context_bar`, `eta0_bar`), [`AlphaNetError::NonFinite`] (`p_bar`), and
    /// [`AlphaNetError::Bound`].
    pub fn poles_backward(
        &self,
        ws: &mut AlphaNetWorkspace,
        p_bar: &[f64],
        grad: &mut [f64],
        inputs: Option<PolesInputBar<'_>>,
    ) -> Result<()> {
        self.check_workspace(ws)?;
        if !ws.filled {
            return Err(AlphaNetError::BackwardBeforeForward("alpha-net workspace"));
        }
        check_len("grad", self.num_params(), grad.len())?;
        let l = self.layout;
        if let Some(bars) = &inputs {
            check_len("e_bar", l.env_dim, bars.e_bar.len())?;
            check_len("x0_bar", l.state_dim, bars.x0_bar.len())?;
            check_len("context_bar", l.context_dim, bars.context_bar.len())?;
            check_len("eta0_bar", self.order(), bars.eta0_bar.len())?;
        }
        ws.o_bar.fill(0.0);
        let Some(bars) = inputs else {
            head_backward(&mut ws.tape, p_bar, &mut ws.o_bar, None)?;
            return self.mlp.backward(&mut ws.mlp, &ws.o_bar, grad, None);
        };
        ws.eta0_bar.fill(0.0);
        head_backward(&mut ws.tape, p_bar, &mut ws.o_bar, Some(&mut ws.eta0_bar))?;
        ws.input_bar.fill(0.0);
        self.mlp
            .backward(&mut ws.mlp, &ws.o_bar, grad, Some(&mut ws.input_bar))?;
        for (range, raw_bar) in [
            (l.env_range(), bars.e_bar),
            (l.state_range(), bars.x0_bar),
            (l.context_range(), bars.context_bar),
        ] {
            for ((x_bar, &u_bar), &s) in raw_bar
                .iter_mut()
                .zip(&ws.input_bar[range.clone()])
                .zip(&self.scale[range])
            {
                *x_bar += u_bar * s;
            }
        }
        for (a, &d) in bars.eta0_bar.iter_mut().zip(&ws.eta0_bar) {
            *a += d;
        }
        Ok(())
    }

    fn check_workspace(&self, ws: &AlphaNetWorkspace) -> Result<()> {
        if ws.mlp.layer_sizes() == self.mlp.layer_sizes() {
            Ok(())
        } else {
            Err(AlphaNetError::WorkspaceMismatch {
                workspace: ws.mlp.layer_sizes().to_vec(),
                network: self.mlp.layer_sizes().to_vec(),
            })
        }
    }

    /// The borrowed serialisation record.
    pub(crate) fn record(&self) -> AlphaNetRecordRef<'_> {
        AlphaNetRecordRef {
            task: &self.task,
            layout: self.layout,
            hidden: self.mlp.hidden_sizes(),
            order: self.order(),
            input_offset: &self.offset,
            input_scale: &self.scale,
            params: self.mlp.params(),
        }
    }

    /// Rebuilds a net from the parts of a record, validating each.
    pub(crate) fn from_record(r: AlphaNetRecord) -> Result<Self> {
        let input_dim = r.layout.input_dim()?;
        check_order(r.order)?;
        let mlp = Mlp::from_params(input_dim, &r.hidden, r.order, r.params)?;
        Ok(Self::from_mlp(r.layout, mlp)?
            .with_normalization(r.input_offset, r.input_scale)?
            .with_task(r.task))
    }

    /// The same net labelled with what it was trained for (a description the trainer
    /// writes and checks, e.g. the system and the obstacle shapes; stored in the file).
    #[must_use]
    pub fn with_task(mut self, task: impl Into<String>) -> Self {
        self.task = task.into();
        self
    }

    /// What the net was trained for (empty if unknown, e.g. a version-1 file).
    #[must_use]
    pub fn task(&self) -> &str {
        &self.task
    }
}

impl Serialize for AlphaNet {
    fn serialize<S: Serializer>(&self, serializer: S) -> std::result::Result<S::Ok, S::Error> {
        check_finite("params", self.params()).map_err(S::Error::custom)?;
        self.record().serialize(serializer)
    }
}

impl TryFrom<AlphaNetRecord> for AlphaNet {
    type Error = AlphaNetError;

    fn try_from(r: AlphaNetRecord) -> Result<Self> {
        Self::from_record(r)
    }
}

/// `Ok` for `1 <= order <= MAX_ORDER`.
fn check_order(order: usize) -> Result<()> {
    if order == 0 {
        return Err(AlphaNetError::ZeroDimension {
            what: "order".into(),
        });
    }
    check_limit(|| "order".into(), order, MAX_ORDER)
}

/// Buffers for one [`AlphaNet`] evaluation and its backward: the [`MlpWorkspace`], the
/// [`HeadTape`], and the normalised input and its gradients.
#[derive(Clone, Debug)]
pub struct AlphaNetWorkspace {
    mlp: MlpWorkspace,
    input: Vec<f64>,
    input_bar: Vec<f64>,
    tape: HeadTape,
    o_bar: Vec<f64>,
    eta0_bar: Vec<f64>,
    filled: bool,
}

impl AlphaNetWorkspace {
    /// Sets the upper cap of the poles of this workspace's head ([`HeadTape::set_cap`]).
    ///
    /// # Errors
    /// [`AlphaNetError::InvalidCap`].
    pub fn set_cap(&mut self, p_max: f64) -> Result<()> {
        self.tape.set_cap(p_max)
    }

    /// The normalised input `u = (l_0 - offset) .* scale` of the last evaluation.
    #[must_use]
    pub fn input(&self) -> &[f64] {
        &self.input
    }

    /// The network output `o` of the last evaluation (before the head).
    #[must_use]
    pub fn output(&self) -> &[f64] {
        self.mlp.output()
    }

    /// The head's tape of the last evaluation (bounds, poles, which bounds were active).
    #[must_use]
    pub fn head(&self) -> &HeadTape {
        &self.tape
    }

    /// Whether the workspace holds a forward pass that a backward can use.
    #[must_use]
    pub fn has_forward(&self) -> bool {
        self.filled
    }
}
