//! The evaluation protocol for one scenario: sample the test set, evaluate Ours, the best
//! constant, Random and the global per-environment optimum on every episode (hard QP,
//! safety audit), and summarise them as a [`ScenarioReport`] with paired statistics.
//!
//! Episodes are independent, so they run in parallel (rayon) with ordered collection, in
//! chunks between which the progress callback runs on the calling thread; every result is
//! a function of the episode index alone, so neither the chunking nor the thread count
//! changes a bit.

use alphanet::{AlphaNet, HeadTape};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use trainer::problem::{Problem, problem};
use trainer::sampler::{Episode, Stream, episode_rng, sample_episodes};

use crate::methods::{EpisodeEval, constant_poles, ours_poles, random_poles, run_episode};
use crate::optimum::{Incumbent, OptimumConfig, global_optimum};
use crate::progress::{Reporter, StageKind};
use crate::report::{Headroom, Paired, PerMethod, Safety, ScenarioReport, Stat};
use crate::{Error, Result};

/// Stream key of the random baseline's generators: `Stream::Other(RANDOM_STREAM)`.
pub const RANDOM_STREAM: u64 = 1;

/// Every method's result on every test episode of a scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRecord {
    /// Index in the test set.
    pub index: usize,
    /// Obstacle parameter vectors.
    pub envs: Vec<Vec<f64>>,
    /// Initial state.
    pub x0: Vec<f64>,
    /// Ours.
    pub ours: EpisodeEval,
    /// The best constant poles.
    pub constant: EpisodeEval,
    /// Random valid gains.
    pub random: EpisodeEval,
    /// The global per-environment optimum.
    pub optimal: EpisodeEval,
    /// Where the optimum's poles came from.
    pub optimal_source: String,
    /// Rollouts of the optimum's search.
    pub optimal_evaluations: usize,
}

/// A scenario's evaluation: the summary and the per-episode records.
#[derive(Clone, Debug, PartialEq)]
pub struct ScenarioEval {
    /// The report row.
    pub report: ScenarioReport,
    /// The test episodes.
    pub episodes: Vec<Episode>,
    /// Per-episode results, in test-set order.
    pub records: Vec<EpisodeRecord>,
}

/// Checks that `net` fits the system and obstacles of `cfg`.
///
/// # Errors
/// [`Error::NetMismatch`].
pub fn check_net(cfg: &trainer::Config, net: &AlphaNet) -> Result<()> {
    let want = trainer::train::layout(cfg);
    trainer::train::check_net(cfg, net).map_err(|_| Error::NetMismatch {
        net: format!(
            "{}, order {}, trained for `{}`",
            trainer::train::describe_layout(net.layout()),
            net.order(),
            net.task()
        ),
        config: format!(
            "{}, order {}, `{}`",
            trainer::train::describe_layout(want),
            cfg.order(),
            trainer::train::task_of(cfg)
        ),
    })
}

/// Episodes per parallel chunk (progress granularity).
fn chunk_len() -> usize {
    (4 * rayon::current_num_threads()).max(8)
}

/// Maps `f` over `items` in parallel, in chunks, reporting progress between chunks; the
/// output is in input order. Each worker gets its own scratch from `init`.
pub(crate) fn par_map_chunked<T, R, S, I, F>(
    items: &[T],
    reporter: &mut Reporter<'_>,
    init: I,
    f: F,
) -> Result<Vec<R>>
where
    T: Sync,
    R: Send,
    I: Fn() -> Result<S> + Sync,
    F: Fn(&mut S, usize, &T) -> Result<R> + Sync,
{
    let mut out = Vec::with_capacity(items.len());
    let chunk = chunk_len();
    for (c, block) in items.chunks(chunk).enumerate() {
        let base = c * chunk;
        let part: Vec<Result<R>> = block
            .par_iter()
            .enumerate()
            .map_init(&init, |state, (k, item)| match state {
                Ok(s) => f(s, base + k, item),
                Err(e) => Err(Error::Plot(format!("worker scratch: {e}"))),
            })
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
///
/// # Errors
/// Those of the sampler.
pub fn test_set(cfg: &trainer::Config) -> Result<Vec<Episode>> {
    Ok(sample_episodes(
        cfg,
        cfg.eval().seed,
        Stream::Test,
        cfg.eval().experiments,
    )?)
}

/// Ours', the constant's and Random's evaluations of every episode.
fn baselines(
    problem: &dyn Problem,
    net: &AlphaNet,
    constant: &[f64],
    episodes: &[Episode],
    reporter: &mut Reporter<'_>,
) -> Result<Vec<[EpisodeEval; 3]>> {
    let cfg = problem.config();
    let m = episodes.first().map_or(1, |e| e.envs.len());
    let r = cfg.order();
    let (seed, width) = (cfg.eval().seed, cfg.eval().random_width);
    par_map_chunked(
        episodes,
        reporter,
        || {
            Ok((
                (0..m).map(|_| net.workspace()).collect::<Vec<_>>(),
                problem.rollout()?,
                HeadTape::new(r)?,
            ))
        },
        |(ws, rollout, tape), i, ep| {
            let p = ours_poles(problem, net, ep, ws)?;
            let ours = run_episode(problem, &mut **rollout, ep, &p)?;
            let pc = constant_poles(problem, ep, constant, tape)?;
            let cons = run_episode(problem, &mut **rollout, ep, &pc)?;
            let mut rng = episode_rng(seed, Stream::Other(RANDOM_STREAM), i as u64);
            let pr = random_poles(problem, ep, width, &mut rng)?;
            let random = run_episode(problem, &mut **rollout, ep, &pr)?;
            Ok([ours, cons, random])
        },
    )
}

/// Runs the whole protocol for one scenario, given the net and the constant poles (both
/// trained by the caller).
///
/// # Errors
/// Those of the net check, the sampler, the rollouts and the search.
pub(crate) fn evaluate_scenario(
    name: &str,
    cfg: &trainer::Config,
    net: &AlphaNet,
    constant: &[f64],
    optimum: &OptimumConfig,
    final_train_loss: Option<f64>,
    reporter: &mut Reporter<'_>,
) -> Result<ScenarioEval> {
    check_net(cfg, net)?;
    let problem = problem(cfg)?;
    let problem = &*problem;
    let episodes = test_set(cfg)?;
    let n = episodes.len();
    reporter.start(StageKind::Evaluate, format!("evaluate {name}"), n);
    let base = baselines(problem, net, constant, &episodes, reporter)?;
    reporter.start(StageKind::Optimum, format!("optimum {name}"), n);
    let opt = par_map_chunked(
        &episodes,
        reporter,
        || problem.rollout().map_err(Error::from),
        |rollout, i, ep| {
            let [ours, cons, _] = &base[i];
            let incumbents = [
                Incumbent {
                    name: "ours",
                    eval: ours,
                },
                Incumbent {
                    name: "constant",
                    eval: cons,
                },
            ];
            global_optimum(problem, &mut **rollout, ep, &incumbents, optimum)
        },
    )?;
    reporter.finish();
    let records: Vec<EpisodeRecord> = episodes
        .iter()
        .zip(base)
        .zip(opt)
        .enumerate()
        .map(
            |(index, ((ep, [ours, constant, random]), o))| EpisodeRecord {
                index,
                envs: ep.envs.clone(),
                x0: ep.x0.clone(),
                ours,
                constant,
                random,
                optimal: o.eval,
                optimal_source: o.source,
                optimal_evaluations: o.evaluations,
            },
        )
        .collect();
    let report = summarise(name, cfg, &records, constant, final_train_loss);
    Ok(ScenarioEval {
        report,
        episodes,
        records,
    })
}

/// The report row of a scenario's records.
pub fn summarise(
    name: &str,
    cfg: &trainer::Config,
    records: &[EpisodeRecord],
    constant: &[f64],
    final_train_loss: Option<f64>,
) -> ScenarioReport {
    let k = cfg.eval().subtasks;
    let losses = |f: &dyn Fn(&EpisodeRecord) -> &EpisodeEval| {
        records.iter().map(|r| f(r).loss).collect::<Vec<f64>>()
    };
    let evals = |f: &dyn Fn(&EpisodeRecord) -> &EpisodeEval| {
        records.iter().map(f).collect::<Vec<&EpisodeEval>>()
    };
    let deadlocks = |f: &dyn Fn(&EpisodeRecord) -> &EpisodeEval| {
        records.iter().filter(|r| f(r).deadlocked()).count()
    };
    let ours_l = losses(&|r| &r.ours);
    let safety_by_method = PerMethod {
        ours: safety_of(&evals(&|r| &r.ours)),
        constant: safety_of(&evals(&|r| &r.constant)),
        random: safety_of(&evals(&|r| &r.random)),
        optimal: safety_of(&evals(&|r| &r.optimal)),
    };
    let s = &safety_by_method;
    let ours_p_max = records
        .iter()
        .flat_map(|r| r.ours.p.iter().copied())
        .fold(f64::NEG_INFINITY, f64::max);
    ScenarioReport {
        name: name.to_owned(),
        experiments: records.len(),
        subtasks: k,
        ours: Stat::of_subtasks(&ours_l, k),
        constant: Stat::of_subtasks(&losses(&|r| &r.constant), k),
        random: Stat::of_subtasks(&losses(&|r| &r.random), k),
        optimal: Stat::of_subtasks(&losses(&|r| &r.optimal), k),
        safety: s.ours.merge(s.constant).merge(s.random).merge(s.optimal),
        safety_by_method,
        deadlocks: PerMethod {
            ours: deadlocks(&|r| &r.ours),
            constant: deadlocks(&|r| &r.constant),
            random: deadlocks(&|r| &r.random),
            optimal: deadlocks(&|r| &r.optimal),
        },
        paired: vec![
            Paired::of("random", &ours_l, &losses(&|r| &r.random)),
            Paired::of("constant", &ours_l, &losses(&|r| &r.constant)),
            Paired::of("optimal", &ours_l, &losses(&|r| &r.optimal)),
        ],
        constant_poles: constant.to_vec(),
        constant_selection: None,
        optimum_evaluations: records
            .iter()
            .map(|r| r.optimal_evaluations as f64)
            .sum::<f64>()
            / records.len().max(1) as f64,
        ours_p_max,
        dt_p_max: cfg.dt() * ours_p_max,
        final_train_loss,
        headroom: Headroom::of(records.iter().map(|r| (&r.constant, &r.optimal))),
    }
}
