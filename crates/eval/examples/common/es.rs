//! The search direction of `es_train`'s evolution strategies: antithetic pairs
//! `theta +- sigma eps_i`, the losses shaped by their centred ranks.
//!
//! With `u(L)` the centred rank of a loss among all `2 P` losses of an iteration (in
//! `[-0.5, 0.5]`), the direction is
//! `g = sum_i (u(L_i^+) - u(L_i^-)) eps_i / (2 P sigma)`, an estimate of the gradient of the
//! Gaussian-smoothed rank utility, which an optimiser *descends* (a lower loss has a lower
//! rank). Ranks make the step invariant to any increasing transformation of the loss, so
//! one heavy-tailed episode batch does not dominate it.

/// Centred ranks of `xs` in `[-0.5, 0.5]`: the least value gets `-0.5`, the largest
/// `0.5`, evenly spaced between (ties broken by index; a single value gets `-0.5`).
pub fn centred_ranks(xs: &[f64]) -> Vec<f64> {
    let mut idx: Vec<usize> = (0..xs.len()).collect();
    idx.sort_by(|&a, &b| xs[a].total_cmp(&xs[b]).then(a.cmp(&b)));
    let mut u = vec![0.0; xs.len()];
    let d = (xs.len().max(2) - 1) as f64;
    for (rank, &i) in idx.iter().enumerate() {
        u[i] = rank as f64 / d - 0.5;
    }
    u
}

/// The direction `g` (length `n`) from the pairs' losses `(L_i^+, L_i^-)` and their
/// perturbations `eps(i)` (each of length `n`).
pub fn direction(
    losses: &[(f64, f64)],
    sigma: f64,
    n: usize,
    eps: impl Fn(usize) -> Vec<f64>,
) -> Vec<f64> {
    let flat: Vec<f64> = losses.iter().flat_map(|&(a, b)| [a, b]).collect();
    let u = centred_ranks(&flat);
    let pairs = losses.len();
    let mut g = vec![0.0; n];
    for i in 0..pairs {
        let w = (u[2 * i] - u[2 * i + 1]) / (2.0 * pairs as f64 * sigma);
        for (gj, e) in g.iter_mut().zip(eps(i)) {
            *gj += w * e;
        }
    }
    g
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centred_ranks_are_evenly_spaced_with_ties_by_index() {
        assert_eq!(
            centred_ranks(&[3.0, 1.0, 2.0, 1.0]),
            vec![0.5, -0.5, 2.0 / 3.0 - 0.5, 1.0 / 3.0 - 0.5]
        );
        assert_eq!(centred_ranks(&[7.0, -2.0]), vec![0.5, -0.5]);
        assert_eq!(centred_ranks(&[5.0]), vec![-0.5]);
        // Invariant to an increasing transformation, and infinities rank last.
        let xs = [0.1, 40.0, 3.0, f64::INFINITY];
        let exp: Vec<f64> = xs.iter().map(|x| x.exp()).collect();
        assert_eq!(centred_ranks(&xs), centred_ranks(&exp));
        assert_eq!(centred_ranks(&xs)[3], 0.5);
    }

    #[test]
    fn one_pair_steps_along_its_perturbation_toward_the_higher_loss() {
        // L+ > L-: u+ = 0.5, u- = -0.5, so g = eps / (2 sigma); a descent step moves
        // toward the lower loss, theta - sigma eps.
        let e = vec![1.0, -2.0, 0.5];
        let g = direction(&[(3.0, 1.0)], 0.25, 3, |_| e.clone());
        assert_eq!(g, vec![2.0, -4.0, 1.0]);
        let g = direction(&[(1.0, 3.0)], 0.25, 3, |_| e.clone());
        assert_eq!(g, vec![-2.0, 4.0, -1.0]);
        // Equal losses: the tie goes by index, L+ ranks first.
        let g = direction(&[(2.0, 2.0)], 0.5, 3, |_| e.clone());
        assert_eq!(g, vec![-1.0, 2.0, -0.5]);
    }

    #[test]
    fn two_pairs_weigh_by_their_rank_differences() {
        // Losses 4, 1 | 2, 3: ranks 3, 0 | 1, 2 -> u = 0.5, -0.5 | -1/6, 1/6.
        // Weights (1) / (4 sigma) and (-1/3) / (4 sigma), sigma = 1.
        let eps = [vec![1.0, 0.0], vec![0.0, 3.0]];
        let g = direction(&[(4.0, 1.0), (2.0, 3.0)], 1.0, 2, |i| eps[i].clone());
        assert!(
            (g[0] - 0.25).abs() < 1e-15 && (g[1] + 0.25).abs() < 1e-15,
            "{g:?}"
        );
    }

    #[test]
    fn the_direction_ascends_a_quadratic() {
        // L(theta) = |theta - c|^2 at theta = 0: the gradient is -2 c. With many pairs the
        // direction points along it (cosine near 1 for a small sigma).
        let c = [1.0, -3.0, 2.0, 0.5];
        let sigma = 1e-3;
        let eps = |i: usize| -> Vec<f64> {
            // A fixed deterministic spread of directions (no generator needed).
            (0..4)
                .map(|j| ((i * 7 + j * 3) as f64 * 1.3).sin())
                .collect()
        };
        let loss = |s: f64, e: &[f64]| -> f64 {
            c.iter()
                .zip(e)
                .map(|(ci, ei)| (s * sigma * ei - ci).powi(2))
                .sum()
        };
        let losses: Vec<(f64, f64)> = (0..400)
            .map(|i| {
                let e = eps(i);
                (loss(1.0, &e), loss(-1.0, &e))
            })
            .collect();
        let g = direction(&losses, sigma, 4, eps);
        let grad: Vec<f64> = c.iter().map(|ci| -2.0 * ci).collect();
        let dot: f64 = g.iter().zip(&grad).map(|(a, b)| a * b).sum();
        let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
        let cosine = dot / (norm(&g) * norm(&grad));
        assert!(cosine > 0.8, "cosine {cosine}");
    }
}
