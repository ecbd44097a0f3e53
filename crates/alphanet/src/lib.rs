//! The alpha-net of Ma et al. (ECC 2022), "Learning Differentiable Safety-Critical Control
//! using Control Barrier Functions for Generalization to Novel Environments": an MLP with a
//! hand-written backward, the bounded head that keeps the poles valid, Adam, and
//! checksummed save/load.
//!
//! # The map
//! The raw input is `l_0 = [e, x_0, c]`: the barrier's parameter vector `e` (length
//! `env_dim`; for the paper's ellipse `e = [c_x, c_y, l1, l2, theta]`), the initial state
//! `x_0` (length `state_dim = n`) and an optional context `c` (length `context_dim >= 0`,
//! for example the other obstacles' parameters), laid out by an [`InputLayout`]. The net
//! computes
//!
//! ```text
//! u = (l_0 - offset) .* scale            (input normalisation; identity by default)
//! o = MLP(u) in R^r                      (ReLU hidden layers, linear output)
//! p_i = max(o_i, b_i(x_0, p_1..p_{i-1})), i = 1..r (sequentially)
//! ```
//!
//! so the poles satisfy the ECBF validity bounds by construction (bounds from
//! [`ecbf::validity_bound`], math in [`head`]) and `K_alpha(p)` keeps `h(x(t)) >= 0`.
//! The backward runs the same chain in reverse, to the parameters and to the raw inputs:
//! `dL/dl_0 = dL/du .* scale`.
//!
//! - [`layout`]: [`InputLayout`] (`input_dim = env_dim + state_dim + context_dim`,
//!   `env_dim >= 1`, `state_dim >= 1`) and the normalisation's conventions.
//! - [`mlp`]: [`Mlp`], all parameters in one flat `Vec<f64>` (per layer `W` row-major, then
//!   `b`), forward/backward in a caller-owned [`MlpWorkspace`]; the backward accumulates.
//! - [`head`]: [`head_forward`] / [`head_backward`] with a [`HeadTape`]; gradients flow
//!   through `o` and through the bounds (so into earlier poles and `eta0`).
//! - [`net`]: [`AlphaNet`] = normalisation + MLP + head, `poles` and `poles_backward`.
//! - [`adam`]: [`Adam`] on the flat parameter slice; a step that would produce a NaN or an
//!   infinity is refused before anything changes.
//! - [`envelope`] and [`persist`]: checksummed, versioned JSON files written atomically.
//! - [`limits`]: the largest sizes accepted anywhere.
//!
//! Conventions at kinks (both one-sided, PyTorch's `ReLU'(0) = 0`): a hidden unit with
//! `z = 0` passes no gradient; a head entry with `o_i == b_i` takes the bound branch.
//!
//! # Limits
//! Every size from a configuration or a file is checked before anything is allocated:
//! layers of at most [`MAX_LAYER_SIZE`] = 2^16 units, at most [`MAX_LAYERS`] = 64 affine
//! layers, at most [`MAX_PARAMS`] = 2^24 parameters, order `r` at most [`MAX_ORDER`] = 8.
//! A violation is an error naming the field and the value, never an allocation abort.
//!
//! # Files
//! Every file is a JSON envelope `{"format", "format_version", "checksum", "payload"}`;
//! the checksum is FNV-1a-64 of the payload's text without insignificant whitespace, so
//! re-indenting a file is harmless but a changed digit is reported
//! ([`AlphaNetError::ChecksumMismatch`]). Version-1 files (no checksum; alpha-nets saved as
//! bare MLPs on `[5-entry ellipse e, x_0]`) still load. A complete alpha-net file, for the
//! one-layer net `o = 2 e - x_0 + 0.5` on a normalised input:
//!
//! ```
//! use alphanet::{AlphaNet, InputLayout, Mlp};
//! let layout = InputLayout { env_dim: 1, state_dim: 1, context_dim: 0 };
//! let mlp = Mlp::from_params(2, &[], 1, vec![2.0, -1.0, 0.5])?;
//! let net = AlphaNet::from_mlp(layout, mlp)?.with_normalization(vec![6.0, 0.0], vec![0.5, 1.0])?;
//! let path = std::env::temp_dir().join(format!("alphanet-crate-doc-{}.json", std::process::id()));
//! net.save_json(&path)?;
//! assert_eq!(
//!     std::fs::read_to_string(&path).unwrap(),
//!     concat!(
//!         r#"{"format":"alphanet.net","format_version":2,"checksum":"fnv1a64:66379a0750268946","#,
//!         r#""payload":{"hidden":[],"input_offset":[6.0,0.0],"input_scale":[0.5,1.0],"#,
//!         r#""layout":{"context_dim":0,"env_dim":1,"state_dim":1},"order":1,"#,
//!         r#""params":[2.0,-1.0,0.5]}}"#
//!     )
//! );
//! assert_eq!(AlphaNet::load_json(&path)?, net);
//! # std::fs::remove_file(&path).ok();
//! # Ok::<(), alphanet::AlphaNetError>(())
//! ```
//!
//! # Performance
//! Forward + backward of the default net (input `5 + 4`, hidden `[100, 100]`, output 2),
//! criterion id `mlp/fwd_bwd/di`: median 6.6 us on this workspace's 2-core machine at load
//! average 3.6, from
//! `cargo bench -p alphanet --bench mlp -- --warm-up-time 1 --measurement-time 3`.
//! The whole alpha-net (normalisation, MLP, head with its bounds; `alphanet/poles_fwd_bwd/di`,
//! and `.../di_input_bars` with the gradients to the raw inputs) costs little more than
//! its MLP: in two runs at load average 7-9 (the machine shared with other builds, so all
//! times inflated about threefold) the medians were 16.8 / 19.0 us for the MLP, 18.0 /
//! 22.8 us for the net and 20.9 / 23.2 us with input gradients. The net runs once per
//! episode and obstacle.

pub mod adam;
pub mod envelope;
pub mod error;
pub mod head;
pub mod layout;
pub mod limits;
pub mod mlp;
pub mod net;
pub mod persist;

pub use adam::{Adam, AdamConfig};
pub use envelope::{from_checked_json, read_format_version, to_checked_json};
pub use error::{AlphaNetError, Result};
pub use head::{HeadTape, head_backward, head_forward};
pub use layout::{ELLIPSE_ENV_DIM, InputLayout};
pub use limits::{MAX_LAYER_SIZE, MAX_LAYERS, MAX_ORDER, MAX_PARAMS};
pub use mlp::{DEFAULT_HIDDEN, DEFAULT_INIT_SCALE, Mlp, MlpConfig, MlpWorkspace};
pub use net::{AlphaNet, AlphaNetWorkspace, PolesInputBar};
pub use persist::{
    ADAM_FORMAT, FORMAT_VERSION, LEGACY_FORMAT_VERSION, MLP_FORMAT, NET_FORMAT,
    cleanup_stale_temps, load_checked_json, save_checked_json, write_atomic,
};
