//! `cargo xtask simulate`: one test-time episode to CSV.
//!
//! Header `t,x0..x{n-1},u_perf0..u_perf{d-1},u0..u{d-1},delta0..delta{m-1},h0..h{m-1}`;
//! one row per sample `t = 0..T`. The control on a row is the one applied from that sample
//! to the next; the last row carries the final state with empty control fields. `h_j` is
//! the true barrier (without the filter's margin) at the sample.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

use alphanet::AlphaNet;
use ecbf::Ellipse;
use trainer::Config;
use trainer::rollout::{D, Plant, QpKind};
use trainer::sampler::Episode;
use trainer::train::{Scratch, net_poles};

use crate::util::{fail, parse_list};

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
    /// Poles `P1,..,Pr` applied to every obstacle (must satisfy the validity bounds).
    #[arg(long, allow_hyphen_values = true)]
    p: Option<String>,
    /// Obstacle `CX,CY,L1,L2,THETA`; repeat for several obstacles.
    #[arg(long = "env", required = true, allow_hyphen_values = true)]
    envs: Vec<String>,
    /// Initial state `X1,..,Xn`.
    #[arg(long, allow_hyphen_values = true)]
    x0: String,
    /// Use the training QP with slack instead of the hard test-time QP.
    #[arg(long)]
    slack: bool,
    /// Output CSV file.
    #[arg(long)]
    out: PathBuf,
}

/// Runs the command.
pub fn run(args: &SimulateArgs) -> ExitCode {
    match simulate(args) {
        Ok(msg) => {
            println!("{msg}");
            ExitCode::SUCCESS
        }
        Err(e) => fail(e),
    }
}

fn simulate(args: &SimulateArgs) -> Result<String, String> {
    let cfg = Config::load(&args.config).map_err(|e| e.to_string())?;
    let (n, r) = (cfg.state_dim(), cfg.order());
    let plant = Plant::new(&cfg).map_err(|e| e.to_string())?;
    let mut envs = Vec::new();
    for (j, text) in args.envs.iter().enumerate() {
        let v = parse_list(&format!("--env #{}", j + 1), text)?;
        let e: [f64; 5] = v.as_slice().try_into().map_err(|_| {
            format!(
                "--env #{}: needs 5 numbers CX,CY,L1,L2,THETA, got {} in `{text}`",
                j + 1,
                v.len()
            )
        })?;
        Ellipse::new(e, r).map_err(|err| format!("--env #{}: {err}", j + 1))?;
        envs.push(e);
    }
    if envs.len() > diffqp::M_MAX {
        return Err(format!(
            "at most {} obstacles, got {}",
            diffqp::M_MAX,
            envs.len()
        ));
    }
    let x0 = parse_list("--x0", &args.x0)?;
    if x0.len() != n {
        return Err(format!(
            "--x0: the config's system has n = {n} states, got {} in `{}`",
            x0.len(),
            args.x0
        ));
    }
    for (j, e) in envs.iter().enumerate() {
        let h = Ellipse::new(*e, r)
            .map_err(|err| err.to_string())?
            .h_at([x0[0], x0[1]]);
        if h <= plant.h_margin() {
            return Err(format!(
                "--x0 starts inside or on obstacle #{} (h = {h:.6} <= margin {})",
                j + 1,
                plant.h_margin()
            ));
        }
    }
    let episode = Episode {
        envs: envs.clone(),
        x0: x0.clone(),
    };
    let m = envs.len();
    let poles: Vec<f64> = match (&args.model, &args.p) {
        (Some(path), _) => {
            let net = AlphaNet::load_json(path).map_err(|e| e.to_string())?;
            if net.state_dim() != n || net.order() != r {
                return Err(format!(
                    "{}: network for n = {}, r = {}, config has n = {n}, r = {r}",
                    path.display(),
                    net.state_dim(),
                    net.order()
                ));
            }
            let mut scratch = Scratch::new(&plant, &net, m).map_err(|e| e.to_string())?;
            net_poles(&plant, &net, &episode, &mut scratch).map_err(|e| e.to_string())?;
            scratch.poles().to_vec()
        }
        (None, Some(text)) => {
            let p = parse_list("--p", text)?;
            if p.len() != r {
                return Err(format!(
                    "--p: the system has order r = {r}, got {} poles in `{text}`",
                    p.len()
                ));
            }
            for (j, e) in envs.iter().enumerate() {
                let eta0 = plant.eta0(e, &x0).map_err(|e| e.to_string())?;
                for i in 1..=r {
                    let b = ecbf::validity_bound(i, &eta0[..r], &p, plant.eps())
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
            p.repeat(m)
        }
        (None, None) => return Err("give --model FILE or --p P1,..,Pr".to_owned()),
    };
    let mut rollout = trainer::rollout::Rollout::new(&plant, m).map_err(|e| e.to_string())?;
    let kind = if args.slack {
        QpKind::Slack
    } else {
        QpKind::Hard
    };
    let out = rollout
        .forward(&plant, &envs, &x0, &poles, kind)
        .map_err(|e| e.to_string())?;
    let min_h = rollout
        .min_h_continuous(&plant)
        .map_err(|e| e.to_string())?;

    let truth: Vec<Ellipse> = envs
        .iter()
        .map(|e| Ellipse::new(*e, r))
        .collect::<Result<_, _>>()
        .map_err(|e| e.to_string())?;
    let mut csv = String::from("t");
    for i in 0..n {
        let _ = write!(csv, ",x{i}");
    }
    for i in 0..D {
        let _ = write!(csv, ",u_perf{i}");
    }
    for i in 0..D {
        let _ = write!(csv, ",u{i}");
    }
    for j in 0..m {
        let _ = write!(csv, ",delta{j}");
    }
    for j in 0..m {
        let _ = write!(csv, ",h{j}");
    }
    csv.push('\n');
    let steps = plant.steps();
    let xs = rollout.states();
    for t in 0..=steps {
        let x = &xs[t * n..(t + 1) * n];
        let _ = write!(csv, "{}", t as f64 * cfg.dt());
        for v in x {
            let _ = write!(csv, ",{v}");
        }
        if t < steps {
            let sol = &rollout.solutions()[t];
            for v in &rollout.u_perf()[t * D..(t + 1) * D] {
                let _ = write!(csv, ",{v}");
            }
            for v in sol.u() {
                let _ = write!(csv, ",{v}");
            }
            for v in sol.delta() {
                let _ = write!(csv, ",{v}");
            }
        } else {
            csv.push_str(&",".repeat(2 * D + m));
        }
        for b in &truth {
            let _ = write!(csv, ",{}", b.h_at([x[0], x[1]]));
        }
        csv.push('\n');
    }
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    alphanet::write_atomic(&args.out, csv.as_bytes()).map_err(|e| e.to_string())?;
    let p_text: Vec<String> = poles.chunks(r).map(|c| format!("{c:.4?}")).collect();
    Ok(format!(
        "wrote {} ({} samples): loss {:.4}, poles {}, min h over continuous time {:.4e}, infeasible hard-QP steps {}",
        args.out.display(),
        steps + 1,
        out.loss,
        p_text.join(" "),
        min_h,
        out.infeasible_steps
    ))
}
