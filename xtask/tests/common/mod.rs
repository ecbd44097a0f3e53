//! Helpers of the end-to-end tests: run the built `xtask` binary, fresh temporary paths,
//! edited copies of the shipped configs, snapshots of directories, and the exit-status
//! convention (0 success, 1 runtime failure, 2 bad flag, file or value with the message on
//! stderr and nothing on stdout, 3 a continuous-time safety violation).
// Each test binary uses a subset of the helpers.
#![allow(dead_code)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::SystemTime;

/// A shipped config, `configs/<name>`.
pub fn config(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../configs")
        .join(name)
}

/// A path under the tests' temporary directory, with nothing there yet.
pub fn tmp(name: &str) -> PathBuf {
    let p = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&p);
    let _ = std::fs::remove_file(&p);
    p
}

/// Runs `xtask ARGS`.
pub fn xtask(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_xtask"))
        .args(args)
        .output()
        .expect("the xtask binary runs")
}

/// `p` as a command-line argument.
pub fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

/// The command's stdout.
pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// The command's stderr.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Exit status 0 with nothing on stderr.
pub fn assert_ok(o: &Output) {
    assert_eq!(o.status.code(), Some(0), "stderr: {}", stderr(o));
    assert!(o.stderr.is_empty(), "stderr: {}", stderr(o));
}

/// Exit status 2, every `needle` in the message on stderr, nothing on stdout.
pub fn assert_bad(o: &Output, needles: &[&str]) {
    assert_eq!(o.status.code(), Some(2), "stderr: {}", stderr(o));
    for needle in needles {
        assert!(
            stderr(o).contains(needle),
            "stderr `{}` lacks `{needle}`",
            stderr(o)
        );
    }
    assert!(o.stdout.is_empty(), "stdout: {}", stdout(o));
}

/// Writes the shipped config `name` to `dest` with each `(from, to)` replaced; each `from`
/// must occur exactly once, so that an edit cannot silently miss.
pub fn edited_config(name: &str, dest: &Path, edits: &[(&str, &str)]) {
    let mut text = std::fs::read_to_string(config(name)).expect("shipped config");
    for (from, to) in edits {
        assert_eq!(text.matches(from).count(), 1, "`{from}` in {name}");
        text = text.replace(from, to);
    }
    if let Some(dir) = dest.parent() {
        std::fs::create_dir_all(dir).expect("temporary directory is writable");
    }
    std::fs::write(dest, text).expect("temporary directory is writable");
}

/// Trains the double integrator for 2 iterations on 3 environments into `dir`; returns
/// the model file.
pub fn train_small_model(dir: &Path) -> PathBuf {
    let o = xtask(&[
        "train",
        "--config",
        s(&config("double_integrator.toml")),
        "--iterations",
        "2",
        "--envs",
        "3",
        "--out",
        s(dir),
    ]);
    assert_ok(&o);
    dir.join("model.json")
}

/// Every file in `dir` (hidden ones included): its bytes and modification time. Equal
/// snapshots mean nothing was written, not even the same bytes again.
pub fn snapshot(dir: &Path) -> BTreeMap<String, (Vec<u8>, SystemTime)> {
    std::fs::read_dir(dir)
        .expect("directory exists")
        .map(|e| {
            let e = e.expect("directory entry");
            let meta = e.metadata().expect("metadata");
            assert!(meta.is_file(), "{} is not a file", e.path().display());
            (
                e.file_name().to_string_lossy().into_owned(),
                (
                    std::fs::read(e.path()).expect("readable"),
                    meta.modified().expect("modification time"),
                ),
            )
        })
        .collect()
}
