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

/// [`eval::outputs::check_out`].
pub fn check_out(
    flag: &str,
    out: &std::path::Path,
    out_is_dir: bool,
    inputs: &[(&str, &std::path::Path)],
) -> Result<(), String> {
    eval::outputs::check_out(flag, out, out_is_dir, inputs)
}

/// [`eval::outputs::check_new_file`], forced by `--force`.
pub fn check_new_file(flag: &str, out: &std::path::Path, force: bool) -> Result<(), String> {
    eval::outputs::check_new_file(flag, out, force, "give --force")
}

/// [`eval::outputs::check_fresh`], forced by `--force`.
pub fn check_fresh(flag: &str, out: &std::path::Path, force: bool) -> Result<(), String> {
    eval::outputs::check_fresh(flag, out, force, "give --force")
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
