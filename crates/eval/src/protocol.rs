//! The Table I protocol for one scenario (DESIGN 2.8): sample the test set, evaluate Ours,
//! Random and the per-environment optimum on every episode (hard QP, safety audit), and
//! summarise them as a [`ScenarioReport`].
//!
//! Episodes are independent, so they run in parallel (rayon) with ordered collection, in
//! chunks between which the progress callback runs on the calling thread; every result is
//! a function of the episode index alone, so neither the chunking nor the thread count
//! changes a bit.

use alphanet::AlphaNet;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use trainer::rollout::{Plant, Rollout};
use trainer::sampler::{Episode, Stream, episode_rng, sample_episodes};
use trainer::train::Scratch;

use crate::config::OptimumConfig;
use crate::methods::{EpisodeEval, ours_poles, random_poles, run_episode};
use crate::optimum::{RandomStarts, per_env_optimum};
use crate::progress::{Reporter, StageKind};
use crate::report::{Safety, ScenarioReport, Stat};
use crate::{Error, Result};

/// Stream key of the random baseline's generators: `Stream::Other(RANDOM_STREAM)`.
pub const RANDOM_STREAM: u64 = 1;

/// Every method's result on every test episode of a scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRecord {
    /// Index in the test set.
    pub index: usize,
    /// Obstacles `e_j`.
    pub envs: Vec<[f64; 5]>,
    /// Initial state.
    pub x0: Vec<f64>,
    /// Ours.
    pub ours: EpisodeEval,
    /// Random valid gains.
    pub random: EpisodeEval,
    /// Per-environment optimum.
    pub optimal: EpisodeEval,
    /// Which optimum start won (0: Ours' start or Ours itself).
    pub optimal_start: usize,
}

/// A scenario's evaluation: the summary and the per-episode records.
#[derive(Clone, Debug, PartialEq)]
pub struct ScenarioEval {
    /// The Table I row.
    pub report: ScenarioReport,
    /// The test episodes.
    pub episodes: Vec<Episode>,
    /// Per-episode results, in test-set order.
    pub records: Vec<EpisodeRecord>,
}

/// Checks that `net` fits the system of `cfg`.
pub fn check_net(cfg: &trainer::Config, net: &AlphaNet) -> Result<()> {
    if net.state_dim() != cfg.state_dim() || net.order() != cfg.order() {
        return Err(Error::NetMismatch {
            net_n: net.state_dim(),
            net_r: net.order(),
            cfg_n: cfg.state_dim(),
            cfg_r: cfg.order(),
        });
    }
    Ok(())
}

/// Episodes per parallel chunk (progress granularity).
fn chunk_len() -> usize {
    (4 * rayon::current_num_threads()).max(8)
}

/// Maps `f` over `items` in parallel, in chunks, reporting progress between chunks; the
/// output is in input order. Each worker gets its own clone of the scratch `proto`.
pub(crate) fn par_map_chunked<T, R, S, F>(
    items: &[T],
    reporter: &mut Reporter<'_>,
    proto: S,
    f: F,
) -> Result<Vec<R>>
where
    T: Sync,
    R: Send,
    S: Clone + Send,
    F: Fn(&mut S, usize, &T) -> Result<R> + Sync,
{
    let mut out = Vec::with_capacity(items.len());
    let chunk = chunk_len();
    for (c, block) in items.chunks(chunk).enumerate() {
        let base = c * chunk;
        let part: Vec<Result<R>> = block
            .par_iter()
            .enumerate()
            .map_with(proto.clone(), |state, (k, item)| f(state, base + k, item))
            .collect();
        for r in part {
            out.push(r?);
        }
        reporter.tick(block.len(), None);
    }
    Ok(out)
}

/// Summary of the safety audit of many episodes.
pub fn safety_of(evals: &[&EpisodeEval]) -> Safety {
    Safety {
        min_h: evals.iter().map(|e| e.min_h).fold(f64::INFINITY, f64::min),
        violations: evals.iter().filter(|e| e.min_h < 0.0).count(),
        infeasible_steps: evals.iter().map(|e| e.infeasible_steps).sum(),
    }
}

/// The test set of a scenario config: `eval.experiments` episodes of [`Stream::Test`].
pub fn test_set(cfg: &trainer::Config) -> Result<Vec<Episode>> {
    Ok(sample_episodes(
        cfg,
        cfg.eval().seed,
        Stream::Test,
        cfg.eval().experiments,
    )?)
}

/// Ours' and Random's evaluations of every episode.
pub(crate) fn ours_and_random(
    cfg: &trainer::Config,
    plant: &Plant,
    net: &AlphaNet,
    episodes: &[Episode],
    reporter: &mut Reporter<'_>,
) -> Result<Vec<(EpisodeEval, EpisodeEval)>> {
    let m = episodes.first().map_or(1, |e| e.envs.len());
    let (seed, width) = (cfg.eval().seed, cfg.eval().random_width);
    par_map_chunked(
        episodes,
        reporter,
        (Scratch::new(plant, net, m)?, Rollout::new(plant, m)?),
        |(scratch, rollout), i, ep| {
            let p = ours_poles(plant, net, ep, scratch)?;
            let ours = run_episode(plant, rollout, ep, &p)?;
            let mut rng = episode_rng(seed, Stream::Other(RANDOM_STREAM), i as u64);
            let pr = random_poles(plant, ep, width, &mut rng)?;
            let random = run_episode(plant, rollout, ep, &pr)?;
            Ok((ours, random))
        },
    )
}

/// Runs the whole protocol for one scenario.
pub(crate) fn evaluate_scenario(
    name: &str,
    cfg: &trainer::Config,
    net: &AlphaNet,
    optimum: &OptimumConfig,
    final_train_loss: Option<f64>,
    reporter: &mut Reporter<'_>,
) -> Result<ScenarioEval> {
    check_net(cfg, net)?;
    let plant = Plant::new(cfg)?;
    let episodes = test_set(cfg)?;
    let n = episodes.len();
    reporter.start(StageKind::Evaluate, format!("evaluate {name}"), n);
    let base = ours_and_random(cfg, &plant, net, &episodes, reporter)?;
    reporter.start(StageKind::Optimum, format!("optimum {name}"), n);
    let m = episodes.first().map_or(1, |e| e.envs.len());
    let seed = cfg.eval().seed;
    let width = cfg.eval().random_width;
    let opt = par_map_chunked(
        &episodes,
        reporter,
        Rollout::new(&plant, m)?,
        |rollout, i, ep| {
            let draws = RandomStarts {
                seed,
                index: i as u64,
                width,
            };
            per_env_optimum(&plant, rollout, ep, &base[i].0, optimum, draws)
        },
    )?;
    reporter.finish();
    let records: Vec<EpisodeRecord> = episodes
        .iter()
        .zip(base)
        .zip(opt)
        .enumerate()
        .map(|(index, ((ep, (ours, random)), o))| EpisodeRecord {
            index,
            envs: ep.envs.clone(),
            x0: ep.x0.clone(),
            ours,
            random,
            optimal: o.eval,
            optimal_start: o.start,
        })
        .collect();
    let report = summarise(name, cfg, &records, final_train_loss);
    Ok(ScenarioEval {
        report,
        episodes,
        records,
    })
}

/// The Table I row of a scenario's records.
pub fn summarise(
    name: &str,
    cfg: &trainer::Config,
    records: &[EpisodeRecord],
    final_train_loss: Option<f64>,
) -> ScenarioReport {
    let k = cfg.eval().subtasks;
    let col = |f: &dyn Fn(&EpisodeRecord) -> &EpisodeEval| {
        let losses: Vec<f64> = records.iter().map(|r| f(r).loss).collect();
        let evals: Vec<&EpisodeEval> = records.iter().map(f).collect();
        (Stat::of_subtasks(&losses, k), safety_of(&evals))
    };
    let (ours, safety) = col(&|r| &r.ours);
    let (random, safety_random) = col(&|r| &r.random);
    let (optimal, safety_optimal) = col(&|r| &r.optimal);
    let ours_p_max = records
        .iter()
        .flat_map(|r| r.ours.p.iter().copied())
        .fold(f64::NEG_INFINITY, f64::max);
    ScenarioReport {
        name: name.to_owned(),
        experiments: records.len(),
        subtasks: k,
        ours,
        random,
        optimal,
        safety,
        safety_random,
        safety_optimal,
        optimum_improved: records
            .iter()
            .filter(|r| r.optimal.loss < r.ours.loss)
            .count(),
        ours_wins_over_random: records
            .iter()
            .filter(|r| r.ours.loss < r.random.loss)
            .count(),
        ours_p_max,
        dt_p_max: cfg.dt() * ours_p_max,
        final_train_loss,
    }
}
