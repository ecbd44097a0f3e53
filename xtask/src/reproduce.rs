//! `cargo xtask reproduce-table1 [--config FILE] [--out DIR]` and
//! `cargo xtask reproduce-paper [--config FILE] [--out DIR]` .
//!
//! Both run from the protocol embedded in the binary (`configs/table1.toml` and the three
//! scenario configs), so they work on a fresh clone from any directory; `--config`
//! replaces it. They train what they need, evaluate Ours, Random and the per-environment
//! optimum with the continuous-time safety audit, and write the reports, configs, models
//! and figures under `--out` (default `results`). `reproduce-paper` adds both ablations
//! and Figure 5. An `--out` that already holds files needs `--force`.
//!
//! Progress: an indicatif bar on stderr when it is a terminal (hidden otherwise). Stdout:
//! the table beside the paper's, the checks and where the time went. Exit status: 0 when
//! every required check passes (the optimum no worse than Ours, no violation), 1 when one
//! fails or the run fails, 2 for a bad flag or config file, 3 when the continuous-time
//! audit finds `h < 0` in any episode of any method.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use eval::{Progress, Reproduction, Table1Config};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// Arguments of `cargo xtask reproduce-table1`.
#[derive(clap::Args)]
pub struct ReproduceTable1Args {
    /// Table I protocol (TOML); default: the embedded configs/table1.toml.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Output directory.
    #[arg(long, value_name = "DIR", default_value = "results")]
    out: PathBuf,
    /// Replace the files of an `--out` that already holds some.
    #[arg(long)]
    force: bool,
}

/// Arguments of `cargo xtask reproduce-paper`.
#[derive(clap::Args)]
pub struct ReproducePaperArgs {
    /// Table I protocol (TOML); default: the embedded configs/table1.toml.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Output directory.
    #[arg(long, value_name = "DIR", default_value = "results")]
    out: PathBuf,
    /// Replace the files of an `--out` that already holds some.
    #[arg(long)]
    force: bool,
}

/// Runs `cargo xtask reproduce-table1`.
pub fn run_table1(args: &ReproduceTable1Args) -> ExitCode {
    run(args.config.as_deref(), &args.out, args.force, false)
}

/// Runs `cargo xtask reproduce-paper`.
pub fn run_paper(args: &ReproducePaperArgs) -> ExitCode {
    run(args.config.as_deref(), &args.out, args.force, true)
}

fn load_config(path: Option<&Path>) -> Result<Table1Config, eval::Error> {
    match path {
        Some(p) => Table1Config::load(p),
        None => Table1Config::embedded(),
    }
}

/// A progress bar driven by the library's events; hidden when stderr is not a terminal.
pub(crate) fn progress_bar() -> ProgressBar {
    let bar = ProgressBar::new(0);
    bar.set_draw_target(if std::io::stderr().is_terminal() {
        ProgressDrawTarget::stderr()
    } else {
        ProgressDrawTarget::hidden()
    });
    if let Ok(style) = ProgressStyle::with_template(
        "{elapsed_precise:.dim} {bar:30.cyan/blue} {pos:>4}/{len:4} {msg}",
    ) {
        bar.set_style(style.progress_chars("=> "));
    }
    bar
}

/// The callback that moves `bar`.
pub(crate) fn on_progress(bar: &ProgressBar) -> impl FnMut(Progress) + '_ {
    let mut label = String::new();
    move |p| match p {
        Progress::Start {
            label: l, total, ..
        } => {
            bar.set_length(total as u64);
            bar.set_position(0);
            bar.set_message(l.clone());
            label = l;
        }
        Progress::Advance { done, message } => {
            bar.set_position(done as u64);
            if let Some(m) = message {
                bar.set_message(format!("{label} ({m})"));
            }
        }
        Progress::Finish { label, seconds, .. } => {
            bar.println(format!("{label}: {seconds:.2} s"));
        }
        _ => {}
    }
}

fn run(config: Option<&Path>, out: &Path, force: bool, paper: bool) -> ExitCode {
    let cfg = match load_config(config) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    // The protocol file and the scenario files it names.
    let files = cfg.input_files();
    let inputs: Vec<(&str, &Path)> = config
        .iter()
        .map(|c| ("--config", *c))
        .chain(files.iter().map(|(name, p)| (name.as_str(), p.as_path())))
        .collect();
    if let Err(e) = crate::util::check_out("--out", out, true, &inputs)
        .and_then(|()| crate::util::check_fresh("--out", out, force))
    {
        eprintln!("error: {e}");
        return ExitCode::from(2);
    }
    let bar = progress_bar();
    let result = {
        let mut cb = on_progress(&bar);
        if paper {
            eval::reproduce_paper(&cfg, out, &mut cb)
        } else {
            eval::reproduce_table1(&cfg, out, &mut cb)
        }
    };
    bar.finish_and_clear();
    let rep: Reproduction = match result {
        Ok(r) => r,
        Err(e @ eval::Error::Io { .. }) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    println!("{}", rep.table1.markdown());
    if let Some(a) = &rep.ablations {
        println!("{}", a.markdown());
    }
    println!("Where the time went:\n{}", rep.timing.summary());
    let figures = rep.files.iter().any(|f| f.starts_with(out.join("figures")));
    println!(
        "Wrote {} files under {} (table1.json, table1.md{}, config/, models/, episodes/{}).",
        rep.files.len(),
        out.display(),
        if rep.ablations.is_some() {
            ", ablations.json, ablations.md"
        } else {
            ""
        },
        if figures { ", figures/" } else { "" }
    );
    if rep.table1.has_violation() {
        eprintln!(
            "error: safety violation: the continuous-time audit found h < 0 (episodes/*.json say where)"
        );
        return ExitCode::from(crate::util::EXIT_VIOLATION);
    }
    let failed: Vec<_> = rep
        .table1
        .checks()
        .into_iter()
        .filter(|c| !c.passed && c.required)
        .collect();
    if failed.is_empty() {
        ExitCode::SUCCESS
    } else {
        for c in failed {
            eprintln!("check failed: {}: {}", c.name, c.detail);
        }
        ExitCode::FAILURE
    }
}
