//! `cargo xtask train`: Algorithm 1 from a config, with checkpoints and resume.

use std::path::PathBuf;
use std::process::ExitCode;

use trainer::Config;
use trainer::train::{Checkpoint, RunFiles, TrainState, train};

use crate::util::{fail, progress_bar};

/// Flags of `cargo xtask train`.
#[derive(clap::Args, Debug)]
pub struct TrainArgs {
    /// Training configuration (TOML). With `--resume`, defaults to the run's `config.toml`.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Override `train.iterations` (the total, counting iterations already done).
    #[arg(long)]
    iterations: Option<usize>,
    /// Override `train.envs`.
    #[arg(long)]
    envs: Option<usize>,
    /// Override `train.seed`.
    #[arg(long)]
    seed: Option<u64>,
    /// Output directory: `model.json`, `checkpoint.json`, `log.jsonl`, `config.toml`.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Continue the run in this directory from its `checkpoint.json`.
    #[arg(long)]
    resume: Option<PathBuf>,
}

/// Runs the command.
pub fn run(args: &TrainArgs) -> ExitCode {
    let Some(out) = args.out.clone().or_else(|| args.resume.clone()) else {
        return fail("train needs --out DIR (or --resume DIR)");
    };
    let config_path = match (&args.config, &args.resume) {
        (Some(c), _) => c.clone(),
        (None, Some(dir)) => RunFiles::in_dir(dir).config,
        (None, None) => return fail("train needs --config FILE"),
    };
    let cfg = match Config::load(&config_path).and_then(|c| {
        c.with(|r| {
            if let Some(n) = args.iterations {
                r.train.iterations = n;
            }
            if let Some(n) = args.envs {
                r.train.envs = n;
            }
            if let Some(s) = args.seed {
                r.train.seed = s;
            }
        })
    }) {
        Ok(c) => c,
        Err(e) => return fail(e),
    };
    let state = match &args.resume {
        Some(dir) => match Checkpoint::load(&RunFiles::in_dir(dir).checkpoint) {
            Ok(s) => s,
            Err(e) => return fail(e),
        },
        None => match TrainState::new(&cfg) {
            Ok(s) => s,
            Err(e) => return fail(e),
        },
    };
    let total = cfg.train().iterations;
    let bar = progress_bar(total as u64, "train");
    bar.set_position(state.iteration as u64);
    let start = std::time::Instant::now();
    let result = train(&cfg, state, Some(&out), |rep| {
        bar.set_message(format!("loss {:.4}", rep.loss));
        bar.inc(1);
    });
    bar.finish_and_clear();
    match result {
        Ok((state, reports)) => {
            if let Some(last) = reports.last() {
                let first = &reports[0];
                println!(
                    "trained {} iterations ({} -> {}) in {:.2} s: loss {:.4} -> {:.4}",
                    reports.len(),
                    first.iteration,
                    state.iteration,
                    start.elapsed().as_secs_f64(),
                    first.loss,
                    last.loss
                );
            } else {
                println!(
                    "nothing to do: {} of {total} iterations already done",
                    state.iteration
                );
            }
            println!("wrote {}", RunFiles::in_dir(&out).model.display());
            ExitCode::SUCCESS
        }
        Err(e) => fail(e),
    }
}
