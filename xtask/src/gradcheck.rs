//! `cargo xtask gradcheck`: the BPTT gradient against central finite differences.

use std::path::PathBuf;
use std::process::ExitCode;

use alphanet::AlphaNet;
use trainer::Config;
use trainer::gradcheck::{GradcheckOptions, gradcheck};
use trainer::rollout::QpKind;
use trainer::train::TrainState;

use crate::util::fail;

/// Flags of `cargo xtask gradcheck`.
#[derive(clap::Args, Debug)]
pub struct GradcheckArgs {
    /// Configuration (TOML).
    #[arg(long)]
    config: PathBuf,
    /// Check this trained network instead of a freshly initialised one.
    #[arg(long)]
    model: Option<PathBuf>,
    /// Number of sampled episodes.
    #[arg(long, allow_negative_numbers = true, default_value_t = 4)]
    episodes: usize,
    /// Random parameter directions per episode.
    #[arg(long, allow_negative_numbers = true, default_value_t = 3)]
    directions: usize,
    /// Seed of the episodes and directions.
    #[arg(long, allow_negative_numbers = true, default_value_t = 7)]
    seed: u64,
    /// Check the test-time (hard) QP instead of the training (slack) QP.
    #[arg(long)]
    hard: bool,
    /// Largest accepted relative error.
    #[arg(long, allow_negative_numbers = true, default_value_t = 1e-5)]
    tolerance: f64,
}

/// Runs the command: exit 0 if every direction is within the tolerance, 1 otherwise.
pub fn run(args: &GradcheckArgs) -> ExitCode {
    if args.episodes == 0 || args.directions == 0 {
        return fail("--episodes and --directions must be at least 1");
    }
    if args.episodes > 10_000 || args.directions > 10_000 {
        return fail("--episodes and --directions must be at most 10000");
    }
    if !(args.tolerance.is_finite() && args.tolerance > 0.0) {
        return fail(format!(
            "--tolerance must be finite and positive, got {}",
            args.tolerance
        ));
    }
    let cfg = match Config::load(&args.config) {
        Ok(c) => c,
        Err(e) => return fail(e),
    };
    let mut state = match TrainState::new(&cfg) {
        Ok(s) => s,
        Err(e) => return fail(e),
    };
    if let Some(path) = &args.model {
        match AlphaNet::load_json(path) {
            Ok(net) => state.net = net,
            Err(e) => return fail(e),
        }
        if let Err(e) = state.check_fits(&cfg) {
            return fail(format!("{}: {e}", path.display()));
        }
    }
    let opts = GradcheckOptions {
        episodes: args.episodes,
        directions: args.directions,
        seed: args.seed,
        kind: if args.hard {
            QpKind::Hard
        } else {
            QpKind::Slack
        },
        ..GradcheckOptions::default()
    };
    let checks = match gradcheck(&cfg, &state, &opts) {
        Ok(c) => c,
        Err(e) => return fail(e),
    };
    println!("episode  analytic               finite difference      relative error");
    for c in &checks {
        println!(
            "{:>7}  {:>+.15e}  {:>+.15e}  {:.3e}",
            c.episode, c.analytic, c.finite_difference, c.relative_error
        );
    }
    let worst = checks.iter().map(|c| c.relative_error).fold(0.0, f64::max);
    println!(
        "max relative error: {worst:.3e} (tolerance {:.1e})",
        args.tolerance
    );
    if worst <= args.tolerance {
        ExitCode::SUCCESS
    } else {
        eprintln!("gradcheck FAILED: {worst:.3e} > {:.1e}", args.tolerance);
        ExitCode::from(1)
    }
}
