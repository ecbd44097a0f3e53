//! The per-environment optimum ("optimal performance solution", DESIGN 2.8): the poles `p`
//! optimised directly for one test episode `(e, x_0)` on the test objective (hard QP) by
//! back-propagation through time.
//!
//! Validity is kept by a parameterisation rather than a projection: for every obstacle and
//! `i = 1..r` (sequentially),
//!
//! `p_i = b_i(x_0, p_1..p_{i-1}) + softplus(z_i)`, `softplus(z) = ln(1 + e^z)`,
//!
//! so every iterate satisfies `p_i > b_i`. The gradient in `z` is the total derivative
//! through the bounds, swept in reverse:
//! `g_i = dL/dp_i + sum_{k > i} g_k db_k/dp_i`, `dL/dz_i = g_i sigmoid(z_i)`
//! ([`ecbf::validity_bound_vjp`]), with `dL/dp` from [`Rollout::backward`].
//!
//! Adam (step size `optimum.step_size`) runs up to `optimum.iterations` steps from each of
//! `optimum.starts` starts: start 0 is the alpha-net's own `p` (offsets below
//! [`MIN_OFFSET`] are lifted to it, where `z` is finite), starts `1..` are random valid
//! draws ([`crate::methods::random_poles`]) from their own per-episode generators. A start
//! stops early after `optimum.patience` consecutive iterations that do not improve its own
//! best loss by the relative `optimum.tolerance` (a rule on loss values only, so it is as
//! deterministic as the rest). Every evaluated loss competes, Ours' exact loss included,
//! so the result is never worse than Ours; it is an upper bound on the true optimum (the
//! loss is not convex in `p`, and with two obstacles more starts still find lower
//! minima).

use alphanet::{Adam, AdamConfig};
use trainer::rollout::{Plant, QpKind, Rollout};
use trainer::sampler::{Episode, Stream, episode_rng};

use crate::Result;
use crate::config::OptimumConfig;
use crate::methods::{EpisodeEval, random_poles, run_episode};

/// Smallest initial offset `p_i - b_i` of a start (so that `z = softplus^-1` is finite).
pub const MIN_OFFSET: f64 = 1e-3;

/// Stream key of start `k >= 1`'s generator: `Stream::Other(OPTIMUM_STREAM + k)`.
pub const OPTIMUM_STREAM: u64 = 1_000;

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
struct Param {
    r: usize,
    eps: f64,
    /// `eta0` of each obstacle, `m x r`.
    eta0: Vec<f64>,
}

impl Param {
    fn new(plant: &Plant, episode: &Episode) -> Result<Self> {
        let r = plant.order();
        let mut eta0 = Vec::with_capacity(episode.envs.len() * r);
        for e in &episode.envs {
            eta0.extend_from_slice(&plant.eta0(e, &episode.x0)?[..r]);
        }
        Ok(Self {
            r,
            eps: plant.eps(),
            eta0,
        })
    }

    /// `p` from `z`.
    fn decode(&self, z: &[f64], p: &mut [f64]) -> Result<()> {
        let r = self.r;
        for (j, eta0) in self.eta0.chunks_exact(r).enumerate() {
            let (zj, pj) = (&z[j * r..(j + 1) * r], &mut p[j * r..(j + 1) * r]);
            for i in 1..=r {
                let b = ecbf::validity_bound(i, eta0, &pj[..i - 1], self.eps)?;
                pj[i - 1] = b + softplus(zj[i - 1]);
            }
        }
        Ok(())
    }

    /// `z` of a valid `p` (offsets lifted to at least [`MIN_OFFSET`]).
    fn encode(&self, p: &[f64], z: &mut [f64]) -> Result<()> {
        let r = self.r;
        for (j, eta0) in self.eta0.chunks_exact(r).enumerate() {
            let (pj, zj) = (&p[j * r..(j + 1) * r], &mut z[j * r..(j + 1) * r]);
            for i in 1..=r {
                let b = ecbf::validity_bound(i, eta0, &pj[..i - 1], self.eps)?;
                zj[i - 1] = softplus_inv((pj[i - 1] - b).max(MIN_OFFSET));
            }
        }
        Ok(())
    }

    /// `dL/dz` from `dL/dp` (consumed: `p_bar` is overwritten by the total derivatives).
    fn backward(&self, z: &[f64], p: &[f64], p_bar: &mut [f64], z_bar: &mut [f64]) -> Result<()> {
        let r = self.r;
        let mut eta0_bar = [0.0; ecbf::MAX_ORDER];
        for (j, eta0) in self.eta0.chunks_exact(r).enumerate() {
            let range = j * r..(j + 1) * r;
            let (zj, pj) = (&z[range.clone()], &p[range.clone()]);
            let gj = &mut p_bar[range.clone()];
            let zbj = &mut z_bar[range];
            for i in (1..=r).rev() {
                let g = gj[i - 1];
                zbj[i - 1] = g * sigmoid(zj[i - 1]);
                if g != 0.0 {
                    ecbf::validity_bound_vjp(
                        i,
                        eta0,
                        &pj[..i - 1],
                        self.eps,
                        g,
                        &mut eta0_bar[..r],
                        &mut gj[..i - 1],
                    )?;
                }
            }
        }
        Ok(())
    }
}

/// The per-environment optimum of one episode.
#[derive(Clone, Debug, PartialEq)]
pub struct OptimumOutcome {
    /// The best poles found, evaluated and audited.
    pub eval: EpisodeEval,
    /// Which start found them (0: Ours' start, or Ours' `p` itself if nothing beat it).
    pub start: usize,
    /// Whether some iterate beat Ours' loss.
    pub improved: bool,
}

/// Where the random starts of one episode come from: start `k >= 1` draws
/// `p_i ~ U[b_i, b_i + width]` from `episode_rng(seed, Stream::Other(OPTIMUM_STREAM + k),
/// index)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RandomStarts {
    /// The test set's seed (`eval.seed`).
    pub seed: u64,
    /// The episode's index in the test set.
    pub index: u64,
    /// Width of the draws (`eval.random_width`).
    pub width: f64,
}

/// Optimises `p` for `episode`, starting from Ours (`ours`, already evaluated) and
/// `settings.starts - 1` random valid draws. `rollout` is scratch.
pub fn per_env_optimum(
    plant: &Plant,
    rollout: &mut Rollout,
    episode: &Episode,
    ours: &EpisodeEval,
    settings: &OptimumConfig,
    draws: RandomStarts,
) -> Result<OptimumOutcome> {
    let param = Param::new(plant, episode)?;
    let len = ours.p.len();
    let mut best_p = ours.p.clone();
    let mut best_loss = ours.loss;
    let mut best_start = 0;
    let mut improved = false;
    let (mut z, mut p) = (vec![0.0; len], vec![0.0; len]);
    let (mut p_bar, mut z_bar) = (vec![0.0; len], vec![0.0; len]);
    let mut x0_bar = vec![0.0; plant.state_dim()];
    let adam_cfg = AdamConfig {
        lr: settings.step_size,
        ..AdamConfig::default()
    };
    for start in 0..settings.starts {
        if start == 0 {
            param.encode(&ours.p, &mut z)?;
        } else {
            let stream = Stream::Other(OPTIMUM_STREAM + start as u64);
            let mut rng = episode_rng(draws.seed, stream, draws.index);
            let p0 = random_poles(plant, episode, draws.width, &mut rng)?;
            param.encode(&p0, &mut z)?;
        }
        let mut adam = Adam::new(len, adam_cfg)?;
        let mut start_best = f64::INFINITY;
        let mut stale = 0;
        for it in 0..=settings.iterations {
            param.decode(&z, &mut p)?;
            let out = rollout.forward(plant, &episode.envs, &episode.x0, &p, QpKind::Hard)?;
            if out.loss < best_loss {
                best_loss = out.loss;
                best_p.copy_from_slice(&p);
                best_start = start;
                improved = true;
            }
            if out.loss < start_best * (1.0 - settings.tolerance) {
                stale = 0;
            } else {
                stale += 1;
            }
            start_best = start_best.min(out.loss);
            if it == settings.iterations || (settings.patience > 0 && stale >= settings.patience) {
                break;
            }
            rollout.backward(plant, &mut p_bar, &mut x0_bar)?;
            param.backward(&z, &p, &mut p_bar, &mut z_bar)?;
            adam.step(&mut z, &z_bar)?;
        }
    }
    let eval = if improved {
        run_episode(plant, rollout, episode, &best_p)?
    } else {
        ours.clone()
    };
    Ok(OptimumOutcome {
        eval,
        start: best_start,
        improved,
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

    /// At rest (`h' = 0`) every bound is `eps`, so `p_i = eps + softplus(z_i)` and
    /// `dL/dz_i = p_bar_i sigmoid(z_i)`: at `z = 0`, `p = eps + ln 2`, `z_bar = p_bar / 2`.
    #[test]
    fn reparameterisation_at_rest_by_hand() {
        let param = Param {
            r: 2,
            eps: 0.1,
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
        ) {
            let r = eta0.len();
            let param = Param { r, eps: 0.1, eta0: eta0.clone() };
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
            // Round-off of the difference quotient: about 1e-16 |w . p| / h (the poles
            // reach 1e5 for steep starts).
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
