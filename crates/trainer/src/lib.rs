//! Training: configs, environment samplers, the rollout with its tape, back-propagation
//! through time, Algorithm 1, checkpoints.
//!
//! The pipeline of DESIGN 2.7: `config -> sampler -> alpha-net -> rollout (LQR -> ECBF rows
//! -> QP -> exact step) -> loss -> adjoint sweep back -> Adam -> checkpoint`.
//!
//! # Performance
//! Criterion medians on the 2-core development machine (rustc 1.95, the workspace's bench
//! profile), from
//! `nice -n -10 cargo bench -p trainer -- --warm-up-time 1 --measurement-time 3`
//! (the machine was shared with other builds at load average 3-4; `nice` keeps the
//! benchmark on its core, without it the figures are up to about 1.5x higher):
//!
//! | bench id | what | median | target |
//! |---|---|---|---|
//! | `rollout/fwd_bwd/double_integrator` | one 8 s episode (400 steps), forward + BPTT | 33-36 us | 50 us |
//! | `rollout/fwd_bwd/quadruple_integrator` | the same, `r = 4` | 47-51 us | 150 us |
//! | `train/iteration/double_integrator` | 30 episodes, network, one Adam step, 1 core | 1.26-1.59 ms | 2 ms |
//!
//! (Two runs each; the rollout benches take iteration 0's 30 training episodes in turn with
//! the fresh network's poles.) For scale (DESIGN 6): one such iteration takes 30-42 s with
//! PyTorch + cvxpylayers and 0.6 s with a closed-form torch filter.
//!
//! Where the time goes (callgrind instruction counts, double integrator, about 460 k
//! instructions per episode): the QP forward 22 % (400 single-row solves), the QP adjoint
//! 18 % (on the ~190 steps with an active row; the others skip it), the Lie derivatives
//! and their state VJP 14 %, the rest (LQR law, exact step, loss, tape, their adjoints) 46 %.
//! Per training iteration the 30 rollouts are about 74 % of the instructions, the
//! alpha-net's forward and backward 15 %, sampling, bounds and Adam the rest.

pub mod config;
pub mod gradcheck;
pub mod rollout;
pub mod sampler;
pub mod train;

pub use config::{Config, RawConfig};

/// Errors of the trainer crate. Every variant names what is wrong and the value.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A configuration field has an invalid value.
    #[error("config field `{field}` = {value}: {reason}")]
    Config {
        /// Dotted path of the field, e.g. `task.dt`.
        field: String,
        /// The offending value.
        value: String,
        /// What the value must satisfy.
        reason: String,
    },
    /// The TOML document could not be parsed (unknown key, wrong type, syntax).
    #[error("config parse error: {0}")]
    Toml(String),
    /// Arguments of mismatched shapes reached the rollout or the trainer.
    #[error("shape mismatch: {0}")]
    Shape(String),
    /// A loss or gradient came out NaN or infinite.
    #[error("non-finite value: {0}")]
    NonFinite(String),
    /// The system or the LQR design failed.
    #[error(transparent)]
    Dynamics(#[from] dynamics::Error),
    /// A barrier, bound or row could not be evaluated (for example a start inside an obstacle).
    #[error(transparent)]
    Ecbf(#[from] ecbf::Error),
    /// The QP failed.
    #[error(transparent)]
    Qp(#[from] diffqp::QpError),
    /// The alpha-net failed.
    #[error(transparent)]
    Net(#[from] alphanet::AlphaNetError),
    /// A file could not be read or written.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: String,
        /// The operating system's message.
        message: String,
    },
}

/// Result alias of the trainer crate.
pub type Result<T> = std::result::Result<T, Error>;
