//! Training: configs, environment samplers, the rollout with its tape, back-propagation
//! through time, Algorithm 1, checkpoints.
//!
//! The pipeline: `config -> sampler -> alpha-net -> rollout (performance controller ->
//! ECBF rows -> QP -> step of the system) -> loss -> adjoint sweep back -> Adam ->
//! checkpoint`, for any system and barrier shape of the configuration ([`problem`]: the
//! runtime choice of the monomorphised types).
//!
pub mod config;
pub mod gradcheck;
pub mod problem;
pub mod rollout;
pub mod sampler;
pub mod threads;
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
    /// A training iteration failed in its episodes (for example a rollout that overflowed
    /// after steps at a huge learning rate); says which iteration and after how many Adam
    /// steps at which learning rate.
    #[error(
        "iteration {iteration}: {source} (in the rollouts of the net after {steps} Adam steps at learning rate {learning_rate:e})"
    )]
    Iteration {
        /// The failed iteration.
        iteration: usize,
        /// Adam steps the net had taken.
        steps: u64,
        /// Adam's learning rate.
        learning_rate: f64,
        /// What failed.
        source: Box<Error>,
    },
    /// The first iteration of a fresh net has an exactly zero gradient: Adam cannot move
    /// the net, and training would return it unchanged. Either every network output is at
    /// or below its validity bound (the head `p = max(o, b)` passes no gradient there) or
    /// no obstacle's row binds in any episode (the poles do not matter).
    #[error(
        "iteration 0: the batch gradient is exactly zero (poles in [{p_min}, {p_max}]), so Adam cannot move the fresh net and training would return it unchanged: either every network output is at or below its validity bound (the head p = max(o, b) passes no gradient there; a wider net.hidden, a larger net.init_scale or another train.seed starts elsewhere), or no obstacle's row binds in any episode (then the poles do not matter)"
    )]
    NoGradient {
        /// Smallest pole of the iteration's episodes.
        p_min: f64,
        /// Largest pole of the iteration's episodes.
        p_max: f64,
    },
    /// An environment variable that sizes the thread pool has a value that is not a
    /// thread count, or one too large to start (see [`threads`]).
    #[error("environment variable {name} = {value:?}: {reason}")]
    Threads {
        /// The variable.
        name: &'static str,
        /// Its value.
        value: String,
        /// What it must satisfy.
        reason: &'static str,
    },
    /// Another process is training into the run directory.
    #[error("{path} is in use by another training process (one run directory, one process)")]
    Busy {
        /// The run directory.
        path: String,
    },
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
