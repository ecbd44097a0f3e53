//! Sizes: every limit is enforced at construction and at load with an error naming the
//! field and the value, for sizes near `usize::MAX`, at `2^40`, and just above and below
//! each limit; nothing panics or aborts on allocation. The parameter count is checked
//! against an exact `u128` oracle over the whole range of sizes.

use std::path::PathBuf;

use alphanet::{
    Adam, AdamConfig, AlphaNet, AlphaNetError, HeadTape, InputLayout, MAX_LAYER_SIZE, MAX_LAYERS,
    MAX_ORDER, MAX_PARAMS, Mlp, MlpConfig, to_checked_json,
};
use proptest::prelude::*;

fn cfg(hidden: Vec<usize>) -> MlpConfig {
    MlpConfig {
        hidden,
        init_scale: 0.04,
    }
}

fn too_large(err: &AlphaNetError) -> (&str, usize, usize) {
    match err {
        AlphaNetError::TooLarge { what, value, limit } => (what.as_str(), *value, *limit),
        other => panic!("expected TooLarge, got {other}"),
    }
}

#[test]
fn the_limits_are_the_documented_values() {
    assert_eq!(
        (MAX_LAYER_SIZE, MAX_LAYERS, MAX_PARAMS, MAX_ORDER),
        (65_536, 64, 16_777_216, 8)
    );
}

#[test]
fn huge_hidden_sizes_are_errors_not_aborts() {
    for h in [usize::MAX, usize::MAX - 1, 1 << 40, MAX_LAYER_SIZE + 1] {
        let err = Mlp::new(9, 2, &cfg(vec![100, h]), 0).unwrap_err();
        assert_eq!(too_large(&err), ("hidden[1]", h, MAX_LAYER_SIZE));
        assert_eq!(
            err.to_string(),
            format!("hidden[1] = {h} exceeds the limit 65536")
        );
        assert_eq!(
            too_large(&Mlp::from_params(9, &[h], 2, vec![]).unwrap_err()),
            ("hidden[0]", h, MAX_LAYER_SIZE)
        );
        let err = AlphaNet::new(InputLayout::single_ellipse(4), 2, &cfg(vec![h]), 0).unwrap_err();
        assert_eq!(too_large(&err), ("hidden[0]", h, MAX_LAYER_SIZE));
    }
    // At the limit a single layer is admissible (1 -> 2^16 -> 1: 3 * 2^16 + 1 parameters).
    let wide = Mlp::new(1, 1, &cfg(vec![MAX_LAYER_SIZE]), 0).unwrap();
    assert_eq!(wide.num_params(), 3 * 65_536 + 1);
    let mut ws = wide.workspace();
    assert_eq!(wide.forward(&[1.0], &mut ws).unwrap().len(), 1);
}

#[test]
fn huge_input_and_output_dimensions_are_errors() {
    for n in [usize::MAX, 1 << 40, MAX_LAYER_SIZE + 1] {
        assert_eq!(
            too_large(&Mlp::new(n, 2, &cfg(vec![3]), 0).unwrap_err()),
            ("input_dim", n, MAX_LAYER_SIZE)
        );
        assert_eq!(
            too_large(&Mlp::new(3, n, &cfg(vec![3]), 0).unwrap_err()),
            ("output_dim", n, MAX_LAYER_SIZE)
        );
    }
    assert_eq!(Mlp::param_count(MAX_LAYER_SIZE, &[], 1).unwrap(), 65_537);
}

#[test]
fn the_number_of_layers_is_bounded() {
    let ok = Mlp::new(2, 1, &cfg(vec![1; MAX_LAYERS - 1]), 0).unwrap();
    assert_eq!(ok.num_layers(), 64);
    let err = Mlp::new(2, 1, &cfg(vec![1; MAX_LAYERS]), 0).unwrap_err();
    assert_eq!(
        err.to_string(),
        "number of layers (hidden.len() + 1) = 65 exceeds the limit 64"
    );
}

#[test]
fn the_parameter_count_is_bounded_exactly() {
    // n_out (n_in + 1) with n_in + 1 = 2^16: exactly 2^24 at n_out = 256.
    assert_eq!(Mlp::param_count(65_535, &[], 256).unwrap(), MAX_PARAMS);
    let at_limit = Mlp::from_params(65_535, &[], 256, vec![0.0; MAX_PARAMS]).unwrap();
    assert_eq!(at_limit.num_params(), 1 << 24);
    drop(at_limit);
    let err = Mlp::param_count(65_535, &[], 257).unwrap_err();
    assert!(
        matches!(&err, AlphaNetError::TooManyParameters { sizes, count: 16_842_752, limit: 16_777_216 } if *sizes == [65_535, 257]),
        "{err}"
    );
    assert_eq!(
        err.to_string(),
        "layer sizes [65535, 257] need 16842752 parameters, more than the limit 16777216"
    );
    // Just above with the other factor: 256 * (65 536 + 1) = 2^24 + 256.
    let err = Mlp::param_count(65_536, &[], 256).unwrap_err();
    assert!(matches!(
        err,
        AlphaNetError::TooManyParameters {
            count: 16_777_472,
            ..
        }
    ));

    // The widest admissible stack: 63 hidden layers of 2^16, counted exactly.
    let hidden = vec![MAX_LAYER_SIZE; MAX_LAYERS - 1];
    let err = Mlp::new(MAX_LAYER_SIZE, MAX_LAYER_SIZE, &cfg(hidden), 0).unwrap_err();
    let want = 64u64 * 65_536 * 65_537;
    assert!(
        matches!(err, AlphaNetError::TooManyParameters { count, .. } if count == want),
        "{err}"
    );
    // Adam for more parameters than any network may have.
    for n in [MAX_PARAMS + 1, 1 << 40, usize::MAX] {
        let err = Adam::new(n, AdamConfig::default()).unwrap_err();
        assert_eq!(too_large(&err), ("num_params", n, MAX_PARAMS));
    }
}

#[test]
fn layout_and_order_limits() {
    let huge = [usize::MAX, 1 << 40, MAX_LAYER_SIZE + 1];
    for n in huge {
        for (layout, what) in [
            (
                InputLayout {
                    env_dim: n,
                    state_dim: 4,
                    context_dim: 0,
                },
                "layout.env_dim",
            ),
            (
                InputLayout {
                    env_dim: 5,
                    state_dim: n,
                    context_dim: 0,
                },
                "layout.state_dim",
            ),
            (
                InputLayout {
                    env_dim: 5,
                    state_dim: 4,
                    context_dim: n,
                },
                "layout.context_dim",
            ),
        ] {
            let err = AlphaNet::new(layout, 2, &cfg(vec![3]), 0).unwrap_err();
            assert_eq!(too_large(&err), (what, n, MAX_LAYER_SIZE));
            // Ranges of an unchecked layout saturate instead of overflowing.
            assert!(layout.context_range().start <= layout.context_range().end);
        }
    }
    let sum = InputLayout {
        env_dim: 30_000,
        state_dim: 30_000,
        context_dim: 5_537,
    };
    assert_eq!(
        too_large(&sum.input_dim().unwrap_err()),
        (
            "input_dim = env_dim + state_dim + context_dim",
            65_537,
            MAX_LAYER_SIZE
        )
    );
    let at = InputLayout {
        context_dim: 5_536,
        ..sum
    };
    assert_eq!(at.input_dim().unwrap(), MAX_LAYER_SIZE);

    let layout = InputLayout::single_ellipse(4);
    assert_eq!(
        AlphaNet::new(layout, MAX_ORDER, &cfg(vec![3]), 0)
            .unwrap()
            .order(),
        8
    );
    for r in [MAX_ORDER + 1, 1 << 40, usize::MAX] {
        let err = AlphaNet::new(layout, r, &cfg(vec![3]), 0).unwrap_err();
        assert_eq!(too_large(&err), ("order", r, MAX_ORDER));
        let err = HeadTape::new(r).unwrap_err();
        assert_eq!(too_large(&err), ("system order r", r, MAX_ORDER));
    }
    assert_eq!(HeadTape::new(MAX_ORDER).unwrap().order(), 8);
    let wide_out = Mlp::new(9, 9, &cfg(vec![3]), 0).unwrap();
    let err = AlphaNet::from_mlp(layout, wide_out).unwrap_err();
    assert_eq!(too_large(&err), ("order", 9, MAX_ORDER));
}

fn dir(name: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join("alphanet-limits")
        .join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Sizes from a file are untrusted: each kind of file, current or version 1, embedded or
/// not, rejects them with the field and the value.
#[test]
fn huge_sizes_in_files_and_records_are_errors() {
    let d = dir("files");
    let path = d.join("model.json");
    let big = 1usize << 40;
    let mlp_payload =
        serde_json::json!({"input_dim": 9, "hidden": [big], "output_dim": 2, "params": []});
    std::fs::write(
        &path,
        to_checked_json("alphanet.mlp", 2, &mlp_payload).unwrap(),
    )
    .unwrap();
    let err = Mlp::load_json(&path).unwrap_err();
    assert!(matches!(err, AlphaNetError::InvalidContent { .. }));
    assert!(
        err.to_string()
            .ends_with("hidden[0] = 1099511627776 exceeds the limit 65536")
    );

    let v1 = serde_json::json!({"format": "alphanet.mlp", "format_version": 1, "input_dim": usize::MAX,
                                "hidden": [3], "output_dim": 2, "params": []});
    std::fs::write(&path, v1.to_string()).unwrap();
    let err = AlphaNet::load_json(&path).unwrap_err();
    assert!(
        err.to_string()
            .ends_with("input_dim = 18446744073709551615 exceeds the limit 65536"),
        "{err}"
    );

    let net_payload = serde_json::json!({
        "layout": {"env_dim": 5, "state_dim": 4, "context_dim": usize::MAX},
        "hidden": [3], "order": 2, "input_offset": [], "input_scale": [], "params": []});
    std::fs::write(
        &path,
        to_checked_json("alphanet.net", 2, &net_payload).unwrap(),
    )
    .unwrap();
    let err = AlphaNet::load_json(&path).unwrap_err();
    assert!(
        err.to_string()
            .ends_with("layout.context_dim = 18446744073709551615 exceeds the limit 65536"),
        "{err}"
    );

    // Embedded (as in a checkpoint): a serde error with the same message.
    let err = serde_json::from_value::<Mlp>(mlp_payload).unwrap_err();
    assert_eq!(
        err.to_string(),
        "hidden[0] = 1099511627776 exceeds the limit 65536"
    );
    let err = serde_json::from_value::<AlphaNet>(net_payload).unwrap_err();
    assert!(
        err.to_string()
            .starts_with("layout.context_dim = 18446744073709551615")
    );

    // A deserialised configuration with a huge layer is data until a network is built.
    let config = config_with_hidden(big);
    assert_eq!(
        too_large(&Mlp::new(9, 2, &config, 0).unwrap_err()),
        ("hidden[0]", big, MAX_LAYER_SIZE)
    );
}

fn config_with_hidden(h: usize) -> MlpConfig {
    serde_json::from_value(serde_json::json!({"hidden": [h], "init_scale": 0.04})).unwrap()
}

/// A size: small, around the layer limit, around `2^40`, or near `usize::MAX`.
fn size() -> impl Strategy<Value = usize> {
    prop_oneof![
        0usize..=4,
        1usize..=300,
        (MAX_LAYER_SIZE - 3)..=(MAX_LAYER_SIZE + 3),
        ((1usize << 40) - 1)..=((1usize << 40) + 1),
        (usize::MAX - 2)..=usize::MAX,
        any::<usize>(),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2048))]

    /// `param_count` never panics, and is `Ok(sum s_l (s_{l-1} + 1))` exactly when every
    /// size is in `1..=MAX_LAYER_SIZE`, there are at most `MAX_LAYERS` layers and the
    /// count is at most `MAX_PARAMS`; otherwise the first violation, in the documented
    /// order, is reported.
    #[test]
    fn param_count_agrees_with_an_exact_oracle(
        input_dim in size(),
        hidden in prop::collection::vec(size(), 0..=3),
        output_dim in size(),
        extra_layers in prop_oneof![Just(0usize), 60usize..=64],
    ) {
        let mut hidden = hidden;
        hidden.extend(std::iter::repeat_n(1, extra_layers));
        let got = Mlp::param_count(input_dim, &hidden, output_dim);
        let sizes: Vec<usize> = std::iter::once(input_dim).chain(hidden.iter().copied()).chain([output_dim]).collect();
        let bad_size = |s: usize| s == 0 || s > MAX_LAYER_SIZE;
        if bad_size(input_dim) {
            prop_assert!(got.is_err());
            let name = got.unwrap_err().to_string();
            prop_assert!(name.starts_with("input_dim"), "{}", name);
        } else if hidden.len() + 1 > MAX_LAYERS {
            let err = got.unwrap_err();
            prop_assert_eq!(too_large(&err), ("number of layers (hidden.len() + 1)", hidden.len() + 1, MAX_LAYERS));
        } else if let Some(i) = hidden.iter().position(|&h| bad_size(h)) {
            let msg = got.unwrap_err().to_string();
            prop_assert!(msg.starts_with(&format!("hidden[{i}]")), "{}", msg);
        } else if bad_size(output_dim) {
            let msg = got.unwrap_err().to_string();
            prop_assert!(msg.starts_with("output_dim"), "{}", msg);
        } else {
            let exact: u128 = sizes.windows(2).map(|w| w[1] as u128 * (w[0] as u128 + 1)).sum();
            if exact <= MAX_PARAMS as u128 {
                prop_assert_eq!(got.unwrap() as u128, exact);
            } else {
                let err = got.unwrap_err();
                let is_count = matches!(&err, AlphaNetError::TooManyParameters { sizes: s, count, .. }
                    if *s == sizes && u128::from(*count) == exact);
                prop_assert!(is_count, "{}", err);
            }
        }
    }
}
