//! Algorithm 1 of the paper: per iteration, sample `n` environments and starts, roll each
//! out with the alpha-net's poles, average the losses, back-propagate through time and take
//! one Adam step.
//!
//! Determinism: episode `i` of iteration `k` is drawn from its own generator
//! ([`crate::sampler::episode_rng`]), episodes run in parallel (rayon) but their gradients
//! are collected and summed in episode order, so the model is bit-identical whatever the
//! thread count. A checkpoint holds the network, Adam's state, the iteration and the
//! resolved configuration, in a checksummed file; resuming from it continues bit-identically
//! to an uninterrupted run. A step that would make any parameter non-finite, or the net's
//! output on one of the iteration's inputs overflow, is refused before anything is changed
//! or written. The output check is usually a proof, not a computation: with
//! `B_0 = max |input|` over the iteration's (normalised) inputs and
//! `B_l = max_j (sum_k |W_l[j][k]| B_(l-1) + |b_l[j]|)`, every output is at most `B_L` in
//! magnitude, so `B_L < 1e300` shows the forward finite in one pass over the parameters;
//! only a larger bound runs the forwards.

use std::fs::OpenOptions;
use std::io::Write;
use std::path::{Path, PathBuf};

use alphanet::{
    Adam, AdamConfig, AlphaNet, AlphaNetWorkspace, InputLayout, MlpConfig, cleanup_stale_temps,
    load_checked_json, save_checked_json, write_atomic,
};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::config::Config;
use crate::problem::{Problem, context_into, net_poles, problem};
use crate::rollout::{Outcome, QpKind};
use crate::sampler::{Episode, Stream, sample_episodes};
use crate::{Error, Result};

/// Forward and backward of one training episode: returns its outcome and **adds**
/// `dL/dtheta` to `grad` (when given). `ws` holds one workspace per obstacle.
///
/// # Errors
/// Those of the net, the rollout and [`net_poles`].
pub fn episode_loss_grad(
    problem: &dyn Problem,
    net: &AlphaNet,
    episode: &Episode,
    kind: QpKind,
    ws: &mut [AlphaNetWorkspace],
    grad: Option<&mut [f64]>,
) -> Result<Outcome> {
    let r = problem.config().order();
    let m = episode.envs.len();
    let mut p = vec![0.0; m * r];
    net_poles(problem, net, episode, ws, &mut p)?;
    let mut rollout = problem.rollout()?;
    let out = rollout.forward(episode, &p, kind)?;
    if let Some(grad) = grad {
        let mut p_bar = vec![0.0; m * r];
        let mut x0_bar = vec![0.0; episode.x0.len()];
        rollout.backward(&mut p_bar, &mut x0_bar)?;
        for j in 0..m {
            net.poles_backward(&mut ws[j], &p_bar[j * r..(j + 1) * r], grad, None)?;
        }
    }
    Ok(out)
}

/// The state of a training run: network, optimiser, iterations done.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainState {
    /// The alpha-net.
    pub net: AlphaNet,
    /// Adam's moments and step count.
    pub adam: Adam,
    /// Iterations completed.
    pub iteration: usize,
}

/// What one iteration measured.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct IterationReport {
    /// Index of the iteration (0-based).
    pub iteration: usize,
    /// Mean episode loss before the update.
    pub loss: f64,
    /// Mean state term of the loss.
    pub state_cost: f64,
    /// Mean slack term of the loss.
    pub slack_cost: f64,
    /// Euclidean norm of the averaged gradient.
    pub grad_norm: f64,
    /// Smallest pole over the iteration's episodes.
    pub p_min: f64,
    /// Largest pole.
    pub p_max: f64,
}

/// The alpha-net input layout of a configuration: `[e, x0, context]` with `e` the
/// obstacle's parameter vector and the context of `net.context`.
pub fn layout(cfg: &Config) -> InputLayout {
    InputLayout {
        env_dim: cfg.env_dim(),
        state_dim: cfg.state_dim(),
        context_dim: crate::problem::context_dim(cfg.net().context, cfg.env_dim()),
    }
}

/// The description of what a net is trained for that [`TrainState::new`] stores in the net
/// and [`check_net`] compares: the system, the obstacle shapes, the relative degree and the
/// context input.
pub fn task_of(cfg: &Config) -> String {
    let shapes: Vec<&str> = cfg.shapes().iter().map(|k| k.name()).collect();
    format!(
        "system {:?}; relative degree {}; obstacle shapes {}; context {:?}",
        cfg.system(),
        cfg.order(),
        shapes.join(","),
        cfg.net().context
    )
}

/// The input sizes of a network in words: `inputs (obstacle 5, state 4, context 0)`.
pub fn describe_layout(l: InputLayout) -> String {
    format!(
        "inputs (obstacle {}, state {}, context {})",
        l.env_dim, l.state_dim, l.context_dim
    )
}

/// Checks that `net` fits `cfg`: the input layout, the order and, when the net records one
/// (every net this crate trains does), the task ([`task_of`]; the shapes part compares the
/// first obstacle's shape, since one net serves every obstacle).
///
/// # Errors
/// [`Error::Shape`] naming the mismatch.
pub fn check_net(cfg: &Config, net: &AlphaNet) -> Result<()> {
    if net.layout() != layout(cfg) || net.order() != cfg.order() {
        return Err(Error::Shape(format!(
            "network with {} and order {} cannot run a config with {} and order {}",
            describe_layout(net.layout()),
            net.order(),
            describe_layout(layout(cfg)),
            cfg.order()
        )));
    }
    let system = |t: &str| t.split("; obstacle shapes").next().map(str::to_owned);
    let shape = |t: &str| {
        t.split("obstacle shapes ")
            .nth(1)
            .and_then(|rest| rest.split([',', ';']).next())
            .map(str::to_owned)
    };
    let want = task_of(cfg);
    if !net.task().is_empty()
        && (system(net.task()) != system(&want) || shape(net.task()) != shape(&want))
    {
        return Err(Error::Shape(format!(
            "network trained for `{}` cannot run a config for `{want}`",
            net.task()
        )));
    }
    Ok(())
}

/// Draws of the training distribution used to estimate the input normalisation.
pub const NORMALIZATION_SAMPLES: usize = 512;

/// The input normalisation of `net.normalize`: per input entry, `offset` the mean and
/// `scale` the inverse standard deviation of the raw input `[e, x0, context]` over
/// [`NORMALIZATION_SAMPLES`] episodes of the training distribution (every obstacle of each;
/// an entry that does not vary keeps `scale = 1`).
///
/// # Errors
/// Those of the sampler.
pub fn input_normalization(cfg: &Config) -> Result<(Vec<f64>, Vec<f64>)> {
    let l = layout(cfg);
    let dim = l.env_dim + l.state_dim + l.context_dim;
    let episodes = sample_episodes(
        cfg,
        cfg.train().seed,
        Stream::Other(0x6e6f726d),
        NORMALIZATION_SAMPLES,
    )?;
    let mut sum = vec![0.0; dim];
    let mut sq = vec![0.0; dim];
    let mut count = 0.0;
    let mut row = vec![0.0; dim];
    for ep in &episodes {
        for (j, e) in ep.envs.iter().enumerate() {
            row[..l.env_dim].copy_from_slice(e);
            row[l.env_dim..l.env_dim + l.state_dim].copy_from_slice(&ep.x0);
            crate::problem::context_into(
                cfg.net().context,
                &ep.envs,
                j,
                &mut row[l.env_dim + l.state_dim..],
            );
            for (i, v) in row.iter().enumerate() {
                sum[i] += v;
                sq[i] += v * v;
            }
            count += 1.0;
        }
    }
    let mean: Vec<f64> = sum.iter().map(|s| s / count).collect();
    let scale = sq
        .iter()
        .zip(&mean)
        .map(|(q, m)| {
            let var = (q / count - m * m).max(0.0);
            if var > 1e-24 { 1.0 / var.sqrt() } else { 1.0 }
        })
        .collect();
    Ok((mean, scale))
}

impl TrainState {
    /// A fresh network (seeded with `train.seed`) and optimiser.
    ///
    /// # Errors
    /// The net's and the optimiser's validation errors.
    pub fn new(cfg: &Config) -> Result<Self> {
        let mlp = MlpConfig {
            hidden: cfg.net().hidden.clone(),
            init_scale: cfg.net().init_scale,
        };
        let mut net = AlphaNet::new(layout(cfg), cfg.order(), &mlp, cfg.train().seed)?
            .with_task(task_of(cfg));
        if cfg.net().normalize {
            let (offset, scale) = input_normalization(cfg)?;
            net = net.with_normalization(offset, scale)?;
        }
        let adam = Adam::new(
            net.num_params(),
            AdamConfig {
                lr: cfg.train().learning_rate,
                ..AdamConfig::default()
            },
        )?;
        Ok(Self {
            net,
            adam,
            iteration: 0,
        })
    }

    /// Checks that the state fits `cfg` (layout and order of the net, learning rate).
    ///
    /// # Errors
    /// [`Error::Shape`] naming the mismatch.
    pub fn check_fits(&self, cfg: &Config) -> Result<()> {
        check_net(cfg, &self.net)?;
        let hidden = self.net.mlp().hidden_sizes();
        if hidden != cfg.net().hidden.as_slice() {
            return Err(Error::Shape(format!(
                "state with hidden layers {hidden:?} cannot run a config with net.hidden = {:?}",
                cfg.net().hidden
            )));
        }
        let lr = self.adam.config().lr;
        if lr != cfg.train().learning_rate {
            return Err(Error::Shape(format!(
                "state with learning rate {lr:e} cannot run a config with train.learning_rate = {:e}",
                cfg.train().learning_rate
            )));
        }
        Ok(())
    }
}

/// The episodes of training iteration `k`.
///
/// # Errors
/// Those of the sampler.
pub fn iteration_episodes(cfg: &Config, k: usize) -> Result<Vec<Episode>> {
    sample_episodes(
        cfg,
        cfg.train().seed,
        Stream::Train(k as u64),
        cfg.train().envs,
    )
}

/// One iteration of Algorithm 1 on `state`. Nothing in `state` changes on error.
///
/// # Errors
/// Those of the batch and of the optimiser (a diverging step is refused).
pub fn train_iteration(problem: &dyn Problem, state: &mut TrainState) -> Result<IterationReport> {
    let cfg = problem.config();
    let k = state.iteration;
    let episodes = iteration_episodes(cfg, k)?;
    let batch = problem
        .batch_loss_grad(&state.net, &episodes, QpKind::Slack)
        .map_err(|source| Error::Iteration {
            iteration: k,
            steps: state.adam.steps(),
            learning_rate: state.adam.config().lr,
            source: Box::new(source),
        })?;
    let eps = &batch.episodes;
    let n = eps.len() as f64;
    let mean = |f: &dyn Fn(&Outcome) -> f64| eps.iter().map(|e| f(&e.outcome)).sum::<f64>() / n;
    let report = IterationReport {
        iteration: k,
        loss: mean(&|o| o.loss),
        state_cost: mean(&|o| o.state_cost),
        slack_cost: mean(&|o| o.slack_cost),
        grad_norm: batch.grad.iter().map(|g| g * g).sum::<f64>().sqrt(),
        p_min: eps.iter().map(|e| e.p_min).fold(f64::INFINITY, f64::min),
        p_max: eps
            .iter()
            .map(|e| e.p_max)
            .fold(f64::NEG_INFINITY, f64::max),
    };
    if !report.grad_norm.is_finite() {
        return Err(Error::NonFinite(format!(
            "iteration {k}: gradient norm {}",
            report.grad_norm
        )));
    }
    if report.grad_norm == 0.0 && state.adam.steps() == 0 {
        return Err(Error::NoGradient {
            p_min: report.p_min,
            p_max: report.p_max,
        });
    }
    // The step lands on copies; it is kept only if the stepped net's outputs stay
    // finite on this iteration's inputs (a finite but ruinous step, from a huge learning
    // rate, overflows the next forward and is refused like a non-finite one).
    let mut net = state.net.clone();
    let grad = clipped(
        batch.grad,
        report.grad_norm,
        problem.config().train().clip_norm,
    );
    let adam = state
        .adam
        .stepped(state.net.params(), &grad, net.params_mut())
        .map_err(|e| match e {
            alphanet::AlphaNetError::DivergingStep { .. } => Error::NonFinite(format!(
                "iteration {k}, learning rate {:e}: {e}",
                state.adam.config().lr
            )),
            other => Error::Net(other),
        })?;
    if let Err(err) = check_outputs_finite(problem, &net, &episodes) {
        return Err(Error::NonFinite(format!(
            "iteration {k}: the Adam step (learning rate {:e}) ruins the net ({err}); \
             parameters and moments are unchanged",
            state.adam.config().lr
        )));
    }
    state.net = net;
    state.adam = adam;
    state.iteration += 1;
    Ok(report)
}

/// `g` scaled to norm `clip` if its norm `norm` exceeds it (`train.clip_norm`), else `g`.
pub fn clipped(mut g: Vec<f64>, norm: f64, clip: Option<f64>) -> Vec<f64> {
    if let Some(c) = clip
        && norm > c
    {
        let s = c / norm;
        for v in &mut g {
            *v *= s;
        }
    }
    g
}

/// Output bound below which [`check_outputs_finite`] needs no forward pass: far enough
/// below `f64::MAX` (1.8e308) that no rounding of the bound can hide an overflow.
const PROVEN_FINITE: f64 = 1e300;

/// Whether `net` gives finite outputs on the inputs of every obstacle of `episodes`.
/// Usually proved without a forward pass: [`alphanet::mlp::Mlp::output_bound`] over the
/// box of these inputs (one pass over the parameters). Only when that bound is not below
/// [`PROVEN_FINITE`] are the forwards evaluated, on the batch's threads, reporting the
/// first failing episode in order (whatever the thread count).
fn check_outputs_finite(problem: &dyn Problem, net: &AlphaNet, episodes: &[Episode]) -> Result<()> {
    let kind = problem.config().net().context;
    let (n_ctx, n_in) = (net.layout().context_dim, net.input_dim());
    let input_into = |e: &Episode, j: usize, ctx: &mut [f64], input: &mut [f64]| {
        context_into(kind, &e.envs, j, ctx);
        net.normalized_input(&e.envs[j], &e.x0, ctx, input)
    };
    let (mut ctx, mut input) = (vec![0.0; n_ctx], vec![0.0; n_in]);
    let mut largest = 0.0_f64;
    for e in episodes {
        for j in 0..e.envs.len() {
            input_into(e, j, &mut ctx, &mut input)?;
            largest = input.iter().fold(largest, |b, v| b.max(v.abs()));
        }
    }
    if net.mlp().output_bound(largest) < PROVEN_FINITE {
        return Ok(());
    }
    let checked: Vec<Result<()>> = episodes
        .par_iter()
        .map_init(
            || (net.mlp().workspace(), vec![0.0; n_ctx], vec![0.0; n_in]),
            |(ws, ctx, input), e| {
                for j in 0..e.envs.len() {
                    input_into(e, j, ctx, input)?;
                    net.mlp().forward(input, ws)?;
                }
                Ok(())
            },
        )
        .collect();
    checked.into_iter().find(Result::is_err).unwrap_or(Ok(()))
}

/// Format tag of [`Checkpoint`] files.
pub const CHECKPOINT_FORMAT: &str = "trainer.checkpoint";
/// Version of the checkpoint format (2: checksummed envelope, with the config).
pub const CHECKPOINT_VERSION: u32 = 2;

/// A resumable training state on disk (`checkpoint.json`).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Checkpoint {
    /// Iterations completed.
    pub iteration: usize,
    /// The network.
    pub net: AlphaNet,
    /// The optimiser.
    pub adam: Adam,
    /// The resolved configuration of the run (TOML).
    pub config: String,
}

fn io_err(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

impl Checkpoint {
    /// Writes `state` and `cfg` atomically to `path` (checksummed).
    ///
    /// # Errors
    /// [`Error::Net`] for a failed write.
    pub fn save(state: &TrainState, cfg: &Config, path: &Path) -> Result<()> {
        let ck = Checkpoint {
            iteration: state.iteration,
            net: state.net.clone(),
            adam: state.adam.clone(),
            config: cfg.to_toml(),
        };
        save_checked_json(path, CHECKPOINT_FORMAT, CHECKPOINT_VERSION, &ck)?;
        Ok(())
    }

    /// Reads a checkpoint: the state and the configuration it was written with. A
    /// truncated, foreign, corrupted (checksum) or inconsistent file is a clear error.
    ///
    /// # Errors
    /// [`Error::Net`] for the file's errors, [`Error::Io`] for inconsistent content.
    pub fn load(path: &Path) -> Result<(TrainState, Config)> {
        let (_, ck): (u32, Checkpoint) =
            load_checked_json(path, CHECKPOINT_FORMAT, &[CHECKPOINT_VERSION])?;
        let cfg = Config::from_toml_str(&ck.config).map_err(|e| {
            io_err(
                path,
                format!("the checkpoint's configuration is invalid: {e}"),
            )
        })?;
        if ck.adam.num_params() != ck.net.num_params() {
            return Err(io_err(
                path,
                format!(
                    "optimiser has {} parameters, network {}",
                    ck.adam.num_params(),
                    ck.net.num_params()
                ),
            ));
        }
        let state = TrainState {
            net: ck.net,
            adam: ck.adam,
            iteration: ck.iteration,
        };
        state.check_fits(&cfg).map_err(|e| io_err(path, e))?;
        Ok((state, cfg))
    }
}

/// The files of a training run in `dir`.
#[derive(Clone, Debug)]
pub struct RunFiles {
    /// `model.json`: the trained network.
    pub model: PathBuf,
    /// `checkpoint.json`.
    pub checkpoint: PathBuf,
    /// `log.jsonl`: one [`IterationReport`] per line.
    pub log: PathBuf,
    /// `config.toml`: the resolved configuration.
    pub config: PathBuf,
}

impl RunFiles {
    /// The file names inside `dir`.
    pub fn in_dir(dir: &Path) -> Self {
        Self {
            model: dir.join("model.json"),
            checkpoint: dir.join("checkpoint.json"),
            log: dir.join("log.jsonl"),
            config: dir.join("config.toml"),
        }
    }

    /// All four paths.
    pub fn all(&self) -> [&Path; 4] {
        [&self.model, &self.checkpoint, &self.log, &self.config]
    }
}

/// Runs Algorithm 1 from `state` until `train.iterations` are done, calling `progress`
/// after every iteration. With `out`, removes stale temporary files of an interrupted
/// write, writes the resolved config (a resumed state: with its first checkpoint, so a
/// resume that fails before it leaves the config unchanged), appends to the log, checkpoints every
/// `train.checkpoint_every` iterations and at the end, and writes the model (all
/// atomically but the append-only log, which is trimmed to the state's iteration; a resumed
/// state trims it with its first line, so a resume that fails in its first iteration
/// leaves every file as it was). A
/// resumed state with nothing left to train (`state.iteration >= train.iterations`)
/// changes no file: only a missing `model.json` is written. A fresh state (iteration 0)
/// replaces the run in `out`: its `model.json` and `checkpoint.json` are removed before the
/// first iteration, so that a run that fails before its first checkpoint leaves only its
/// own `config.toml` and `log.jsonl`.
///
/// # Errors
/// Those of [`train_iteration`] and of the files; what was written before an error stays
/// valid (the last checkpoint is never replaced by a failed step).
pub fn train(
    cfg: &Config,
    mut state: TrainState,
    out: Option<&Path>,
    mut progress: impl FnMut(&IterationReport),
) -> Result<(TrainState, Vec<IterationReport>)> {
    state.check_fits(cfg)?;
    let problem = problem(cfg)?;
    let files = out.map(RunFiles::in_dir);
    // One process per run directory: held until this function returns.
    let _lock = match out {
        Some(dir) => {
            std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
            lock_run_dir(dir)?
        }
        None => None,
    };
    if state.iteration > 0 && state.iteration >= cfg.train().iterations {
        // Nothing to train (a finished run resumed, or resumed with fewer iterations than
        // it has done): the run's files stay exactly as they are. Only a missing model (a
        // kill between the last checkpoint and the model) is written.
        if let Some(f) = &files
            && !f.model.exists()
        {
            state.net.save_json(&f.model)?;
        }
        return Ok((state, Vec::new()));
    }
    let mut log = None;
    if let (Some(dir), Some(f)) = (out, &files) {
        cleanup_stale_temps(dir)?;
        if state.iteration == 0 {
            // A fresh run replaces the one in `dir`: its model and checkpoint go first, so
            // a failure before this run's first checkpoint never leaves them beside this
            // run's config and log (a directory that would claim the old model is the
            // new run's).
            for path in [&f.model, &f.checkpoint] {
                match std::fs::remove_file(path) {
                    Ok(()) => {}
                    Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                    Err(e) => return Err(io_err(path, e)),
                }
            }
        }
        // A resumed run (which may change `train.iterations`) writes its config with its
        // first checkpoint: a resume that fails before then leaves `config.toml` the
        // configuration of the checkpoint it resumed.
        if state.iteration == 0 {
            write_atomic(&f.config, cfg.to_toml().as_bytes())?;
        }
        check_log(&f.log, state.iteration)?;
        if state.iteration == 0 {
            log = Some(open_log(&f.log, 0)?);
        }
    }
    let mut config_pending = state.iteration > 0;
    let mut checkpoint = |state: &TrainState, f: &RunFiles| -> Result<()> {
        if config_pending {
            write_atomic(&f.config, cfg.to_toml().as_bytes())?;
            config_pending = false;
        }
        Checkpoint::save(state, cfg, &f.checkpoint)
    };
    let mut reports = Vec::new();
    while state.iteration < cfg.train().iterations {
        let rep = train_iteration(&*problem, &mut state)?;
        if let Some(f) = &files {
            // A resumed run trims and opens its log with its first line: a resume whose
            // first iteration fails leaves the log as it was.
            let file = match &mut log {
                Some(file) => file,
                None => log.insert(open_log(&f.log, rep.iteration)?),
            };
            let line = serde_json::to_string(&rep).map_err(|e| io_err(&f.log, e))?;
            writeln!(file, "{line}").map_err(|e| io_err(&f.log, e))?;
            if state.iteration.is_multiple_of(cfg.train().checkpoint_every) {
                file.flush().map_err(|e| io_err(&f.log, e))?;
                checkpoint(&state, f)?;
            }
        }
        progress(&rep);
        reports.push(rep);
    }
    if let Some(f) = &files {
        checkpoint(&state, f)?;
        state.net.save_json(&f.model)?;
    }
    Ok((state, reports))
}

/// An exclusive advisory lock on the run directory `dir` (on Unix: `flock` of the
/// directory itself, released when the returned handle is dropped or the process dies, so
/// a killed run leaves no stale lock), so that two processes never train into one run.
///
/// # Errors
/// [`Error::Busy`] if another process holds it, [`Error::Io`] if `dir` cannot be opened.
pub fn lock_run_dir(dir: &Path) -> Result<Option<std::fs::File>> {
    #[cfg(unix)]
    {
        let handle = std::fs::File::open(dir).map_err(|e| io_err(dir, e))?;
        match handle.try_lock() {
            Ok(()) => Ok(Some(handle)),
            Err(std::fs::TryLockError::WouldBlock) => Err(Error::Busy {
                path: dir.display().to_string(),
            }),
            Err(std::fs::TryLockError::Error(e)) => Err(io_err(dir, e)),
        }
    }
    #[cfg(not(unix))]
    {
        let _ = dir;
        Ok(None)
    }
}

/// Checks that the log of a run resumed at `iteration` holds every iteration before it:
/// one report per line for iterations `0, 1, ..., iteration - 1`, in order, followed by any
/// lines of later iterations (written after the checkpoint; the resumed run rewrites them)
/// and at most one incomplete last line (a kill in the middle of a write).
///
/// # Errors
/// [`Error::Io`] naming the log for a missing file (`iteration > 0`), a gap, a line out
/// of order or an unreadable line before the last.
pub fn check_log(path: &Path, iteration: usize) -> Result<()> {
    let bad = |message: String| Error::Io {
        path: path.display().to_string(),
        message,
    };
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(_) if iteration == 0 => return Ok(()),
        Err(e) => {
            return Err(bad(format!(
                "{e}: the checkpoint is at iteration {iteration}, so the log of iterations 0..{iteration} is lost (start the run again with --force)"
            )));
        }
    };
    let lines: Vec<&str> = text.lines().collect();
    let mut next = 0;
    for (k, line) in lines.iter().enumerate() {
        let Ok(rep) = serde_json::from_str::<IterationReport>(line) else {
            if k + 1 == lines.len() && !text.ends_with('\n') {
                break; // the incomplete last line of a killed write
            }
            return Err(bad(format!("line {} is not an iteration report", k + 1)));
        };
        if rep.iteration >= iteration {
            continue;
        }
        if rep.iteration != next {
            return Err(bad(format!(
                "line {} holds iteration {} where iteration {next} was expected: the log was truncated or edited (the checkpoint is at iteration {iteration}; start the run again with --force)",
                k + 1,
                rep.iteration
            )));
        }
        next += 1;
    }
    if next != iteration {
        return Err(bad(format!(
            "the log ends at iteration {next}, the checkpoint is at iteration {iteration}: the log was truncated (start the run again with --force)"
        )));
    }
    Ok(())
}

/// The log, trimmed to the lines of iterations before `iteration` ([`trim_log`]), opened
/// for appending.
fn open_log(path: &Path, iteration: usize) -> Result<std::fs::File> {
    trim_log(path, iteration)?;
    OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(|e| io_err(path, e))
}

/// Keeps only the log lines of iterations before `iteration` (a resumed run rewrites the
/// iterations after its checkpoint).
fn trim_log(path: &Path, iteration: usize) -> Result<()> {
    let Ok(text) = std::fs::read_to_string(path) else {
        return Ok(());
    };
    let kept: String = text
        .lines()
        .filter(|l| {
            serde_json::from_str::<IterationReport>(l).is_ok_and(|r| r.iteration < iteration)
        })
        .map(|l| format!("{l}\n"))
        .collect();
    write_atomic(path, kept.as_bytes())?;
    Ok(())
}
