//! The alpha-net of DESIGN 2.4: the [`Mlp`] on `l_0 = [e, x_0]` followed by the bounded
//! [head](crate::head), i.e. `p = head(MLP([e, x_0]), eta(x_0))`, and its backward from
//! `dL/dp` to `dL/dparams` (and optionally to `e`, `x_0` and `eta0`).
//!
//! The input dimension is `5 + n` (`e = [c_x, c_y, l1, l2, theta]`, `x_0 in R^n`), the
//! output dimension the system order `r`. The net is evaluated once per episode and per
//! obstacle (the same net for every obstacle, as in the paper's multi-obstacle test); the
//! caller computes `eta0 = [h, h', ..., h^(r-1)]` at `x_0` from the obstacle's barrier
//! (`ecbf`) and chains `eta0_bar` back through it if it needs gradients in `e` or `x_0`
//! beyond the network's direct ones.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{AlphaNetError, Result, check_len};
use crate::head::{HeadTape, head_backward, head_forward};
use crate::mlp::{Mlp, MlpConfig, MlpWorkspace};

/// Length of the environment vector `e = [c_x, c_y, l1, l2, theta]`.
pub const ENV_DIM: usize = 5;

/// The alpha-net: an [`Mlp`] with input `5 + n` and output `r`, plus the bounded head.
///
/// Serde (de)serialises it as its [`Mlp`] record.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "Mlp", into = "Mlp")]
pub struct AlphaNet {
    mlp: Mlp,
}

/// Where [`AlphaNet::poles_backward`] adds the input gradients `dL/de`, `dL/dx_0` (the
/// network's direct dependence) and `dL/deta0` (through the validity bounds).
#[derive(Debug)]
pub struct PolesInputBar<'a> {
    /// `dL/de`, accumulated.
    pub e_bar: &'a mut [f64; ENV_DIM],
    /// `dL/dx_0` through the network input, accumulated (length `n`).
    pub x0_bar: &'a mut [f64],
    /// `dL/deta0` through the bounds, accumulated (length `r`).
    pub eta0_bar: &'a mut [f64],
}

impl AlphaNet {
    /// A seeded alpha-net for state dimension `n_state` and system order `order`
    /// (`config.hidden`, default `[100, 100]`; parameters uniform in
    /// `(0, config.init_scale)`).
    ///
    /// # Errors
    /// As [`Mlp::new`]; [`AlphaNetError::ZeroDimension`] also for `n_state == 0`.
    ///
    /// # Example
    /// ```
    /// use alphanet::{AlphaNet, MlpConfig};
    /// let net = AlphaNet::new(4, 2, &MlpConfig::default(), 0)?; // double integrator
    /// let mut ws = net.workspace();
    /// let e = [0.0, 0.0, 6.0, 6.0, 0.0];
    /// let x0 = [-1.0, 0.0, 0.0, 0.0];
    /// // eta0 = [h, h'] at x0 for the circle h = 6 |y|^2 - 1 at rest: [5, 0].
    /// let mut p = [0.0; 2];
    /// net.poles(&e, &x0, &[5.0, 0.0], 0.1, &mut ws, &mut p)?;
    /// assert!(p[0] >= 0.1 && p[1] >= 0.1);
    /// # Ok::<(), alphanet::AlphaNetError>(())
    /// ```
    pub fn new(n_state: usize, order: usize, config: &MlpConfig, seed: u64) -> Result<Self> {
        if n_state == 0 {
            return Err(AlphaNetError::ZeroDimension {
                what: "state dimension n".into(),
            });
        }
        Ok(Self {
            mlp: Mlp::new(ENV_DIM + n_state, order, config, seed)?,
        })
    }

    /// Wraps an existing network whose input dimension is `5 + n`, `n >= 1`.
    ///
    /// # Errors
    /// [`AlphaNetError::NotAnAlphaNet`] if `mlp.input_dim() <= 5`.
    ///
    /// # Example
    /// ```
    /// use alphanet::{AlphaNet, Mlp, MlpConfig};
    /// let mlp = Mlp::new(5 + 8, 4, &MlpConfig::default(), 0)?; // quadruple integrator
    /// let net = AlphaNet::from_mlp(mlp)?;
    /// assert_eq!((net.state_dim(), net.order()), (8, 4));
    /// # Ok::<(), alphanet::AlphaNetError>(())
    /// ```
    pub fn from_mlp(mlp: Mlp) -> Result<Self> {
        if mlp.input_dim() <= ENV_DIM {
            return Err(AlphaNetError::NotAnAlphaNet(mlp.input_dim()));
        }
        Ok(Self { mlp })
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

    /// State dimension `n`.
    #[must_use]
    pub fn state_dim(&self) -> usize {
        self.mlp.input_dim() - ENV_DIM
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
            input: vec![0.0; self.mlp.input_dim()],
            input_bar: vec![0.0; self.mlp.input_dim()],
            tape: HeadTape::alloc(r),
            o_bar: vec![0.0; r],
        }
    }

    /// Poles `p = head(MLP([e, x_0]), eta0)` for one obstacle, written to `p_out`
    /// (length `r`). Allocation-free. If the network fails, or the head after it, the
    /// workspace holds no forward pass and a backward is refused.
    ///
    /// # Errors
    /// [`AlphaNetError::WorkspaceMismatch`], [`AlphaNetError::LengthMismatch`] for `x0`,
    /// `eta0` or `p_out`,
    /// [`AlphaNetError::NonFinite`] for a non-finite input, and the head's errors
    /// ([`head_forward`]).
    pub fn poles(
        &self,
        e: &[f64; ENV_DIM],
        x0: &[f64],
        eta0: &[f64],
        eps: f64,
        ws: &mut AlphaNetWorkspace,
        p_out: &mut [f64],
    ) -> Result<()> {
        self.check_workspace(ws)?;
        check_len("x0", self.state_dim(), x0.len())?;
        ws.input[..ENV_DIM].copy_from_slice(e);
        ws.input[ENV_DIM..].copy_from_slice(x0);
        let o = self.mlp.forward(&ws.input, &mut ws.mlp)?;
        head_forward(o, eta0, eps, p_out, &mut ws.tape)
    }

    /// Backward of the last [`AlphaNet::poles`] in `ws`: given `p_bar = dL/dp`, **adds**
    /// `dL/dparams` to `grad` (flat layout, length [`AlphaNet::num_params`]) and, if
    /// `inputs` is given, **adds** the input gradients to its slices. Allocation-free.
    ///
    /// # Errors
    /// [`AlphaNetError::BackwardBeforeForward`], [`AlphaNetError::LengthMismatch`],
    /// [`AlphaNetError::NonFinite`] (`p_bar`), and [`AlphaNetError::Bound`].
    pub fn poles_backward(
        &self,
        ws: &mut AlphaNetWorkspace,
        p_bar: &[f64],
        grad: &mut [f64],
        inputs: Option<PolesInputBar<'_>>,
    ) -> Result<()> {
        self.check_workspace(ws)?;
        check_len("grad", self.num_params(), grad.len())?;
        if !ws.mlp.has_forward() {
            return Err(AlphaNetError::BackwardBeforeForward("alpha-net workspace"));
        }
        if let Some(bars) = &inputs {
            check_len("x0_bar", self.state_dim(), bars.x0_bar.len())?;
            check_len("eta0_bar", self.order(), bars.eta0_bar.len())?;
        }
        ws.o_bar.fill(0.0);
        match inputs {
            None => {
                head_backward(&mut ws.tape, p_bar, &mut ws.o_bar, None)?;
                self.mlp.backward(&mut ws.mlp, &ws.o_bar, grad, None)
            }
            Some(bars) => {
                head_backward(&mut ws.tape, p_bar, &mut ws.o_bar, Some(bars.eta0_bar))?;
                ws.input_bar.fill(0.0);
                self.mlp
                    .backward(&mut ws.mlp, &ws.o_bar, grad, Some(&mut ws.input_bar))?;
                let (e_part, x_part) = ws.input_bar.split_at(ENV_DIM);
                for (a, &d) in bars.e_bar.iter_mut().zip(e_part) {
                    *a += d;
                }
                for (a, &d) in bars.x0_bar.iter_mut().zip(x_part) {
                    *a += d;
                }
                Ok(())
            }
        }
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

    /// Writes the network to `path` (the [`Mlp`] format), atomically.
    ///
    /// # Errors
    /// As [`Mlp::save_json`].
    pub fn save_json(&self, path: impl AsRef<Path>) -> Result<()> {
        self.mlp.save_json(path)
    }

    /// Reads a network written by [`AlphaNet::save_json`] (or [`Mlp::save_json`]).
    ///
    /// # Errors
    /// As [`Mlp::load_json`]; [`AlphaNetError::InvalidContent`] wrapping
    /// [`AlphaNetError::NotAnAlphaNet`] if its input dimension is not `5 + n`.
    pub fn load_json(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let mlp = Mlp::load_json(path)?;
        Self::from_mlp(mlp).map_err(|e| AlphaNetError::InvalidContent {
            path: path.to_path_buf(),
            source: Box::new(e),
        })
    }
}

impl TryFrom<Mlp> for AlphaNet {
    type Error = AlphaNetError;

    fn try_from(mlp: Mlp) -> Result<Self> {
        Self::from_mlp(mlp)
    }
}

impl From<AlphaNet> for Mlp {
    fn from(net: AlphaNet) -> Self {
        net.mlp
    }
}

/// Buffers for one [`AlphaNet`] evaluation and its backward: the [`MlpWorkspace`], the
/// [`HeadTape`], and the assembled input and its gradients.
#[derive(Clone, Debug)]
pub struct AlphaNetWorkspace {
    mlp: MlpWorkspace,
    input: Vec<f64>,
    input_bar: Vec<f64>,
    tape: HeadTape,
    o_bar: Vec<f64>,
}

impl AlphaNetWorkspace {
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
}
