//! Adam: hand-computed steps, descent on a quadratic, validation, and bit-identical resume.

use alphanet::{Adam, AdamConfig, AlphaNetError};

#[test]
fn first_two_steps_match_hand_computation() {
    let cfg = AdamConfig {
        lr: 0.01,
        beta1: 0.9,
        beta2: 0.999,
        eps: 1e-8,
    };
    let mut adam = Adam::new(2, cfg).unwrap();
    let mut theta = [1.0, -2.0];
    adam.step(&mut theta, &[0.5, -3.0]).unwrap();
    // t = 1: m = 0.1 g, v = 0.001 g^2, m_hat = g, v_hat = g^2, step = lr g / (|g| + eps).
    let want0 = 1.0 - 0.01 * 0.5 / (0.5 + 1e-8);
    let want1 = -2.0 + 0.01 * 3.0 / (3.0 + 1e-8);
    assert!(
        (theta[0] - want0).abs() < 1e-15 && (theta[1] - want1).abs() < 1e-15,
        "{theta:?}"
    );
    let m = adam.first_moment();
    assert!(
        (m[0] - 0.05).abs() < 1e-16 && (m[1] + 0.3).abs() < 1e-16,
        "{m:?}"
    );
    let v = adam.second_moment();
    assert!(
        (v[0] - 0.001 * 0.25).abs() < 1e-18 && (v[1] - 0.009).abs() < 1e-17,
        "{v:?}"
    );

    adam.step(&mut theta, &[1.0, 1.0]).unwrap();
    // t = 2, coordinate 0: m = 0.9 * 0.05 + 0.1 * 1 = 0.145, v = 0.999 * 0.00025 + 0.001 = 0.00124975,
    // m_hat = 0.145 / 0.19, v_hat = 0.00124975 / 0.001999.
    let (m_hat, v_hat) = (0.145 / 0.19, 0.001_249_75 / 0.001_999);
    let want0 = want0 - 0.01 * m_hat / (f64::sqrt(v_hat) + 1e-8);
    assert!(
        (theta[0] - want0).abs() < 1e-14,
        "{} vs {}",
        theta[0],
        want0
    );
    assert_eq!(adam.steps(), 2);
}

#[test]
fn decreases_a_quadratic() {
    // L = sum_i a_i (theta_i - c_i)^2 with mixed curvatures.
    let a = [1.0, 10.0, 0.1, 3.0];
    let c = [0.5, -1.0, 2.0, 0.0];
    let loss = |t: &[f64]| {
        t.iter()
            .zip(&a)
            .zip(&c)
            .map(|((t, a), c)| a * (t - c) * (t - c))
            .sum::<f64>()
    };
    let mut theta = [0.0; 4];
    let mut adam = Adam::new(
        4,
        AdamConfig {
            lr: 0.05,
            ..AdamConfig::default()
        },
    )
    .unwrap();
    let start = loss(&theta);
    let mut last = start;
    for k in 0..400 {
        let g: Vec<f64> = theta
            .iter()
            .zip(&a)
            .zip(&c)
            .map(|((t, a), c)| 2.0 * a * (t - c))
            .collect();
        adam.step(&mut theta, &g).unwrap();
        if k == 10 {
            assert!(loss(&theta) < start, "loss did not drop in the first steps");
        }
        last = loss(&theta);
    }
    assert!(last < 1e-3 * start, "loss {start} -> {last}");
}

#[test]
fn invalid_settings_and_inputs_are_errors() {
    for (cfg, field) in [
        (
            AdamConfig {
                lr: 0.0,
                ..AdamConfig::default()
            },
            "lr",
        ),
        (
            AdamConfig {
                lr: f64::NAN,
                ..AdamConfig::default()
            },
            "lr",
        ),
        (
            AdamConfig {
                beta1: 1.0,
                ..AdamConfig::default()
            },
            "beta1",
        ),
        (
            AdamConfig {
                beta2: -0.1,
                ..AdamConfig::default()
            },
            "beta2",
        ),
        (
            AdamConfig {
                eps: 0.0,
                ..AdamConfig::default()
            },
            "eps",
        ),
    ] {
        let err = Adam::new(3, cfg).unwrap_err();
        assert!(
            matches!(err, AlphaNetError::InvalidAdamSetting { field: f, .. } if f == field),
            "{err}"
        );
    }
    let err = Adam::new(
        1,
        AdamConfig {
            beta1: 1.0,
            ..AdamConfig::default()
        },
    )
    .unwrap_err();
    assert_eq!(err.to_string(), "Adam beta1 must be in [0, 1), got 1");

    let mut adam = Adam::new(2, AdamConfig::default()).unwrap();
    let mut theta = [1.0, 2.0];
    assert!(matches!(
        adam.step(&mut theta, &[1.0]),
        Err(AlphaNetError::LengthMismatch {
            what: "grad",
            expected: 2,
            found: 1
        })
    ));
    assert!(matches!(
        adam.step(&mut theta[..1], &[1.0, 1.0]),
        Err(AlphaNetError::LengthMismatch { what: "params", .. })
    ));
    assert!(matches!(
        adam.step(&mut theta, &[1.0, f64::NAN]),
        Err(AlphaNetError::NonFinite {
            what: "grad",
            index: 1,
            ..
        })
    ));
    assert_eq!(theta, [1.0, 2.0]);
    assert_eq!(adam.steps(), 0);
    assert!(adam.set_lr(-1.0).is_err());
    adam.set_lr(0.5).unwrap();
    assert_eq!(adam.config().lr, 0.5);
    assert!(matches!(
        Adam::from_state(AdamConfig::default(), 3, vec![0.0], vec![-1.0]),
        Err(AlphaNetError::InvalidAdamSetting { field: "v", .. })
    ));
    assert!(matches!(
        Adam::from_state(AdamConfig::default(), 3, vec![0.0; 2], vec![0.0]),
        Err(AlphaNetError::LengthMismatch { what: "v", .. })
    ));
}

fn grad_at(k: usize, theta: &[f64]) -> Vec<f64> {
    theta
        .iter()
        .enumerate()
        .map(|(i, t)| (t - 0.3 * i as f64).sin() + 0.01 * k as f64)
        .collect()
}

#[test]
fn resume_from_serialised_state_is_bit_identical() {
    let mut straight = Adam::new(
        5,
        AdamConfig {
            lr: 0.03,
            ..AdamConfig::default()
        },
    )
    .unwrap();
    let mut theta_a = vec![0.1, -0.2, 0.3, 1.7, -4.0];
    for k in 0..20 {
        let g = grad_at(k, &theta_a);
        straight.step(&mut theta_a, &g).unwrap();
    }

    let mut first = Adam::new(
        5,
        AdamConfig {
            lr: 0.03,
            ..AdamConfig::default()
        },
    )
    .unwrap();
    let mut theta_b = vec![0.1, -0.2, 0.3, 1.7, -4.0];
    for k in 0..7 {
        let g = grad_at(k, &theta_b);
        first.step(&mut theta_b, &g).unwrap();
    }
    let json = serde_json::to_string(&first).unwrap();
    let theta_json = serde_json::to_string(&theta_b).unwrap();
    let mut resumed: Adam = serde_json::from_str(&json).unwrap();
    let mut theta_b: Vec<f64> = serde_json::from_str(&theta_json).unwrap();
    assert_eq!(resumed, first);
    for k in 7..20 {
        let g = grad_at(k, &theta_b);
        resumed.step(&mut theta_b, &g).unwrap();
    }
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&theta_a), bits(&theta_b));
    assert_eq!(resumed, straight);
}

#[test]
fn embedded_record_is_validated() {
    let adam = Adam::new(2, AdamConfig::default()).unwrap();
    let mut value = serde_json::to_value(&adam).unwrap();
    assert_eq!(
        value,
        serde_json::json!({"lr": 0.001, "beta1": 0.9, "beta2": 0.999, "eps": 1e-8, "t": 0,
                           "m": [0.0, 0.0], "v": [0.0, 0.0]})
    );
    value["m"] = serde_json::json!([0.0]);
    let err = serde_json::from_value::<Adam>(value).unwrap_err();
    assert!(
        err.to_string().contains("v has length 2, expected 1"),
        "{err}"
    );
}

#[test]
fn step_counter_at_u64_max_is_an_error_and_changes_nothing() {
    let cfg = AdamConfig::default();
    let mut adam = Adam::from_state(cfg, u64::MAX, vec![0.1, -0.2], vec![0.01, 0.04]).unwrap();
    let before = adam.clone();
    let mut theta = [1.0, 2.0];
    let err = adam.step(&mut theta, &[0.5, 0.5]).unwrap_err();
    assert!(matches!(err, AlphaNetError::StepCounterOverflow(u64::MAX)));
    assert_eq!(
        err.to_string(),
        "Adam step counter t = 18446744073709551615 cannot advance: it would overflow u64"
    );
    assert_eq!((adam, theta), (before, [1.0, 2.0]));

    // One below: the last step there is, taken normally (bias corrections are 1 by then).
    let mut adam = Adam::from_state(cfg, u64::MAX - 1, vec![0.0], vec![0.0]).unwrap();
    let mut theta = [1.0];
    adam.step(&mut theta, &[2.0]).unwrap();
    assert_eq!(adam.steps(), u64::MAX);
    let (m, v) = (0.1 * 2.0, 0.001 * 4.0);
    assert_eq!(theta, [1.0 - 1e-3 * m / (f64::sqrt(v) + 1e-8)]);
}

fn unchanged(adam: &Adam, before: &Adam, theta: &[f64], theta0: &[f64]) {
    assert_eq!(adam, before);
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(theta), bits(theta0));
}

#[test]
fn diverging_steps_are_refused_before_anything_changes() {
    // lr = 1e308: the first step moves every coordinate by about lr, which overflows for
    // the second coordinate only; the first would have been written by a one-pass update.
    let mut adam = Adam::new(
        2,
        AdamConfig {
            lr: 1e308,
            ..AdamConfig::default()
        },
    )
    .unwrap();
    let before = adam.clone();
    let theta0 = [0.0, -1e308];
    let mut theta = theta0;
    let err = adam.step(&mut theta, &[1.0, 1.0]).unwrap_err();
    assert!(
        matches!(err, AlphaNetError::DivergingStep { what: "params", index: 1, value } if value == f64::NEG_INFINITY),
        "{err}"
    );
    assert_eq!(
        err.to_string(),
        "Adam step refused: params[1] would become -inf; parameters and moments are unchanged"
    );
    unchanged(&adam, &before, &theta, &theta0);

    // A finite gradient whose square overflows the second moment.
    let mut adam = Adam::new(3, AdamConfig::default()).unwrap();
    let before = adam.clone();
    let theta0 = [0.5, 0.5, 0.5];
    let mut theta = theta0;
    let err = adam.step(&mut theta, &[1.0, -2.0, 1e200]).unwrap_err();
    assert!(
        matches!(err, AlphaNetError::DivergingStep { what: "v", index: 2, value } if value == f64::INFINITY),
        "{err}"
    );
    unchanged(&adam, &before, &theta, &theta0);

    // A parameter that is already not finite cannot be stepped.
    let mut theta = [0.5, f64::NAN, 0.5];
    let err = adam.step(&mut theta, &[1.0, 1.0, 1.0]).unwrap_err();
    assert!(
        matches!(
            err,
            AlphaNetError::DivergingStep {
                what: "params",
                index: 1,
                ..
            }
        ),
        "{err}"
    );
    assert_eq!(adam, before);
    assert_eq!(theta[0], 0.5);

    // The same state then takes a normal step.
    let mut theta = theta0;
    adam.step(&mut theta, &[1.0, -2.0, 3.0]).unwrap();
    assert_eq!(adam.steps(), 1);
    assert!(theta.iter().all(|t| t.is_finite()));
}

#[test]
fn every_invalid_setting_is_named() {
    let d = AdamConfig::default();
    for (cfg, msg) in [
        (
            AdamConfig {
                lr: f64::INFINITY,
                ..d
            },
            "Adam lr must be finite and positive, got inf",
        ),
        (
            AdamConfig { lr: -1e-3, ..d },
            "Adam lr must be finite and positive, got -0.001",
        ),
        (
            AdamConfig {
                beta1: f64::NAN,
                ..d
            },
            "Adam beta1 must be in [0, 1), got NaN",
        ),
        (
            AdamConfig {
                beta1: -0.0001,
                ..d
            },
            "Adam beta1 must be in [0, 1), got -0.0001",
        ),
        (
            AdamConfig { beta2: 1.0, ..d },
            "Adam beta2 must be in [0, 1), got 1",
        ),
        (
            AdamConfig {
                eps: f64::INFINITY,
                ..d
            },
            "Adam eps must be finite and positive, got inf",
        ),
        (
            AdamConfig { eps: f64::NAN, ..d },
            "Adam eps must be finite and positive, got NaN",
        ),
        (
            AdamConfig { eps: -1e-8, ..d },
            "Adam eps must be finite and positive, got -0.00000001",
        ),
    ] {
        assert_eq!(cfg.validate().unwrap_err().to_string(), msg);
        assert_eq!(Adam::new(1, cfg).unwrap_err().to_string(), msg);
        assert_eq!(
            Adam::from_state(cfg, 0, vec![0.0], vec![0.0])
                .unwrap_err()
                .to_string(),
            msg
        );
    }
    // The edges of the ranges are admissible.
    for cfg in [
        AdamConfig {
            beta1: 0.0,
            beta2: 0.0,
            ..d
        },
        AdamConfig {
            beta1: 1.0 - f64::EPSILON / 2.0,
            ..d
        },
        AdamConfig {
            lr: f64::MAX,
            eps: f64::MIN_POSITIVE,
            ..d
        },
    ] {
        cfg.validate().unwrap();
    }
    // A restored state is checked too.
    assert_eq!(
        Adam::from_state(d, 1, vec![f64::NAN], vec![0.0])
            .unwrap_err()
            .to_string(),
        "m[0] is not finite: NaN"
    );
    assert_eq!(
        Adam::from_state(d, 1, vec![0.0], vec![f64::INFINITY])
            .unwrap_err()
            .to_string(),
        "v[0] is not finite: inf"
    );
}

/// `stepped` is `step` on copies: the same bits over many steps (moments, parameters and
/// step count), the same errors, and the original state and parameters untouched.
#[test]
fn stepped_is_step_on_copies() {
    let cfg = AdamConfig {
        lr: 0.05,
        ..AdamConfig::default()
    };
    let mut in_place = Adam::new(5, cfg).unwrap();
    let mut copy = in_place.clone();
    let mut theta = vec![0.3, -1.2, 0.0, 4.5, -0.25];
    let mut theta_copy = theta.clone();
    for k in 0..20 {
        let g = grad_at(k, &theta);
        let before = copy.clone();
        let theta_before = theta_copy.clone();
        let mut out = vec![0.0; 5];
        let next = copy.stepped(&theta_copy, &g, &mut out).unwrap();
        unchanged(&copy, &before, &theta_copy, &theta_before);
        in_place.step(&mut theta, &g).unwrap();
        assert_eq!(next, in_place, "step {k}");
        assert_eq!(
            out.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            theta.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            "step {k}"
        );
        (copy, theta_copy) = (next, out);
    }
    assert_eq!(copy.steps(), 20);

    // The same refusals as `step`, naming the same entry.
    let big = Adam::new(
        2,
        AdamConfig {
            lr: 1e308,
            ..AdamConfig::default()
        },
    )
    .unwrap();
    let mut out = [7.0, 7.0];
    let err = big
        .stepped(&[0.0, -1e308], &[1.0, 1.0], &mut out)
        .unwrap_err();
    assert_eq!(
        err.to_string(),
        "Adam step refused: params[1] would become -inf; parameters and moments are unchanged"
    );
    assert_eq!(big.steps(), 0);
    let err = copy
        .stepped(&theta_copy, &[1.0; 4], &mut [0.0; 5])
        .unwrap_err();
    assert!(matches!(err, AlphaNetError::LengthMismatch { .. }), "{err}");
    let err = copy
        .stepped(&theta_copy, &[1.0; 5], &mut [0.0; 4])
        .unwrap_err();
    assert!(err.to_string().contains("params_out"), "{err}");
    let err = copy
        .stepped(&theta_copy, &[1.0, f64::NAN, 1.0, 1.0, 1.0], &mut [0.0; 5])
        .unwrap_err();
    assert!(matches!(err, AlphaNetError::NonFinite { .. }), "{err}");
    let last = Adam::from_state(cfg, u64::MAX, vec![0.0], vec![0.0]).unwrap();
    let err = last.stepped(&[1.0], &[1.0], &mut [0.0]).unwrap_err();
    assert!(matches!(err, AlphaNetError::StepCounterOverflow(u64::MAX)));
}
