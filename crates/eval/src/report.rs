//! Table I reports: `table1.json` (the schema of DESIGN 5) and `table1.md` (our table
//! beside the paper's numbers).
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

/// The continuous-time safety audit of one scenario's test episodes ("Ours").
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Safety {
    /// Smallest `h` over continuous time, over every episode and obstacle.
    pub min_h: f64,
    /// Episodes whose continuous-time minimum of `h` is below zero.
    pub violations: usize,
    /// Steps where the hard QP was infeasible and the slack QP was used instead.
    pub infeasible_steps: usize,
}

/// One row of Table I.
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
    /// Mean training loss of the last training iteration.
    pub final_train_loss: f64,
    /// Seconds spent on this scenario (training included).
    pub seconds: f64,
}

/// `table1.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Table1 {
    /// One entry per scenario.
    pub scenarios: Vec<ScenarioReport>,
    /// Wall time of the whole run.
    pub wall_seconds: f64,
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
    /// Our table beside the paper's, as Markdown.
    pub fn markdown(&self) -> String {
        let mut out = String::new();
        out.push_str("| Scenario | Random (ours) | Ours | Per-env. optimum | Ours vs Random | Random (paper) | Ours (paper) | Paper gap |\n");
        out.push_str("|---|---|---|---|---|---|---|---|\n");
        for sc in &self.scenarios {
            let gap = 100.0 * (sc.ours.mean - sc.random.mean) / sc.random.mean;
            let (pr, po) = paper_values(&sc.name)
                .map(|(r, o)| (pm(&r), pm(&o), 100.0 * (o.mean - r.mean) / r.mean))
                .map(|(r, o, g)| (format!("{r} | {o}"), format!("{g:+.1} %")))
                .unwrap_or_else(|| ("- | -".to_owned(), "-".to_owned()));
            out.push_str(&format!(
                "| {} | {} | **{}** | {} | {gap:+.1} % | {pr} | {po} |\n",
                title(&sc.name),
                pm(&sc.random),
                pm(&sc.ours),
                pm(&sc.optimal),
            ));
        }
        out.push_str("\nSafety audit (continuous time, exact intersample minimum of h):\n\n");
        out.push_str("| Scenario | experiments | min h (Ours) | violations (Ours / Random / Optimum) | infeasible hard-QP steps (Ours) |\n");
        out.push_str("|---|---|---|---|---|\n");
        for sc in &self.scenarios {
            out.push_str(&format!(
                "| {} | {} | {:.3e} | {} / {} / {} | {} |\n",
                title(&sc.name),
                sc.experiments,
                sc.safety.min_h,
                sc.safety.violations,
                sc.safety_random.violations,
                sc.safety_optimal.violations,
                sc.safety.infeasible_steps,
            ));
        }
        out.push_str(&format!("\nWall time: {:.1} s\n", self.wall_seconds));
        out
    }
}
