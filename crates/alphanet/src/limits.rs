//! Upper limits on every size this crate allocates for, enforced when a network, a head
//! tape or an optimiser is built and when a file or an embedded record is loaded.
//!
//! A size in a configuration or a file is untrusted input: `hidden = [2^40]` would
//! otherwise abort the process on allocation (or panic with "capacity overflow" near
//! `usize::MAX`). The limits bound every buffer the crate sizes from such a number:
//!
//! ```text
//! layer size s_l        <= MAX_LAYER_SIZE = 2^16   (input, every hidden layer, output)
//! affine layers L       <= MAX_LAYERS     = 64     (hidden layers + 1)
//! parameters            <= MAX_PARAMS     = 2^24   (sum_l s_l s_{l-1} + s_l)
//! system order r        <= MAX_ORDER      = 8      (number of poles; ecbf's limit)
//! ```
//!
//! With these, the parameter vector (and each Adam moment) is at most 128 MiB and a
//! workspace at most `(MAX_LAYERS + 1) * MAX_LAYER_SIZE` activations (34 MiB); the count
//! `sum_l s_l (s_{l-1} + 1) <= 64 * (2^32 + 2^16)` is computed exactly in `u64`, so
//! every size computation is checked before anything is allocated. The paper's net
//! (`9 -> 100 -> 100 -> 2`, 11 302 parameters) is far inside. Each violation is an
//! [`AlphaNetError::TooLarge`](crate::AlphaNetError::TooLarge) naming the field and its
//! value, or [`AlphaNetError::TooManyParameters`](crate::AlphaNetError::TooManyParameters)
//! with the layer sizes and the count.

/// Largest admissible layer size (input dimension, each hidden layer, output dimension).
pub const MAX_LAYER_SIZE: usize = 1 << 16;

/// Largest admissible number of affine layers `L = hidden.len() + 1`.
pub const MAX_LAYERS: usize = 64;

/// Largest admissible total number of parameters of a network (and length of an Adam
/// state).
pub const MAX_PARAMS: usize = 1 << 24;

/// Largest admissible system order `r` (number of poles): the validity bounds of `ecbf`
/// are defined up to this order.
pub const MAX_ORDER: usize = ecbf::MAX_ORDER;
