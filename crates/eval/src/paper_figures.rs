//! The paper's Figures 1-5, drawn from the evaluations (every run re-simulated with the
//! poles it was evaluated with, so the figures show exactly the tabulated runs):
//!
//! 1. Motivating example (double integrator): gains optimised for environment 1 applied to
//!    environment 2, against environment 2's own optimum.
//! 2. Double integrator, two test environments: Ours against the per-environment optimum.
//! 3. The same for the quadruple integrator.
//! 4. Two obstacles: Ours against the random valid gains.
//! 5. Ablations (quadruple integrator): (a) the fixed-obstacle net against Ours, (b) Ours'
//!    poles scaled by 1, 3 and 0.5.
//!
//! Which test environments are shown is a fixed rule, not a choice by eye: among the
//! episodes where Ours ends within [`REACHED`] of the goal, those where its filter changed
//! the performance input most (largest `dt sum |u - u_perf|^2`, ties by index), i.e. where
//! the obstacle is most in the way but still passed (episodes that end stuck in front of
//! an obstacle are only taken if too few pass). For Figure 1, environment 1 is that
//! episode of the double integrator and environment 2 the test episode on which its tuned
//! gains lose most relative to the episode's own optimum.

use std::path::{Path, PathBuf};

use alphanet::HeadTape;
use trainer::problem::{DynRollout, Problem, problem};
use trainer::sampler::Episode;

use crate::Result;
use crate::ablation::AblationRuns;
use crate::figures::{Panel, Scene, Series, figure};
use crate::methods::{run_episode, scaled_poles};
use crate::protocol::{EpisodeRecord, ScenarioEval};

/// Final distance from the goal below which an episode counts as having passed the
/// obstacles (for the choice of the episodes drawn).
pub const REACHED: f64 = 0.05;

/// Indices of the `k` episodes drawn: Ours reached the goal (within [`REACHED`]) first,
/// then the largest filter effort of Ours, then the index.
pub fn most_filtered(records: &[EpisodeRecord], k: usize) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..records.len()).collect();
    let stuck = |i: usize| records[i].ours.final_distance >= REACHED;
    idx.sort_by(|&a, &b| {
        stuck(a)
            .cmp(&stuck(b))
            .then(
                records[b]
                    .ours
                    .filter_effort
                    .total_cmp(&records[a].ours.filter_effort),
            )
            .then(a.cmp(&b))
    });
    idx.truncate(k);
    idx
}

fn fmt_p(p: &[f64]) -> String {
    let parts: Vec<String> = p.iter().map(|v| format!("{v:.2}")).collect();
    format!("[{}]", parts.join(", "))
}

/// Re-simulates `episode` with `p` and packages it for a figure (positions projected on
/// the first two state entries, the first two inputs).
pub(crate) fn series(
    problem: &dyn Problem,
    rollout: &mut dyn DynRollout,
    episode: &Episode,
    p: &[f64],
    name: &str,
) -> Result<Series> {
    let ev = run_episode(problem, rollout, episode, p)?;
    let tr = rollout.trajectory();
    let two = |v: &[f64]| [v[0], v.get(1).copied().unwrap_or(0.0)];
    Ok(Series {
        label: format!("{name}, p = {} (loss {:.2})", fmt_p(p), ev.loss),
        positions: tr.states.chunks_exact(tr.n).map(two).collect(),
        controls: tr.u.chunks_exact(tr.inputs).map(two).collect(),
    })
}

pub(crate) fn scene(cfg: &trainer::Config, episode: &Episode, title: String) -> Scene {
    let goal = &cfg.task().goal;
    Scene {
        title,
        obstacles: cfg
            .shapes()
            .iter()
            .copied()
            .zip(episode.envs.iter().cloned())
            .collect(),
        goal: [goal[0], goal.get(1).copied().unwrap_or(0.0)],
        dt: cfg.dt(),
    }
}

/// Figure 1: the motivating example, written to `path`.
pub fn figure1(path: &Path, cfg: &trainer::Config, di: &ScenarioEval) -> Result<()> {
    let problem = problem(cfg)?;
    let problem = &*problem;
    let mut rollout = problem.rollout()?;
    let mut tape = HeadTape::new(cfg.order())?;
    let Some(&e1) = most_filtered(&di.records, 1).first() else {
        return Ok(());
    };
    let p1 = &di.records[e1].optimal.p;
    let mut worst: Option<(f64, usize, Vec<f64>, usize)> = None;
    for (j, ep) in di.episodes.iter().enumerate() {
        if j == e1 {
            continue;
        }
        let (p, clamped) = scaled_poles(problem, ep, p1, 1.0, &mut tape)?;
        let loss = run_episode(problem, &mut *rollout, ep, &p)?.loss;
        let ratio = loss / di.records[j].optimal.loss;
        if worst.as_ref().is_none_or(|w| ratio > w.0) {
            worst = Some((ratio, j, p, clamped));
        }
    }
    let mut panels = vec![Panel {
        scene: scene(
            cfg,
            &di.episodes[e1],
            format!("environment 1 (test episode {e1}): K_alpha tuned for it"),
        ),
        runs: vec![series(
            problem,
            &mut *rollout,
            &di.episodes[e1],
            p1,
            "tuned for env. 1",
        )?],
    }];
    if let Some((ratio, e2, p, clamped)) = worst {
        let ep = &di.episodes[e2];
        let tuned = if clamped > 0 {
            format!("env. 1's gains ({clamped} clamped)")
        } else {
            "env. 1's gains".to_owned()
        };
        panels.push(Panel {
            scene: scene(
                cfg,
                ep,
                format!(
                    "environment 2 (test episode {e2}): env. 1's gains cost {:+.0} %",
                    100.0 * (ratio - 1.0)
                ),
            ),
            runs: vec![
                series(problem, &mut *rollout, ep, &p, &tuned)?,
                series(
                    problem,
                    &mut *rollout,
                    ep,
                    &di.records[e2].optimal.p,
                    "env. 2's own optimum",
                )?,
            ],
        });
    }
    figure(
        path,
        "Fig. 1: a K_alpha hand-tuned (optimised) for one environment, applied to another",
        &panels,
    )
}

/// Which runs a comparison figure draws for each episode.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Compare {
    /// Ours against the per-environment optimum.
    OursVsOptimal,
    /// Ours against the random valid gains.
    OursVsRandom,
    /// Ours against the best constant poles.
    OursVsConstant,
}

/// Figures 2-4: the two most-filtered test episodes of `ev`, Ours against the optimum or
/// the random gains.
pub fn comparison_figure(
    path: &Path,
    title: &str,
    cfg: &trainer::Config,
    ev: &ScenarioEval,
    compare: Compare,
) -> Result<()> {
    let problem = problem(cfg)?;
    let problem = &*problem;
    let mut rollout = problem.rollout()?;
    let mut panels = Vec::new();
    for i in most_filtered(&ev.records, 2) {
        let (ep, rec) = (&ev.episodes[i], &ev.records[i]);
        let (other, name) = match compare {
            Compare::OursVsOptimal => (&rec.optimal.p, "global optimum"),
            Compare::OursVsConstant => (&rec.constant.p, "best constant"),
            Compare::OursVsRandom => (&rec.random.p, "random valid"),
        };
        panels.push(Panel {
            scene: scene(cfg, ep, format!("test episode {i}")),
            runs: vec![
                series(problem, &mut *rollout, ep, &rec.ours.p, "Ours")?,
                series(problem, &mut *rollout, ep, other, name)?,
            ],
        });
    }
    figure(path, title, &panels)
}

/// Figure 5: the ablations on the most-filtered quadruple-integrator test episode.
pub fn figure5(
    path: &Path,
    cfg: &trainer::Config,
    qi: &ScenarioEval,
    runs: &AblationRuns,
) -> Result<()> {
    let problem = problem(cfg)?;
    let problem = &*problem;
    let mut rollout = problem.rollout()?;
    let Some(&i) = most_filtered(&qi.records, 1).first() else {
        return Ok(());
    };
    let (ep, rec) = (&qi.episodes[i], &qi.records[i]);
    let mut panels = Vec::new();
    if let Some(fixed) = runs.fixed_obstacle.get(i) {
        panels.push(Panel {
            scene: scene(
                cfg,
                ep,
                format!("(a) test episode {i}: net trained on one fixed obstacle vs Ours"),
            ),
            runs: vec![
                series(problem, &mut *rollout, ep, &rec.ours.p, "Ours")?,
                series(problem, &mut *rollout, ep, &fixed.p, "fixed-obstacle net")?,
            ],
        });
    }
    let mut scaled = vec![series(problem, &mut *rollout, ep, &rec.ours.p, "Ours x 1")?];
    for (c, evals, clamps) in &runs.scaled {
        if let (Some(e), Some(&k)) = (evals.get(i), clamps.get(i)) {
            let name = if k > 0 {
                format!("Ours x {c} ({k} clamped)")
            } else {
                format!("Ours x {c}")
            };
            scaled.push(series(problem, &mut *rollout, ep, &e.p, &name)?);
        }
    }
    panels.push(Panel {
        scene: scene(cfg, ep, format!("(b) test episode {i}: Ours' poles scaled")),
        runs: scaled,
    });
    figure(
        path,
        "Fig. 5: ablations on the quadruple integrator",
        &panels,
    )
}

/// The file names of the figures inside `dir`.
pub fn figure_paths(dir: &Path) -> [PathBuf; 5] {
    [
        dir.join("fig1_motivating_example.svg"),
        dir.join("fig2_double_integrator.svg"),
        dir.join("fig3_quadruple_integrator.svg"),
        dir.join("fig4_multiple_obstacles.svg"),
        dir.join("fig5_ablations.svg"),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::methods::EpisodeEval;

    fn record(index: usize, effort: f64, final_distance: f64) -> EpisodeRecord {
        let ev = EpisodeEval {
            loss: 1.0,
            state_cost: 1.0,
            slack_cost: 0.0,
            infeasible_steps: 0,
            min_h: 0.5,
            min_h_step: 0,
            min_h_time: 0.0,
            min_h_obstacle: 0,
            filter_effort: effort,
            final_distance,
            p: vec![1.0, 1.0],
        };
        EpisodeRecord {
            index,
            envs: vec![vec![0.0, 0.0, 6.0, 6.0, 0.0]],
            x0: vec![-1.0, 0.0, 0.0, 0.0],
            ours: ev.clone(),
            constant: ev.clone(),
            random: ev.clone(),
            optimal: ev,
            optimal_source: "grid".to_owned(),
            optimal_evaluations: 1,
        }
    }

    #[test]
    fn episodes_drawn_pass_first_then_most_filtered_then_by_index() {
        let recs = vec![
            record(0, 1.0, 0.01),
            record(1, 9.0, 0.50), // most filtered, but stuck: last
            record(2, 3.0, 0.01),
            record(3, 3.0, 0.02), // tie with 2: by index
            record(4, 0.5, 0.01),
        ];
        assert_eq!(most_filtered(&recs, 3), vec![2, 3, 0]);
        assert_eq!(most_filtered(&recs, 10), vec![2, 3, 0, 4, 1]);
    }
}
