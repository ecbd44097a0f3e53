//! `cargo xtask benchmark [--config FILE] [--out DIR]`: the benchmark beyond the paper.
//!
//! Runs the protocol embedded in the binary (`configs/benchmark.toml` and its scenario
//! configs under `configs/benchmark/`), or the one `--config` names (scenario paths
//! relative to it). For every scenario it trains the alpha-net (Algorithm 1) and the best
//! constant poles with the same budget, evaluates Ours, the constant, random valid poles
//! and the global per-environment optimum on the test set with the continuous-time safety
//! audit, and writes `benchmark.json` (deterministic for a given protocol), `benchmark.md`,
//! `benchmark.toml` (the protocol as run, over the resolved scenario configs in `config/`:
//! `--config OUT/benchmark.toml` reruns it with the same numbers; only a reference net's
//! label, which names its config file, changes), `episodes/`, `models/`, `config/` and
//! `figures/` under `--out` (default
//! `results/benchmark`; one that already holds files needs `--force`). Exit status: 0 on success, 1 when the run fails, 2 for a bad flag
//! or config file, 3 when the audit finds `h < 0` in any episode of any method.

use std::path::PathBuf;
use std::process::ExitCode;

use eval::BenchmarkConfig;

use crate::reproduce::{on_progress, progress_bar};
use crate::util::{EXIT_VIOLATION, check_fresh, check_out};

/// Arguments of `cargo xtask benchmark`.
#[derive(clap::Args)]
pub struct BenchmarkArgs {
    /// Benchmark protocol (TOML); default: the embedded configs/benchmark.toml.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Output directory.
    #[arg(long, value_name = "DIR", default_value = "results/benchmark")]
    out: PathBuf,
    /// Replace the files of an `--out` that already holds some.
    #[arg(long)]
    force: bool,
}

/// Runs `cargo xtask benchmark`.
pub fn run(args: &BenchmarkArgs) -> ExitCode {
    if let Some(c) = &args.config
        && let Err(e) = check_out("--out", &args.out, true, &[("--config", c.as_path())])
    {
        eprintln!("error: {e}");
        return ExitCode::from(2);
    }
    if let Err(e) = check_fresh("--out", &args.out, args.force) {
        eprintln!("error: {e}");
        return ExitCode::from(2);
    }
    let cfg = match &args.config {
        Some(p) => BenchmarkConfig::load(p),
        None => BenchmarkConfig::embedded(),
    };
    let cfg = match cfg {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    // The scenario files the protocol names are inputs too.
    let files = cfg.input_files();
    let inputs: Vec<(&str, &std::path::Path)> = files
        .iter()
        .map(|(name, path)| (name.as_str(), path.as_path()))
        .collect();
    if let Err(e) = check_out("--out", &args.out, true, &inputs) {
        eprintln!("error: {e}");
        return ExitCode::from(2);
    }
    let bar = progress_bar();
    let result = {
        let mut cb = on_progress(&bar);
        eval::run_benchmark(&cfg, &args.out, &mut cb)
    };
    bar.finish_and_clear();
    let run = match result {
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
    println!("{}", run.benchmark.markdown_body());
    println!("Where the time went:\n{}", run.timing.summary());
    let figures = run
        .files
        .iter()
        .any(|f| f.starts_with(args.out.join("figures")));
    println!(
        "Wrote {} files under {} (benchmark.json, benchmark.md, benchmark.toml, config/, models/, episodes/{}).",
        run.files.len(),
        args.out.display(),
        if figures { ", figures/" } else { "" }
    );
    if run.benchmark.has_violation() {
        eprintln!("error: safety violation: the continuous-time audit found h < 0");
        for line in run.benchmark.violation_report() {
            eprintln!("  {line}");
        }
        return ExitCode::from(EXIT_VIOLATION);
    }
    ExitCode::SUCCESS
}
