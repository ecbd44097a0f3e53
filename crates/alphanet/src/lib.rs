//! The alpha-net (DESIGN 2.4): an MLP with a hand-written backward, the bounded head that
//! keeps the poles valid, Adam, and serde save/load.
//!
//! The network maps `l_0 = [e, x_0]` (environment `e = [c_x, c_y, l1, l2, theta]`, initial
//! state `x_0 in R^n`) to `o in R^r`; the head turns `o` into poles
//!
//! ```text
//! p_i = max(o_i, b_i(x_0, p_1..p_{i-1})),   i = 1..r (sequentially),
//! ```
//!
//! that satisfy the ECBF validity bounds of DESIGN 2.3 by construction (bounds from
//! [`ecbf::validity_bound`]), so `K_alpha(p)` keeps `h(x(t)) >= 0`.
//!
//! - [`mlp`]: [`Mlp`], all parameters in one flat `Vec<f64>` (per layer `W` row-major, then
//!   `b`), forward/backward in a caller-owned [`MlpWorkspace`]; the backward accumulates.
//! - [`head`]: [`head_forward`] / [`head_backward`] with a [`HeadTape`]; gradients flow
//!   through `o` and through the bounds (so into earlier poles and `eta0`).
//! - [`net`]: [`AlphaNet`] = MLP + head, `poles` and `poles_backward`.
//! - [`adam`]: [`Adam`] on the flat parameter slice, serialisable for bit-identical resume.
//! - [`persist`]: atomic JSON save/load with `format` and `format_version`, one typed
//!   error per way a file can be wrong.
//!
//! Conventions at kinks (both one-sided, PyTorch's `ReLU'(0) = 0`): a hidden unit with
//! `z = 0` passes no gradient; a head entry with `o_i == b_i` takes the bound branch.
//!
//! # Performance
//! Forward + backward of the default net (input `5 + 4`, hidden `[100, 100]`, output 2),
//! criterion id `mlp/fwd_bwd/di`: median 6.6 us on this workspace's 2-core machine at load
//! average 3.6 (10.6 us at load 5.9; the machine was shared with other jobs), from
//! `cargo bench -p alphanet --bench mlp -- --warm-up-time 1 --measurement-time 3`.
//! The net runs once per episode and obstacle.

pub mod adam;
pub mod error;
pub mod head;
pub mod mlp;
pub mod net;
pub mod persist;

pub use adam::{Adam, AdamConfig};
pub use error::{AlphaNetError, Result};
pub use head::{HeadTape, head_backward, head_forward};
pub use mlp::{DEFAULT_HIDDEN, DEFAULT_INIT_SCALE, Mlp, MlpConfig, MlpWorkspace};
pub use net::{AlphaNet, AlphaNetWorkspace, ENV_DIM, PolesInputBar};
pub use persist::{FORMAT_VERSION, write_atomic, write_json_atomic};
