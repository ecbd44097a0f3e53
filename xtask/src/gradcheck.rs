//! `cargo xtask gradcheck`: the BPTT gradient against central finite differences.
//!
//! A direction with analytic derivative `a` and central difference `f` passes when
//! `|a - f| <= atol + rtol * max(|a|, |f|)`: `--tolerance` is `rtol` (default `1e-5`),
//! `--atol` the absolute floor for the rounding of the difference itself (default `5e-8`,
//! `0` for a purely relative test). Exit status 0 when every direction passes, 1 when one
//! fails, 2 for a bad flag or file.

use std::path::PathBuf;
use std::process::ExitCode;

use alphanet::AlphaNet;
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
    /// Relative tolerance `rtol`: finite and positive.
    #[arg(long, allow_hyphen_values = true, value_parser = positive, default_value = "1e-5")]
    tolerance: f64,
    /// Absolute floor `atol`: finite and non-negative.
    #[arg(long, allow_hyphen_values = true, value_parser = non_negative, default_value = "5e-8")]
    atol: f64,
}

/// A finite number `> 0` (hyphenated values reach here, so `-1e-3` is named in the error).
fn positive(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err("must be finite and positive".to_owned()),
    }
}

/// A finite number `>= 0`.
fn non_negative(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        _ => Err("must be finite and non-negative".to_owned()),
    }
}

/// Runs the command: exit 0 if every direction passes (module docs), 1 otherwise.
pub fn run(args: &GradcheckArgs) -> ExitCode {
    if args.episodes == 0 || args.directions == 0 {
        return fail("--episodes and --directions must be at least 1");
    }
    if args.episodes > 10_000 || args.directions > 10_000 {
        return fail("--episodes and --directions must be at most 10000");
    }
    let cfg = match crate::util::load_config(&args.config) {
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
        rtol: args.tolerance,
        atol: args.atol,
        ..GradcheckOptions::default()
    };
    let checks = match gradcheck(&cfg, &state, &opts) {
        Ok(c) => c,
        Err(e) => return fail(e),
    };
    println!("episode  analytic               finite difference      relative error  verdict");
    for c in &checks {
        println!(
            "{:>7}  {:>+.15e}  {:>+.15e}  {:.3e}       {}",
            c.episode,
            c.analytic,
            c.finite_difference,
            c.relative_error,
            if c.passed { "pass" } else { "FAIL" }
        );
    }
    let worst = checks.iter().map(|c| c.relative_error).fold(0.0, f64::max);
    let failed = checks.iter().filter(|c| !c.passed).count();
    println!(
        "max relative error: {worst:.3e}; {} of {} directions pass (tolerance {:.1e}, atol {:.1e})",
        checks.len() - failed,
        checks.len(),
        args.tolerance,
        args.atol
    );
    if failed == 0 {
        ExitCode::SUCCESS
    } else {
        eprintln!(
            "gradcheck FAILED: {failed} of {} directions have |a - f| > {:.1e} + {:.1e} max(|a|, |f|)",
            checks.len(),
            args.atol,
            args.tolerance
        );
        ExitCode::from(1)
    }
}
