//! Helpers shared by the subcommands: error exit, comma-separated number lists, progress.

use std::io::IsTerminal;
use std::process::ExitCode;

use indicatif::{ProgressBar, ProgressStyle};

/// Prints `msg` on stderr and returns exit status 2 (bad input).
pub fn fail(msg: impl std::fmt::Display) -> ExitCode {
    eprintln!("error: {msg}");
    ExitCode::from(2)
}

/// Parses `"1.0,-2,3e-1"` into numbers; `what` names the flag in the error.
pub fn parse_list(what: &str, text: &str) -> Result<Vec<f64>, String> {
    text.split(',')
        .map(|s| {
            let s = s.trim();
            let v: f64 = s
                .parse()
                .map_err(|_| format!("{what}: `{s}` is not a number (in `{text}`)"))?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(format!("{what}: `{s}` is not finite (in `{text}`)"))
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
