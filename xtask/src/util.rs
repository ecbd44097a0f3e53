//! Helpers shared by the subcommands: error exit, comma-separated number lists, progress.

use std::io::IsTerminal;
use std::process::ExitCode;

use indicatif::{ProgressBar, ProgressStyle};

/// Prints `msg` on stderr and returns exit status 2 (bad input).
pub fn fail(msg: impl std::fmt::Display) -> ExitCode {
    eprintln!("error: {msg}");
    ExitCode::from(2)
}

/// Parses `"1.0,-2,3e-1"` into numbers; `what` names the flag in the error. Every number
/// must be finite and at most `trainer::config::MAX_PARAMETER` (1e12) in absolute value
/// (ellipse weights `l = 1 / a^2` up to 1e12 are obstacles of semi-axis 1e-6; beyond the
/// bound the filter's squares and products of states, parameters and poles leave the range
/// of f64).
pub fn parse_list(what: &str, text: &str) -> Result<Vec<f64>, String> {
    let max = trainer::config::MAX_PARAMETER;
    text.split(',')
        .map(|s| {
            let s = s.trim();
            let v: f64 = s
                .parse()
                .map_err(|_| format!("{what}: `{s}` is not a number (in `{text}`)"))?;
            if !v.is_finite() {
                Err(format!("{what}: `{s}` is not finite (in `{text}`)"))
            } else if v.abs() > max {
                Err(format!(
                    "{what}: `{s}` is beyond {max:e} in absolute value (in `{text}`)"
                ))
            } else {
                Ok(v)
            }
        })
        .collect()
}

/// A progress bar on stderr when it is a terminal, hidden otherwise.
pub fn progress_bar(len: u64, prefix: &str) -> ProgressBar {
    if !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(len);
    if let Ok(style) =
        ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} {elapsed_precise} {msg}")
    {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_prefix(prefix.to_owned());
    bar
}

/// Exit status of a run whose continuous-time safety audit found `h < 0`.
pub const EXIT_VIOLATION: u8 = 3;

/// An absolute, normalised form of `p` (symlinks resolved where the path exists), for
/// comparing paths.
fn normalise(p: &std::path::Path) -> std::path::PathBuf {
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

/// Refuses an output path (`flag` names it) that equals one of the `inputs` (as files) or,
/// when `out_is_dir`, contains one of them: writing there could overwrite what was read.
pub fn check_out(
    flag: &str,
    out: &std::path::Path,
    out_is_dir: bool,
    inputs: &[(&str, &std::path::Path)],
) -> Result<(), String> {
    let o = normalise(out);
    for (name, input) in inputs {
        let i = normalise(input);
        if i == o {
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
/// run, or a mistyped path, would silently replace what is there), and a directory.
pub fn check_new_file(flag: &str, out: &std::path::Path, force: bool) -> Result<(), String> {
    if out.is_dir() {
        return Err(format!(
            "{flag} {} is a directory, not a file",
            out.display()
        ));
    }
    if out.exists() && !force {
        return Err(format!(
            "{flag} {} already exists: choose another file, or give --force to replace it",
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

/// Refuses an output directory (`flag` names it) that already holds files unless `force`:
/// a second run would silently replace results (or another command's run) there.
pub fn check_fresh(flag: &str, out: &std::path::Path, force: bool) -> Result<(), String> {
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
            "{flag} {} already holds files (e.g. {name}): choose another directory, or give --force to replace what this command writes there",
            out.display()
        )),
        None => Ok(()),
    }
}

/// The alpha-net's poles for `episode` (`m x r`), refused (naming `model`) when they or
/// their ECBF gains `K_alpha` (the coefficients of `prod (s + p_i)`) are not finite numbers:
/// a model whose outputs overflow is bad input, like `--p` poles that do.
pub fn model_poles(
    model: &std::path::Path,
    problem: &dyn trainer::problem::Problem,
    net: &alphanet::AlphaNet,
    episode: &trainer::sampler::Episode,
) -> Result<Vec<f64>, String> {
    let r = problem.config().order();
    let m = episode.envs.len();
    let mut ws: Vec<_> = (0..m).map(|_| net.workspace()).collect();
    let mut p = vec![0.0; m * r];
    trainer::problem::net_poles(problem, net, episode, &mut ws, &mut p)
        .map_err(|e| format!("--model {}: {e}", model.display()))?;
    for (j, row) in p.chunks_exact(r).enumerate() {
        let finite = ecbf::k_alpha(row).is_ok_and(|k| k[..r].iter().all(|v| v.is_finite()));
        if !finite {
            return Err(format!(
                "--model {}: its poles {row:?} for obstacle #{} give ECBF gains beyond the range of f64",
                model.display(),
                j + 1
            ));
        }
    }
    Ok(p)
}

/// `trainer::Config::load` for the `--config` flag: a file that cannot be read says which
/// flag named it (`--config PATH: No such file or directory`); a bad value keeps its own
/// message, which names the field.
pub fn load_config(path: &std::path::Path) -> Result<trainer::Config, String> {
    trainer::Config::load(path).map_err(|e| match e {
        trainer::Error::Io { .. } => format!("--config {e}"),
        e => e.to_string(),
    })
}
