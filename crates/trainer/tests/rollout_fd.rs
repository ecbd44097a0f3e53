//! The rollout's BPTT sweep against central finite differences (DESIGN 2.7): `dL/dp` and
//! `dL/dx_0` from [`Rollout::backward`] for random sampled episodes, random valid poles
//! (`p_i >= b_i`, via `ecbf::sequential_poles`), orders `r = 1..4`, one or two obstacles,
//! slack and hard QPs, on a 2 s horizon. A case whose `+h` or `-h` evaluation changes the
//! active set (or the hard/slack fallback) of any step is filtered out: the loss has a
//! kink there and a finite difference across it means nothing.

mod common;

use diffqp::{ActiveSet, Mode};
use proptest::prelude::*;
use trainer::Config;
use trainer::rollout::{Plant, QpKind, Rollout};
use trainer::sampler::{Episode, Stream, episode_rng, sample_episode};

struct Case {
    plant: Plant,
    episode: Episode,
    p: Vec<f64>,
    kind: QpKind,
}

fn config(r: usize, m: usize) -> Config {
    let base = if m == 1 {
        "double_integrator.toml"
    } else {
        "multiple_obstacles.toml"
    };
    common::config(base)
        .with(|raw| {
            raw.system.order = r;
            raw.task.horizon = 2.0;
        })
        .unwrap()
}

/// A sampled episode with poles `p_i = b_i + offset_i` chosen sequentially.
fn case(r: usize, m: usize, hard: bool, seed: u64, offsets: &[f64]) -> Case {
    let cfg = config(r, m);
    let plant = Plant::new(&cfg).unwrap();
    let episode = sample_episode(&cfg, &mut episode_rng(seed, Stream::Other(77), 0)).unwrap();
    let mut p = vec![0.0; m * r];
    for (j, e) in episode.envs.iter().enumerate() {
        let eta0 = plant.eta0(e, &episode.x0).unwrap();
        let (pj, bj) =
            ecbf::sequential_poles(&eta0[..r], plant.eps(), |i, b| b + offsets[j * r + i - 1])
                .unwrap();
        assert!((0..r).all(|i| pj[i] >= bj[i]));
        p[j * r..(j + 1) * r].copy_from_slice(&pj[..r]);
    }
    let kind = if hard { QpKind::Hard } else { QpKind::Slack };
    Case {
        plant,
        episode,
        p,
        kind,
    }
}

/// The loss and the per-step (active set, mode) signature of one forward pass.
fn run(c: &Case, rollout: &mut Rollout, x0: &[f64], p: &[f64]) -> (f64, Vec<(ActiveSet, Mode)>) {
    let out = rollout
        .forward(&c.plant, &c.episode.envs, x0, p, c.kind)
        .unwrap();
    let sig = rollout
        .solutions()
        .iter()
        .map(|s| (s.active(), s.mode()))
        .collect();
    (out.loss, sig)
}

/// Checks every coordinate of `p` and `x_0`; `Err` if a perturbation crosses a kink.
/// Returns the number of steps with an active row and the number of steps.
fn check(c: &Case) -> Result<(usize, usize), TestCaseError> {
    let m = c.episode.envs.len();
    let n = c.episode.x0.len();
    let mut rollout = Rollout::new(&c.plant, m).unwrap();
    let (_, sig0) = run(c, &mut rollout, &c.episode.x0, &c.p);
    let mut p_bar = vec![f64::NAN; c.p.len()];
    let mut x0_bar = vec![f64::NAN; n];
    rollout.backward(&c.plant, &mut p_bar, &mut x0_bar).unwrap();
    let active_steps = sig0.iter().filter(|(a, _)| !a.is_empty()).count();
    let analytic: Vec<f64> = p_bar.iter().chain(&x0_bar).copied().collect();
    for (k, &g) in analytic.iter().enumerate() {
        let (mut p, mut x0) = (c.p.clone(), c.episode.x0.clone());
        let value = if k < p.len() {
            &mut p[k]
        } else {
            &mut x0[k - c.p.len()]
        };
        let h = 1e-6 * value.abs().max(1.0);
        let v0 = *value;
        *value = v0 + h;
        let (plus, sig_plus) = run(c, &mut rollout, &x0, &p);
        let (p, x0) = if k < c.p.len() {
            let mut p = p;
            p[k] = v0 - h;
            (p, x0)
        } else {
            let mut x0 = x0;
            x0[k - c.p.len()] = v0 - h;
            (p, x0)
        };
        let (minus, sig_minus) = run(c, &mut rollout, &x0, &p);
        prop_assume!(
            sig_plus == sig0 && sig_minus == sig0,
            "active set changes at coordinate {}",
            k
        );
        let fd = (plus - minus) / (2.0 * h);
        let what = if k < c.p.len() {
            format!("p[{k}]")
        } else {
            format!("x0[{}]", k - c.p.len())
        };
        prop_assert!(
            (g - fd).abs() <= 1e-6 * (1.0 + g.abs().max(fd.abs())),
            "{what}: BPTT {g} vs FD {fd} ({} active steps)",
            active_steps
        );
    }
    Ok((active_steps, sig0.len()))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn bptt_matches_central_differences(
        r in 1usize..=4,
        m in 1usize..=2,
        hard in any::<bool>(),
        seed in any::<u64>(),
        offsets in prop::collection::vec(0.0f64..10.0, 8),
    ) {
        check(&case(r, m, hard, seed, &offsets))?;
    }
}

/// The property above is not vacuous: most of its cases are checked (not filtered out),
/// their gradients flow through the QP adjoint and the row VJPs (steps with an active
/// row), and many mix active and inactive steps (so the shortcut for inactive steps is
/// covered as well).
#[test]
fn finite_difference_cases_exercise_the_qp() {
    let (mut checked, mut with_active, mut mixed) = (0, 0, 0);
    for seed in 0..48u64 {
        let (r, m, hard) = (
            1 + (seed % 4) as usize,
            1 + (seed / 4 % 2) as usize,
            seed % 3 == 0,
        );
        let offsets: Vec<f64> = (0..8).map(|i| ((seed + i) % 5) as f64 * 2.5).collect();
        if let Ok((active, steps)) = check(&case(r, m, hard, seed, &offsets)) {
            checked += 1;
            with_active += usize::from(active > 0);
            mixed += usize::from(active > 0 && active < steps);
        }
    }
    eprintln!("{checked} of 48 cases checked, {with_active} with an active row, {mixed} mixed");
    assert!(
        checked >= 40,
        "only {checked} of 48 cases survive the kink filter"
    );
    assert!(
        with_active >= 20,
        "only {with_active} of {checked} cases have an active row"
    );
    assert!(
        mixed >= 10,
        "only {mixed} of {checked} cases mix active and inactive steps"
    );
}
