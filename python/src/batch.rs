//! Batches of independent instances on the rayon pool.
//!
//! Every instance is solved by the same sequential code whatever thread takes it, so the
//! results are bit-identical to a serial loop for any `RAYON_NUM_THREADS`. Instances go to
//! the pool in chunks of [`CHUNK`] (one task per chunk, not per ~50 ns instance), and a
//! failure is reported for the lowest failing instance index, again independent of the
//! thread count.

use pyo3::PyErr;
use rayon::iter::ParallelIterator;

use crate::args::value_error;

/// Instances per rayon task.
pub(crate) const CHUNK: usize = 1024;

/// The failure of one instance of a batch.
#[derive(Debug)]
pub(crate) struct InstanceError {
    /// Index of the instance in the batch.
    pub(crate) index: usize,
    /// What went wrong: the solver's message, or why the instance was refused.
    pub(crate) message: String,
}

impl InstanceError {
    /// The failure of instance `index` with the Rust error `error`.
    pub(crate) fn new(index: usize, error: impl std::fmt::Display) -> Self {
        Self {
            index,
            message: error.to_string(),
        }
    }

    /// A `ValueError` with the message, prefixed by the function and the instance.
    pub(crate) fn into_py(self, function: &str) -> PyErr {
        value_error(format!(
            "{function}: instance {}: {}",
            self.index, self.message
        ))
    }
}

/// `ValueError` unless the environment's `RAYON_NUM_THREADS` is unset or a thread count
/// in `0..=1024`: called before a computation starts rayon's pool (a value rayon would
/// ignore, or a pool of tens of thousands of threads that takes minutes to start).
pub(crate) fn check_threads() -> pyo3::PyResult<()> {
    trainer::threads::check_rayon_env().map_err(|e| value_error(e.to_string()))
}

/// The error of the lowest failing instance among the chunks' first errors.
pub(crate) fn first_error(
    chunks: impl ParallelIterator<Item = Option<InstanceError>>,
) -> Option<InstanceError> {
    chunks.flatten().min_by_key(|e| e.index)
}
