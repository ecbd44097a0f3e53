//! `cargo xtask train`: Algorithm 1 from a config, with checkpoints and resume.
//!
//! * `train --config FILE --out DIR`: a new run. `DIR` must not hold a run already (use
//!   `--resume DIR`, or `--force` to replace it) and must not contain the config file.
//! * `train --resume DIR [--iterations N]`: continues the run from its checkpoint, with the
//!   configuration stored in the checkpoint; `--config FILE` is accepted only if it is that
//!   configuration (apart from `train.iterations`).
//!
//! Everything is read and checked before anything is written, so a refused command leaves
//! the directory untouched. Exit status 2 for bad flags, files or values, 1 if training
//! fails (e.g. a diverging step, which is refused before the checkpoint is replaced).

use std::path::PathBuf;
use std::process::ExitCode;

use trainer::Config;
use trainer::train::{Checkpoint, RunFiles, TrainState, train};

use crate::util::{check_out, fail, progress_bar};

/// Flags of `cargo xtask train`.
#[derive(clap::Args, Debug)]
pub struct TrainArgs {
    /// Training configuration (TOML). With `--resume`, only to confirm the run's own.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Override `train.iterations` (the total, counting iterations already done).
    #[arg(long, allow_negative_numbers = true)]
    iterations: Option<usize>,
    /// Override `train.envs` (new runs only).
    #[arg(long, allow_negative_numbers = true)]
    envs: Option<usize>,
    /// Override `train.seed` (new runs only).
    #[arg(long, allow_negative_numbers = true)]
    seed: Option<u64>,
    /// Output directory: `model.json`, `checkpoint.json`, `log.jsonl`, `config.toml`.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Continue the run in this directory from its `checkpoint.json`.
    #[arg(long, conflicts_with = "out")]
    resume: Option<PathBuf>,
    /// Replace an existing run in `--out`.
    #[arg(long, conflicts_with = "resume")]
    force: bool,
}

/// `cfg` with `train.iterations` set to `n`, for comparing configs up to it.
fn normalised(cfg: &Config, n: usize) -> Result<String, String> {
    Ok(cfg
        .with(|r| r.train.iterations = n)
        .map_err(|e| e.to_string())?
        .to_toml())
}

fn prepare(args: &TrainArgs) -> Result<(Config, TrainState, PathBuf), String> {
    let (cfg, state, out) = prepare_files(args)?;
    // The plant and its LQR, built once before anything is written: a config whose LQR
    // has no solution (weights of wildly different scales) is bad input.
    trainer::problem::problem(&cfg).map_err(|e| format!("the config's plant: {e}"))?;
    Ok((cfg, state, out))
}

fn prepare_files(args: &TrainArgs) -> Result<(Config, TrainState, PathBuf), String> {
    if let Some(dir) = &args.resume {
        if args.envs.is_some() || args.seed.is_some() {
            return Err("--envs and --seed cannot change a run being resumed".to_owned());
        }
        let files = RunFiles::in_dir(dir);
        let (state, ck_cfg) = Checkpoint::load(&files.checkpoint)
            .map_err(|e| format!("--resume {}: {e}", dir.display()))?;
        if let Some(path) = &args.config {
            let given = crate::util::load_config(path)?;
            if normalised(&given, 0)? != normalised(&ck_cfg, 0)? {
                return Err(format!(
                    "--config {} is not the configuration of the run in {} (only --iterations may change on resume; start a new run with --out to train another configuration)",
                    path.display(),
                    dir.display()
                ));
            }
        }
        let cfg = match args.iterations {
            Some(n) => ck_cfg
                .with(|r| r.train.iterations = n)
                .map_err(|e| e.to_string())?,
            None => ck_cfg,
        };
        state.check_fits(&cfg).map_err(|e| e.to_string())?;
        trainer::train::check_log(&files.log, state.iteration).map_err(|e| e.to_string())?;
        return Ok((cfg, state, dir.clone()));
    }
    let Some(out) = args.out.clone() else {
        return Err("train needs --out DIR (or --resume DIR)".to_owned());
    };
    let Some(config) = &args.config else {
        return Err("train needs --config FILE".to_owned());
    };
    check_out("--out", &out, true, &[("--config", config.as_path())])?;
    if out.exists() && !out.is_dir() {
        return Err(format!(
            "--out {} is an existing file, not a run directory (choose another path)",
            out.display()
        ));
    }
    let files = RunFiles::in_dir(&out);
    if !args.force
        && let Some(existing) = files.all().into_iter().find(|p| p.exists())
    {
        if !files.checkpoint.exists() {
            // A run that stopped before its first checkpoint (a refused step, a kill):
            // there is nothing to resume.
            return Err(format!(
                "{} holds a training run that stopped before its first checkpoint ({} exists, {} does not): nothing to resume; replace it with --force",
                out.display(),
                existing.display(),
                files.checkpoint.display()
            ));
        }
        return Err(format!(
            "{} already holds a training run ({} exists): continue it with --resume {}, or replace it with --force",
            out.display(),
            existing.display(),
            out.display()
        ));
    }
    let cfg = crate::util::load_config(config)?
        .with(|r| {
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
        .map_err(|e| e.to_string())?;
    let state = TrainState::new(&cfg).map_err(|e| e.to_string())?;
    Ok((cfg, state, out))
}

/// Runs the command.
pub fn run(args: &TrainArgs) -> ExitCode {
    let (cfg, state, out) = match prepare(args) {
        Ok(v) => v,
        Err(e) => return fail(e),
    };
    let total = cfg.train().iterations;
    let had_model = RunFiles::in_dir(&out).model.exists();
    // A resumed run whose first iteration fails has made no progress of its own: what failed
    // is its input, the checkpoint's state and the run's config (exit 2, the run's files
    // unchanged).
    let resumed_at = args.resume.is_some().then_some(state.iteration);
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
            if let (Some(first), Some(last)) = (reports.first(), reports.last()) {
                println!(
                    "trained {} iterations ({} -> {}) in {:.2} s: loss {:.4} -> {:.4}",
                    reports.len(),
                    first.iteration,
                    state.iteration,
                    start.elapsed().as_secs_f64(),
                    first.loss,
                    last.loss
                );
                println!("wrote {}", RunFiles::in_dir(&out).model.display());
            } else if had_model {
                println!(
                    "nothing to do: {} of {total} iterations already done; the run's files are unchanged",
                    state.iteration
                );
            } else {
                println!(
                    "nothing to do: {} of {total} iterations already done\nwrote {}",
                    state.iteration,
                    RunFiles::in_dir(&out).model.display()
                );
            }
            ExitCode::SUCCESS
        }
        // The sampler giving up and a fresh net without a gradient are properties of the
        // config (the fields are named); a run directory in use by another process is the
        // user's to resolve.
        Err(
            e @ (trainer::Error::Config { .. }
            | trainer::Error::Busy { .. }
            | trainer::Error::NoGradient { .. }),
        ) => fail(e),
        Err(trainer::Error::Iteration { source, .. })
            if matches!(*source, trainer::Error::Config { .. }) =>
        {
            fail(source)
        }
        Err(e @ trainer::Error::Iteration { iteration, .. }) if resumed_at == Some(iteration) => {
            fail(format!(
                "--resume {}: the first resumed iteration fails on the checkpoint's state and \
                 the run's config; the run's files are unchanged: {e}",
                out.display()
            ))
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
