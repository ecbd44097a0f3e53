//! The reports: `table1.json` (the schema of DESIGN 5 plus extra fields), `table1.md` (our
//! table beside the paper's numbers, with the safety audit), `ablations.json` /
//! `ablations.md`, and the acceptance checks of a run.
//!
//! Statistics follow the paper's protocol: the experiments are split into consecutive
//! subtasks of equal size, and a column reports the mean and the standard deviation of the
//! subtask means. The standard deviation is the sample one (divisor `k - 1` for `k`
//! subtasks); the paper does not say which it used.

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

/// The continuous-time safety audit of one method on one scenario's test episodes.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Safety {
    /// Smallest `h` over continuous time, over every episode and obstacle.
    pub min_h: f64,
    /// Episodes whose continuous-time minimum of `h` is below zero.
    pub violations: usize,
    /// Steps where the hard QP was infeasible and the slack QP was used instead.
    pub infeasible_steps: usize,
}

/// One row of Table I (`table1.json`'s `scenarios[]`, DESIGN 5, plus extra fields).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScenarioReport {
    /// `double_integrator`, `quadruple_integrator` or `multiple_obstacles`.
    pub name: String,
    /// Number of test experiments.
    pub experiments: usize,
    /// Number of subtasks.
    pub subtasks: usize,
    /// The learned alpha-net.
    pub ours: Stat,
    /// Random valid `K_alpha`.
    pub random: Stat,
    /// Per-environment optimum of `p`.
    pub optimal: Stat,
    /// Safety audit of "Ours".
    pub safety: Safety,
    /// Safety audit of the random baseline.
    pub safety_random: Safety,
    /// Safety audit of the per-environment optimum.
    pub safety_optimal: Safety,
    /// Episodes where the optimum strictly improved on Ours.
    pub optimum_improved: usize,
    /// Episodes where Ours' loss is below Random's.
    pub ours_wins_over_random: usize,
    /// Largest pole Ours used on the test set.
    pub ours_p_max: f64,
    /// `dt` times it (the discrete-time stability margin of the filter, DESIGN 3).
    pub dt_p_max: f64,
    /// Mean training loss of the last training iteration of the net used (`None` if the
    /// net was not trained in this run).
    pub final_train_loss: Option<f64>,
}

impl ScenarioReport {
    /// `100 (Ours - Random) / Random`: negative when Ours is better.
    pub fn ours_vs_random_percent(&self) -> f64 {
        100.0 * (self.ours.mean - self.random.mean) / self.random.mean
    }

    /// `100 (Ours - Optimal) / Optimal`: how far Ours is above the optimum.
    pub fn ours_vs_optimal_percent(&self) -> f64 {
        100.0 * (self.ours.mean - self.optimal.mean) / self.optimal.mean
    }

    /// Continuous-time violations of all three methods.
    pub fn total_violations(&self) -> usize {
        self.safety.violations + self.safety_random.violations + self.safety_optimal.violations
    }
}

/// `table1.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Table1 {
    /// One entry per scenario.
    pub scenarios: Vec<ScenarioReport>,
    /// Wall time of the whole run (the only field that differs between runs).
    pub wall_seconds: f64,
}

/// One acceptance check of a reproduction (issue 5), e.g. "Ours below Random".
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Check {
    /// What is checked.
    pub name: String,
    /// Whether it holds.
    pub passed: bool,
    /// The measured values.
    pub detail: String,
}

impl Table1 {
    /// The acceptance checks: per scenario, Ours below Random, the optimum no worse than
    /// Ours, and zero continuous-time violations over every method's test episodes.
    pub fn checks(&self) -> Vec<Check> {
        let mut out = Vec::new();
        for sc in &self.scenarios {
            out.push(Check {
                name: format!("{}: Ours below Random", sc.name),
                passed: sc.ours.mean < sc.random.mean,
                detail: format!(
                    "{:.4} vs {:.4} ({:+.1} %)",
                    sc.ours.mean,
                    sc.random.mean,
                    sc.ours_vs_random_percent()
                ),
            });
            out.push(Check {
                name: format!("{}: optimum no worse than Ours", sc.name),
                passed: sc.optimal.mean <= sc.ours.mean,
                detail: format!(
                    "{:.4} vs {:.4} (Ours {:+.2} % above)",
                    sc.optimal.mean,
                    sc.ours.mean,
                    sc.ours_vs_optimal_percent()
                ),
            });
            out.push(Check {
                name: format!("{}: no continuous-time safety violation", sc.name),
                passed: sc.total_violations() == 0,
                detail: format!(
                    "{} violations over {} episodes x 3 methods, min h {:.3e}",
                    sc.total_violations(),
                    sc.experiments,
                    sc.safety
                        .min_h
                        .min(sc.safety_random.min_h)
                        .min(sc.safety_optimal.min_h)
                ),
            });
        }
        out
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
    /// `100 (variant - Ours) / Ours`.
    pub vs_ours_percent: f64,
    /// Episodes where the variant's loss is below Ours'.
    pub better_than_ours: usize,
    /// Safety audit.
    pub safety: Safety,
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
        out.push_str("| Variant | loss | vs Ours | episodes better than Ours | clamped poles (episodes) | min h | violations |\n");
        out.push_str("|---|---|---|---|---|---|---|\n");
        out.push_str(&format!(
            "| Ours | {} | - | - | - | {:.3e} | {} |\n",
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
                "| {label} | {} | {:+.1} % | {} / {} | {} ({}) | {:.3e} | {} |\n",
                pm(&v.loss),
                v.vs_ours_percent,
                v.better_than_ours,
                self.experiments,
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

fn title(name: &str) -> &str {
    match name {
        "double_integrator" => "Double Integrator",
        "quadruple_integrator" => "Quadruple Integrator",
        "multiple_obstacles" => "Multiple Obstacles",
        other => other,
    }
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

    /// Our table beside the paper's, as Markdown, with the safety audit of every method
    /// and the acceptance checks (no wall time, so it is identical between runs).
    pub fn markdown_body(&self) -> String {
        let mut out = String::new();
        out.push_str("| Scenario | Random (ours) | Ours | Per-env. optimum | Ours vs Random | Ours vs optimum | Random (paper) | Ours (paper) | Paper gap |\n");
        out.push_str("|---|---|---|---|---|---|---|---|---|\n");
        for sc in &self.scenarios {
            let (pr, po) = paper_values(&sc.name)
                .map(|(r, o)| (pm(&r), pm(&o), 100.0 * (o.mean - r.mean) / r.mean))
                .map(|(r, o, g)| (format!("{r} | {o}"), format!("{g:+.1} %")))
                .unwrap_or_else(|| ("- | -".to_owned(), "-".to_owned()));
            out.push_str(&format!(
                "| {} | {} | **{}** | {} | {:+.1} % | {:+.2} % | {pr} | {po} |\n",
                title(&sc.name),
                pm(&sc.random),
                pm(&sc.ours),
                pm(&sc.optimal),
                sc.ours_vs_random_percent(),
                sc.ours_vs_optimal_percent(),
            ));
        }
        out.push_str("\nLoss: mean ± std of the subtask means (");
        if let Some(sc) = self.scenarios.first() {
            out.push_str(&format!(
                "{} experiments in {} subtasks per scenario, ",
                sc.experiments, sc.subtasks
            ));
        }
        out.push_str("hard QP at test time). The paper's hyperparameters are unpublished: compare the relative gaps, not the absolute losses.\n");
        out.push_str("\nSafety audit (continuous time, exact intersample minimum of h, every test episode of every method):\n\n");
        out.push_str("| Scenario | experiments | min h (Ours / Random / Optimum) | violations (Ours / Random / Optimum) | infeasible hard-QP steps (Ours / Random / Optimum) | largest pole of Ours (dt p) |\n");
        out.push_str("|---|---|---|---|---|---|\n");
        for sc in &self.scenarios {
            out.push_str(&format!(
                "| {} | {} | {:.3e} / {:.3e} / {:.3e} | {} / {} / {} | {} / {} / {} | {:.2} ({:.3}) |\n",
                title(&sc.name),
                sc.experiments,
                sc.safety.min_h,
                sc.safety_random.min_h,
                sc.safety_optimal.min_h,
                sc.safety.violations,
                sc.safety_random.violations,
                sc.safety_optimal.violations,
                sc.safety.infeasible_steps,
                sc.safety_random.infeasible_steps,
                sc.safety_optimal.infeasible_steps,
                sc.ours_p_max,
                sc.dt_p_max,
            ));
        }
        out.push_str("\nAcceptance checks:\n\n");
        out.push_str(&checks_markdown(&self.checks()));
        out
    }
}
