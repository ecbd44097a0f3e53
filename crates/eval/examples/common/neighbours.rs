//! The nearest-neighbour choice of `side_choice`: for a query, the candidate with the least
//! summed loss over its `K` nearest training episodes, and the leave-one-out loss that picks
//! `K` and the features. Shared with the examples' tests (its unit tests run there).

use rayon::prelude::*;

/// Neighbour counts tried by the leave-one-out selection.
pub const KS: [usize; 8] = [3, 5, 10, 20, 40, 80, 160, 320];
/// Loss, deadlock flag and continuous-time minimum of `h` of every candidate, per episode.
pub type Scores = Vec<Vec<(f64, bool, f64)>>;

/// Training features standardised by their own mean and deviation; the same map for `rows`.
pub fn standardise(train: &[Vec<f64>], rows: &[Vec<f64>]) -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
    let d = train.first().map_or(0, Vec::len);
    let n = train.len() as f64;
    let (mut mu, mut sd) = (vec![0.0; d], vec![0.0; d]);
    for q in 0..d {
        mu[q] = train.iter().map(|f| f[q]).sum::<f64>() / n;
        let var = train.iter().map(|f| (f[q] - mu[q]).powi(2)).sum::<f64>() / n;
        sd[q] = if var > 0.0 { var.sqrt() } else { 1.0 };
    }
    let map = |fs: &[Vec<f64>]| {
        fs.iter()
            .map(|f| (0..d).map(|q| (f[q] - mu[q]) / sd[q]).collect())
            .collect()
    };
    (map(train), map(rows))
}

/// The `k_max` nearest training episodes of `f` on features `subset` (nearest first),
/// skipping training episode `skip`.
pub fn neighbours(
    train: &[Vec<f64>],
    f: &[f64],
    subset: &[usize],
    k_max: usize,
    skip: Option<usize>,
) -> Vec<usize> {
    let mut d: Vec<(f64, usize)> = train
        .iter()
        .enumerate()
        .filter(|&(i, _)| Some(i) != skip)
        .map(|(i, t)| (subset.iter().map(|&q| (t[q] - f[q]).powi(2)).sum(), i))
        .collect();
    let order = |a: &(f64, usize), b: &(f64, usize)| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1));
    if d.len() > k_max {
        d.select_nth_unstable_by(k_max, order);
        d.truncate(k_max);
    }
    d.sort_by(order);
    d.into_iter().map(|(_, i)| i).collect()
}

/// The candidate with the least summed training loss over each of `ks` neighbour counts,
/// for one query (`nb` nearest first).
pub fn choices(scores: &Scores, nb: &[usize], ks: &[usize]) -> Vec<usize> {
    let n_c = scores.first().map_or(0, Vec::len);
    let mut sums = vec![0.0; n_c];
    let mut out = Vec::with_capacity(ks.len());
    let mut taken = 0;
    for &k in ks {
        for &i in &nb[taken..k.min(nb.len())] {
            for (s, row) in sums.iter_mut().zip(&scores[i]) {
                *s += row.0;
            }
        }
        taken = k.min(nb.len());
        let c = (0..n_c)
            .min_by(|&a, &b| sums[a].total_cmp(&sums[b]))
            .unwrap_or(0);
        out.push(c);
    }
    out
}

/// Leave-one-out mean training loss of the neighbour choice on `subset`, per entry of `KS`.
pub fn loo(scores: &Scores, ft: &[Vec<f64>], subset: &[usize]) -> Vec<f64> {
    let k_max = KS[KS.len() - 1];
    let per: Vec<Vec<f64>> = (0..ft.len())
        .into_par_iter()
        .map(|i| {
            let nb = neighbours(ft, &ft[i], subset, k_max, Some(i));
            choices(scores, &nb, &KS)
                .into_iter()
                .map(|c| scores[i][c].0)
                .collect()
        })
        .collect();
    (0..KS.len())
        .map(|k| per.iter().map(|row| row[k]).sum::<f64>() / ft.len() as f64)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn neighbours_are_the_nearest_on_the_subset_nearest_first() {
        let train = vec![
            vec![0.0, 100.0],
            vec![3.0, 0.0],
            vec![1.0, -50.0],
            vec![2.0, 7.0],
        ];
        // Only feature 0 counts: distances 0.9, 2.1, 0.1, 1.1 from 0.9.
        assert_eq!(
            neighbours(&train, &[0.9, 0.0], &[0], 3, None),
            vec![2, 0, 3]
        );
        assert_eq!(
            neighbours(&train, &[0.9, 0.0], &[0], 9, Some(2)),
            vec![0, 3, 1]
        );
        // Both features: episode 1 is nearest to (3, 1).
        assert_eq!(neighbours(&train, &[3.0, 1.0], &[0, 1], 1, None), vec![1]);
        // Ties go to the lower index.
        assert_eq!(neighbours(&train, &[0.5, 0.0], &[0], 2, None), vec![0, 2]);
    }

    #[test]
    fn choices_take_the_least_summed_loss_over_the_first_k() {
        let row = |l: [f64; 3]| l.iter().map(|&v| (v, false, 1.0)).collect::<Vec<_>>();
        let scores: Scores = vec![
            row([1.0, 5.0, 9.0]),
            row([9.0, 0.0, 9.0]),
            row([9.0, 9.0, 0.0]),
        ];
        // Nearest first: 0, then 1, then 2. K = 1 picks episode 0's best (candidate 0),
        // K = 2 sums (10, 5, 18) -> 1, K = 3 sums (19, 14, 18) -> 1, and K beyond the
        // neighbours uses all of them.
        assert_eq!(
            choices(&scores, &[0, 1, 2], &[1, 2, 3, 9]),
            vec![0, 1, 1, 1]
        );
        // Nearest first 2, then 0: (9, 9, 0) -> 2, then (10, 14, 9) -> 2.
        assert_eq!(choices(&scores, &[2, 0], &[1, 2]), vec![2, 2]);
        // Each neighbour counts once across the ks: (0, 3) then (4, 3) -> 0, 1.
        let two = |l: [f64; 2]| l.iter().map(|&v| (v, false, 1.0)).collect::<Vec<_>>();
        let scores: Scores = vec![two([0.0, 3.0]), two([4.0, 0.0])];
        assert_eq!(choices(&scores, &[0, 1], &[1, 2]), vec![0, 1]);
    }

    #[test]
    fn leave_one_out_never_uses_the_episode_it_scores() {
        // Two clusters of four, far apart; `KS[0] = 3` neighbours stay in the cluster.
        // Episode 0 alone prefers candidate 1 strongly enough that it would pick it with
        // itself among its neighbours (sums 7 against 4 with two others), and pay 0;
        // without itself its three neighbours pick candidate 0 and it pays 5. Its
        // neighbours 1-3 see it and pick candidate 1 (sums 7 against 4), paying 2 each;
        // the other cluster picks candidate 1 and pays 1 each.
        let row = |l: [f64; 2]| l.iter().map(|&v| (v, false, 1.0)).collect::<Vec<_>>();
        let ft: Vec<Vec<f64>> = [0.0, 0.1, 0.2, 0.3, 10.0, 10.1, 10.2, 10.3]
            .iter()
            .map(|&x| vec![x])
            .collect();
        let mut scores: Scores = vec![row([5.0, 0.0])];
        scores.extend((0..3).map(|_| row([1.0, 2.0])));
        scores.extend((0..4).map(|_| row([2.0, 1.0])));
        assert_eq!(KS[0], 3);
        assert_eq!(
            loo(&scores, &ft, &[0])[0],
            (5.0 + 3.0 * 2.0 + 4.0 * 1.0) / 8.0
        );
    }

    #[test]
    fn standardise_maps_both_sets_by_the_training_moments() {
        let (t, r) = standardise(&[vec![1.0, 5.0], vec![3.0, 5.0]], &[vec![5.0, 6.0]]);
        assert_eq!(t, vec![vec![-1.0, 0.0], vec![1.0, 0.0]]);
        // Mean 2, deviation 1; a constant feature keeps deviation 1.
        assert_eq!(r, vec![vec![3.0, 1.0]]);
    }
}
