//! Gradient check of the whole BPTT pipeline: the analytic `dL/dtheta` (alpha-net, head,
//! rollout, QP adjoint, system adjoint) against central finite differences of the episode
//! loss along random unit directions in parameter space, on several sampled episodes.
//!
//! The episodes come from the configuration's own distributions (so moving starts, limits
//! and nonlinear systems are checked wherever a config has them).
//!
//! Acceptance of one direction, with analytic `a = dL/dtheta . v` and finite difference
//! `f = (L(theta + h v) - L(theta - h v)) / 2h`:
//!
//! `|a - f| <= atol + rtol * max(|a|, |f|)`.
//!
//! The relative part `rtol` (default `1e-5`) is the accuracy expected of BPTT against a
//! central difference (truncation error `O(h^2)`). The absolute floor `atol` (default `5e-8`)
//! covers the rounding of the finite difference itself, about `eps_mach |L| / h`, which
//! does not shrink with the derivative: without it a direction whose derivative is about
//! `1e-12` in both forms would fail on relative error alone (measured on the moving starts:
//! the rounding difference is `2e-8` at the default step `h = 1e-5`).

use rand::RngExt;
use rand_distr::{Distribution, StandardNormal};

use crate::config::Config;
use crate::problem::problem;
use crate::rollout::QpKind;
use crate::sampler::{Stream, episode_rng, sample_episodes};
use crate::train::{TrainState, episode_loss_grad};
use crate::{Error, Result};

/// Settings of [`gradcheck`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GradcheckOptions {
    /// Episodes to check.
    pub episodes: usize,
    /// Random directions per episode.
    pub directions: usize,
    /// Finite-difference step along the unit direction.
    pub step: f64,
    /// Seed of the episodes and directions.
    pub seed: u64,
    /// Which QP the rollout uses.
    pub kind: QpKind,
    /// Relative tolerance `rtol` of the acceptance test (module docs); finite, `>= 0`.
    pub rtol: f64,
    /// Absolute floor `atol` of the acceptance test (module docs); finite, `>= 0`.
    pub atol: f64,
}

impl Default for GradcheckOptions {
    fn default() -> Self {
        Self {
            episodes: 4,
            directions: 3,
            step: 1e-5,
            seed: 7,
            kind: QpKind::Slack,
            rtol: 1e-5,
            atol: 5e-8,
        }
    }
}

/// One checked direction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DirectionCheck {
    /// Episode index.
    pub episode: usize,
    /// `dL/dtheta . v` from BPTT.
    pub analytic: f64,
    /// `(L(theta + h v) - L(theta - h v)) / 2h`.
    pub finite_difference: f64,
    /// `|analytic - fd| / max(|analytic|, |fd|, 1e-8)`, for reporting.
    pub relative_error: f64,
    /// Whether the direction passes `|a - f| <= atol + rtol * max(|a|, |f|)` ([`agrees`]).
    pub passed: bool,
}

/// The acceptance test `|a - f| <= atol + rtol * max(|a|, |f|)` of an analytic derivative
/// `a` against a finite difference `f` (false if either is NaN).
///
/// # Example
/// ```
/// use trainer::gradcheck::agrees;
/// // Both about 1e-12: far apart relatively, within the absolute floor.
/// assert!(agrees(1e-12, 3e-12, 1e-5, 5e-8));
/// assert!(!agrees(1e-12, 3e-12, 1e-5, 0.0));
/// // The floor does not hide a real error.
/// assert!(!agrees(1.0, 1.0 + 1e-4, 1e-5, 5e-8));
/// ```
pub fn agrees(analytic: f64, finite_difference: f64, rtol: f64, atol: f64) -> bool {
    let scale = analytic.abs().max(finite_difference.abs());
    (analytic - finite_difference).abs() <= atol + rtol * scale
}

/// Checks the BPTT gradient of `state`'s network under `cfg`. Returns every direction's
/// result, each with its verdict under `opts.rtol` and `opts.atol`.
///
/// # Errors
/// [`Error::Config`] naming `rtol` or `atol` unless it is finite and `>= 0`; those of the
/// sampler, the rollout and the net.
pub fn gradcheck(
    cfg: &Config,
    state: &TrainState,
    opts: &GradcheckOptions,
) -> Result<Vec<DirectionCheck>> {
    for (field, v) in [("rtol", opts.rtol), ("atol", opts.atol)] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(Error::Config {
                field: format!("gradcheck.{field}"),
                value: v.to_string(),
                reason: "must be finite and non-negative".to_owned(),
            });
        }
    }
    state.check_fits(cfg)?;
    let problem = problem(cfg)?;
    let episodes = sample_episodes(cfg, opts.seed, Stream::Other(1), opts.episodes)?;
    let m = cfg.env().obstacles.len();
    let mut ws: Vec<_> = (0..m).map(|_| state.net.workspace()).collect();
    let np = state.net.num_params();
    let mut rng = episode_rng(opts.seed, Stream::Other(2), 0);
    let mut out = Vec::new();
    let mut net = state.net.clone();
    for (i, ep) in episodes.iter().enumerate() {
        let mut grad = vec![0.0; np];
        episode_loss_grad(
            &*problem,
            &state.net,
            ep,
            opts.kind,
            &mut ws,
            Some(&mut grad),
        )?;
        for _ in 0..opts.directions {
            let mut v: Vec<f64> = (0..np).map(|_| StandardNormal.sample(&mut rng)).collect();
            // Mix in a sparse component so single large-gradient weights are exercised too.
            let k = rng.random_range(0..np);
            v[k] += 10.0;
            let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
            v.iter_mut().for_each(|x| *x /= norm);
            let analytic: f64 = grad.iter().zip(&v).map(|(g, d)| g * d).sum();
            let mut loss_at = |sign: f64| -> Result<f64> {
                for ((p, p0), d) in net.params_mut().iter_mut().zip(state.net.params()).zip(&v) {
                    *p = p0 + sign * opts.step * d;
                }
                Ok(episode_loss_grad(&*problem, &net, ep, opts.kind, &mut ws, None)?.loss)
            };
            let fd = (loss_at(1.0)? - loss_at(-1.0)?) / (2.0 * opts.step);
            let rel = (analytic - fd).abs() / analytic.abs().max(fd.abs()).max(1e-8);
            out.push(DirectionCheck {
                episode: i,
                analytic,
                finite_difference: fd,
                relative_error: rel,
                passed: agrees(analytic, fd, opts.rtol, opts.atol),
            });
        }
    }
    Ok(out)
}
