//! `cargo xtask eval --config FILE --model FILE [--out DIR]`: evaluates a trained alpha-net
//! on a scenario config's test set: Ours, the best constant poles (trained here on the
//! config's training distribution), random valid gains and the global per-environment
//! optimum (settings from the embedded `configs/table1.toml`), with the continuous-time
//! safety audit. Writes `eval.json`, `eval.md`, `episodes.json`, `constant.json`,
//! `config.toml` and `figures/ours_vs_optimum.svg` under `--out` (default `results/eval`)
//! and prints the table. A config with several obstacles evaluates the net once per
//! obstacle constraint. Exit status 2 for a bad flag, config or model file (or an `--out`
//! that contains them), 1 if the evaluation fails, 3 when the audit finds `h < 0` in any
//! method's episode (the reports are written, stderr says where). An `--out` that already
//! holds files needs `--force`.

use std::path::PathBuf;
use std::process::ExitCode;

use alphanet::AlphaNet;

use crate::reproduce::{on_progress, progress_bar};
use crate::util::{EXIT_VIOLATION, check_fresh, check_out, model_poles};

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
    /// Replace the files of an `--out` that already holds some.
    #[arg(long)]
    force: bool,
}

/// Runs `cargo xtask eval`.
pub fn run(args: &EvalArgs) -> ExitCode {
    if let Err(e) = check_out(
        "--out",
        &args.out,
        true,
        &[
            ("--config", args.config.as_path()),
            ("--model", args.model.as_path()),
        ],
    )
    .and_then(|()| check_fresh("--out", &args.out, args.force))
    {
        eprintln!("error: {e}");
        return ExitCode::from(2);
    }
    let cfg = match crate::util::load_config(&args.config) {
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
    if let Err(e) = eval::protocol::check_net(&cfg, &net) {
        eprintln!("error: {}: {e}", args.model.display());
        return ExitCode::from(2);
    }
    // The model's poles on every test episode, before anything runs: a model whose
    // outputs overflow is bad input (exit 2), not a failure of the evaluation.
    let checked = trainer::problem::problem(&cfg)
        .map_err(|e| format!("{}: {e}", args.config.display()))
        .and_then(|problem| {
            let test = eval::protocol::test_set(&cfg).map_err(|e| e.to_string())?;
            test.iter().enumerate().try_for_each(|(k, ep)| {
                model_poles(&args.model, &*problem, &net, ep)
                    .map(|_| ())
                    .map_err(|e| format!("test episode {k}: {e}"))
            })
        });
    if let Err(e) = checked {
        eprintln!("error: {e}");
        return ExitCode::from(2);
    }
    let (optimum, constant) = match eval::Table1Config::embedded() {
        Ok(t) => (t.optimum().clone(), *t.constant()),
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
        eval::evaluate(&name, &cfg, &net, &optimum, &constant, &args.out, &mut cb)
    };
    bar.finish_and_clear();
    match result {
        Ok(report) => {
            let violations = report.safety.violations;
            let table = eval::Table1 {
                scenarios: vec![report],
                wall_seconds: 0.0,
            };
            println!("{}", table.markdown_body());
            println!(
                "Wrote eval.json, eval.md, episodes.json, constant.json, config.toml, figures/ under {}",
                args.out.display()
            );
            if violations > 0 {
                eprintln!(
                    "error: safety violation: {violations} episodes with h < 0 over continuous time (min h {:.6e}); episodes.json has the step, time and obstacle of each",
                    table.scenarios[0].safety.min_h
                );
                return ExitCode::from(EXIT_VIOLATION);
            }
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
