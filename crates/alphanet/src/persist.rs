//! Save and load of networks and optimiser state as self-describing JSON, written
//! atomically.
//!
//! Every file is one JSON object with a `format` tag (`"alphanet.mlp"`, `"alphanet.adam"`)
//! and a `format_version` ([`FORMAT_VERSION`]), then the architecture and the flat
//! parameters, e.g.
//!
//! ```text
//! {"format":"alphanet.mlp","format_version":1,"input_dim":9,"hidden":[100,100],
//!  "output_dim":2,"params":[...]}
//! ```
//!
//! Floats round-trip bit-exactly (serde_json prints the shortest representation that
//! parses back to the same `f64`, and this crate enables its exact parser).
//!
//! Loading distinguishes, with the path in every message: an unreadable file
//! ([`AlphaNetError::Io`]), a truncated one ([`AlphaNetError::Truncated`]), non-JSON
//! ([`AlphaNetError::Json`]), JSON of another kind ([`AlphaNetError::Foreign`]), an
//! unknown version ([`AlphaNetError::FormatVersion`]), a missing or mistyped field
//! ([`AlphaNetError::Malformed`]) and content that fails validation such as a params
//! vector of the wrong length ([`AlphaNetError::InvalidContent`]).
//!
//! Writing goes to a temporary file in the destination's directory, which is flushed and
//! synced, then renamed over the destination (and the directory synced), so a crash
//! leaves either the old file or the new one, never a torn file.

use std::fs::{self, File};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::adam::{Adam, AdamConfig};
use crate::error::{AlphaNetError, Result, check_finite};
use crate::mlp::Mlp;

/// The format version this build writes and reads.
pub const FORMAT_VERSION: u32 = 1;
/// `format` tag of a saved [`Mlp`].
pub const MLP_FORMAT: &str = "alphanet.mlp";
/// `format` tag of a saved [`Adam`] state.
pub const ADAM_FORMAT: &str = "alphanet.adam";

/// On-disk (and serde) form of an [`Mlp`].
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct MlpRecord {
    format: String,
    format_version: u32,
    input_dim: usize,
    hidden: Vec<usize>,
    output_dim: usize,
    params: Vec<f64>,
}

impl From<Mlp> for MlpRecord {
    fn from(mlp: Mlp) -> Self {
        let (sizes, params) = mlp.into_parts();
        Self {
            format: MLP_FORMAT.into(),
            format_version: FORMAT_VERSION,
            input_dim: sizes[0],
            hidden: sizes[1..sizes.len() - 1].to_vec(),
            output_dim: sizes[sizes.len() - 1],
            params,
        }
    }
}

impl TryFrom<MlpRecord> for Mlp {
    type Error = AlphaNetError;

    fn try_from(r: MlpRecord) -> Result<Self> {
        check_tag(&r.format, r.format_version, MLP_FORMAT)?;
        Mlp::from_params(r.input_dim, &r.hidden, r.output_dim, r.params)
    }
}

/// On-disk (and serde) form of an [`Adam`] state.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct AdamRecord {
    format: String,
    format_version: u32,
    lr: f64,
    beta1: f64,
    beta2: f64,
    eps: f64,
    t: u64,
    m: Vec<f64>,
    v: Vec<f64>,
}

impl From<Adam> for AdamRecord {
    fn from(adam: Adam) -> Self {
        let (config, t, m, v) = adam.into_parts();
        Self {
            format: ADAM_FORMAT.into(),
            format_version: FORMAT_VERSION,
            lr: config.lr,
            beta1: config.beta1,
            beta2: config.beta2,
            eps: config.eps,
            t,
            m,
            v,
        }
    }
}

impl TryFrom<AdamRecord> for Adam {
    type Error = AlphaNetError;

    fn try_from(r: AdamRecord) -> Result<Self> {
        check_tag(&r.format, r.format_version, ADAM_FORMAT)?;
        let config = AdamConfig {
            lr: r.lr,
            beta1: r.beta1,
            beta2: r.beta2,
            eps: r.eps,
        };
        Adam::from_state(config, r.t, r.m, r.v)
    }
}

/// Rejects a record of another kind or version. Files are checked earlier, with their
/// path, by [`read_tagged`]; this catches records embedded elsewhere (a checkpoint).
fn check_tag(format: &str, version: u32, expected: &'static str) -> Result<()> {
    if format == expected && version == FORMAT_VERSION {
        Ok(())
    } else {
        Err(AlphaNetError::RecordTag {
            expected,
            format: format.to_owned(),
            version,
        })
    }
}

impl Mlp {
    /// Writes the network to `path` as JSON (format in the [module docs](crate::persist)),
    /// atomically.
    ///
    /// # Errors
    /// [`AlphaNetError::NonFinite`] if a parameter is NaN or infinite (JSON cannot hold
    /// it), [`AlphaNetError::Io`] if the file cannot be written.
    ///
    /// # Example
    /// ```
    /// use alphanet::{Mlp, MlpConfig};
    /// let net = Mlp::new(9, 2, &MlpConfig { hidden: vec![8], init_scale: 0.04 }, 1)?;
    /// let path = std::env::temp_dir().join(format!("alphanet-doc-{}.json", std::process::id()));
    /// net.save_json(&path)?;
    /// assert_eq!(Mlp::load_json(&path)?, net);
    /// # std::fs::remove_file(&path).ok();
    /// # Ok::<(), alphanet::AlphaNetError>(())
    /// ```
    pub fn save_json(&self, path: impl AsRef<Path>) -> Result<()> {
        check_finite("params", self.params())?;
        write_json_atomic(path.as_ref(), self)
    }

    /// Reads a network written by [`Mlp::save_json`].
    ///
    /// # Errors
    /// One typed error per failure mode, naming the path (see the
    /// [module docs](crate::persist)).
    pub fn load_json(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let record: MlpRecord = read_tagged(path, MLP_FORMAT)?;
        Mlp::try_from(record).map_err(|e| in_file(path, e))
    }
}

impl Adam {
    /// Writes the optimiser state (hyperparameters, step count, moments) to `path` as
    /// JSON, atomically. Loading it back resumes bit-identically.
    ///
    /// # Errors
    /// [`AlphaNetError::Io`] if the file cannot be written.
    pub fn save_json(&self, path: impl AsRef<Path>) -> Result<()> {
        write_json_atomic(path.as_ref(), self)
    }

    /// Reads a state written by [`Adam::save_json`].
    ///
    /// # Errors
    /// One typed error per failure mode, naming the path (see the
    /// [module docs](crate::persist)).
    pub fn load_json(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let record: AdamRecord = read_tagged(path, ADAM_FORMAT)?;
        Adam::try_from(record).map_err(|e| in_file(path, e))
    }
}

fn in_file(path: &Path, e: AlphaNetError) -> AlphaNetError {
    AlphaNetError::InvalidContent {
        path: path.to_path_buf(),
        source: Box::new(e),
    }
}

/// Serialises `value` as JSON and writes it to `path` atomically (see
/// [`write_atomic`]).
///
/// # Errors
/// [`AlphaNetError::Io`] on any file-system failure; [`AlphaNetError::Json`] if `value`
/// cannot be serialised (for example a map with non-string keys).
pub fn write_json_atomic<T: Serialize + ?Sized>(path: &Path, value: &T) -> Result<()> {
    let bytes = serde_json::to_vec(value).map_err(|source| AlphaNetError::Json {
        path: path.to_path_buf(),
        source,
    })?;
    write_atomic(path, &bytes)
}

/// Writes `bytes` to `path` atomically: a temporary file in the same directory is
/// written, flushed and synced, then renamed over `path`, and the directory is synced.
/// On failure the temporary file is removed and `path` is untouched.
///
/// # Errors
/// [`AlphaNetError::Io`] naming the operation and the file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let io = |op: &'static str, p: &Path| {
        let p = p.to_path_buf();
        move |source| AlphaNetError::Io {
            op,
            path: p,
            source,
        }
    };
    let file_name = path
        .file_name()
        .ok_or_else(|| AlphaNetError::Io {
            op: "write",
            path: path.to_path_buf(),
            source: std::io::Error::new(std::io::ErrorKind::InvalidInput, "not a file name"),
        })?
        .to_string_lossy()
        .into_owned();
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    // pid + a process-wide counter: concurrent writers (threads or processes) never share
    // a temporary file.
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let tmp = dir.join(format!(".{file_name}.tmp.{}.{n}", std::process::id()));
    let result = (|| {
        let mut file = File::create(&tmp).map_err(io("create", &tmp))?;
        file.write_all(bytes).map_err(io("write", &tmp))?;
        file.flush().map_err(io("flush", &tmp))?;
        file.sync_all().map_err(io("sync", &tmp))?;
        drop(file);
        fs::rename(&tmp, path).map_err(io("rename into place", path))
    })();
    if result.is_err() {
        // Best effort: the error being returned is the one that matters.
        let _ = fs::remove_file(&tmp);
        return result;
    }
    sync_dir(&dir).map_err(io("sync directory", &dir))
}

#[cfg(unix)]
fn sync_dir(dir: &Path) -> std::io::Result<()> {
    File::open(dir)?.sync_all()
}

#[cfg(not(unix))]
fn sync_dir(_dir: &Path) -> std::io::Result<()> {
    // Directories cannot be opened for syncing here; the rename is still atomic.
    Ok(())
}

/// Reads `path`, checks that it is a complete JSON object tagged `format = expected`
/// with the current version, and deserialises it.
fn read_tagged<T: DeserializeOwned>(path: &Path, expected: &'static str) -> Result<T> {
    let p = || path.to_path_buf();
    let bytes = fs::read(path).map_err(|source| AlphaNetError::Io {
        op: "read",
        path: p(),
        source,
    })?;
    let value: serde_json::Value = serde_json::from_slice(&bytes).map_err(|source| {
        if source.is_eof() {
            AlphaNetError::Truncated {
                path: p(),
                line: source.line(),
                column: source.column(),
            }
        } else {
            AlphaNetError::Json { path: p(), source }
        }
    })?;
    let foreign = |detail: String| AlphaNetError::Foreign {
        path: p(),
        expected,
        detail,
    };
    let serde_json::Value::Object(map) = &value else {
        return Err(foreign(format!(
            "the top level is {}, not an object",
            kind(&value)
        )));
    };
    match map.get("format") {
        None => return Err(foreign("it has no \"format\" field".into())),
        Some(serde_json::Value::String(s)) if s == expected => {}
        Some(other) => return Err(foreign(format!("its \"format\" is {other}"))),
    }
    match map.get("format_version") {
        None => return Err(foreign("it has no \"format_version\" field".into())),
        Some(v) if v.as_u64() == Some(u64::from(FORMAT_VERSION)) => {}
        Some(v) => {
            return Err(AlphaNetError::FormatVersion {
                path: p(),
                found: v.to_string(),
                expected: FORMAT_VERSION,
            });
        }
    }
    serde_json::from_value(value).map_err(|e| AlphaNetError::Malformed {
        path: p(),
        expected,
        detail: e.to_string(),
    })
}

fn kind(v: &serde_json::Value) -> &'static str {
    match v {
        serde_json::Value::Null => "null",
        serde_json::Value::Bool(_) => "a boolean",
        serde_json::Value::Number(_) => "a number",
        serde_json::Value::String(_) => "a string",
        serde_json::Value::Array(_) => "an array",
        serde_json::Value::Object(_) => "an object",
    }
}
