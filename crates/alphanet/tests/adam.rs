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
    assert_eq!(value["format"], "alphanet.adam");
    value["m"] = serde_json::json!([0.0]);
    let err = serde_json::from_value::<Adam>(value).unwrap_err();
    assert!(
        err.to_string().contains("v has length 2, expected 1"),
        "{err}"
    );
}
