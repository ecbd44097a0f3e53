//! `cargo xtask optimize-poles --config C --env E [--env E2 ...] --x0 X [--model M] --out F.json`:
//! the global per-episode optimum of one episode, by the search Table I uses (a log-spaced
//! grid of per-obstacle poles, then local BPTT refinement; settings from the embedded
//! `configs/table1.toml` or `--protocol FILE`), with Ours' poles as an extra start when
//! `--model` is given.
//!
//! Writes `{"loss", "poles": [[...] per obstacle], "evaluations", "source", "min_h",
//! "final_distance"}`; an `--out` file that exists is replaced only with `--force`.
//! Exit status 0, 2 for bad input (nothing written), 3 if the best poles' continuous-time
//! audit finds `h < 0` (the file is written).

use std::path::PathBuf;
use std::process::ExitCode;

use alphanet::AlphaNet;
use eval::methods::{ours_poles, run_episode};
use eval::optimum::{Incumbent, global_optimum};
use serde::Serialize;
use trainer::problem::problem;
use trainer::sampler::Episode;

use crate::util::{EXIT_VIOLATION, check_new_file, check_out, fail, parse_list};

/// Flags of `cargo xtask optimize-poles`.
#[derive(clap::Args, Debug)]
pub struct OptimizeArgs {
    /// Configuration (TOML): system, time grid, QP, margins.
    #[arg(long)]
    config: PathBuf,
    /// Obstacle parameters (the shape's parameter vector); repeat for several obstacles.
    #[arg(long = "env", required = true, allow_hyphen_values = true)]
    envs: Vec<String>,
    /// Initial state.
    #[arg(long, allow_hyphen_values = true)]
    x0: String,
    /// A trained alpha-net whose poles start one refinement.
    #[arg(long)]
    model: Option<PathBuf>,
    /// The protocol file whose `[optimum]` settings to use (default: the embedded
    /// configs/table1.toml).
    #[arg(long)]
    protocol: Option<PathBuf>,
    /// Output JSON file (missing parent directories are created; one that exists needs
    /// `--force`).
    #[arg(long)]
    out: PathBuf,
    /// Replace an existing `--out` file.
    #[arg(long)]
    force: bool,
}

#[derive(Serialize)]
struct Output {
    loss: f64,
    poles: Vec<Vec<f64>>,
    evaluations: usize,
    source: String,
    min_h: f64,
    final_distance: f64,
}

/// Runs the command.
pub fn run(args: &OptimizeArgs) -> ExitCode {
    match optimize(args) {
        Ok((msg, violated)) => {
            println!("{msg}");
            if violated {
                eprintln!(
                    "error: safety violation: the best poles' trajectory has h < 0 over continuous time"
                );
                ExitCode::from(EXIT_VIOLATION)
            } else {
                ExitCode::SUCCESS
            }
        }
        Err(e) => fail(e),
    }
}

fn optimize(args: &OptimizeArgs) -> Result<(String, bool), String> {
    let mut inputs = vec![("--config", args.config.as_path())];
    if let Some(m) = &args.model {
        inputs.push(("--model", m.as_path()));
    }
    if let Some(p) = &args.protocol {
        inputs.push(("--protocol", p.as_path()));
    }
    check_out("--out", &args.out, false, &inputs)?;
    check_new_file("--out", &args.out, args.force)?;
    let base = crate::util::load_config(&args.config)?;
    let m = args.envs.len();
    let cfg = if m == base.env().obstacles.len() {
        base
    } else {
        base.with(|raw| {
            let first = raw.env.obstacles[0].clone();
            raw.env.obstacles = vec![first; m];
        })
        .map_err(|e| format!("--env: {m} obstacles: {e}"))?
    };
    let protocol = match &args.protocol {
        Some(p) => eval::Table1Config::load(p),
        None => eval::Table1Config::embedded(),
    }
    .map_err(|e| e.to_string())?;
    // The scenario files the protocol names are inputs too (`--force` must not replace one).
    let files = protocol.input_files();
    let named: Vec<(&str, &std::path::Path)> = files
        .iter()
        .map(|(name, p)| (name.as_str(), p.as_path()))
        .collect();
    check_out("--out", &args.out, false, &named)?;
    let settings = protocol.optimum().clone();
    let problem = problem(&cfg).map_err(|e| e.to_string())?;
    let mut envs = Vec::with_capacity(m);
    for (j, text) in args.envs.iter().enumerate() {
        let v = parse_list(&format!("--env #{}", j + 1), text)?;
        trainer::sampler::barrier(&cfg, j, &v)
            .map_err(|err| format!("--env #{} `{text}`: {err}", j + 1))?;
        envs.push(v);
    }
    let x0 = parse_list("--x0", &args.x0)?;
    if x0.len() != cfg.state_dim() {
        return Err(format!(
            "--x0: the config's system has n = {} states, got {}",
            cfg.state_dim(),
            x0.len()
        ));
    }
    if let Some(why) =
        trainer::problem::start_refusal(&*problem, &envs, &x0).map_err(|e| e.to_string())?
    {
        return Err(format!("--x0 {why}"));
    }
    let episode = Episode { envs, x0 };
    let mut rollout = problem.rollout().map_err(|e| e.to_string())?;
    let ours = match &args.model {
        Some(path) => {
            let net = AlphaNet::load_json(path).map_err(|e| e.to_string())?;
            eval::protocol::check_net(&cfg, &net)
                .map_err(|e| format!("{}: {e}", path.display()))?;
            let mut ws: Vec<_> = (0..m).map(|_| net.workspace()).collect();
            let p = ours_poles(&*problem, &net, &episode, &mut ws).map_err(|e| e.to_string())?;
            Some(run_episode(&*problem, &mut *rollout, &episode, &p).map_err(|e| e.to_string())?)
        }
        None => None,
    };
    let incumbents: Vec<Incumbent<'_>> = ours
        .iter()
        .map(|eval| Incumbent { name: "ours", eval })
        .collect();
    let out = global_optimum(&*problem, &mut *rollout, &episode, &incumbents, &settings)
        .map_err(|e| e.to_string())?;
    let r = cfg.order();
    let result = Output {
        loss: out.eval.loss,
        poles: out.eval.p.chunks(r).map(<[f64]>::to_vec).collect(),
        evaluations: out.evaluations,
        source: out.source.clone(),
        min_h: out.eval.min_h,
        final_distance: out.eval.final_distance,
    };
    let mut text = serde_json::to_string_pretty(&result).map_err(|e| e.to_string())?;
    text.push('\n');
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    alphanet::write_atomic(&args.out, text.as_bytes()).map_err(|e| e.to_string())?;
    let ours_text = ours
        .as_ref()
        .map_or(String::new(), |o| format!(" (Ours {:.4})", o.loss));
    Ok((
        format!(
            "wrote {}: loss {:.4}{ours_text}, poles {:?}, {} rollouts, from {}",
            args.out.display(),
            out.eval.loss,
            result.poles,
            out.evaluations,
            out.source
        ),
        out.eval.min_h < 0.0,
    ))
}
