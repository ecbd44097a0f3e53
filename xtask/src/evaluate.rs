//! `cargo xtask eval --config FILE --model FILE [--out DIR]`: evaluates a trained alpha-net
//! on a scenario config's test set (DESIGN 2.8): Ours, Random valid gains and the
//! per-environment optimum (settings from the embedded `configs/table1.toml`), with the
//! continuous-time safety audit. Writes `eval.json`, `eval.md`, `episodes.json`,
//! `config.toml` and `figures/ours_vs_optimum.svg` under `--out` (default
//! `results/eval`) and prints the table. A config with several obstacles evaluates the
//! net once per obstacle constraint. Exit status 2 for a bad flag, config or model file,
//! 1 if the evaluation fails.

use std::path::PathBuf;
use std::process::ExitCode;

use alphanet::AlphaNet;

use crate::reproduce::{on_progress, progress_bar};

/// Arguments of `cargo xtask eval`.
#[derive(clap::Args)]
pub struct EvalArgs {
    /// Scenario config (TOML, as configs/*.toml).
    #[arg(long, value_name = "FILE")]
    config: PathBuf,
    /// Trained network (model.json written by training or by reproduce-table1).
    #[arg(long, value_name = "FILE")]
    model: PathBuf,
    /// Output directory.
    #[arg(long, value_name = "DIR", default_value = "results/eval")]
    out: PathBuf,
}

/// Runs `cargo xtask eval`.
pub fn run(args: &EvalArgs) -> ExitCode {
    let cfg = match trainer::Config::load(&args.config) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let net = match AlphaNet::load_json(&args.model) {
        Ok(n) => n,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let optimum = match eval::Table1Config::embedded() {
        Ok(t) => *t.optimum(),
        Err(e) => {
            eprintln!("error: embedded table1 config: {e}");
            return ExitCode::FAILURE;
        }
    };
    let name = args.config.file_stem().map_or_else(
        || "scenario".to_owned(),
        |s| s.to_string_lossy().into_owned(),
    );
    let bar = progress_bar();
    let result = {
        let mut cb = on_progress(&bar);
        eval::evaluate(&name, &cfg, &net, &optimum, &args.out, &mut cb)
    };
    bar.finish_and_clear();
    match result {
        Ok(report) => {
            let table = eval::Table1 {
                scenarios: vec![report],
                wall_seconds: 0.0,
            };
            println!("{}", table.markdown_body());
            println!(
                "Wrote eval.json, eval.md, episodes.json, config.toml, figures/ under {}",
                args.out.display()
            );
            ExitCode::SUCCESS
        }
        Err(e @ (eval::Error::NetMismatch { .. } | eval::Error::Io { .. })) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
