//! The crate's error type: every way a network, a head evaluation, an optimiser step or a
//! file can be invalid, with the offending field and value in the message.

use std::path::PathBuf;

use crate::layout::InputLayout;

/// Everything that can go wrong in this crate.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum AlphaNetError {
    /// A dimension (input, hidden, output, a layout field, the system order) is zero.
    #[error("{what} must be at least 1, got 0")]
    ZeroDimension {
        /// Which dimension (`input_dim`, `hidden[1]`, `layout.state_dim`, ...).
        what: String,
    },
    /// A size is above its documented limit ([`crate::limits`]).
    #[error("{what} = {value} exceeds the limit {limit}")]
    TooLarge {
        /// Which size (`hidden[0]`, `input_dim`, `number of layers`, `num_params`, ...).
        what: String,
        /// The rejected value.
        value: usize,
        /// The largest admissible value.
        limit: usize,
    },
    /// The layer sizes are each admissible but need more parameters in total than
    /// [`crate::limits::MAX_PARAMS`].
    #[error("layer sizes {sizes:?} need {count} parameters, more than the limit {limit}")]
    TooManyParameters {
        /// The layer sizes `[s_0, ..., s_L]`.
        sizes: Vec<usize>,
        /// The parameter count they need (exact: every size is at most
        /// [`crate::limits::MAX_LAYER_SIZE`], so it cannot overflow).
        count: u64,
        /// [`crate::limits::MAX_PARAMS`].
        limit: usize,
    },
    /// The initialisation scale is not a finite positive number.
    #[error("init_scale must be finite and positive, got {0}")]
    InvalidInitScale(f64),
    /// A slice argument or a stored vector has the wrong length.
    #[error("{what} has length {found}, expected {expected}")]
    LengthMismatch {
        /// Which argument or field.
        what: &'static str,
        /// The length the architecture requires.
        expected: usize,
        /// The length that was given.
        found: usize,
    },
    /// An input, output, gradient or parameter entry is NaN or infinite.
    #[error("{what}[{index}] is not finite: {value}")]
    NonFinite {
        /// Which argument or field.
        what: &'static str,
        /// Index of the first offending entry.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// An entry of the input normalisation's scale is zero or not finite.
    #[error("input_scale[{index}] must be finite and non-zero, got {value}")]
    InvalidScale {
        /// Index of the first offending entry.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// A network's input dimension does not match the input layout it is used with.
    #[error(
        "input layout {layout:?} needs input_dim = env_dim + state_dim + context_dim = \
         {expected}, the network has input_dim = {input_dim}"
    )]
    LayoutMismatch {
        /// The layout.
        layout: InputLayout,
        /// The input dimension the layout needs.
        expected: usize,
        /// The network's input dimension.
        input_dim: usize,
    },
    /// A workspace or tape built for another architecture was passed in.
    #[error("workspace was built for layer sizes {workspace:?}, the network has {network:?}")]
    WorkspaceMismatch {
        /// Layer sizes the workspace was allocated for.
        workspace: Vec<usize>,
        /// Layer sizes of the network it was used with.
        network: Vec<usize>,
    },
    /// A backward pass was requested before any forward pass filled the workspace/tape.
    #[error("backward called before forward: the {0} holds no forward pass")]
    BackwardBeforeForward(&'static str),
    /// An Adam hyperparameter (or a restored second moment) is out of range.
    #[error("Adam {field} must be {requirement}, got {value}")]
    InvalidAdamSetting {
        /// Which hyperparameter ("lr", "beta1", "beta2", "eps", or "v").
        field: &'static str,
        /// The admissible range, in words.
        requirement: &'static str,
        /// The rejected value.
        value: f64,
    },
    /// Adam's step counter is at `u64::MAX` and cannot advance.
    #[error("Adam step counter t = {0} cannot advance: it would overflow u64")]
    StepCounterOverflow(u64),
    /// An Adam step would make a parameter or a moment NaN or infinite; it was refused
    /// before anything was modified.
    #[error(
        "Adam step refused: {what}[{index}] would become {value}; parameters and moments \
         are unchanged"
    )]
    DivergingStep {
        /// `"params"`, `"m"` or `"v"`.
        what: &'static str,
        /// Index of the first entry that would become non-finite.
        index: usize,
        /// The value it would take.
        value: f64,
    },
    /// The head's margin `eps` is not finite and positive.
    #[error("head margin eps must be finite and positive, got {0}")]
    InvalidEps(f64),
    /// A version-1 alpha-net file (input `[e, x_0]` with a 5-entry ellipse `e`) has an
    /// input dimension that is not `5 + n` for a state dimension `n >= 1`.
    #[error("a version-1 alpha-net needs input_dim = 5 + n with n >= 1, got input_dim = {0}")]
    NotAnAlphaNet(usize),
    /// An embedded record (for example inside a checkpoint) carries `format` /
    /// `format_version` tags other than those of a legacy version-1 record of its kind.
    #[error(
        "embedded record has format {format:?} version {version}; only legacy version-1 \
         {expected:?} records carry tags (current records are untagged)"
    )]
    RecordTag {
        /// The tag that was expected.
        expected: &'static str,
        /// The tag found (empty if missing).
        format: String,
        /// The version found (0 if missing).
        version: u32,
    },
    /// A validity bound of the head could not be evaluated (for example `h(x_0) <= 0`: a
    /// start inside or on the obstacle).
    #[error("validity bound b_{i}: {source}")]
    Bound {
        /// 1-based index of the bound.
        i: usize,
        /// The error raised by `ecbf`.
        source: ecbf::Error,
    },
    /// The previous pole sits at its validity bound, so `v_{i-1}(x_0) = eps v_{i-2}(x_0) > 0`
    /// in exact arithmetic, yet it evaluates to `value <= 0`: the bound is a difference of
    /// terms so large that f64 cannot resolve it. The start state needs poles beyond what
    /// f64 represents usefully (typically a start close to the obstacle, moving fast
    /// toward it, for a system of high relative degree).
    #[error(
        "validity bound b_{i}: with p_{prev} at its validity bound {pole:e}, v_{prev}(x_0) is positive in exact arithmetic but evaluates to {value} in f64: the start state needs poles beyond what f64 resolves (it is too close to the obstacle for its speed)"
    )]
    BoundUnresolved {
        /// 1-based index of the bound that could not be evaluated.
        i: usize,
        /// `i - 1`: the index of the pole at its bound and of `v`.
        prev: usize,
        /// That pole (its bound).
        pole: f64,
        /// The computed `v_{i-1}(x_0)`.
        value: f64,
    },
    /// The upper cap of the poles is not positive.
    #[error("the pole cap must be positive, got {0}")]
    InvalidCap(f64),
    /// A validity bound exceeds the poles' upper cap: the start needs poles the cap forbids.
    #[error(
        "validity bound b_{i} = {bound} exceeds the pole cap {cap} (the start state needs faster poles than the sampled-data limit allows)"
    )]
    BoundAboveCap {
        /// 1-based index of the bound.
        i: usize,
        /// The bound.
        bound: f64,
        /// The cap.
        cap: f64,
    },
    /// A payload could not be serialised (for example a network with a NaN parameter).
    #[error("cannot serialise the {format} payload: {source}")]
    Serialize {
        /// The `format` tag of the file being written.
        format: String,
        /// The serialiser's error.
        source: serde_json::Error,
    },
    /// Reading, writing, syncing, renaming or removing a file failed.
    #[error("cannot {op} {path}: {source}")]
    Io {
        /// What was attempted ("read", "write", "rename", ...).
        op: &'static str,
        /// The file concerned.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The file ends in the middle of its JSON document.
    #[error("{path} is truncated: its JSON ends early (line {line}, column {column})")]
    Truncated {
        /// The file concerned.
        path: PathBuf,
        /// Line where the input ran out.
        line: usize,
        /// Column where the input ran out.
        column: usize,
    },
    /// The file is not JSON at all.
    #[error("{path} is not valid JSON: {source}")]
    Json {
        /// The file concerned.
        path: PathBuf,
        /// The parser's error.
        source: serde_json::Error,
    },
    /// The file is JSON but not a file of the expected kind.
    #[error("{path} is not an {expected} file: {detail}")]
    Foreign {
        /// The file concerned.
        path: PathBuf,
        /// The `format` tag that was expected.
        expected: String,
        /// What was found instead.
        detail: String,
    },
    /// The file has the right kind but a format version this build cannot read.
    #[error("{path} has format_version {found}, this build reads format_version {expected:?}")]
    FormatVersion {
        /// The file concerned.
        path: PathBuf,
        /// The version in the file, as written there.
        found: String,
        /// The versions this build reads for this kind of file.
        expected: Vec<u32>,
    },
    /// The payload does not hash to the checksum recorded in the file: the file was
    /// edited or corrupted after it was written.
    #[error(
        "{path}: checksum mismatch: the file records {expected}, its payload hashes to \
         {found} (the file was modified or corrupted after it was written)"
    )]
    ChecksumMismatch {
        /// The file concerned.
        path: PathBuf,
        /// The checksum recorded in the file.
        expected: String,
        /// The checksum of the payload as found.
        found: String,
    },
    /// The file has the right kind and version but a field is missing or mistyped.
    #[error("{path} is a malformed {expected} file: {detail}")]
    Malformed {
        /// The file concerned.
        path: PathBuf,
        /// The `format` tag of the file.
        expected: String,
        /// The deserialiser's message, naming the field.
        detail: String,
    },
    /// The file parsed but describes an invalid network or optimiser (wrong params length,
    /// zero layer size, ...); `source` says what.
    #[error("{path}: {source}")]
    InvalidContent {
        /// The file concerned.
        path: PathBuf,
        /// The validation error.
        source: Box<AlphaNetError>,
    },
}

/// The crate's result type.
pub type Result<T> = std::result::Result<T, AlphaNetError>;

/// The index and value of the first non-finite entry of `xs`, as an error naming `what`.
pub(crate) fn check_finite(what: &'static str, xs: &[f64]) -> Result<()> {
    match xs.iter().position(|x| !x.is_finite()) {
        None => Ok(()),
        Some(index) => Err(AlphaNetError::NonFinite {
            what,
            index,
            value: xs[index],
        }),
    }
}

/// `Err(LengthMismatch)` unless `found == expected`.
pub(crate) fn check_len(what: &'static str, expected: usize, found: usize) -> Result<()> {
    if found == expected {
        Ok(())
    } else {
        Err(AlphaNetError::LengthMismatch {
            what,
            expected,
            found,
        })
    }
}

/// `Err(TooLarge)` if `value > limit`.
pub(crate) fn check_limit(what: impl FnOnce() -> String, value: usize, limit: usize) -> Result<()> {
    if value <= limit {
        Ok(())
    } else {
        Err(AlphaNetError::TooLarge {
            what: what(),
            value,
            limit,
        })
    }
}
