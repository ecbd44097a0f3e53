//! Evaluation: the paper's Table I, the random-gain baseline, the per-environment optimum,
//! the two ablations, Figures 1-5 (SVG) and the reports (JSON, Markdown).
//!
//! The protocol of Table I, for each scenario (double integrator, quadruple integrator,
//! double integrator with two obstacles evaluated with the single-obstacle net once per
//! obstacle constraint): `N = 200` test episodes drawn from `eval.seed` on the test stream
//! (disjoint from training), split into 4 consecutive subtasks of 50; each column reports
//! the mean and the standard deviation of the subtask means of the test loss
//!
//! `L = (dt / dt_ref) sum_{t=0..T} |x_t - x_goal|^2 + lambda_delta sum_t |delta_t|^2`
//!
//! under the **hard** ECBF-QP (`delta = 0` unless the infeasibility fallback fires; those
//! steps are counted), for
//! - **Ours**: `p = alpha_net(e, x_0)`,
//! - **Random**: valid random poles `p_i ~ U[b_i, b_i + width]`, sequentially
//!   ([`methods::random_poles`]),
//! - **Optimal**: `p` optimised directly for the episode by BPTT ([`optimum`]).
//!
//! Every test episode of every method also gets the continuous-time safety audit
//! (`min_t h(y(t))` from the exact intersample minimum). Each scenario's report also
//! splits the optimum's gain over the best constant by class of episode
//! ([`report::Headroom`]: deadlocks the optimum escapes, steps where its poles make the
//! hard QP infeasible, and the rest).
//!
//! Entry points: [`reproduce_table1`], [`reproduce_paper`] (Table I, both ablations, every
//! figure) and [`evaluate`] (one trained net on one config). They never print: progress
//! goes to a callback ([`Progress`]), and everything they write but the wall times is
//! bit-identical between runs and independent of the thread count (per-episode
//! generators, rayon with ordered collection, reductions in episode order).

pub mod ablation;
pub mod benchmark;
pub mod config;
pub mod constant;
pub mod curve;
pub mod figures;
pub mod imitation;
pub mod methods;
pub mod optimum;
pub mod outputs;
pub mod paper_figures;
pub mod progress;
pub mod protocol;
pub mod report;
pub mod reproduce;

pub use benchmark::{Benchmark, BenchmarkConfig, BenchmarkRun, run_benchmark};
pub use config::{OptimumConfig, RawTable1Config, Scenario, Table1Config};
pub use progress::{Progress, StageKind, StageTime, Timing};
pub use report::{
    AblationReport, Check, Headroom, Paired, PerMethod, Safety, ScenarioReport, Share, Stat, Table1,
};
pub use reproduce::{Reproduction, evaluate, reproduce_paper, reproduce_table1};

/// Errors of the eval crate. Every variant names what is wrong and the value.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A field of the Table I configuration has an invalid value.
    #[error("protocol config field `{field}` = {value}: {reason}")]
    Config {
        /// Dotted path of the field, e.g. `optimum.starts`.
        field: String,
        /// The offending value.
        value: String,
        /// What the value must satisfy.
        reason: String,
    },
    /// A TOML document could not be parsed (unknown key, wrong type, syntax).
    #[error("{path}: parse error: {message}")]
    Toml {
        /// The file (or `table1 config` for a string).
        path: String,
        /// The parser's message, with line and column.
        message: String,
    },
    /// A scenario config could not be loaded or failed validation.
    #[error("scenario {scenario}: {source}")]
    Scenario {
        /// The scenario.
        scenario: String,
        /// What the trainer's validation said.
        source: trainer::Error,
    },
    /// A network does not fit the scenario it is evaluated on.
    #[error("network ({net}) cannot run a config that needs ({config})")]
    NetMismatch {
        /// The net's input layout and order.
        net: String,
        /// What the config needs.
        config: String,
    },
    /// Training, a rollout or a sampler failed.
    #[error(transparent)]
    Trainer(#[from] trainer::Error),
    /// The alpha-net (or its head) failed.
    #[error(transparent)]
    Net(#[from] alphanet::AlphaNetError),
    /// A validity bound could not be evaluated.
    #[error(transparent)]
    Ecbf(#[from] ecbf::Error),
    /// Drawing a figure failed.
    #[error("plot: {0}")]
    Plot(String),
    /// A file could not be read or written.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: String,
        /// The operating system's message.
        message: String,
    },
}

/// Result alias of the eval crate.
pub type Result<T> = std::result::Result<T, Error>;

pub(crate) fn io_err(path: &std::path::Path, e: impl std::fmt::Display) -> Error {
    Error::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}
