//! The native module `diffcbf._diffcbf` of the Python package `diffcbf`: a thin layer over
//! the Rust crates that checks arguments, converts NumPy arrays and splits batches across
//! threads, and holds no numerical logic of its own.
//!
//! Layout, so that more bindings slot in beside the existing ones: `args` converts and
//! checks NumPy inputs and builds outputs, `batch` runs independent instances on the
//! rayon pool with thread-count-independent results and errors, and each binding module
//! registers its functions in `_diffcbf`: `qp` (the ECBF-QP `min |u - u_perf|^2 +
//! zeta |delta|^2  s.t.  A u + b + delta >= 0, u_min <= u <= u_max` of `diffqp`, forward
//! and vector-Jacobian product, with `limits` checking the box), `filter` (the safety
//! filter of `ecbf`) and `pipeline` (one episode, training and evaluation through
//! `trainer` and `eval`). The GIL is released while a batch, an episode, a training run or
//! an evaluation runs.

mod args;
mod batch;
mod filter;
mod limits;
mod pipeline;
mod qp;

use pyo3::prelude::*;

/// Native part of `diffcbf`; import the functions from `diffcbf`.
#[pymodule]
fn _diffcbf(module: &Bound<'_, PyModule>) -> PyResult<()> {
    module.add("__version__", env!("CARGO_PKG_VERSION"))?;
    qp::register(module)?;
    pipeline::register(module)?;
    filter::register(module)
}
