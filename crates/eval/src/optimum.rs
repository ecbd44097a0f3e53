//! The global per-environment optimum: the poles optimised directly for one test episode
//! `(e, x_0)` on the test objective (hard QP), with separate poles per obstacle, by a
//! search that escapes local basins.
//!
//! The loss is not convex in the poles: with an obstacle across the straight path, large
//! poles let the robot run up to the boundary and stall there (a deadlock basin), small
//! ones slide around it early; local gradients do not see across that basin boundary. So
//! the search has two stages:
//!
//! 1. **Grid.** Every obstacle gets candidate poles `v rho^(i / (r - 1))`, `i = 0..r`, for
//!    `v` on a log-spaced grid (`grid_points` values from `grid_min` to `grid_max`) and
//!    `rho` in `ratios` (equal poles for `rho = 1`, which only reach critically damped
//!    gains; one fast and one slow pole otherwise), clamped to the validity bounds by the
//!    alpha-net's head (`p_i = max(o_i, b_i)`). With `m` obstacles all `candidates^m`
//!    combinations are evaluated when that is at most `max_combinations`; otherwise one
//!    candidate for all obstacles is picked first, then `sweeps` coordinate sweeps try
//!    every candidate for each obstacle in turn with the others fixed.
//! 2. **Local refinement.** From the `refine_starts` best distinct grid points, Ours' poles
//!    and the best constant poles, Adam on `z` with `p_i = b_i(x_0, p_1..p_{i-1}) +
//!    softplus(z_i)` (every iterate valid), the gradient through the bounds swept in
//!    reverse (`g_i = dL/dp_i + sum_{k > i} g_k db_k/dp_i`, `dL/dz_i = g_i sigmoid(z_i)`,
//!    [`ecbf::validity_bound_vjp`]), up to `iterations` steps, a start stopping early after
//!    `patience` steps without a relative improvement of `tolerance`. Each start is spread
//!    slightly off equal poles first ([`ASYMMETRY`]): `K_alpha` is symmetric in the poles,
//!    so the gradient at equal poles never leaves the diagonal.
//!
//! Every evaluated loss competes, Ours' and the constant's included, so the result is never
//! worse than either; the number of rollouts is reported (`evaluations`). It is the best
//! found, an upper bound on the true optimum.

use alphanet::{Adam, AdamConfig, HeadTape};
use serde::{Deserialize, Serialize};
use trainer::problem::{DynRollout, Problem};
use trainer::rollout::QpKind;
use trainer::sampler::Episode;

use crate::Result;
use crate::methods::{EpisodeEval, clamp_to_bounds, run_episode};

/// Smallest initial offset `p_i - b_i` of a refinement start (so that `z` is finite).
pub const MIN_OFFSET: f64 = 1e-3;

/// Relative spread of a refinement start's poles around the start (`p_i (1 + ASYMMETRY t_i)`,
/// `t_i` from `-1/2` to `1/2`): `K_alpha` is symmetric in the poles, so from equal poles the
/// gradient never leaves the diagonal.
pub const ASYMMETRY: f64 = 0.2;

/// Settings of the global search (`[optimum]` of the protocol configs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OptimumConfig {
    /// Smallest grid value.
    pub grid_min: f64,
    /// Largest grid value.
    pub grid_max: f64,
    /// Number of log-spaced grid values (at least 1).
    pub grid_points: usize,
    /// Largest number of grid combinations evaluated over all obstacles before the
    /// coordinate search is used instead.
    pub max_combinations: usize,
    /// Ratios `rho` of the slowest to the fastest pole of one obstacle's candidates.
    pub ratios: Vec<f64>,
    /// Coordinate sweeps over the obstacles (each over every candidate, the others fixed)
    /// when the full product is too large.
    pub sweeps: usize,
    /// Number of best distinct grid points refined (besides Ours and the constant).
    pub refine_starts: usize,
    /// Adam steps per refinement start.
    pub iterations: usize,
    /// Adam learning rate on `z`.
    pub step_size: f64,
    /// Stop a start after this many steps without a relative improvement of `tolerance`
    /// (0: never stop early).
    pub patience: usize,
    /// Relative improvement that resets the patience counter.
    pub tolerance: f64,
}

impl Default for OptimumConfig {
    fn default() -> Self {
        Self {
            grid_min: 0.5,
            grid_max: 200.0,
            grid_points: 8,
            max_combinations: 1100,
            ratios: vec![1.0, 0.2, 0.05, 0.02],
            sweeps: 2,
            refine_starts: 3,
            iterations: 30,
            step_size: 0.3,
            patience: 6,
            tolerance: 1e-4,
        }
    }
}

impl OptimumConfig {
    /// The grid values.
    pub fn grid(&self) -> Vec<f64> {
        log_grid(self.grid_min, self.grid_max, self.grid_points)
    }

    /// The per-obstacle candidates for `r` poles: for every grid value `v` and ratio
    /// `rho`, the poles `v rho^(i / (r - 1))`, `i = 0..r` (equal poles for `rho = 1`; one
    /// obstacle's fast and slow poles otherwise).
    pub fn candidates(&self, r: usize) -> Vec<Vec<f64>> {
        let ratios: &[f64] = if r > 1 { &self.ratios } else { &[1.0] };
        let mut out = Vec::new();
        for &rho in ratios {
            for v in self.grid() {
                out.push(
                    (0..r)
                        .map(|i| {
                            v * rho.powf(if r > 1 {
                                i as f64 / (r - 1) as f64
                            } else {
                                0.0
                            })
                        })
                        .collect(),
                );
            }
        }
        out
    }
}

/// `k` log-spaced values from `lo` to `hi` (`lo` alone for `k = 1`).
pub fn log_grid(lo: f64, hi: f64, k: usize) -> Vec<f64> {
    if k <= 1 {
        return vec![lo];
    }
    let (a, b) = (lo.ln(), hi.ln());
    (0..k)
        .map(|i| (a + (b - a) * i as f64 / (k - 1) as f64).exp())
        .collect()
}

fn softplus(z: f64) -> f64 {
    z.max(0.0) + (-z.abs()).exp().ln_1p()
}

fn sigmoid(z: f64) -> f64 {
    1.0 / (1.0 + (-z).exp())
}

/// `softplus^-1(y) = ln(e^y - 1)`, for `y > 0`.
fn softplus_inv(y: f64) -> f64 {
    if y > 30.0 {
        y + (-(-y).exp()).ln_1p()
    } else {
        y.exp_m1().ln()
    }
}

/// Per-obstacle `eta0` at `x_0` and the reparameterisation `z <-> p`.
pub(crate) struct Param {
    r: usize,
    eps: f64,
    /// The pole cap (`+inf`: none). With a cap, `p_i = b_i + (cap - b_i) sigmoid(z_i)`.
    cap: f64,
    /// `eta0` of each obstacle, `m x r`.
    eta0: Vec<f64>,
}

impl Param {
    pub(crate) fn new(problem: &dyn Problem, episode: &Episode) -> Result<Self> {
        let cfg = problem.config();
        let r = cfg.order();
        let mut eta0 = Vec::with_capacity(episode.envs.len() * r);
        for (j, e) in episode.envs.iter().enumerate() {
            eta0.extend_from_slice(&problem.eta0(j, e, &episode.x0)?);
        }
        Ok(Self {
            r,
            eps: cfg.ecbf().eps,
            cap: cfg.pole_cap(),
            eta0,
        })
    }

    /// `p` from `z`.
    pub(crate) fn decode(&self, z: &[f64], p: &mut [f64]) -> Result<()> {
        let r = self.r;
        for (j, eta0) in self.eta0.chunks_exact(r).enumerate() {
            let (zj, pj) = (&z[j * r..(j + 1) * r], &mut p[j * r..(j + 1) * r]);
            for i in 1..=r {
                let b = ecbf::validity_bound(i, eta0, &pj[..i - 1], self.eps)?;
                pj[i - 1] = if self.cap.is_finite() {
                    b + (self.cap - b).max(0.0) * sigmoid(zj[i - 1])
                } else {
                    b + softplus(zj[i - 1])
                };
            }
        }
        Ok(())
    }

    /// `z` of a valid `p` (offsets lifted to at least [`MIN_OFFSET`]).
    pub(crate) fn encode(&self, p: &[f64], z: &mut [f64]) -> Result<()> {
        let r = self.r;
        for (j, eta0) in self.eta0.chunks_exact(r).enumerate() {
            let (pj, zj) = (&p[j * r..(j + 1) * r], &mut z[j * r..(j + 1) * r]);
            for i in 1..=r {
                let b = ecbf::validity_bound(i, eta0, &pj[..i - 1], self.eps)?;
                zj[i - 1] = if self.cap.is_finite() {
                    let f = ((pj[i - 1] - b) / (self.cap - b)).clamp(1e-6, 1.0 - 1e-6);
                    (f / (1.0 - f)).ln()
                } else {
                    softplus_inv((pj[i - 1] - b).max(MIN_OFFSET))
                };
            }
        }
        Ok(())
    }

    /// `dL/dz` from `dL/dp` (consumed: `p_bar` is overwritten by the total derivatives).
    pub(crate) fn backward(
        &self,
        z: &[f64],
        p: &[f64],
        p_bar: &mut [f64],
        z_bar: &mut [f64],
    ) -> Result<()> {
        let r = self.r;
        let mut eta0_bar = [0.0; ecbf::MAX_ORDER];
        for (j, eta0) in self.eta0.chunks_exact(r).enumerate() {
            let range = j * r..(j + 1) * r;
            let (zj, pj) = (&z[range.clone()], &p[range.clone()]);
            let gj = &mut p_bar[range.clone()];
            let zbj = &mut z_bar[range];
            for i in (1..=r).rev() {
                let g = gj[i - 1];
                let sg = sigmoid(zj[i - 1]);
                // Through the bound: dp_i/db_i = 1 (softplus) or 1 - sigmoid (capped).
                let (dz, db) = if self.cap.is_finite() {
                    let b = ecbf::validity_bound(i, eta0, &pj[..i - 1], self.eps)?;
                    ((self.cap - b).max(0.0) * sg * (1.0 - sg), 1.0 - sg)
                } else {
                    (sg, 1.0)
                };
                zbj[i - 1] = g * dz;
                if g != 0.0 {
                    ecbf::validity_bound_vjp(
                        i,
                        eta0,
                        &pj[..i - 1],
                        self.eps,
                        g * db,
                        &mut eta0_bar[..r],
                        &mut gj[..i - 1],
                    )?;
                }
            }
        }
        Ok(())
    }
}

/// The result of the search on one episode.
#[derive(Clone, Debug, PartialEq)]
pub struct OptimumOutcome {
    /// The best poles found, evaluated and audited.
    pub eval: EpisodeEval,
    /// Where they came from: `"grid"`, `"ours"`, `"constant"`, or `"refined <start>"`.
    pub source: String,
    /// Rollouts evaluated.
    pub evaluations: usize,
}

/// What the search competes against: already-evaluated poles (Ours, the constant).
#[derive(Clone, Debug)]
pub struct Incumbent<'a> {
    /// Name of the source.
    pub name: &'static str,
    /// Its evaluation.
    pub eval: &'a EpisodeEval,
}

struct Search<'a> {
    problem: &'a dyn Problem,
    rollout: &'a mut dyn DynRollout,
    episode: &'a Episode,
    best_loss: f64,
    best_p: Vec<f64>,
    source: String,
    evaluations: usize,
}

impl Search<'_> {
    fn loss(&mut self, p: &[f64], source: impl FnOnce() -> String) -> Result<f64> {
        let out = self.rollout.forward(self.episode, p, QpKind::Hard)?;
        self.evaluations += 1;
        if out.loss < self.best_loss {
            self.best_loss = out.loss;
            self.best_p.copy_from_slice(p);
            self.source = source();
        }
        Ok(out.loss)
    }
}

/// The global search on `episode` (module docs), given the already-evaluated incumbents
/// (Ours, the constant; their poles start refinements).
///
/// # Errors
/// Those of the rollouts, the bounds and the optimiser.
pub fn global_optimum(
    problem: &dyn Problem,
    rollout: &mut dyn DynRollout,
    episode: &Episode,
    incumbents: &[Incumbent<'_>],
    settings: &OptimumConfig,
) -> Result<OptimumOutcome> {
    let cfg = problem.config();
    let (m, r) = (episode.envs.len(), cfg.order());
    let len = m * r;
    let mut tape = HeadTape::new(r)?;
    let first = incumbents.first().map(|i| i.eval.clone());
    let mut s = Search {
        problem,
        rollout,
        episode,
        best_loss: f64::INFINITY,
        best_p: vec![0.0; len],
        source: String::new(),
        evaluations: 0,
    };
    for inc in incumbents {
        if inc.eval.loss < s.best_loss {
            s.best_loss = inc.eval.loss;
            s.best_p.copy_from_slice(&inc.eval.p);
            s.source = inc.name.to_owned();
        }
    }
    // Stage 1: the grid of per-obstacle candidates (module docs).
    let cands = settings.candidates(r);
    let g = cands.len();
    let mut scored: Vec<(f64, Vec<f64>)> = Vec::new();
    let mut eval_choice =
        |s: &mut Search<'_>, choice: &[usize], scored: &mut Vec<(f64, Vec<f64>)>| -> Result<f64> {
            let o: Vec<f64> = choice
                .iter()
                .flat_map(|&k| cands[k].iter().copied())
                .collect();
            let (p, _) = clamp_to_bounds(s.problem, s.episode, &o, &mut tape)?;
            let loss = s.loss(&p, || "grid".to_owned())?;
            scored.push((loss, p));
            Ok(loss)
        };
    let combos = g
        .checked_pow(m as u32)
        .filter(|&c| c <= settings.max_combinations);
    if let Some(total) = combos {
        let mut choice = vec![0usize; m];
        for idx in 0..total {
            let mut rest = idx;
            for c in choice.iter_mut() {
                *c = rest % g;
                rest /= g;
            }
            eval_choice(&mut s, &choice, &mut scored)?;
        }
    } else {
        let mut best = (f64::INFINITY, 0);
        for k in 0..g {
            let loss = eval_choice(&mut s, &vec![k; m], &mut scored)?;
            if loss < best.0 {
                best = (loss, k);
            }
        }
        let mut choice = vec![best.1; m];
        let mut best_loss = best.0;
        for _ in 0..settings.sweeps {
            let mut moved = false;
            for j in 0..m {
                let keep = choice[j];
                let mut best_j = (best_loss, keep);
                for k in (0..g).filter(|&k| k != keep) {
                    choice[j] = k;
                    let loss = eval_choice(&mut s, &choice, &mut scored)?;
                    if loss < best_j.0 {
                        best_j = (loss, k);
                    }
                }
                choice[j] = best_j.1;
                moved |= best_j.1 != keep;
                best_loss = best_j.0;
            }
            if !moved {
                break;
            }
        }
    }
    scored.sort_by(|a, b| a.0.total_cmp(&b.0));
    scored.dedup_by(|a, b| a.1 == b.1);
    // Stage 2: local refinement.
    let param = Param::new(problem, episode)?;
    let mut starts: Vec<(String, Vec<f64>)> = scored
        .into_iter()
        .take(settings.refine_starts)
        .enumerate()
        .map(|(k, (_, p))| (format!("refined grid {k}"), p))
        .collect();
    for inc in incumbents {
        starts.push((format!("refined {}", inc.name), inc.eval.p.clone()));
    }
    let (mut z, mut p) = (vec![0.0; len], vec![0.0; len]);
    let (mut p_bar, mut z_bar) = (vec![0.0; len], vec![0.0; len]);
    let mut x0_bar = vec![0.0; episode.x0.len()];
    let adam_cfg = AdamConfig {
        lr: settings.step_size,
        ..AdamConfig::default()
    };
    for (name, p0) in &starts {
        // K_alpha is symmetric in the poles, so the gradient at equal poles points along the
        // diagonal and Adam would never leave it: start slightly off it.
        let spread: Vec<f64> = p0
            .iter()
            .enumerate()
            .map(|(k, v)| {
                let i = k % r;
                let t = if r > 1 {
                    i as f64 / (r - 1) as f64 - 0.5
                } else {
                    0.0
                };
                v * (1.0 + ASYMMETRY * t)
            })
            .collect();
        let (spread, _) = clamp_to_bounds(problem, episode, &spread, &mut tape)?;
        param.encode(&spread, &mut z)?;
        let mut adam = Adam::new(len, adam_cfg)?;
        let mut start_best = f64::INFINITY;
        let mut stale = 0;
        for it in 0..=settings.iterations {
            param.decode(&z, &mut p)?;
            let loss = s.loss(&p, || name.clone())?;
            if loss < start_best * (1.0 - settings.tolerance) {
                stale = 0;
            } else {
                stale += 1;
            }
            start_best = start_best.min(loss);
            if it == settings.iterations || (settings.patience > 0 && stale >= settings.patience) {
                break;
            }
            s.rollout.backward(&mut p_bar, &mut x0_bar)?;
            param.backward(&z, &p, &mut p_bar, &mut z_bar)?;
            if adam.step(&mut z, &z_bar).is_err() {
                break;
            }
        }
    }
    let eval = match first {
        Some(e) if s.source == incumbents[0].name => e,
        _ => {
            let best_p = s.best_p.clone();
            run_episode(problem, s.rollout, episode, &best_p)?
        }
    };
    Ok(OptimumOutcome {
        eval,
        source: s.source,
        evaluations: s.evaluations,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn softplus_inverse_round_trips() {
        for y in [1e-3, 0.1, 1.0, 7.5, 29.0, 31.0, 80.0] {
            let z = softplus_inv(y);
            assert!((softplus(z) - y).abs() <= 1e-12 * y.max(1.0), "y = {y}");
        }
    }

    #[test]
    fn log_grid_endpoints() {
        let g = log_grid(0.5, 200.0, 10);
        assert_eq!(g.len(), 10);
        assert!((g[0] - 0.5).abs() < 1e-15 && (g[9] - 200.0).abs() < 1e-12);
        assert!((g[1] / g[0] - g[9] / g[8]).abs() < 1e-12);
        assert_eq!(log_grid(3.0, 9.0, 1), vec![3.0]);
    }

    /// At rest (`h' = 0`) every bound is `eps`, so `p_i = eps + softplus(z_i)` and
    /// `dL/dz_i = p_bar_i sigmoid(z_i)`: at `z = 0`, `p = eps + ln 2`, `z_bar = p_bar / 2`.
    #[test]
    fn reparameterisation_at_rest_by_hand() {
        let param = Param {
            r: 2,
            eps: 0.1,
            cap: f64::INFINITY,
            eta0: vec![3.0, 0.0],
        };
        let z = [0.0, 0.0];
        let mut p = [0.0; 2];
        param.decode(&z, &mut p).unwrap();
        let expect = 0.1 + std::f64::consts::LN_2;
        assert!((p[0] - expect).abs() < 1e-15 && (p[1] - expect).abs() < 1e-15);
        let (mut p_bar, mut z_bar) = ([1.0, 2.0], [0.0; 2]);
        param.backward(&z, &p, &mut p_bar, &mut z_bar).unwrap();
        assert!((z_bar[0] - 0.5).abs() < 1e-15 && (z_bar[1] - 1.0).abs() < 1e-15);
        let mut z_back = [0.0; 2];
        param.encode(&p, &mut z_back).unwrap();
        assert!(z_back.iter().all(|v| v.abs() < 1e-12), "{z_back:?}");
    }

    fn order_and_eta0() -> impl Strategy<Value = Vec<f64>> {
        prop_oneof![Just(2usize), Just(3usize), Just(4usize)].prop_flat_map(|r| {
            (0.2..5.0f64, prop::collection::vec(-3.0..3.0f64, r - 1)).prop_map(|(h, rest)| {
                let mut eta0 = vec![h];
                eta0.extend(rest);
                eta0
            })
        })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        /// `dL/dz` through the sequential bounds against central differences of
        /// `L = w . p(z)`, away from the kink of `max(., 0)` in the bounds.
        #[test]
        fn reparameterisation_gradient_matches_finite_differences(
            eta0 in order_and_eta0(),
            seed_z in prop::collection::vec(-3.0..3.0f64, 4),
            seed_w in prop::collection::vec(-2.0..2.0f64, 4),
            cap in any::<bool>(),
        ) {
            let r = eta0.len();
            let param = Param { r, eps: 0.1, cap: if cap { 50.0 } else { f64::INFINITY }, eta0: eta0.clone() };
            let (z, w) = (&seed_z[..r], &seed_w[..r]);
            let mut p = vec![0.0; r];
            param.decode(z, &mut p).unwrap();
            for i in 1..r {
                let ratio = -ecbf::v_dot(i - 1, &eta0, &p).unwrap() / ecbf::v(i - 1, &eta0, &p).unwrap();
                prop_assume!(ratio.abs() > 1e-4);
            }
            let f = |z: &[f64]| {
                let mut p = vec![0.0; r];
                param.decode(z, &mut p).unwrap();
                p.iter().zip(w).map(|(a, b)| a * b).sum::<f64>()
            };
            let mut p_bar = w.to_vec();
            let mut z_bar = vec![0.0; r];
            param.backward(z, &p, &mut p_bar, &mut z_bar).unwrap();
            let h = 1e-6;
            let roundoff = 1e-8 * p.iter().zip(w).map(|(a, b)| (a * b).abs()).sum::<f64>();
            for k in 0..r {
                let (mut zp, mut zm) = (z.to_vec(), z.to_vec());
                zp[k] += h;
                zm[k] -= h;
                let fd = (f(&zp) - f(&zm)) / (2.0 * h);
                prop_assert!(
                    (fd - z_bar[k]).abs() <= 1e-6 * fd.abs().max(1.0) + roundoff,
                    "k = {}: fd {} vs analytic {}", k, fd, z_bar[k]
                );
            }
        }
    }
}
