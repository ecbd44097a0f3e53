//! The samplers of `P_e` and `P_0`: seeded, independent of the order episodes are drawn in,
//! and every draw satisfies the rejection rule and the truncation.

use proptest::prelude::*;
use trainer::Config;
use trainer::sampler::{Stream, episode_rng, h_at, sample_episode, sample_episodes};

fn cfg(name: &str) -> Config {
    let dir = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../configs");
    Config::load(&dir.join(name)).unwrap()
}

#[test]
fn same_seed_same_episodes_and_order_independent() {
    let c = cfg("multiple_obstacles.toml");
    let a = sample_episodes(&c, 5, Stream::Train(3), 20).unwrap();
    let b = sample_episodes(&c, 5, Stream::Train(3), 20).unwrap();
    assert_eq!(a, b);
    // Drawing episode 17 alone gives the same episode as drawing it 18th in a batch.
    let alone = sample_episode(&c, &mut episode_rng(5, Stream::Train(3), 17)).unwrap();
    assert_eq!(alone, a[17]);
    let other_seed = sample_episodes(&c, 6, Stream::Train(3), 20).unwrap();
    let other_stream = sample_episodes(&c, 5, Stream::Test, 20).unwrap();
    assert_ne!(a, other_seed);
    assert_ne!(a, other_stream);
}

#[test]
fn draws_respect_the_distribution_on_average() {
    let c = cfg("double_integrator.toml");
    let eps = sample_episodes(&c, 1, Stream::Test, 2000).unwrap();
    let mean_cx = eps.iter().map(|e| e.envs[0][0]).sum::<f64>() / 2000.0;
    let mean_l1 = eps.iter().map(|e| e.envs[0][2]).sum::<f64>() / 2000.0;
    let mean_y0 = eps.iter().map(|e| e.x0[0]).sum::<f64>() / 2000.0;
    // Centre N(0, 0.15^2): the mean of 2000 draws is within 5 standard errors (0.017).
    assert!(mean_cx.abs() < 0.02, "mean cx {mean_cx}");
    // l ~ N(6, 1.5^2) truncated to [3, 12] (nearly symmetric): mean near 6.
    assert!((mean_l1 - 6.0).abs() < 0.2, "mean l1 {mean_l1}");
    assert!((mean_y0 + 1.0).abs() < 0.02, "mean start x {mean_y0}");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]
    #[test]
    fn every_draw_is_admissible(seed in any::<u64>(), index in any::<u64>(), mo in any::<bool>()) {
        let c = cfg(if mo { "multiple_obstacles.toml" } else { "quadruple_integrator.toml" });
        let ep = sample_episode(&c, &mut episode_rng(seed, Stream::Test, index)).unwrap();
        let t = c.task();
        prop_assert_eq!(ep.x0.len(), c.state_dim());
        prop_assert!(ep.x0[2..].iter().all(|&v| v == 0.0));
        let y0 = [ep.x0[0], ep.x0[1]];
        for (i, y) in y0.iter().enumerate() {
            prop_assert!(t.start_low[i] <= *y && *y <= t.start_high[i]);
        }
        prop_assert_eq!(ep.envs.len(), c.env().obstacles.len());
        for e in &ep.envs {
            prop_assert!((3.0..=12.0).contains(&e[2]) && (3.0..=12.0).contains(&e[3]));
            prop_assert!(h_at(e, y0) >= 0.1);
            prop_assert!(h_at(e, t.goal) >= 0.1);
        }
    }
}
