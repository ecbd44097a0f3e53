//! The crate's error type: every way a network, a head evaluation, an optimiser step or a
//! file can be invalid, with the offending field and value in the message.

use std::path::PathBuf;

/// Everything that can go wrong in this crate.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum AlphaNetError {
    /// A layer dimension (input, hidden or output) is zero.
    #[error("{what} must be at least 1, got 0")]
    ZeroDimension {
        /// Which dimension (`input_dim`, `hidden[1]`, `output_dim`, ...).
        what: String,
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
    /// An Adam hyperparameter is out of range.
    #[error("Adam {field} must be {requirement}, got {value}")]
    InvalidAdamSetting {
        /// Which hyperparameter ("lr", "beta1", "beta2", "eps").
        field: &'static str,
        /// The admissible range, in words.
        requirement: &'static str,
        /// The rejected value.
        value: f64,
    },
    /// The head's margin `eps` is not finite and positive.
    #[error("head margin eps must be finite and positive, got {0}")]
    InvalidEps(f64),
    /// The alpha-net's input dimension is not `5 + n` for a state dimension `n >= 1`.
    #[error("an alpha-net needs input_dim = 5 + n with n >= 1, got input_dim = {0}")]
    NotAnAlphaNet(usize),
    /// A serialised record (for example inside a checkpoint) has another `format` tag or
    /// `format_version`.
    #[error(
        "record has format {format:?} version {version}, expected format {expected:?} version {}",
        crate::persist::FORMAT_VERSION
    )]
    RecordTag {
        /// The tag that was expected.
        expected: &'static str,
        /// The tag found.
        format: String,
        /// The version found.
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
    /// Reading, writing, syncing or renaming a file failed.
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
        expected: &'static str,
        /// What was found instead.
        detail: String,
    },
    /// The file has the right kind but a format version this build cannot read.
    #[error("{path} has format_version {found}, this build reads format_version {expected}")]
    FormatVersion {
        /// The file concerned.
        path: PathBuf,
        /// The version in the file, as written there.
        found: String,
        /// The version this build reads and writes.
        expected: u32,
    },
    /// The file has the right kind and version but a field is missing or mistyped.
    #[error("{path} is a malformed {expected} file: {detail}")]
    Malformed {
        /// The file concerned.
        path: PathBuf,
        /// The `format` tag of the file.
        expected: &'static str,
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
