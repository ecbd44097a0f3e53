//! The paper's two ablations, on the quadruple integrator's test set:
//!
//! 1. **Fixed obstacle**: an alpha-net trained on ONE obstacle (the obstacle distribution
//!    with zero standard deviations, i.e. every training episode has the obstacle at the
//!    distribution's means) and tested on the novel obstacles of the test set, against
//!    Ours (trained on the full distribution).
//! 2. **Scaled poles**: Ours' learned `p` multiplied by each scale (3.0 and 0.5 by default);
//!    a scaled pole below its validity bound is clamped to it, sequentially
//!    ([`crate::methods::scaled_poles`]), and the clamps are counted.

use alphanet::{AlphaNet, HeadTape};
use trainer::problem::problem;

use crate::Result;
use crate::methods::{EpisodeEval, ours_poles, run_episode, scaled_poles};
use crate::progress::{Reporter, StageKind};
use crate::protocol::{ScenarioEval, par_map_chunked, safety_of};
use crate::report::{AblationReport, Paired, Stat, VariantReport};

/// The config of ablation 1: every obstacle distribution collapsed to its means
/// (`center_std = l_std = theta_std = radius_std = offset_std = 0`), everything else as in
/// `cfg`.
///
/// # Example
/// ```
/// let cfg = trainer::Config::from_toml_str("[system]\norder = 4\n")?;
/// let fixed = eval::ablation::fixed_obstacle_config(&cfg)?;
/// assert_eq!(fixed.env().obstacles[0].center_std, 0.0);
/// # Ok::<(), eval::Error>(())
/// ```
pub fn fixed_obstacle_config(cfg: &trainer::Config) -> Result<trainer::Config> {
    Ok(cfg.with(|raw| {
        for o in &mut raw.env.obstacles {
            o.center_std = 0.0;
            o.l_std = 0.0;
            o.theta_std = 0.0;
            o.radius_std = 0.0;
            o.offset_std = 0.0;
        }
    })?)
}

/// Per-episode results of the ablations (for figures).
#[derive(Clone, Debug, PartialEq)]
pub struct AblationRuns {
    /// Ablation 1: the fixed-obstacle net on every test episode.
    pub fixed_obstacle: Vec<EpisodeEval>,
    /// Ablation 2: `(scale, per-episode results, clamps per episode)`.
    pub scaled: Vec<(f64, Vec<EpisodeEval>, Vec<usize>)>,
}

fn variant(
    name: String,
    scale: Option<f64>,
    evals: &[EpisodeEval],
    clamps: &[usize],
    base: &ScenarioEval,
    final_train_loss: Option<f64>,
) -> VariantReport {
    let k = base.report.subtasks;
    let losses: Vec<f64> = evals.iter().map(|e| e.loss).collect();
    let loss = Stat::of_subtasks(&losses, k);
    let ours: Vec<f64> = base.records.iter().map(|r| r.ours.loss).collect();
    VariantReport {
        paired: Paired::of(&name, &ours, &losses),
        name,
        scale,
        loss,
        safety: safety_of(&evals.iter().collect::<Vec<_>>()),
        deadlocks: evals.iter().filter(|e| e.deadlocked()).count(),
        clamped_poles: clamps.iter().sum(),
        clamped_episodes: clamps.iter().filter(|&&c| c > 0).count(),
        final_train_loss,
    }
}

/// Runs both ablations against `base` (the evaluation of Ours on `cfg`'s test set), given
/// the fixed-obstacle net (trained by the caller on [`fixed_obstacle_config`]).
pub(crate) fn run_ablations(
    cfg: &trainer::Config,
    base: &ScenarioEval,
    fixed_net: &AlphaNet,
    fixed_final_loss: Option<f64>,
    scales: &[f64],
    reporter: &mut Reporter<'_>,
) -> Result<(AblationReport, AblationRuns)> {
    let problem = problem(cfg)?;
    let problem = &*problem;
    let m = base.episodes.first().map_or(1, |e| e.envs.len());
    let n = base.episodes.len();
    reporter.start(
        StageKind::Ablation,
        format!("ablations {}", base.report.name),
        n * (1 + scales.len()),
    );
    let fixed = par_map_chunked(
        &base.episodes,
        reporter,
        || {
            Ok((
                (0..m).map(|_| fixed_net.workspace()).collect::<Vec<_>>(),
                problem.rollout()?,
            ))
        },
        |(ws, rollout), _, ep| {
            let p = ours_poles(problem, fixed_net, ep, ws)?;
            run_episode(problem, &mut **rollout, ep, &p)
        },
    )?;
    let mut scaled = Vec::with_capacity(scales.len());
    for &c in scales {
        let runs: Vec<(EpisodeEval, usize)> = par_map_chunked(
            &base.records,
            reporter,
            || Ok((problem.rollout()?, HeadTape::new(cfg.order())?)),
            |(rollout, tape), i, rec| {
                let (p, clamped) = scaled_poles(problem, &base.episodes[i], &rec.ours.p, c, tape)?;
                Ok((
                    run_episode(problem, &mut **rollout, &base.episodes[i], &p)?,
                    clamped,
                ))
            },
        )?;
        let (evals, clamps): (Vec<EpisodeEval>, Vec<usize>) = runs.into_iter().unzip();
        scaled.push((c, evals, clamps));
    }
    reporter.finish();
    let report = AblationReport {
        scenario: base.report.name.clone(),
        experiments: base.report.experiments,
        subtasks: base.report.subtasks,
        ours: base.report.ours,
        ours_safety: base.report.safety_by_method.ours,
        fixed_obstacle: variant(
            "fixed_obstacle_net".to_owned(),
            None,
            &fixed,
            &[],
            base,
            fixed_final_loss,
        ),
        scaled: scaled
            .iter()
            .map(|(c, e, k)| variant(format!("scale_{c}"), Some(*c), e, k, base, None))
            .collect(),
    };
    Ok((
        report,
        AblationRuns {
            fixed_obstacle: fixed,
            scaled,
        },
    ))
}
