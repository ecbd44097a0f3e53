//! Algorithm 1 of the paper: per iteration, sample `n` environments and starts, roll each
//! out with the alpha-net's poles, average the losses, back-propagate through time and take
//! one Adam step.
//!
//! Determinism: episode `i` of iteration `k` is drawn from its own generator
//! ([`crate::sampler::episode_rng`]), episodes run in parallel (rayon) but their gradients
//! are collected and summed in episode order, so the model is bit-identical whatever the
//! thread count. A checkpoint holds the network, Adam's state and the iteration; resuming
//! from it continues bit-identically to an uninterrupted run.

use std::fs::OpenOptions;
use std::io::Write;
use std::path::{Path, PathBuf};

use alphanet::{Adam, AdamConfig, AlphaNet, AlphaNetWorkspace, Mlp, MlpConfig, write_atomic};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::config::Config;
use crate::rollout::{Outcome, Plant, QpKind, Rollout};
use crate::sampler::{Episode, Stream, sample_episodes};
use crate::{Error, Result};

/// Per-thread buffers of one episode's forward and backward pass.
#[derive(Clone, Debug)]
pub struct Scratch {
    rollout: Rollout,
    ws: Vec<AlphaNetWorkspace>,
    p: Vec<f64>,
    p_bar: Vec<f64>,
    x0_bar: Vec<f64>,
}

impl Scratch {
    /// Buffers for episodes of `plant` with `m` obstacles, for `net`.
    pub fn new(plant: &Plant, net: &AlphaNet, m: usize) -> Result<Self> {
        let r = plant.order();
        Ok(Self {
            rollout: Rollout::new(plant, m)?,
            ws: (0..m).map(|_| net.workspace()).collect(),
            p: vec![0.0; m * r],
            p_bar: vec![0.0; m * r],
            x0_bar: vec![0.0; plant.state_dim()],
        })
    }

    /// The rollout of the last episode (trajectory, QP solutions).
    pub fn rollout(&self) -> &Rollout {
        &self.rollout
    }

    /// The poles of the last episode, `m x r`.
    pub fn poles(&self) -> &[f64] {
        &self.p
    }
}

/// The alpha-net's poles for every obstacle of `episode` (`m x r` into `scratch`).
pub fn net_poles(
    plant: &Plant,
    net: &AlphaNet,
    episode: &Episode,
    scratch: &mut Scratch,
) -> Result<()> {
    poles_into(plant, net, episode, &mut scratch.ws, &mut scratch.p)
}

/// [`net_poles`] into explicit buffers: one workspace per obstacle, `p` of `m x r`.
fn poles_into(
    plant: &Plant,
    net: &AlphaNet,
    episode: &Episode,
    ws: &mut [AlphaNetWorkspace],
    p: &mut [f64],
) -> Result<()> {
    let r = plant.order();
    if ws.len() < episode.envs.len() || p.len() != episode.envs.len() * r {
        return Err(Error::Shape(format!(
            "episode with {} obstacles for buffers of {} workspaces and {} poles",
            episode.envs.len(),
            ws.len(),
            p.len()
        )));
    }
    for (j, e) in episode.envs.iter().enumerate() {
        let eta0 = plant.eta0(e, &episode.x0)?;
        net.poles(
            e,
            &episode.x0,
            &eta0[..r],
            plant.eps(),
            &mut ws[j],
            &mut p[j * r..(j + 1) * r],
        )?;
    }
    Ok(())
}

/// Forward and backward of one training episode: returns its outcome and **adds**
/// `dL/dtheta` to `grad` (when given).
pub fn episode_loss_grad(
    plant: &Plant,
    net: &AlphaNet,
    episode: &Episode,
    kind: QpKind,
    scratch: &mut Scratch,
    grad: Option<&mut [f64]>,
) -> Result<Outcome> {
    net_poles(plant, net, episode, scratch)?;
    let out = scratch
        .rollout
        .forward(plant, &episode.envs, &episode.x0, &scratch.p, kind)?;
    if let Some(grad) = grad {
        scratch
            .rollout
            .backward(plant, &mut scratch.p_bar, &mut scratch.x0_bar)?;
        let r = plant.order();
        for j in 0..episode.envs.len() {
            net.poles_backward(
                &mut scratch.ws[j],
                &scratch.p_bar[j * r..(j + 1) * r],
                grad,
                None,
            )?;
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
    /// Smallest and largest pole over the iteration's episodes.
    pub p_min: f64,
    /// Largest pole.
    pub p_max: f64,
}

fn mlp_config(cfg: &Config) -> MlpConfig {
    MlpConfig {
        hidden: cfg.net().hidden.clone(),
        init_scale: cfg.net().init_scale,
    }
}

impl TrainState {
    /// A fresh network (seeded with `train.seed`) and optimiser.
    pub fn new(cfg: &Config) -> Result<Self> {
        let net = AlphaNet::new(
            cfg.state_dim(),
            cfg.order(),
            &mlp_config(cfg),
            cfg.train().seed,
        )?;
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
}

/// The episodes of training iteration `k`.
pub fn iteration_episodes(cfg: &Config, k: usize) -> Result<Vec<Episode>> {
    sample_episodes(
        cfg,
        cfg.train().seed,
        Stream::Train(k as u64),
        cfg.train().envs,
    )
}

/// One episode's result inside a [`Batch`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpisodeSummary {
    /// Loss terms and infeasibility count.
    pub outcome: Outcome,
    /// Smallest pole of the episode.
    pub p_min: f64,
    /// Largest pole of the episode.
    pub p_max: f64,
}

/// Losses of a batch of episodes and their mean gradient.
#[derive(Clone, Debug, PartialEq)]
pub struct Batch {
    /// Per-episode results, in episode order.
    pub episodes: Vec<EpisodeSummary>,
    /// Mean of the episodes' `dL/dtheta`.
    pub grad: Vec<f64>,
}

/// Mean loss and mean gradient over `episodes`, computed in parallel and reduced in
/// episode order (bit-identical for any thread count).
///
/// Two phases: in parallel, each episode's poles (the network forward, its tape kept per
/// episode), rollout and BPTT sweep give `dL_i/dp`; then, sequentially in episode order,
/// the network backward of every episode accumulates `(1/N) dL_i/dp` into the one gradient
/// vector. So no per-episode parameter-sized buffer exists, and the order of every
/// floating-point sum is fixed whatever the thread count.
pub fn batch_loss_grad(
    plant: &Plant,
    net: &AlphaNet,
    episodes: &[Episode],
    kind: QpKind,
) -> Result<Batch> {
    let m = episodes.first().map_or(1, |e| e.envs.len());
    let r = plant.order();
    let mut tapes: Vec<(Vec<AlphaNetWorkspace>, Vec<f64>)> = episodes
        .iter()
        .map(|_| ((0..m).map(|_| net.workspace()).collect(), vec![0.0; m * r]))
        .collect();
    let per: Vec<Result<EpisodeSummary>> = episodes
        .par_iter()
        .zip(tapes.par_iter_mut())
        .map_init(
            || {
                (
                    Rollout::new(plant, m),
                    vec![0.0; m * r],
                    vec![0.0; plant.state_dim()],
                )
            },
            |(rollout, p, x0_bar), (ep, (ws, p_bar))| {
                let rollout = rollout.as_mut().map_err(|e| Error::Shape(e.to_string()))?;
                if ep.envs.len() != m {
                    return Err(Error::Shape(format!(
                        "batch of {m}-obstacle episodes holds one with {}",
                        ep.envs.len()
                    )));
                }
                poles_into(plant, net, ep, ws, p)?;
                let outcome = rollout.forward(plant, &ep.envs, &ep.x0, p, kind)?;
                rollout.backward(plant, p_bar, x0_bar)?;
                Ok(EpisodeSummary {
                    outcome,
                    p_min: p.iter().copied().fold(f64::INFINITY, f64::min),
                    p_max: p.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                })
            },
        )
        .collect();
    let mut grad = vec![0.0; net.num_params()];
    let mut summaries = Vec::with_capacity(episodes.len());
    let inv = 1.0 / episodes.len().max(1) as f64;
    for (item, (ws, p_bar)) in per.into_iter().zip(&mut tapes) {
        summaries.push(item?);
        p_bar.iter_mut().for_each(|g| *g *= inv);
        for (j, w) in ws.iter_mut().enumerate() {
            net.poles_backward(w, &p_bar[j * r..(j + 1) * r], &mut grad, None)?;
        }
    }
    Ok(Batch {
        episodes: summaries,
        grad,
    })
}

/// One iteration of Algorithm 1 on `state`.
pub fn train_iteration(
    cfg: &Config,
    plant: &Plant,
    state: &mut TrainState,
) -> Result<IterationReport> {
    let k = state.iteration;
    let episodes = iteration_episodes(cfg, k)?;
    let batch = batch_loss_grad(plant, &state.net, &episodes, QpKind::Slack)?;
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
    state.adam.step(state.net.params_mut(), &batch.grad)?;
    state.iteration += 1;
    Ok(report)
}

/// Format tag of [`Checkpoint`] files.
pub const CHECKPOINT_FORMAT: &str = "trainer.checkpoint";
/// Version of the checkpoint format.
pub const CHECKPOINT_VERSION: u32 = 1;

/// A resumable training state on disk (`checkpoint.json`).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Checkpoint {
    /// Always [`CHECKPOINT_FORMAT`].
    pub format: String,
    /// Always [`CHECKPOINT_VERSION`].
    pub format_version: u32,
    /// Iterations completed.
    pub iteration: usize,
    /// The network.
    pub net: Mlp,
    /// The optimiser.
    pub adam: Adam,
}

fn io_err(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

impl Checkpoint {
    /// Writes `state` atomically to `path`.
    pub fn save(state: &TrainState, path: &Path) -> Result<()> {
        let ck = Checkpoint {
            format: CHECKPOINT_FORMAT.to_owned(),
            format_version: CHECKPOINT_VERSION,
            iteration: state.iteration,
            net: state.net.mlp().clone(),
            adam: state.adam.clone(),
        };
        let text = serde_json::to_string(&ck).map_err(|e| io_err(path, e))?;
        write_atomic(path, text.as_bytes())?;
        Ok(())
    }

    /// Reads a checkpoint; a truncated, foreign or mismatched file is a clear error.
    pub fn load(path: &Path) -> Result<TrainState> {
        let text = std::fs::read_to_string(path).map_err(|e| io_err(path, e))?;
        let ck: Checkpoint = serde_json::from_str(&text)
            .map_err(|e| io_err(path, format!("not a valid checkpoint file: {e}")))?;
        if ck.format != CHECKPOINT_FORMAT || ck.format_version != CHECKPOINT_VERSION {
            return Err(io_err(
                path,
                format!(
                    "format `{}` version {}, expected `{CHECKPOINT_FORMAT}` version {CHECKPOINT_VERSION}",
                    ck.format, ck.format_version
                ),
            ));
        }
        let net = AlphaNet::from_mlp(ck.net)?;
        if ck.adam.num_params() != net.num_params() {
            return Err(io_err(
                path,
                format!(
                    "optimiser has {} parameters, network {}",
                    ck.adam.num_params(),
                    net.num_params()
                ),
            ));
        }
        Ok(TrainState {
            net,
            adam: ck.adam,
            iteration: ck.iteration,
        })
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
}

/// Runs Algorithm 1 from `state` until `train.iterations` are done, calling `progress`
/// after every iteration. With `out`, writes the resolved config, appends to the log,
/// checkpoints every `train.checkpoint_every` iterations and at the end, and writes the
/// model (all atomically but the append-only log, which is trimmed on resume).
pub fn train(
    cfg: &Config,
    mut state: TrainState,
    out: Option<&Path>,
    mut progress: impl FnMut(&IterationReport),
) -> Result<(TrainState, Vec<IterationReport>)> {
    let plant = Plant::new(cfg)?;
    let files = out.map(RunFiles::in_dir);
    let mut log = None;
    if let (Some(dir), Some(f)) = (out, &files) {
        std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
        write_atomic(&f.config, cfg.to_toml().as_bytes())?;
        trim_log(&f.log, state.iteration)?;
        log = Some(
            OpenOptions::new()
                .create(true)
                .append(true)
                .open(&f.log)
                .map_err(|e| io_err(&f.log, e))?,
        );
    }
    let mut reports = Vec::new();
    while state.iteration < cfg.train().iterations {
        let rep = train_iteration(cfg, &plant, &mut state)?;
        if let (Some(file), Some(f)) = (log.as_mut(), &files) {
            let line = serde_json::to_string(&rep).map_err(|e| io_err(&f.log, e))?;
            writeln!(file, "{line}").map_err(|e| io_err(&f.log, e))?;
            if state.iteration.is_multiple_of(cfg.train().checkpoint_every) {
                file.flush().map_err(|e| io_err(&f.log, e))?;
                Checkpoint::save(&state, &f.checkpoint)?;
            }
        }
        progress(&rep);
        reports.push(rep);
    }
    if let Some(f) = &files {
        Checkpoint::save(&state, &f.checkpoint)?;
        state.net.save_json(&f.model)?;
    }
    Ok((state, reports))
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
