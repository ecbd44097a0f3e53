//! The choice net of `side_choice`: a choice among pole combinations by a regression of
//! their losses. An MLP maps an episode's standardised features to a predicted
//! `z_c = ln r_c` per candidate, with `r_c` the episode's loss at candidate `c` over its
//! loss at a reference candidate (the equal constant), so that the heavy-tailed losses
//! weigh alike; trained on `1/2 mean_c (z_c - ln r_c)^2`. At test time it takes
//! `argmin z`.
//!
//! (Minimising the expected relative loss of a softmax choice instead,
//! `sum_c softmax(-z)_c r_c`, collapsed to one candidate for every episode: its gradient
//! reaches a candidate only in proportion to the probability it already has.)

use alphanet::{Adam, AdamConfig, Mlp, MlpConfig};
use rand::SeedableRng;
use rand::rngs::Xoshiro256PlusPlus;
use rand::seq::SliceRandom;

use crate::neighbours::Scores;

/// Any error of the training.
pub type BoxError = Box<dyn std::error::Error + Send + Sync>;

/// Hidden layers of the choice net.
pub const HIDDEN: [usize; 2] = [64, 64];
/// Most training epochs.
pub const EPOCHS: usize = 200;
/// Episodes per Adam step.
const BATCH: usize = 32;
/// Adam's learning rate.
const LR: f64 = 1e-3;

/// Index of the smallest entry of `z` (ties: the first).
pub fn argmin(z: &[f64]) -> usize {
    (0..z.len())
        .min_by(|&a, &b| z[a].total_cmp(&z[b]))
        .unwrap_or(0)
}

/// The regression loss `L = 1/2 mean_c (z_c - ln r_c)^2` of one episode and its
/// `dL/dz_c = (z_c - ln r_c) / n` into `z_bar`.
pub fn log_loss_grad(z: &[f64], r: &[f64], z_bar: &mut [f64]) -> f64 {
    let n = z.len() as f64;
    let mut l = 0.0;
    for ((zb, &zc), &rc) in z_bar.iter_mut().zip(z).zip(r) {
        let e = zc - rc.ln();
        l += 0.5 * e * e / n;
        *zb = e / n;
    }
    l
}

/// The trained net and the epoch kept (by the mean relative loss of its argmin choice on
/// the last fifth of the training episodes, at least one of them, which it does not fit;
/// 0 is the initial net).
///
/// `x[i]` are episode `i`'s inputs, `scores[i]` its losses, `reference` the candidate the
/// losses are taken relative to.
pub fn train(
    x: &[Vec<f64>],
    scores: &Scores,
    reference: usize,
    seed: u64,
) -> Result<(Mlp, usize), BoxError> {
    let n = x.len();
    let n_c = scores.first().map_or(0, Vec::len);
    let d = x.first().map_or(0, Vec::len);
    let rel: Vec<Vec<f64>> = scores
        .iter()
        .map(|row| {
            let base = row[reference].0.max(1e-12);
            row.iter().map(|s| s.0.max(1e-12) / base).collect()
        })
        .collect();
    // At least one validation episode (with two or more), so the epoch is always chosen
    // on episodes the net does not fit.
    let n_val = if n >= 2 { (n / 5).max(1) } else { 0 };
    let n_fit = n - n_val;
    let (fit, val): (Vec<usize>, Vec<usize>) = ((0..n_fit).collect(), (n_fit..n).collect());
    let config = MlpConfig {
        hidden: HIDDEN.to_vec(),
        init_scale: 0.1,
    };
    let mut mlp = Mlp::new(d, n_c, &config, seed)?;
    // Centre the initial weights (the MLP draws them in (0, init_scale)).
    for w in mlp.params_mut() {
        *w -= 0.05;
    }
    let mut adam = Adam::new(
        mlp.num_params(),
        AdamConfig {
            lr: LR,
            ..AdamConfig::default()
        },
    )?;
    let mut ws = mlp.workspace();
    let val_loss = |mlp: &Mlp, ws: &mut alphanet::MlpWorkspace| -> Result<f64, BoxError> {
        let mut s = 0.0;
        for &i in &val {
            s += rel[i][argmin(mlp.forward(&x[i], ws)?)];
        }
        Ok(s / val.len().max(1) as f64)
    };
    let mut best = (val_loss(&mlp, &mut ws)?, mlp.clone(), 0);
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x6368_6f69_6365);
    let mut order = fit.clone();
    let mut grad = vec![0.0; mlp.num_params()];
    let mut z_bar = vec![0.0; n_c];
    for epoch in 1..=EPOCHS {
        order.shuffle(&mut rng);
        for batch in order.chunks(BATCH) {
            grad.iter_mut().for_each(|g| *g = 0.0);
            for &i in batch {
                let z = mlp.forward(&x[i], &mut ws)?.to_vec();
                log_loss_grad(&z, &rel[i], &mut z_bar);
                z_bar.iter_mut().for_each(|g| *g /= batch.len() as f64);
                mlp.backward(&mut ws, &z_bar, &mut grad, None)?;
            }
            adam.step(mlp.params_mut(), &grad)?;
        }
        let v = val_loss(&mlp, &mut ws)?;
        if v < best.0 {
            best = (v, mlp.clone(), epoch);
        }
    }
    Ok((best.1, best.2))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_regression_gradient_matches_central_differences() {
        let z = [0.3, -1.2, 2.0, 0.0];
        let r = [1.0, 0.5, 3.0, 0.9];
        let mut g = [0.0; 4];
        let mut scratch = [0.0; 4];
        // At z = ln r the loss and its gradient vanish.
        let exact: Vec<f64> = r.iter().map(|v: &f64| v.ln()).collect();
        assert_eq!(log_loss_grad(&exact, &r, &mut g), 0.0);
        assert_eq!(g, [0.0; 4]);
        // Hand value: errors (0.3, -1.2 - ln 0.5, 2 - ln 3, -ln 0.9).
        let l = log_loss_grad(&z, &r, &mut g);
        let e: Vec<f64> = z.iter().zip(&r).map(|(a, b)| a - b.ln()).collect();
        let want = e.iter().map(|v| 0.5 * v * v / 4.0).sum::<f64>();
        assert!((l - want).abs() < 1e-15, "{l} vs {want}");
        for c in 0..4 {
            let h = 1e-6;
            let (mut zp, mut zm) = (z, z);
            zp[c] += h;
            zm[c] -= h;
            let fd = (log_loss_grad(&zp, &r, &mut scratch) - log_loss_grad(&zm, &r, &mut scratch))
                / (2.0 * h);
            assert!((fd - g[c]).abs() < 1e-9, "c = {c}: {fd} vs {}", g[c]);
        }
    }

    #[test]
    fn argmin_takes_the_first_of_equal_minima() {
        assert_eq!(argmin(&[1.0, -3.0, -3.0, 4.0]), 1);
        assert_eq!(argmin(&[-2.0]), 0);
    }

    #[test]
    fn it_learns_a_rule_of_one_feature() {
        // Candidate 0 is best for x < 0, candidate 1 for x > 0: the net must learn the
        // sign of its input from 100 episodes, and gets every one of 40 new ones right.
        let xs: Vec<f64> = (0..100).map(|i| (i as f64 * 0.7351).sin()).collect();
        let row = |x: f64| {
            let (a, b) = if x < 0.0 { (1.0, 2.0) } else { (2.0, 1.0) };
            vec![(a, false, 1.0), (b, false, 1.0)]
        };
        let scores: Scores = xs.iter().map(|&x| row(x)).collect();
        let x: Vec<Vec<f64>> = xs.iter().map(|&v| vec![v]).collect();
        let (mlp, epoch) = train(&x, &scores, 0, 7).unwrap();
        assert!(epoch > 0);
        let mut ws = mlp.workspace();
        for k in 0..40 {
            let v = (k as f64 * 1.913).cos();
            if v.abs() < 0.05 {
                continue;
            }
            let c = argmin(mlp.forward(&[v], &mut ws).unwrap());
            assert_eq!(c, usize::from(v > 0.0), "x = {v}");
        }
    }
}
