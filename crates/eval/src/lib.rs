//! Evaluation: Table I, baselines, ablations, figures and reports.

pub mod figures;
pub mod report;

/// Errors of the eval crate.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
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
