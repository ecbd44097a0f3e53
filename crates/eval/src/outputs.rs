//! Checks of output paths before a command writes anything, shared by the command line
//! and the Python package, so that nothing a run read or wrote before is lost: an output
//! may not be or contain one of the run's inputs, an output file that exists is replaced
//! only when forced, and an output directory that already holds files is written into
//! only when forced.
//!
//! Every check names the output by `flag` (`--out` on the command line, `out_dir` in
//! Python) and says how to force it by `force_hint` (`give --force`, `pass force=True`).
//!
//! # Example
//! ```
//! use std::path::Path;
//! let dir = std::env::temp_dir().join("eval-outputs-doc");
//! std::fs::create_dir_all(&dir)?;
//! let config = dir.join("config.toml");
//! std::fs::write(&config, "")?;
//! // An output directory that holds the config could overwrite it, forced or not.
//! let err = eval::outputs::check_out("--out", &dir, true, &[("--config", config.as_path())])
//!     .unwrap_err();
//! assert!(err.contains("contains the input --config"));
//! // It already holds a file: refused unless forced.
//! assert!(eval::outputs::check_fresh("--out", &dir, false, "give --force").is_err());
//! assert!(eval::outputs::check_fresh("--out", &dir, true, "give --force").is_ok());
//! # std::fs::remove_dir_all(&dir)?;
//! # Ok::<(), std::io::Error>(())
//! ```

use std::path::{Path, PathBuf};

/// An absolute, normalised form of `p` (symlinks resolved where the path exists), for
/// comparing paths.
fn normalise(p: &Path) -> PathBuf {
    if let Ok(c) = p.canonicalize() {
        return c;
    }
    // A path that does not exist yet: canonicalise its deepest existing ancestor.
    let abs = if p.is_absolute() {
        p.to_path_buf()
    } else {
        std::env::current_dir().map_or_else(|_| p.to_path_buf(), |d| d.join(p))
    };
    let mut tail = Vec::new();
    let mut cur = abs.as_path();
    loop {
        if let Ok(c) = cur.canonicalize() {
            let mut out = c;
            for t in tail.iter().rev() {
                out.push(t);
            }
            return out;
        }
        match (cur.parent(), cur.file_name()) {
            (Some(parent), Some(name)) => {
                tail.push(name.to_owned());
                cur = parent;
            }
            _ => return abs,
        }
    }
}

/// Whether `a` and `b` both exist and are one file (on Unix: the same device and inode,
/// which also catches a hard link, whose path differs from the input's).
fn same_file(a: &Path, b: &Path) -> bool {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        if let (Ok(x), Ok(y)) = (std::fs::metadata(a), std::fs::metadata(b)) {
            return x.dev() == y.dev() && x.ino() == y.ino();
        }
    }
    #[cfg(not(unix))]
    let _ = (a, b);
    false
}

/// Refuses an output path (`flag` names it) that equals one of the `inputs` (as files: the
/// same normalised path, or the same file by another name such as a hard link) or, when
/// `out_is_dir`, contains one of them: writing there could overwrite what was read.
pub fn check_out(
    flag: &str,
    out: &Path,
    out_is_dir: bool,
    inputs: &[(&str, &Path)],
) -> Result<(), String> {
    let o = normalise(out);
    for (name, input) in inputs {
        let i = normalise(input);
        if i == o || same_file(out, input) {
            return Err(format!(
                "{flag} {} would overwrite the input {name} {} (choose another output)",
                out.display(),
                input.display()
            ));
        }
        if out_is_dir && i.starts_with(&o) {
            return Err(format!(
                "{flag} {} contains the input {name} {}, which the run could overwrite (choose an output directory that holds no input)",
                out.display(),
                input.display()
            ));
        }
    }
    Ok(())
}

/// Refuses an output file (`flag` names it) that already exists unless `force` (a second
/// run, or a mistyped path, would silently replace what is there; the message says to
/// `force_hint`), and a directory.
pub fn check_new_file(flag: &str, out: &Path, force: bool, force_hint: &str) -> Result<(), String> {
    if out.is_dir() {
        return Err(format!(
            "{flag} {} is a directory, not a file",
            out.display()
        ));
    }
    if out.exists() && !force {
        return Err(format!(
            "{flag} {} already exists: choose another file, or {force_hint} to replace it",
            out.display()
        ));
    }
    // Outputs are written to a temporary file and renamed over the target: a device, pipe
    // or socket there would be replaced by a regular file, not written into.
    if let Ok(meta) = std::fs::metadata(out)
        && !meta.is_file()
    {
        return Err(format!(
            "{flag} {} is not a regular file (a device, pipe or socket is not replaced)",
            out.display()
        ));
    }
    Ok(())
}

/// Refuses an output directory (`flag` names it) that already holds files unless `force`
/// (a second run would silently replace results, or another command's run, there; the
/// message says to `force_hint`), and a file.
pub fn check_fresh(flag: &str, out: &Path, force: bool, force_hint: &str) -> Result<(), String> {
    if out.is_file() {
        return Err(format!(
            "{flag} {} is a file, not a directory",
            out.display()
        ));
    }
    if force {
        return Ok(());
    }
    let first = std::fs::read_dir(out)
        .ok()
        .and_then(|mut entries| entries.next())
        .and_then(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned());
    match first {
        Some(name) => Err(format!(
            "{flag} {} already holds files (e.g. {name}): choose another directory, or {force_hint} to replace what this command writes there",
            out.display()
        )),
        None => Ok(()),
    }
}
