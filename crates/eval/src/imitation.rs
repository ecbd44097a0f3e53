//! Imitation of the global optimum: a learnability check of the per-environment optimum's
//! headroom.
//!
//! The global optimum ([`crate::optimum`]) picks poles for one episode `(e, x_0)` with the
//! episode in hand. If those poles were a regular function of `(e, x_0)`, a model fitted on
//! other episodes' optima would capture the optimum's advantage over the best constant,
//! and training the alpha-net to regress them would be the way to win. This module tests
//! that directly, with the simplest such model:
//!
//! 1. **Labels.** `episodes` training episodes are drawn from the scenario's distribution
//!    (stream [`IMITATION_STREAM`], the scenario's training seed), and each is labelled
//!    with its global optimum (the same search and settings as the test set's optimum,
//!    with the best constant poles as the incumbent).
//! 2. **Prediction.** A test episode's feature vector is its obstacle parameters followed
//!    by `x_0`; every coordinate is divided by its standard deviation over the labelled
//!    episodes with as many obstacles (the population one, dividing by their count; 1
//!    where it is 0). The `neighbours` labelled episodes nearest in Euclidean
//!    distance (ties broken by the lower index) vote per pole coordinate ([`Vote`]): the
//!    smallest pole (the most cautious neighbour, the default) or the median of `ln p` (for
//!    an even count, the mean of the two middle values). The result is clamped to the
//!    validity bounds and the pole cap of the test episode like every other method's poles.
//!
//! Why the cautious vote: with actuator limits a pole slightly faster than an episode's
//! optimum can make the hard QP infeasible and the robot collide, so the median of the
//! neighbours' optima is not a safe gain. Both are measurements of the same question.
//!
//! Only episodes with as many obstacles as the test episode are neighbours.
//!
//! # Example
//! ```
//! use eval::imitation::{Labelled, Vote};
//! use trainer::sampler::Episode;
//! // Two labelled episodes with one obstacle and a 2-d state (features: 2 + 2).
//! let labelled = Labelled::new(
//!     vec![vec![0.0, 0.0, 0.0, 0.0], vec![2.0, 2.0, 2.0, 2.0]],
//!     vec![vec![1.0, 2.0], vec![4.0, 8.0]],
//! )?;
//! let near_second = Episode { envs: vec![vec![1.9, 1.9]], x0: vec![1.9, 1.9] };
//! assert_eq!(labelled.predict(&near_second, 1, Vote::Median)?, vec![4.0, 8.0]);
//! // Two neighbours: the geometric mean of their poles, or the smaller ones.
//! let p = labelled.predict(&near_second, 2, Vote::Median)?;
//! assert!((p[0] - 2.0).abs() < 1e-12 && (p[1] - 4.0).abs() < 1e-12);
//! assert_eq!(labelled.predict(&near_second, 2, Vote::Min)?, vec![1.0, 2.0]);
//! # Ok::<(), eval::Error>(())
//! ```

use serde::{Deserialize, Serialize};
use trainer::problem::Problem;
use trainer::sampler::{Episode, Stream, sample_episodes};

use crate::methods::{clamp_to_bounds, constant_poles, run_episode};
use crate::optimum::{Incumbent, OptimumConfig, global_optimum};
use crate::progress::{Reporter, StageKind};
use crate::protocol::par_map_chunked;
use crate::{Error, Result};

/// Stream key of the labelled training episodes: `Stream::Other(IMITATION_STREAM)`.
pub const IMITATION_STREAM: u64 = 0x696d_6974;

/// Largest number of labelled episodes (each costs one global search).
pub const MAX_EPISODES: usize = 100_000;

/// `[imitation]` of the benchmark protocol.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImitationConfig {
    /// Labelled training episodes per scenario (0: no imitation row).
    pub episodes: usize,
    /// Neighbours that vote on a test episode's poles.
    pub neighbours: usize,
    /// How they vote.
    pub vote: Vote,
}

/// How the nearest labelled episodes combine their poles, per coordinate.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Vote {
    /// The smallest pole: the most cautious neighbour.
    #[default]
    Min,
    /// The median of `ln p` (the geometric mean of the two middle poles for an even count).
    Median,
}

impl Default for ImitationConfig {
    fn default() -> Self {
        Self {
            episodes: 0,
            neighbours: 5,
            vote: Vote::Min,
        }
    }
}

impl ImitationConfig {
    /// Checks the ranges: `episodes <= MAX_EPISODES`, `1 <= neighbours <= episodes` (when
    /// `episodes > 0`).
    ///
    /// # Errors
    /// [`Error::Config`] naming the field and the value.
    pub fn validate(&self) -> Result<()> {
        if self.episodes > MAX_EPISODES {
            return Err(Error::Config {
                field: "imitation.episodes".to_owned(),
                value: self.episodes.to_string(),
                reason: format!("must be at most {MAX_EPISODES}"),
            });
        }
        if self.episodes > 0 && !(1..=self.episodes).contains(&self.neighbours) {
            return Err(Error::Config {
                field: "imitation.neighbours".to_owned(),
                value: self.neighbours.to_string(),
                reason: format!("must be in 1..=imitation.episodes ({})", self.episodes),
            });
        }
        Ok(())
    }

    /// The method's name in the reports.
    pub fn label(&self) -> String {
        let vote = match self.vote {
            Vote::Min => "smallest",
            Vote::Median => "median",
        };
        format!(
            "imitation of the optimum ({vote} poles of the {} nearest of {} optimum-labelled training episodes)",
            self.neighbours, self.episodes
        )
    }
}

/// Labelled episodes: features and the optimum's poles.
#[derive(Clone, Debug, PartialEq)]
pub struct Labelled {
    features: Vec<Vec<f64>>,
    poles: Vec<Vec<f64>>,
    /// Per feature length: the population standard deviation of each coordinate over the
    /// labelled episodes of that length (1 where it is 0).
    scale: Vec<(usize, Vec<f64>)>,
}

/// An episode's feature vector: its obstacle parameters in order, then `x_0`.
pub fn features(episode: &Episode) -> Vec<f64> {
    let mut f: Vec<f64> = episode.envs.iter().flatten().copied().collect();
    f.extend_from_slice(&episode.x0);
    f
}

impl Labelled {
    /// From feature vectors and their poles (positive and finite). The scale of each
    /// coordinate is computed over the episodes with the same feature length.
    ///
    /// # Errors
    /// [`Error::Config`] for mismatched counts, no episodes, or poles that are not
    /// positive and finite.
    pub fn new(features: Vec<Vec<f64>>, poles: Vec<Vec<f64>>) -> Result<Self> {
        let bad = |value: String, reason: &str| Error::Config {
            field: "imitation labels".to_owned(),
            value,
            reason: reason.to_owned(),
        };
        if features.is_empty() || features.len() != poles.len() {
            return Err(bad(
                format!("{} features, {} pole vectors", features.len(), poles.len()),
                "needs one pole vector per feature vector, and at least one",
            ));
        }
        for (i, p) in poles.iter().enumerate() {
            if let Some(v) = p.iter().find(|v| !(v.is_finite() && **v > 0.0)) {
                return Err(bad(
                    format!("poles[{i}] holds {v}"),
                    "poles must be positive and finite",
                ));
            }
        }
        // One scale per feature length (one per obstacle count), each computed once.
        let mut lengths: Vec<usize> = features.iter().map(Vec::len).collect();
        lengths.sort_unstable();
        lengths.dedup();
        let scale = lengths
            .into_iter()
            .map(|len| {
                let same: Vec<&Vec<f64>> = features.iter().filter(|g| g.len() == len).collect();
                let n = same.len() as f64;
                let sd = (0..len)
                    .map(|q| {
                        let mean = same.iter().map(|g| g[q]).sum::<f64>() / n;
                        let var = same.iter().map(|g| (g[q] - mean).powi(2)).sum::<f64>() / n;
                        let sd = var.sqrt();
                        if sd > 0.0 && sd.is_finite() { sd } else { 1.0 }
                    })
                    .collect();
                (len, sd)
            })
            .collect();
        Ok(Self {
            features,
            poles,
            scale,
        })
    }

    /// Number of labelled episodes.
    pub fn len(&self) -> usize {
        self.features.len()
    }

    /// Whether there are none (never, for a constructed value).
    pub fn is_empty(&self) -> bool {
        self.features.is_empty()
    }

    /// The poles predicted for `episode` by its `k` nearest labelled episodes (module
    /// docs), before clamping.
    ///
    /// # Errors
    /// [`Error::Config`] when no labelled episode has the episode's feature length, or
    /// `k == 0`.
    pub fn predict(&self, episode: &Episode, k: usize, vote: Vote) -> Result<Vec<f64>> {
        let f = features(episode);
        let scale = self
            .scale
            .iter()
            .find(|(len, _)| *len == f.len())
            .map_or(&[][..], |(_, s)| s.as_slice());
        let mut near: Vec<(f64, usize)> = self
            .features
            .iter()
            .enumerate()
            .filter(|(_, g)| g.len() == f.len())
            .map(|(j, g)| {
                let d = f
                    .iter()
                    .zip(g)
                    .zip(scale)
                    .map(|((a, b), s)| ((a - b) / s).powi(2))
                    .sum::<f64>();
                (d, j)
            })
            .collect();
        if near.is_empty() || k == 0 {
            return Err(Error::Config {
                field: "imitation".to_owned(),
                value: format!("{k} neighbours, feature length {}", f.len()),
                reason: "no labelled episode has this many obstacles (or k = 0)".to_owned(),
            });
        }
        near.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        near.truncate(k);
        let len = self.poles[near[0].1].len();
        // The median of ln p is the log of the median of p (ln is increasing): the middle
        // pole itself, or the geometric mean of the two middle ones.
        let mut vals = Vec::with_capacity(near.len());
        Ok((0..len)
            .map(|q| {
                vals.clear();
                vals.extend(near.iter().map(|&(_, j)| self.poles[j][q]));
                vals.sort_by(f64::total_cmp);
                let n = vals.len();
                if vote == Vote::Min {
                    vals[0]
                } else if n % 2 == 1 {
                    vals[n / 2]
                } else {
                    vals[n / 2 - 1].sqrt() * vals[n / 2].sqrt()
                }
            })
            .collect())
    }
}

/// Labels `settings.episodes` training episodes of `cfg` with their global optimum
/// (incumbent: the constant `c`, clamped per episode).
///
/// # Errors
/// Those of the sampler, the rollouts and the search.
pub(crate) fn label(
    name: &str,
    problem: &dyn Problem,
    c: &[f64],
    optimum: &OptimumConfig,
    settings: &ImitationConfig,
    reporter: &mut Reporter<'_>,
) -> Result<Labelled> {
    let cfg = problem.config();
    let episodes = sample_episodes(
        cfg,
        cfg.train().seed,
        Stream::Other(IMITATION_STREAM),
        settings.episodes,
    )?;
    reporter.start(
        StageKind::Optimum,
        format!("imitation labels {name}"),
        episodes.len(),
    );
    let poles = par_map_chunked(
        &episodes,
        reporter,
        || Ok((problem.rollout()?, alphanet::HeadTape::new(cfg.order())?)),
        |(rollout, tape), _, ep| {
            let p = constant_poles(problem, ep, c, tape)?;
            let cons = run_episode(problem, &mut **rollout, ep, &p)?;
            let inc = [Incumbent {
                name: "constant",
                eval: &cons,
            }];
            Ok(global_optimum(problem, &mut **rollout, ep, &inc, optimum)?
                .eval
                .p)
        },
    )?;
    reporter.finish();
    Labelled::new(episodes.iter().map(features).collect(), poles)
}

/// The imitation's poles for `episode`, clamped to its bounds and cap.
///
/// # Errors
/// Those of [`Labelled::predict`] and the bounds.
pub(crate) fn imitation_poles(
    problem: &dyn Problem,
    labelled: &Labelled,
    settings: &ImitationConfig,
    episode: &Episode,
    tape: &mut alphanet::HeadTape,
) -> Result<Vec<f64>> {
    let o = labelled.predict(episode, settings.neighbours, settings.vote)?;
    Ok(clamp_to_bounds(problem, episode, &o, tape)?.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ep(v: &[f64]) -> Episode {
        Episode {
            envs: vec![v[..2].to_vec()],
            x0: v[2..].to_vec(),
        }
    }

    #[test]
    fn neighbours_vote_by_the_median_of_log_poles() {
        // Features on a line; scale: the std of (0, 1, 2, 3, 10) per coordinate.
        let f: Vec<Vec<f64>> = [0.0, 1.0, 2.0, 3.0, 10.0]
            .iter()
            .map(|&x| vec![x, 0.0, 0.0])
            .collect();
        let p = vec![vec![1.0], vec![2.0], vec![100.0], vec![8.0], vec![1000.0]];
        let l = Labelled::new(f, p).unwrap();
        let q = ep(&[1.2, 0.0, 0.0]);
        // Nearest: 1 (2.0), then 2 (100.0), then 0 (1.0), then 3 (8.0).
        assert_eq!(l.predict(&q, 1, Vote::Median).unwrap(), vec![2.0]);
        assert_eq!(l.predict(&q, 3, Vote::Median).unwrap(), vec![2.0]);
        let two = l.predict(&q, 2, Vote::Median).unwrap()[0];
        assert!((two - (2.0f64 * 100.0).sqrt()).abs() < 1e-9, "{two}");
        let four = l.predict(&q, 4, Vote::Median).unwrap()[0];
        assert!((four - (2.0f64 * 8.0).sqrt()).abs() < 1e-12, "{four}");
        // All five: the median is 8.
        assert_eq!(l.predict(&q, 5, Vote::Median).unwrap(), vec![8.0]);
        // k above the count takes them all.
        assert_eq!(l.predict(&q, 50, Vote::Median).unwrap(), vec![8.0]);
        // The cautious vote: the smallest of the k nearest.
        assert_eq!(l.predict(&q, 2, Vote::Min).unwrap(), vec![2.0]);
        assert_eq!(l.predict(&q, 3, Vote::Min).unwrap(), vec![1.0]);
        assert_eq!(l.predict(&q, 5, Vote::Min).unwrap(), vec![1.0]);
    }

    #[test]
    fn distances_are_scaled_per_coordinate() {
        // Coordinate 0 spreads over 100, coordinate 1 over 1: in raw distance the query is
        // nearer to the first episode, in scaled distance to the second.
        let f = vec![vec![0.0, 0.0, 0.0], vec![100.0, 1.0, 0.0]];
        let l = Labelled::new(f, vec![vec![1.0], vec![2.0]]).unwrap();
        // Raw distances 30.02 and 70; scaled (std 50 and 0.5): 4.36 and 1.96.
        let q = ep(&[30.0, 1.0, 0.0]);
        assert_eq!(l.predict(&q, 1, Vote::Median).unwrap(), vec![2.0]);
    }

    #[test]
    fn ties_go_to_the_lower_index_and_constant_coordinates_do_not_divide_by_zero() {
        let f = vec![vec![1.0, 5.0, 0.0], vec![-1.0, 5.0, 0.0]];
        let l = Labelled::new(f, vec![vec![3.0], vec![7.0]]).unwrap();
        assert_eq!(
            l.predict(&ep(&[0.0, 5.0, 0.0]), 1, Vote::Min).unwrap(),
            vec![3.0]
        );
    }

    #[test]
    fn only_episodes_with_as_many_obstacles_are_neighbours() {
        let f = vec![vec![0.0, 0.0, 0.0], vec![0.0, 0.0, 0.0, 0.0, 0.0]];
        let l = Labelled::new(f, vec![vec![3.0], vec![7.0, 9.0]]).unwrap();
        let two = Episode {
            envs: vec![vec![0.0, 0.0], vec![0.0, 0.0]],
            x0: vec![0.0],
        };
        assert_eq!(l.predict(&two, 1, Vote::Min).unwrap(), vec![7.0, 9.0]);
        let three = Episode {
            envs: vec![vec![0.0, 0.0]; 3],
            x0: vec![0.0],
        };
        let e = l.predict(&three, 1, Vote::Min).unwrap_err().to_string();
        assert!(
            e.contains("no labelled episode has this many obstacles"),
            "{e}"
        );
    }

    #[test]
    fn bad_labels_and_settings_are_refused_by_name() {
        let e = Labelled::new(vec![vec![0.0]], vec![vec![0.0]])
            .unwrap_err()
            .to_string();
        assert!(e.contains("poles[0] holds 0"), "{e}");
        let e = Labelled::new(vec![], vec![]).unwrap_err().to_string();
        assert!(e.contains("0 features, 0 pole vectors"), "{e}");
        let c = ImitationConfig {
            episodes: 4,
            neighbours: 5,
            vote: Vote::Min,
        };
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains("imitation.neighbours") && e.contains('5'), "{e}");
        let c = ImitationConfig {
            episodes: 4,
            neighbours: 0,
            vote: Vote::Median,
        };
        assert!(c.validate().is_err());
        let c = ImitationConfig {
            episodes: MAX_EPISODES + 1,
            neighbours: 1,
            vote: Vote::Min,
        };
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains("imitation.episodes"), "{e}");
        assert!(ImitationConfig::default().validate().is_ok());
    }
}
