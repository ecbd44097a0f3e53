//! Save and load of networks and optimiser state, written atomically in the checksummed
//! envelope of [`crate::envelope`].
//!
//! | kind | `format` | payload |
//! |---|---|---|
//! | [`AlphaNet`] | `"alphanet.net"` | `layout`, `hidden`, `order`, `input_offset`, `input_scale`, `params` |
//! | [`Mlp`] | `"alphanet.mlp"` | `input_dim`, `hidden`, `output_dim`, `params` |
//! | [`Adam`] | `"alphanet.adam"` | `lr`, `beta1`, `beta2`, `eps`, `t`, `m`, `v` |
//!
//! all at `format_version` [`FORMAT_VERSION`] (2), for example (keys sorted, as written)
//!
//! ```text
//! {"format":"alphanet.net","format_version":2,"checksum":"fnv1a64:…","payload":{
//!  "hidden":[100,100],"input_offset":[0.0,…],"input_scale":[1.0,…],
//!  "layout":{"context_dim":0,"env_dim":5,"state_dim":4},"order":2,"params":[…]}}
//! ```
//!
//! `params` is the flat parameter vector of [`crate::mlp`]; the input dimension of an
//! alpha-net is `env_dim + state_dim + context_dim`.
//!
//! **Version 1** files (no checksum, the fields at the top level beside `format` and
//! `format_version`) still load: `alphanet.mlp` and `alphanet.adam` files as such, and an
//! `alphanet.mlp` file of input dimension `5 + n` as an alpha-net
//! ([`AlphaNet::from_legacy_mlp`]: `env_dim = 5`, `context_dim = 0`, identity
//! normalisation), since version 1 saved alpha-nets as bare MLPs. The same holds for
//! records embedded in a checkpoint: the serde forms are the untagged payloads, and a
//! legacy record tagged `{"format": ..., "format_version": 1}` is accepted too.
//!
//! Loading distinguishes, with the path in every message: an unreadable file
//! ([`AlphaNetError::Io`]), then the envelope's errors (truncated, not JSON, foreign,
//! unknown version, checksum mismatch, malformed; see [`crate::envelope`]), then content
//! that fails validation, such as a params vector of the wrong length or a layer above
//! the [limits](crate::limits) ([`AlphaNetError::InvalidContent`]).
//!
//! Writing goes to a temporary file `.<name>.alphanet-tmp.<pid>.<n>` in the destination's
//! directory, which is flushed and synced, then renamed over the destination (and the
//! directory synced), so a crash leaves either the old file or the new one, never a torn
//! file; a process killed mid-write leaves its temporary file behind, which
//! [`cleanup_stale_temps`] removes.

use std::fs::{self, File};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::adam::{Adam, AdamConfig};
use crate::envelope::{
    expect_format, foreign, format_of, open_envelope, parse_object, to_checked_json, version_in,
};
use crate::error::{AlphaNetError, Result, check_finite};
use crate::layout::InputLayout;
use crate::mlp::Mlp;
use crate::net::AlphaNet;

/// The format version this build writes (and the newest it reads).
pub const FORMAT_VERSION: u32 = 2;
/// The previous, unchecksummed version, still read.
pub const LEGACY_FORMAT_VERSION: u32 = 1;
/// `format` tag of a saved [`AlphaNet`].
pub const NET_FORMAT: &str = "alphanet.net";
/// `format` tag of a saved [`Mlp`] (and of version-1 alpha-nets).
pub const MLP_FORMAT: &str = "alphanet.mlp";
/// `format` tag of a saved [`Adam`] state.
pub const ADAM_FORMAT: &str = "alphanet.adam";

/// Infix of this crate's temporary files, `.<name>.alphanet-tmp.<pid>.<n>`.
const TEMP_INFIX: &str = ".alphanet-tmp.";

/// Serde form of an [`Mlp`] (the payload of its file).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct MlpRecord {
    /// Only in legacy version-1 records.
    #[serde(default)]
    format: Option<String>,
    /// Only in legacy version-1 records.
    #[serde(default)]
    format_version: Option<u32>,
    input_dim: usize,
    hidden: Vec<usize>,
    output_dim: usize,
    params: Vec<f64>,
}

/// Borrowed serde form of an [`Mlp`].
#[derive(Serialize)]
pub(crate) struct MlpRecordRef<'a> {
    pub(crate) input_dim: usize,
    pub(crate) hidden: &'a [usize],
    pub(crate) output_dim: usize,
    pub(crate) params: &'a [f64],
}

impl TryFrom<MlpRecord> for Mlp {
    type Error = AlphaNetError;

    fn try_from(r: MlpRecord) -> Result<Self> {
        check_legacy_tags(r.format, r.format_version, MLP_FORMAT)?;
        Mlp::from_params(r.input_dim, &r.hidden, r.output_dim, r.params)
    }
}

/// Serde form of an [`Adam`] state (the payload of its file).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct AdamRecord {
    /// Only in legacy version-1 records.
    #[serde(default)]
    format: Option<String>,
    /// Only in legacy version-1 records.
    #[serde(default)]
    format_version: Option<u32>,
    lr: f64,
    beta1: f64,
    beta2: f64,
    eps: f64,
    t: u64,
    m: Vec<f64>,
    v: Vec<f64>,
}

/// Borrowed serde form of an [`Adam`] state.
#[derive(Serialize)]
pub(crate) struct AdamRecordRef<'a> {
    pub(crate) lr: f64,
    pub(crate) beta1: f64,
    pub(crate) beta2: f64,
    pub(crate) eps: f64,
    pub(crate) t: u64,
    pub(crate) m: &'a [f64],
    pub(crate) v: &'a [f64],
}

impl TryFrom<AdamRecord> for Adam {
    type Error = AlphaNetError;

    fn try_from(r: AdamRecord) -> Result<Self> {
        check_legacy_tags(r.format, r.format_version, ADAM_FORMAT)?;
        let config = AdamConfig {
            lr: r.lr,
            beta1: r.beta1,
            beta2: r.beta2,
            eps: r.eps,
        };
        Adam::from_state(config, r.t, r.m, r.v)
    }
}

/// Serde form of an [`AlphaNet`] (the payload of its file).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct AlphaNetRecord {
    #[serde(default)]
    pub(crate) task: String,
    pub(crate) layout: InputLayout,
    pub(crate) hidden: Vec<usize>,
    pub(crate) order: usize,
    pub(crate) input_offset: Vec<f64>,
    pub(crate) input_scale: Vec<f64>,
    pub(crate) params: Vec<f64>,
}

/// Borrowed serde form of an [`AlphaNet`].
#[derive(Serialize)]
pub(crate) struct AlphaNetRecordRef<'a> {
    #[serde(skip_serializing_if = "str::is_empty")]
    pub(crate) task: &'a str,
    pub(crate) layout: InputLayout,
    pub(crate) hidden: &'a [usize],
    pub(crate) order: usize,
    pub(crate) input_offset: &'a [f64],
    pub(crate) input_scale: &'a [f64],
    pub(crate) params: &'a [f64],
}

/// Current records are untagged; a tagged one must be a legacy version-1 record of the
/// right kind.
fn check_legacy_tags(
    format: Option<String>,
    version: Option<u32>,
    expected: &'static str,
) -> Result<()> {
    match (format, version) {
        (None, None) => Ok(()),
        (Some(f), Some(LEGACY_FORMAT_VERSION)) if f == expected => Ok(()),
        (format, version) => Err(AlphaNetError::RecordTag {
            expected,
            format: format.unwrap_or_default(),
            version: version.unwrap_or(0),
        }),
    }
}

impl Mlp {
    /// Writes the network to `path` as an `alphanet.mlp` file (format in the
    /// [module docs](crate::persist)), atomically.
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
        save_checked_json(path.as_ref(), MLP_FORMAT, FORMAT_VERSION, &self.record())
    }

    /// Reads a network written by [`Mlp::save_json`] (version 2, or a version-1 file).
    ///
    /// # Errors
    /// One typed error per failure mode, naming the path (see the
    /// [module docs](crate::persist)).
    pub fn load_json(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let record: MlpRecord = load_versioned(path, MLP_FORMAT)?;
        Mlp::try_from(record).map_err(|e| in_file(path, e))
    }
}

impl Adam {
    /// Writes the optimiser state (hyperparameters, step count, moments) to `path` as an
    /// `alphanet.adam` file, atomically. Loading it back resumes bit-identically.
    ///
    /// # Errors
    /// [`AlphaNetError::Io`] if the file cannot be written.
    pub fn save_json(&self, path: impl AsRef<Path>) -> Result<()> {
        save_checked_json(path.as_ref(), ADAM_FORMAT, FORMAT_VERSION, &self.record())
    }

    /// Reads a state written by [`Adam::save_json`] (version 2, or a version-1 file).
    ///
    /// # Errors
    /// One typed error per failure mode, naming the path (see the
    /// [module docs](crate::persist)).
    pub fn load_json(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let record: AdamRecord = load_versioned(path, ADAM_FORMAT)?;
        Adam::try_from(record).map_err(|e| in_file(path, e))
    }
}

impl AlphaNet {
    /// Writes the net (layout, normalisation, architecture, parameters) to `path` as an
    /// `alphanet.net` file (format in the [module docs](crate::persist)), atomically.
    ///
    /// # Errors
    /// [`AlphaNetError::NonFinite`] if a parameter is NaN or infinite,
    /// [`AlphaNetError::Io`] if the file cannot be written.
    ///
    /// # Example
    /// ```
    /// use alphanet::{AlphaNet, InputLayout, MlpConfig};
    /// let layout = InputLayout { env_dim: 5, state_dim: 4, context_dim: 5 };
    /// let cfg = MlpConfig { hidden: vec![8], ..MlpConfig::default() };
    /// let net = AlphaNet::new(layout, 2, &cfg, 1)?.with_normalization(vec![0.5; 14], vec![2.0; 14])?;
    /// let path = std::env::temp_dir().join(format!("alphanet-net-doc-{}.json", std::process::id()));
    /// net.save_json(&path)?;
    /// assert_eq!(AlphaNet::load_json(&path)?, net);
    /// # std::fs::remove_file(&path).ok();
    /// # Ok::<(), alphanet::AlphaNetError>(())
    /// ```
    pub fn save_json(&self, path: impl AsRef<Path>) -> Result<()> {
        check_finite("params", self.params())?;
        save_checked_json(path.as_ref(), NET_FORMAT, FORMAT_VERSION, &self.record())
    }

    /// Reads a net written by [`AlphaNet::save_json`], or a version-1 alpha-net file (an
    /// `alphanet.mlp` file of input dimension `5 + n`, read as
    /// [`AlphaNet::from_legacy_mlp`]).
    ///
    /// # Errors
    /// One typed error per failure mode, naming the path (see the
    /// [module docs](crate::persist)); [`AlphaNetError::Foreign`] for a version-2
    /// `alphanet.mlp` file (a bare MLP has no input layout: load it with
    /// [`Mlp::load_json`] and wrap it with [`AlphaNet::from_mlp`]).
    pub fn load_json(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = read_text(path, NET_FORMAT)?;
        let map = parse_object(&text, NET_FORMAT, path)?;
        if format_of(&map, NET_FORMAT, path)? == MLP_FORMAT {
            if version_in(
                &map,
                MLP_FORMAT,
                &[LEGACY_FORMAT_VERSION, FORMAT_VERSION],
                path,
            )? != LEGACY_FORMAT_VERSION
            {
                return Err(foreign(
                    path,
                    NET_FORMAT,
                    format!(
                        "it is an {MLP_FORMAT} file of version {FORMAT_VERSION}, a bare MLP \
                         without an input layout (load it with Mlp::load_json and wrap it \
                         with AlphaNet::from_mlp)"
                    ),
                ));
            }
            let record: MlpRecord = legacy_record(map, MLP_FORMAT, path)?;
            return Mlp::try_from(record)
                .and_then(AlphaNet::from_legacy_mlp)
                .map_err(|e| in_file(path, e));
        }
        expect_format(&map, NET_FORMAT, path)?;
        version_in(&map, NET_FORMAT, &[FORMAT_VERSION], path)?;
        let record: AlphaNetRecord = open_envelope(&text, NET_FORMAT, path)?;
        AlphaNet::from_record(record).map_err(|e| in_file(path, e))
    }
}

/// Writes `payload` to `path` atomically in the checksummed envelope of
/// [`to_checked_json`] (for a trainer's checkpoint: the same mechanism as this crate's
/// files).
///
/// # Errors
/// [`AlphaNetError::Serialize`] if `payload` cannot be serialised, [`AlphaNetError::Io`]
/// on any file-system failure.
pub fn save_checked_json<T: Serialize + ?Sized>(
    path: &Path,
    format: &str,
    version: u32,
    payload: &T,
) -> Result<()> {
    let text = to_checked_json(format, version, payload)?;
    write_atomic(path, text.as_bytes())
}

/// Reads a file written by [`save_checked_json`]: see
/// [`from_checked_json`](crate::envelope::from_checked_json). Returns the file's version
/// and the payload.
///
/// # Errors
/// [`AlphaNetError::Io`] if the file cannot be read, [`AlphaNetError::Foreign`] if it is
/// not UTF-8, and the envelope's errors.
///
/// # Example
/// ```
/// use alphanet::{load_checked_json, save_checked_json};
/// #[derive(serde::Serialize, serde::Deserialize, PartialEq, Debug)]
/// struct Run { iteration: usize, loss: f64 }
/// let path = std::env::temp_dir().join(format!("alphanet-ckpt-doc-{}.json", std::process::id()));
/// save_checked_json(&path, "demo.run", 4, &Run { iteration: 7, loss: 0.25 })?;
/// let (version, run): (u32, Run) = load_checked_json(&path, "demo.run", &[4])?;
/// assert_eq!((version, run), (4, Run { iteration: 7, loss: 0.25 }));
/// # std::fs::remove_file(&path).ok();
/// # Ok::<(), alphanet::AlphaNetError>(())
/// ```
pub fn load_checked_json<T: DeserializeOwned>(
    path: &Path,
    format: &str,
    versions: &[u32],
) -> Result<(u32, T)> {
    let text = read_text(path, format)?;
    crate::envelope::from_checked_json(&text, format, versions, path)
}

/// The record of a version-2 envelope or of a legacy version-1 file of kind `format`.
fn load_versioned<T: DeserializeOwned>(path: &Path, format: &'static str) -> Result<T> {
    let text = read_text(path, format)?;
    let map = parse_object(&text, format, path)?;
    expect_format(&map, format, path)?;
    match version_in(&map, format, &[LEGACY_FORMAT_VERSION, FORMAT_VERSION], path)? {
        LEGACY_FORMAT_VERSION => legacy_record(map, format, path),
        _ => open_envelope(&text, format, path),
    }
}

/// A version-1 file: the record's fields beside its tags, no checksum.
fn legacy_record<T: DeserializeOwned>(
    map: serde_json::Map<String, serde_json::Value>,
    format: &str,
    path: &Path,
) -> Result<T> {
    serde_json::from_value(serde_json::Value::Object(map)).map_err(|e| AlphaNetError::Malformed {
        path: path.to_path_buf(),
        expected: format.to_owned(),
        detail: e.to_string(),
    })
}

fn read_text(path: &Path, expected: &str) -> Result<String> {
    let bytes = fs::read(path).map_err(|source| AlphaNetError::Io {
        op: "read",
        path: path.to_path_buf(),
        source,
    })?;
    String::from_utf8(bytes).map_err(|e| {
        foreign(
            path,
            expected,
            format!(
                "it is not UTF-8 text (invalid byte at offset {})",
                e.utf8_error().valid_up_to()
            ),
        )
    })
}

fn in_file(path: &Path, e: AlphaNetError) -> AlphaNetError {
    AlphaNetError::InvalidContent {
        path: path.to_path_buf(),
        source: Box::new(e),
    }
}

/// Writes `bytes` to `path` atomically: a temporary file `.<name>.alphanet-tmp.<pid>.<n>`
/// in the same directory is written, flushed and synced, then renamed over `path`, and the
/// directory is synced. On failure the temporary file is removed and `path` is untouched.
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
    let tmp = dir.join(format!(
        ".{file_name}{TEMP_INFIX}{}.{n}",
        std::process::id()
    ));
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

/// Removes the temporary files that [`write_atomic`] left in `dir` when its process was
/// killed mid-write: regular files named `.<name>.alphanet-tmp.<pid>.<n>` (`pid`, `n`
/// decimal). Those of the calling process are kept (another of its threads may be writing
/// one); other files, subdirectories and other processes' names are never touched. Call it
/// when no other process writes into `dir`, for example when a training run starts.
/// Returns the removed paths, sorted.
///
/// # Errors
/// [`AlphaNetError::Io`] if `dir` cannot be listed or a stale file cannot be removed (one
/// that vanished meanwhile is not an error).
///
/// # Example
/// ```
/// use alphanet::cleanup_stale_temps;
/// let dir = std::env::temp_dir().join(format!("alphanet-cleanup-doc-{}", std::process::id()));
/// std::fs::create_dir_all(&dir).unwrap();
/// std::fs::write(dir.join(".model.json.alphanet-tmp.4000000000.3"), "{\"form").unwrap();
/// std::fs::write(dir.join("model.json"), "{}").unwrap();
/// let removed = cleanup_stale_temps(&dir)?;
/// assert_eq!(removed, vec![dir.join(".model.json.alphanet-tmp.4000000000.3")]);
/// assert!(dir.join("model.json").exists());
/// # std::fs::remove_dir_all(&dir).ok();
/// # Ok::<(), alphanet::AlphaNetError>(())
/// ```
pub fn cleanup_stale_temps(dir: &Path) -> Result<Vec<PathBuf>> {
    let io = |op: &'static str, p: &Path| {
        let p = p.to_path_buf();
        move |source| AlphaNetError::Io {
            op,
            path: p,
            source,
        }
    };
    let own_pid = std::process::id();
    let mut removed = Vec::new();
    for entry in fs::read_dir(dir).map_err(io("list", dir))? {
        let entry = entry.map_err(io("list", dir))?;
        let name = entry.file_name();
        let Some(pid) = name.to_str().and_then(temp_file_pid) else {
            continue;
        };
        let path = entry.path();
        if pid == own_pid || !entry.file_type().map_err(io("inspect", &path))?.is_file() {
            continue;
        }
        match fs::remove_file(&path) {
            Ok(()) => removed.push(path),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(io("remove", &path)(e)),
        }
    }
    removed.sort();
    Ok(removed)
}

/// The writer's pid if `name` is `.<name>.alphanet-tmp.<pid>.<n>`.
fn temp_file_pid(name: &str) -> Option<u32> {
    let rest = name.strip_prefix('.')?;
    let (target, tail) = rest.rsplit_once(TEMP_INFIX)?;
    let (pid, n) = tail.split_once('.')?;
    let decimal = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
    (!target.is_empty() && decimal(n) && decimal(pid))
        .then(|| pid.parse().ok())
        .flatten()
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
