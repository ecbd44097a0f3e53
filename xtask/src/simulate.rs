//! `cargo xtask simulate`: one test-time episode to CSV, for any system of the config.
//!
//! Header `t,x0..x{n-1},u_perf0..u_perf{M-1},u0..u{M-1},delta0..delta{m-1},h0..h{m-1}`
//! (`n` states in the system's layout, `M` inputs, `m` obstacles); one row per sample
//! `t = 0..T`. The control on a row is the one applied from that sample to the next; the
//! last row carries the final state with empty control fields. `h_j` is the true barrier
//! (without the filter's margin) at the sample.
//!
//! Obstacles: one `--env` per obstacle, the parameter vector of the config's shape (e.g.
//! `CX,CY,L1,L2,THETA` for an ellipse). With as many `--env` as the config has obstacles,
//! obstacle `j` has the config's shape `j`; otherwise every obstacle has the shape of the
//! config's first obstacle.
//!
//! An `--out` file that exists is replaced only with `--force`.
//!
//! Exit status: 0 on success, 2 for a bad flag, file or value (nothing is written), 3 when
//! the continuous-time safety audit finds `h < 0` (the CSV is written, stderr says where).

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

use alphanet::AlphaNet;
use trainer::Config;
use trainer::problem::{Problem, problem};
use trainer::rollout::QpKind;
use trainer::sampler::Episode;

use crate::util::{EXIT_VIOLATION, check_new_file, check_out, fail, model_poles, parse_list};

/// Flags of `cargo xtask simulate`.
#[derive(clap::Args, Debug)]
#[command(group(clap::ArgGroup::new("gains").required(true).args(["model", "p"])))]
pub struct SimulateArgs {
    /// Configuration (TOML): system, time grid, QP and margins.
    #[arg(long)]
    config: PathBuf,
    /// Trained alpha-net (`model.json`): poles from the network, per obstacle.
    #[arg(long)]
    model: Option<PathBuf>,
    /// Poles `P1,..,Pr` applied to every obstacle (finite, positive and at or above the
    /// validity bounds at the start).
    #[arg(long, allow_hyphen_values = true)]
    p: Option<String>,
    /// Obstacle parameters (the shape's parameter vector); repeat for several obstacles.
    #[arg(long = "env", required = true, allow_hyphen_values = true)]
    envs: Vec<String>,
    /// Initial state `X1,..,Xn`.
    #[arg(long, allow_hyphen_values = true)]
    x0: String,
    /// Use the training QP with slack instead of the hard test-time QP.
    #[arg(long)]
    slack: bool,
    /// Output CSV file (missing parent directories are created; one that exists needs
    /// `--force`).
    #[arg(long)]
    out: PathBuf,
    /// Replace an existing `--out` file.
    #[arg(long)]
    force: bool,
}

enum Failure {
    Input(String),
    Violation(String, String),
}

impl From<String> for Failure {
    fn from(s: String) -> Self {
        Failure::Input(s)
    }
}

/// Runs the command.
pub fn run(args: &SimulateArgs) -> ExitCode {
    match simulate(args) {
        Ok(msg) => {
            println!("{msg}");
            ExitCode::SUCCESS
        }
        Err(Failure::Input(e)) => fail(e),
        Err(Failure::Violation(summary, e)) => {
            println!("{summary}");
            eprintln!("error: {e}");
            ExitCode::from(EXIT_VIOLATION)
        }
    }
}

/// The config with `m` obstacles (module docs).
fn with_obstacles(cfg: &Config, m: usize) -> Result<Config, String> {
    if m == cfg.env().obstacles.len() {
        return Ok(cfg.clone());
    }
    cfg.with(|raw| {
        let first = raw.env.obstacles[0].clone();
        raw.env.obstacles = vec![first; m];
    })
    .map_err(|e| format!("--env: {m} obstacles: {e}"))
}

fn poles(
    args: &SimulateArgs,
    problem: &dyn Problem,
    episode: &Episode,
) -> Result<Vec<f64>, String> {
    let cfg = problem.config();
    let (r, m) = (cfg.order(), episode.envs.len());
    match (&args.model, &args.p) {
        (Some(path), _) => {
            let net = AlphaNet::load_json(path).map_err(|e| e.to_string())?;
            trainer::train::check_net(cfg, &net).map_err(|e| format!("{}: {e}", path.display()))?;
            model_poles(path, problem, &net, episode)
        }
        (None, Some(text)) => {
            let p = parse_list("--p", text)?;
            if p.len() != r {
                return Err(format!(
                    "--p: the system has relative degree r = {r}, got {} pole(s) in `{text}`",
                    p.len()
                ));
            }
            if let Some(v) = p.iter().find(|v| **v <= 0.0) {
                return Err(format!("--p: poles must be positive, got {v} in `{text}`"));
            }
            // The ECBF gains are the coefficients of prod (s + p_i): they must be numbers.
            let k = ecbf::k_alpha(&p).map_err(|e| format!("--p: {e}"))?;
            if let Some(i) = k[..r].iter().position(|k| !k.is_finite()) {
                return Err(format!(
                    "--p: the poles `{text}` give an ECBF gain k{} = {} beyond the range of f64",
                    i + 1,
                    k[i]
                ));
            }
            let cap = cfg.pole_cap();
            if let Some(i) = p.iter().position(|v| *v > cap) {
                return Err(format!(
                    "--p: p{} = {} exceeds the pole cap {cap} of this system (ecbf.pole_cap_dt / task.dt: faster poles are unsafe between samples)",
                    i + 1,
                    p[i]
                ));
            }
            for (j, e) in episode.envs.iter().enumerate() {
                let eta0 = problem.eta0(j, e, &episode.x0).map_err(|e| e.to_string())?;
                for i in 1..=r {
                    let b = ecbf::validity_bound(i, &eta0, &p, cfg.ecbf().eps)
                        .map_err(|err| format!("--p for obstacle #{}: {err}", j + 1))?;
                    if p[i - 1] < b {
                        return Err(format!(
                            "--p: p{i} = {} is below its validity bound b{i} = {b:.6} for obstacle #{} (forward invariance needs p_i >= b_i)",
                            p[i - 1],
                            j + 1
                        ));
                    }
                }
            }
            Ok(p.repeat(m))
        }
        (None, None) => Err("give --model FILE or --p P1,..,Pr".to_owned()),
    }
}

fn simulate(args: &SimulateArgs) -> Result<String, Failure> {
    let mut inputs = vec![("--config", args.config.as_path())];
    if let Some(m) = &args.model {
        inputs.push(("--model", m.as_path()));
    }
    check_out("--out", &args.out, false, &inputs)?;
    check_new_file("--out", &args.out, args.force)?;
    let cfg = crate::util::load_config(&args.config)?;
    let cfg = with_obstacles(&cfg, args.envs.len())?;
    let (n, r) = (cfg.state_dim(), cfg.order());
    let problem = problem(&cfg).map_err(|e| e.to_string())?;
    let mut envs = Vec::new();
    for (j, text) in args.envs.iter().enumerate() {
        let v = parse_list(&format!("--env #{}", j + 1), text)?;
        trainer::sampler::barrier(&cfg, j, &v)
            .map_err(|err| format!("--env #{} `{text}`: {err}", j + 1))?;
        envs.push(v);
    }
    let x0 = parse_list("--x0", &args.x0)?;
    if x0.len() != n {
        return Err(format!(
            "--x0: the config's system has n = {n} states, got {} in `{}`",
            x0.len(),
            args.x0
        )
        .into());
    }
    if let Some(why) =
        trainer::problem::start_refusal(&*problem, &envs, &x0).map_err(|e| e.to_string())?
    {
        return Err(format!("--x0 {why}").into());
    }
    let episode = Episode { envs, x0 };
    let poles = poles(args, &*problem, &episode)?;
    let mut rollout = problem.rollout().map_err(|e| e.to_string())?;
    let kind = if args.slack {
        QpKind::Slack
    } else {
        QpKind::Hard
    };
    let out = rollout
        .forward(&episode, &poles, kind)
        .map_err(|e| e.to_string())?;
    let audit = rollout.audit().map_err(|e| e.to_string())?;
    let tr = rollout.trajectory();
    let (mi, m) = (tr.inputs, tr.obstacles);
    let mut csv = String::from("t");
    for i in 0..n {
        let _ = write!(csv, ",x{i}");
    }
    for i in 0..mi {
        let _ = write!(csv, ",u_perf{i}");
    }
    for i in 0..mi {
        let _ = write!(csv, ",u{i}");
    }
    for j in 0..m {
        let _ = write!(csv, ",delta{j}");
    }
    for j in 0..m {
        let _ = write!(csv, ",h{j}");
    }
    csv.push('\n');
    let steps = cfg.steps();
    for t in 0..=steps {
        let _ = write!(csv, "{}", t as f64 * cfg.dt());
        for v in &tr.states[t * n..(t + 1) * n] {
            let _ = write!(csv, ",{v}");
        }
        if t < steps {
            for v in tr.u_perf[t * mi..(t + 1) * mi]
                .iter()
                .chain(&tr.u[t * mi..(t + 1) * mi])
            {
                let _ = write!(csv, ",{v}");
            }
            for v in &tr.delta[t * m..(t + 1) * m] {
                let _ = write!(csv, ",{v}");
            }
        } else {
            csv.push_str(&",".repeat(2 * mi + m));
        }
        for v in &tr.h[t * m..(t + 1) * m] {
            let _ = write!(csv, ",{v}");
        }
        csv.push('\n');
    }
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    alphanet::write_atomic(&args.out, csv.as_bytes()).map_err(|e| e.to_string())?;
    let p_text: Vec<String> = poles.chunks(r).map(|c| format!("{c:.4?}")).collect();
    let method = if audit.exact {
        "exact"
    } else {
        "sampled estimate"
    };
    // The training QP (`--slack`) is always feasible: no hard QP runs to count.
    let infeasible = if args.slack {
        String::new()
    } else {
        format!(", infeasible hard-QP steps {}", out.infeasible_steps)
    };
    let summary = format!(
        "wrote {} ({} samples): loss {:.4}, poles {}, min h over continuous time {:.4e} ({method}){infeasible}",
        args.out.display(),
        steps + 1,
        out.loss,
        p_text.join(" "),
        audit.min_h,
    );
    if audit.min_h < 0.0 {
        return Err(Failure::Violation(
            summary,
            format!(
                "safety violation: h = {:.6e} < 0 for obstacle #{} in step {} (t = {:.6} s)",
                audit.min_h,
                audit.obstacle + 1,
                audit.step,
                audit.time
            ),
        ));
    }
    Ok(summary)
}
