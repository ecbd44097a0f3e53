//! The reports: `table1.json` / `benchmark.json` (one [`ScenarioReport`] per scenario),
//! their Markdown tables, `ablations.json` / `ablations.md`, and the acceptance checks.
//!
//! Statistics: the experiments are split into consecutive subtasks of equal size, and a
//! column reports the mean and the sample standard deviation (divisor `k - 1`) of the
//! subtask means (the paper's protocol). Comparisons between two methods are **paired**
//! over the same episodes ([`Paired`]): the mean of the per-episode differences
//! `L_ours - L_baseline` with its standard error `sd / sqrt(n)`, and the number of episodes
//! each side wins.

use serde::{Deserialize, Serialize};

/// Mean and standard deviation of the subtask means.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Stat {
    /// Mean of the subtask means.
    pub mean: f64,
    /// Sample standard deviation of the subtask means.
    pub std: f64,
}

impl Stat {
    /// Splits `losses` into `subtasks` consecutive groups of equal size and summarises the
    /// group means. `losses.len()` must be a positive multiple of `subtasks` (the config
    /// validation guarantees it).
    ///
    /// # Example
    /// ```
    /// let s = eval::report::Stat::of_subtasks(&[1.0, 3.0, 5.0, 7.0], 2);
    /// assert_eq!(s.mean, 4.0);
    /// assert!((s.std - 8.0_f64.sqrt()).abs() < 1e-12);
    /// ```
    pub fn of_subtasks(losses: &[f64], subtasks: usize) -> Self {
        let size = losses.len() / subtasks.max(1);
        let means: Vec<f64> = losses
            .chunks(size.max(1))
            .map(|c| c.iter().sum::<f64>() / c.len() as f64)
            .collect();
        let k = means.len() as f64;
        let mean = means.iter().sum::<f64>() / k;
        let var = if means.len() > 1 {
            means.iter().map(|m| (m - mean).powi(2)).sum::<f64>() / (k - 1.0)
        } else {
            0.0
        };
        Self {
            mean,
            std: var.sqrt(),
        }
    }
}

/// A paired comparison of Ours against a baseline over the same episodes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Paired {
    /// The baseline's name.
    pub baseline: String,
    /// Mean of `L_ours - L_baseline` (negative: Ours is better).
    pub mean_diff: f64,
    /// Its standard error `sd / sqrt(n)` (sample standard deviation).
    pub std_err: f64,
    /// `100 mean_diff / mean(L_baseline)`.
    pub percent: f64,
    /// Episodes where Ours' loss is strictly lower.
    pub wins: usize,
    /// Episodes where the baseline's loss is strictly lower.
    pub losses: usize,
    /// Episodes.
    pub n: usize,
}

impl Paired {
    /// The comparison of `ours` against `base` (same length, same episodes).
    ///
    /// # Example
    /// ```
    /// let p = eval::report::Paired::of("c", &[1.0, 2.0, 3.0], &[2.0, 2.0, 5.0]);
    /// assert_eq!((p.wins, p.losses, p.n), (2, 0, 3));
    /// assert!((p.mean_diff + 1.0).abs() < 1e-15);
    /// assert!((p.std_err - 1.0 / 3f64.sqrt()).abs() < 1e-15);
    /// ```
    pub fn of(baseline: &str, ours: &[f64], base: &[f64]) -> Self {
        let n = ours.len().min(base.len());
        let d: Vec<f64> = ours.iter().zip(base).map(|(a, b)| a - b).collect();
        let nf = n.max(1) as f64;
        let mean = d.iter().sum::<f64>() / nf;
        let var = if n > 1 {
            d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (nf - 1.0)
        } else {
            0.0
        };
        let base_mean = base.iter().sum::<f64>() / nf;
        Self {
            baseline: baseline.to_owned(),
            mean_diff: mean,
            std_err: (var / nf).sqrt(),
            percent: 100.0 * mean / base_mean,
            wins: d.iter().filter(|&&x| x < 0.0).count(),
            losses: d.iter().filter(|&&x| x > 0.0).count(),
            n,
        }
    }
}

/// The continuous-time safety audit of some episodes.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Safety {
    /// Smallest `h` over continuous time, over every episode and obstacle.
    pub min_h: f64,
    /// Episodes whose continuous-time minimum of `h` is below zero.
    pub violations: usize,
    /// Steps where the hard QP was infeasible and the slack QP was used instead.
    pub infeasible_steps: usize,
}

impl Safety {
    /// The audit of both.
    pub fn merge(self, other: Safety) -> Safety {
        Safety {
            min_h: self.min_h.min(other.min_h),
            violations: self.violations + other.violations,
            infeasible_steps: self.infeasible_steps + other.infeasible_steps,
        }
    }
}

/// A value per method.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PerMethod<T> {
    /// The learned alpha-net.
    pub ours: T,
    /// The best constant poles.
    pub constant: T,
    /// Random valid poles.
    pub random: T,
    /// The global per-environment optimum.
    pub optimal: T,
}

/// One class of test episodes in a [`Headroom`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Share {
    /// Test episodes in the class.
    pub episodes: usize,
    /// Their summed `L_constant - L_optimum` over the number of **all** test episodes, so
    /// that the classes' gains add up to [`Headroom::gain`] (up to rounding).
    pub gain: f64,
}

/// Where the global optimum's gain over the best constant comes from. Every test episode
/// falls into the first of four classes that fits it:
/// 1. `deadlock_escapes`: the constant deadlocks (final distance to the goal above 0.5)
///    and the optimum does not;
/// 2. `optimum_infeasible`: the optimum's poles make the hard QP infeasible at some step,
///    so what the search found includes the fallback's slack steps;
/// 3. `constant_infeasible`: the constant's poles make it infeasible, the optimum's do
///    not;
/// 4. `other`.
///
/// The first two are gains that no smooth function of the environment is likely to
/// learn: which side of an obstacle to pass, or poles just past the edge of feasibility.
///
/// # Example
/// ```
/// use eval::methods::EpisodeEval;
/// use eval::report::{Headroom, Share};
/// let ep = |loss: f64, infeasible_steps: usize, final_distance: f64| EpisodeEval {
///     loss,
///     state_cost: loss,
///     slack_cost: 0.0,
///     infeasible_steps,
///     min_h: 1.0,
///     min_h_step: 0,
///     min_h_time: 0.0,
///     min_h_obstacle: 0,
///     filter_effort: 0.0,
///     final_distance,
///     p: vec![1.0, 1.0],
/// };
/// // (constant, optimum): a deadlock escaped, an infeasible optimum, a plain gain.
/// let c = [ep(9.0, 0, 0.8), ep(5.0, 0, 0.0), ep(3.0, 0, 0.0)];
/// let o = [ep(1.0, 0, 0.1), ep(4.0, 2, 0.0), ep(2.0, 0, 0.0)];
/// let h = Headroom::of(c.iter().zip(&o));
/// assert_eq!(h.gain, 10.0 / 3.0);
/// assert_eq!(h.deadlock_escapes, Share { episodes: 1, gain: 8.0 / 3.0 });
/// assert_eq!(h.optimum_infeasible, Share { episodes: 1, gain: 1.0 / 3.0 });
/// assert_eq!(h.other, Share { episodes: 1, gain: 1.0 / 3.0 });
/// ```
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Headroom {
    /// The mean of `L_constant - L_optimum` over the test episodes.
    pub gain: f64,
    /// The constant deadlocks, the optimum does not.
    pub deadlock_escapes: Share,
    /// The optimum's poles make the hard QP infeasible at some step.
    pub optimum_infeasible: Share,
    /// The constant's poles make the hard QP infeasible, the optimum's do not.
    pub constant_infeasible: Share,
    /// The remaining episodes.
    pub other: Share,
}

impl Headroom {
    /// The classes of `(constant, optimum)` results, one pair per test episode.
    pub fn of<'a>(
        pairs: impl IntoIterator<
            Item = (
                &'a crate::methods::EpisodeEval,
                &'a crate::methods::EpisodeEval,
            ),
        >,
    ) -> Self {
        let mut h = Self::default();
        let mut total = 0.0;
        let mut n = 0usize;
        for (c, o) in pairs {
            let d = c.loss - o.loss;
            total += d;
            n += 1;
            let class = if c.deadlocked() && !o.deadlocked() {
                &mut h.deadlock_escapes
            } else if o.infeasible_steps > 0 {
                &mut h.optimum_infeasible
            } else if c.infeasible_steps > 0 {
                &mut h.constant_infeasible
            } else {
                &mut h.other
            };
            class.episodes += 1;
            class.gain += d;
        }
        if n > 0 {
            let n = n as f64;
            h.gain = total / n;
            for s in [
                &mut h.deadlock_escapes,
                &mut h.optimum_infeasible,
                &mut h.constant_infeasible,
                &mut h.other,
            ] {
                s.gain /= n;
            }
        }
        h
    }
}

/// The [`Headroom`] of each scenario as a Markdown table (after a blank line).
pub fn headroom_markdown<'a>(scenarios: impl IntoIterator<Item = &'a ScenarioReport>) -> String {
    let mut out = String::from(
        "\nWhere the optimum's gain over the best constant comes from: each class's \
         contribution to the mean gain over all test episodes (an episode counts in the \
         first class that fits it; in brackets the class's episodes and its share of the \
         gain, rounded). In the two infeasible classes the hard QP falls back to the slack \
         QP at some step, with the optimum's poles (poles past the edge of feasibility) \
         or with the constant's.\n\n\
         | Scenario | optimum's gain | deadlocks the optimum escapes | the optimum's poles make the hard QP infeasible | the constant's make it infeasible | other episodes |\n\
         |---|---|---|---|---|---|\n",
    );
    for s in scenarios {
        let h = &s.headroom;
        let cell = |c: &Share| {
            let share = if h.gain == 0.0 {
                0.0
            } else {
                100.0 * c.gain / h.gain
            };
            format!("{:.3} ({}, {share:.0} %)", c.gain, c.episodes)
        };
        out.push_str(&format!(
            "| {} | {:.3} ({:.2} % of the constant) | {} | {} | {} | {} |\n",
            title(&s.name),
            h.gain,
            if s.constant.mean == 0.0 {
                0.0
            } else {
                100.0 * h.gain / s.constant.mean
            },
            cell(&h.deadlock_escapes),
            cell(&h.optimum_infeasible),
            cell(&h.constant_infeasible),
            cell(&h.other),
        ));
    }
    out
}

/// One scenario of Table I or of the benchmark.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScenarioReport {
    /// The scenario's name.
    pub name: String,
    /// Number of test experiments.
    pub experiments: usize,
    /// Number of subtasks.
    pub subtasks: usize,
    /// The learned alpha-net.
    pub ours: Stat,
    /// The best constant poles (trained on the training distribution).
    pub constant: Stat,
    /// Random valid poles.
    pub random: Stat,
    /// The global per-environment optimum (best found).
    pub optimal: Stat,
    /// The safety audit over every method's test episodes.
    pub safety: Safety,
    /// The audit per method.
    pub safety_by_method: PerMethod<Safety>,
    /// Episodes ending more than 0.5 from the goal, per method.
    pub deadlocks: PerMethod<usize>,
    /// Ours against each baseline, paired.
    pub paired: Vec<Paired>,
    /// The constant poles.
    pub constant_poles: Vec<f64>,
    /// The constant's final selection between Adam's end point and a grid of equal poles
    /// (`None` when turned off, or when the scenario reuses another scenario's constant,
    /// as Table I's multiple obstacles reuses the double integrator's).
    #[serde(default)]
    pub constant_selection: Option<crate::constant::Selection>,
    /// Mean rollouts per episode of the optimum's search.
    pub optimum_evaluations: f64,
    /// Largest pole Ours used on the test set.
    pub ours_p_max: f64,
    /// `dt` times it.
    pub dt_p_max: f64,
    /// Mean training loss of the last training iteration of the net used (`None` if the
    /// net was not trained in this run).
    pub final_train_loss: Option<f64>,
    /// Where the optimum's gain over the constant comes from.
    #[serde(default)]
    pub headroom: Headroom,
}

impl ScenarioReport {
    /// `100 (Ours - X) / X` for the mean losses.
    pub fn ours_vs(&self, x: &Stat) -> f64 {
        100.0 * (self.ours.mean - x.mean) / x.mean
    }

    /// The paired comparison against `baseline`.
    pub fn paired_with(&self, baseline: &str) -> Option<&Paired> {
        self.paired.iter().find(|p| p.baseline == baseline)
    }
}

/// `table1.json` (and the benchmark's `benchmark.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Table1 {
    /// One entry per scenario.
    pub scenarios: Vec<ScenarioReport>,
    /// Wall time of the whole run (the only field that differs between runs).
    pub wall_seconds: f64,
}

/// One acceptance check of a run, e.g. "Ours below Random".
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Check {
    /// What is checked.
    pub name: String,
    /// Whether it holds.
    pub passed: bool,
    /// The measured values.
    pub detail: String,
    /// Whether a failure fails the run (the optimum's consistency and safety) or is only
    /// reported (how Ours compares with the constant: a finding, not a requirement).
    pub required: bool,
}

impl Table1 {
    /// The checks: per scenario, the optimum no worse than Ours, and zero continuous-time
    /// violations over every method's test episodes; and how Ours compares with the
    /// constant (reported, not required).
    pub fn checks(&self) -> Vec<Check> {
        let mut out = Vec::new();
        for sc in &self.scenarios {
            out.push(Check {
                name: format!("{}: optimum no worse than Ours", sc.name),
                passed: sc.optimal.mean <= sc.ours.mean,
                detail: format!(
                    "{:.4} vs {:.4} (Ours {:+.2} % above)",
                    sc.optimal.mean,
                    sc.ours.mean,
                    sc.ours_vs(&sc.optimal)
                ),
                required: true,
            });
            out.push(Check {
                name: format!("{}: no continuous-time safety violation", sc.name),
                passed: sc.safety.violations == 0,
                detail: format!(
                    "{} violations over {} episodes x 4 methods, min h {:.3e}",
                    sc.safety.violations, sc.experiments, sc.safety.min_h
                ),
                required: true,
            });
            if let Some(p) = sc.paired_with("constant") {
                out.push(Check {
                    name: format!("{}: Ours below the best constant", sc.name),
                    passed: p.mean_diff < 0.0,
                    detail: format!(
                        "paired difference {:+.4} ± {:.4} ({:+.2} %), Ours wins {} of {}",
                        p.mean_diff, p.std_err, p.percent, p.wins, p.n
                    ),
                    required: false,
                });
            }
        }
        out
    }

    /// Whether any scenario has a continuous-time violation.
    pub fn has_violation(&self) -> bool {
        self.scenarios.iter().any(|s| s.safety.violations > 0)
    }
}

/// The checks as Markdown list lines (`- [x] name: detail`).
pub fn checks_markdown(checks: &[Check]) -> String {
    checks
        .iter()
        .map(|c| {
            format!(
                "- [{}] {}: {}\n",
                if c.passed { "x" } else { " " },
                c.name,
                c.detail
            )
        })
        .collect()
}

/// One variant of an ablation (`ablations.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct VariantReport {
    /// E.g. `fixed_obstacle_net` or `scale_3`.
    pub name: String,
    /// Scale applied to Ours' poles (ablation 2), if any.
    pub scale: Option<f64>,
    /// Test loss.
    pub loss: Stat,
    /// Ours against the variant, paired.
    pub paired: Paired,
    /// Safety audit.
    pub safety: Safety,
    /// Deadlocks.
    pub deadlocks: usize,
    /// Poles clamped to their validity bound (ablation 2).
    pub clamped_poles: usize,
    /// Episodes with at least one clamped pole.
    pub clamped_episodes: usize,
    /// Final training loss of the variant's own net (ablation 1).
    pub final_train_loss: Option<f64>,
}

/// `ablations.json`: both ablations on one scenario's test set (the quadruple
/// integrator).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AblationReport {
    /// The scenario.
    pub scenario: String,
    /// Test experiments.
    pub experiments: usize,
    /// Subtasks.
    pub subtasks: usize,
    /// Ours, for reference.
    pub ours: Stat,
    /// Ours' safety audit.
    pub ours_safety: Safety,
    /// Ablation 1: the net trained on one fixed obstacle.
    pub fixed_obstacle: VariantReport,
    /// Ablation 2: Ours' poles scaled.
    pub scaled: Vec<VariantReport>,
}

impl AblationReport {
    /// The ablations as Markdown.
    pub fn markdown(&self) -> String {
        let mut out = format!(
            "Ablations on the {} test set ({} experiments, {} subtasks; loss mean ± std of the subtask means, hard QP):\n\n",
            title(&self.scenario),
            self.experiments,
            self.subtasks
        );
        out.push_str("| Variant | loss | Ours - variant (paired, ± s.e.) | Ours wins | deadlocks | clamped poles (episodes) | min h | violations |\n");
        out.push_str("|---|---|---|---|---|---|---|---|\n");
        out.push_str(&format!(
            "| Ours | {} | - | - | - | - | {:.3e} | {} |\n",
            pm(&self.ours),
            self.ours_safety.min_h,
            self.ours_safety.violations
        ));
        for v in std::iter::once(&self.fixed_obstacle).chain(&self.scaled) {
            let label = match v.scale {
                Some(c) => format!("Ours' p x {c}"),
                None => "net trained on one fixed obstacle".to_owned(),
            };
            out.push_str(&format!(
                "| {label} | {} | {:+.4} ± {:.4} ({:+.2} %) | {} / {} | {} | {} ({}) | {:.3e} | {} |\n",
                pm(&v.loss),
                v.paired.mean_diff,
                v.paired.std_err,
                v.paired.percent,
                v.paired.wins,
                v.paired.n,
                v.deadlocks,
                v.clamped_poles,
                v.clamped_episodes,
                v.safety.min_h,
                v.safety.violations
            ));
        }
        out
    }
}

/// The paper's Table I (Random, Ours) for a scenario name.
pub fn paper_values(name: &str) -> Option<(Stat, Stat)> {
    let s = |mean, std| Stat { mean, std };
    match name {
        "double_integrator" => Some((s(26.8832, 0.7259), s(26.6774, 0.5998))),
        "quadruple_integrator" => Some((s(34.2979, 1.1136), s(32.2187, 0.8840))),
        "multiple_obstacles" => Some((s(62.2640, 2.2653), s(40.6258, 3.6791))),
        _ => None,
    }
}

fn pm(s: &Stat) -> String {
    format!("{:.4} ± {:.4}", s.mean, s.std)
}

/// A display title for a scenario name.
pub fn title(name: &str) -> String {
    match name {
        "double_integrator" => "Double Integrator".to_owned(),
        "quadruple_integrator" => "Quadruple Integrator".to_owned(),
        "multiple_obstacles" => "Multiple Obstacles".to_owned(),
        other => other.replace('_', " "),
    }
}

/// The constants' selections as a Markdown list (empty if no scenario has one).
pub fn selection_markdown<'a>(scenarios: impl IntoIterator<Item = &'a ScenarioReport>) -> String {
    let mut out = String::new();
    for s in scenarios {
        let Some(sel) = s.constant_selection.as_ref() else {
            continue;
        };
        if out.is_empty() {
            out.push_str("\nThe best constant: Adam's end point against a grid of equal poles on the first training batches:\n\n");
        }
        let verdict = if sel.chose_grid {
            "the grid value replaced Adam's end point"
        } else {
            "Adam's end point kept"
        };
        out.push_str(&format!(
            "- **{}**: {verdict} (mean slack-QP loss on {} training episodes: Adam's end point {:.3}, grid value {:.3}: {:.3}); constant c = {:?} (before the validity-bound clamp)\n",
            title(&s.name),
            sel.episodes,
            sel.adam_loss,
            sel.grid_value,
            sel.grid_loss,
            s.constant_poles
                .iter()
                .map(|v| (v * 1000.0).round() / 1000.0)
                .collect::<Vec<_>>()
        ));
    }
    out
}

impl Table1 {
    /// [`Table1::markdown_body`] followed by the wall time.
    pub fn markdown(&self) -> String {
        format!(
            "{}\nWall time: {:.1} s\n",
            self.markdown_body(),
            self.wall_seconds
        )
    }

    /// The loss table (with the paper's values where it has them), the paired comparisons,
    /// the deadlocks and the safety audit, as Markdown, with the checks (no wall time, so
    /// it is identical between runs).
    pub fn markdown_body(&self) -> String {
        let paper = self
            .scenarios
            .iter()
            .any(|s| paper_values(&s.name).is_some());
        let mut out = String::new();
        out.push_str("| Scenario | Random | Best constant | Ours | Global optimum | Ours vs constant (paired) | Ours vs optimum |");
        if paper {
            out.push_str(" Random (paper) | Ours (paper) |");
        }
        out.push('\n');
        out.push_str("|---|---|---|---|---|---|---|");
        if paper {
            out.push_str("---|---|");
        }
        out.push('\n');
        for sc in &self.scenarios {
            let vs_c = sc.paired_with("constant").map_or("-".to_owned(), |p| {
                format!(
                    "{:+.2} % ({:+.3} ± {:.3}, wins {}/{})",
                    p.percent, p.mean_diff, p.std_err, p.wins, p.n
                )
            });
            out.push_str(&format!(
                "| {} | {} | {} | **{}** | {} | {} | {:+.2} % |",
                title(&sc.name),
                pm(&sc.random),
                pm(&sc.constant),
                pm(&sc.ours),
                pm(&sc.optimal),
                vs_c,
                sc.ours_vs(&sc.optimal),
            ));
            if paper {
                match paper_values(&sc.name) {
                    Some((r, o)) => out.push_str(&format!(" {} | {} |", pm(&r), pm(&o))),
                    None => out.push_str(" - | - |"),
                }
            }
            out.push('\n');
        }
        out.push_str("\nLoss: mean ± std of the subtask means (");
        if let Some(sc) = self.scenarios.first() {
            out.push_str(&format!(
                "{} experiments in {} subtasks per scenario, ",
                sc.experiments, sc.subtasks
            ));
        }
        out.push_str("hard QP at test time).\n");
        out.push_str("\nPaired differences Ours - baseline over the same episodes (mean ± standard error; wins of Ours / of the baseline), deadlocks (final distance to the goal > 0.5) per method:\n\n");
        out.push_str("| Scenario | vs random | vs constant | vs optimum | deadlocks (Ours / constant / random / optimum) | constant poles | optimum rollouts per episode |\n");
        out.push_str("|---|---|---|---|---|---|---|\n");
        for sc in &self.scenarios {
            let cell = |b: &str| {
                sc.paired_with(b).map_or("-".to_owned(), |p| {
                    format!(
                        "{:+.3} ± {:.3} ({}/{})",
                        p.mean_diff, p.std_err, p.wins, p.losses
                    )
                })
            };
            let d = &sc.deadlocks;
            out.push_str(&format!(
                "| {} | {} | {} | {} | {} / {} / {} / {} | {:.2?} | {:.0} |\n",
                title(&sc.name),
                cell("random"),
                cell("constant"),
                cell("optimal"),
                d.ours,
                d.constant,
                d.random,
                d.optimal,
                sc.constant_poles,
                sc.optimum_evaluations,
            ));
        }
        out.push_str("\nSafety audit (continuous time: exact intersample minimum of h on integrator chains, sampled estimate otherwise; every test episode of every method):\n\n");
        out.push_str("| Scenario | min h (Ours / constant / random / optimum) | violations | infeasible hard-QP steps | largest pole of Ours (dt p) |\n");
        out.push_str("|---|---|---|---|---|\n");
        for sc in &self.scenarios {
            let s = &sc.safety_by_method;
            out.push_str(&format!(
                "| {} | {:.3e} / {:.3e} / {:.3e} / {:.3e} | {} / {} / {} / {} | {} / {} / {} / {} | {:.2} ({:.3}) |\n",
                title(&sc.name),
                s.ours.min_h,
                s.constant.min_h,
                s.random.min_h,
                s.optimal.min_h,
                s.ours.violations,
                s.constant.violations,
                s.random.violations,
                s.optimal.violations,
                s.ours.infeasible_steps,
                s.constant.infeasible_steps,
                s.random.infeasible_steps,
                s.optimal.infeasible_steps,
                sc.ours_p_max,
                sc.dt_p_max,
            ));
        }
        out.push_str(&headroom_markdown(&self.scenarios));
        out.push_str(&selection_markdown(&self.scenarios));
        out.push_str("\nChecks:\n\n");
        out.push_str(&checks_markdown(&self.checks()));
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::methods::EpisodeEval;

    fn ep(loss: f64, infeasible_steps: usize, final_distance: f64) -> EpisodeEval {
        EpisodeEval {
            loss,
            state_cost: loss,
            slack_cost: 0.0,
            infeasible_steps,
            min_h: 1.0,
            min_h_step: 0,
            min_h_time: 0.0,
            min_h_obstacle: 0,
            filter_effort: 0.0,
            final_distance,
            p: vec![1.0, 1.0],
        }
    }

    /// Every class, the precedence between them, and the edges of each test (a deadlock
    /// is a final distance strictly above 0.5; one infeasible step counts).
    #[test]
    fn headroom_classes_take_the_first_that_fits() {
        let pairs = [
            // Deadlock escaped, although the optimum is also infeasible.
            (ep(40.0, 0, 0.9), ep(8.0, 3, 0.2)),
            // Both deadlock: not an escape; the optimum is infeasible.
            (ep(30.0, 0, 0.9), ep(28.0, 1, 0.7)),
            // The constant is infeasible, the optimum not.
            (ep(20.0, 2, 0.0), ep(4.0, 0, 0.0)),
            // Final distance exactly 0.5 is no deadlock: other.
            (ep(6.0, 0, 0.5), ep(5.0, 0, 0.0)),
            // The optimum worse on an episode (a negative gain) stays in its class.
            (ep(3.0, 0, 0.0), ep(3.5, 0, 0.0)),
        ];
        let h = Headroom::of(pairs.iter().map(|(c, o)| (c, o)));
        let n = 5.0;
        assert_eq!(h.gain, (32.0 + 2.0 + 16.0 + 1.0 - 0.5) / n);
        assert_eq!(
            h.deadlock_escapes,
            Share {
                episodes: 1,
                gain: 32.0 / n
            }
        );
        assert_eq!(
            h.optimum_infeasible,
            Share {
                episodes: 1,
                gain: 2.0 / n
            }
        );
        assert_eq!(
            h.constant_infeasible,
            Share {
                episodes: 1,
                gain: 16.0 / n
            }
        );
        assert_eq!(
            h.other,
            Share {
                episodes: 2,
                gain: 0.5 / n
            }
        );
        assert_eq!(Headroom::of(std::iter::empty()), Headroom::default());
    }

    #[test]
    fn headroom_markdown_gives_gain_percent_and_shares() {
        let c = [ep(10.0, 0, 0.9), ep(10.0, 0, 0.0)];
        let o = [ep(4.0, 0, 0.0), ep(8.0, 0, 0.0)];
        let report = ScenarioReport {
            name: "two_obstacles".to_owned(),
            experiments: 2,
            subtasks: 1,
            ours: Stat {
                mean: 9.0,
                std: 0.0,
            },
            constant: Stat {
                mean: 10.0,
                std: 0.0,
            },
            random: Stat {
                mean: 12.0,
                std: 0.0,
            },
            optimal: Stat {
                mean: 6.0,
                std: 0.0,
            },
            safety: Safety {
                min_h: 1.0,
                violations: 0,
                infeasible_steps: 0,
            },
            safety_by_method: PerMethod {
                ours: Safety {
                    min_h: 1.0,
                    violations: 0,
                    infeasible_steps: 0,
                },
                constant: Safety {
                    min_h: 1.0,
                    violations: 0,
                    infeasible_steps: 0,
                },
                random: Safety {
                    min_h: 1.0,
                    violations: 0,
                    infeasible_steps: 0,
                },
                optimal: Safety {
                    min_h: 1.0,
                    violations: 0,
                    infeasible_steps: 0,
                },
            },
            deadlocks: PerMethod {
                ours: 0,
                constant: 1,
                random: 0,
                optimal: 0,
            },
            paired: Vec::new(),
            constant_poles: vec![1.0, 1.0],
            constant_selection: None,
            optimum_evaluations: 1.0,
            ours_p_max: 1.0,
            dt_p_max: 0.02,
            final_train_loss: None,
            headroom: Headroom::of(c.iter().zip(&o)),
        };
        let md = headroom_markdown([&report]);
        assert!(
            md.ends_with(
                "| two obstacles | 4.000 (40.00 % of the constant) | 3.000 (1, 75 %) | 0.000 (0, 0 %) | 0.000 (0, 0 %) | 1.000 (1, 25 %) |\n"
            ),
            "{md}"
        );
    }
}
