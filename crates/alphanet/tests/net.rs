//! The alpha-net (normalisation + MLP + bounded head): poles are valid, the backward from
//! `dL/dp` to the parameters and to the raw inputs matches central finite differences for
//! any layout and normalisation, the normalisation is exactly `(l_0 - offset) .* scale`,
//! version-1 nets reproduce their recorded outputs bit for bit, save/load, and errors.

use std::path::PathBuf;

use alphanet::{
    AlphaNet, AlphaNetError, AlphaNetWorkspace, InputLayout, Mlp, MlpConfig, PolesInputBar,
};
use proptest::prelude::*;

mod common;
use common::{bound, eta_ellipse};

fn small(hidden: &[usize]) -> MlpConfig {
    MlpConfig {
        hidden: hidden.to_vec(),
        init_scale: 0.04,
    }
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

#[test]
fn default_net_shape_and_valid_poles() {
    let net = AlphaNet::new(InputLayout::single_ellipse(4), 2, &MlpConfig::default(), 1).unwrap();
    assert_eq!(
        (net.input_dim(), net.order(), net.num_params()),
        (9, 2, 11_302)
    );
    assert_eq!(net.layout(), InputLayout::single_ellipse(4));
    assert_eq!(net.mlp().layer_sizes(), &[9, 100, 100, 2]);
    assert_eq!(net.input_offset(), &[0.0; 9]);
    assert_eq!(net.input_scale(), &[1.0; 9]);
    let e = [0.1, -0.05, 6.0, 4.0, 0.3];
    let x0 = [-1.0, 0.1, 0.3, -0.1];
    let eta0 = eta_ellipse([e[0], e[1]], [e[2], e[3]], e[4], &x0, 2);
    let mut ws = net.workspace();
    let mut p = [0.0; 2];
    net.poles(&e, &x0, &[], &eta0, 0.1, &mut ws, &mut p)
        .unwrap();
    for i in 1..=2 {
        assert!(p[i - 1] >= bound(&eta0, &p, i, 0.1).0);
    }
    assert_eq!(ws.head().poles(), &p);
    assert_eq!(ws.output().len(), 2);
    assert!(ws.has_forward());
}

/// Values recorded with the previous version of this crate (input `[e, x_0]`, no
/// normalisation) for the committed version-1 file: the file loads as the single-ellipse
/// layout with the identity normalisation, and forward and backward are bit-identical.
#[test]
fn v1_file_loads_and_reproduces_the_recorded_outputs_bit_for_bit() {
    let net = AlphaNet::load_json(fixture("v1_alphanet_double_integrator.json")).unwrap();
    assert_eq!(net.layout(), InputLayout::single_ellipse(4));
    assert_eq!(net.mlp().layer_sizes(), &[9, 3, 2]);
    assert_eq!(
        (net.input_offset(), net.input_scale()),
        (&[0.0; 9][..], &[1.0; 9][..])
    );
    let e = [0.1, -0.05, 6.0, 4.0, 0.3];
    let x0 = [-1.0, 0.1, 0.3, -0.1];
    let mut ws = net.workspace();
    let mut p = [0.0; 2];
    net.poles(&e, &x0, &[], &[4.5, -1.25], 0.1, &mut ws, &mut p)
        .unwrap();
    assert_eq!(p, [2.163630215671128, 3.1047189787316056]);
    assert_eq!(ws.output(), &[2.163630215671128, 3.1047189787316056]);
    let mut grad = vec![0.0; net.num_params()];
    let (mut e_bar, mut x0_bar, mut eta0_bar) = ([0.0; 5], [0.0; 4], [0.0; 2]);
    net.poles_backward(
        &mut ws,
        &[1.0, -0.5],
        &mut grad,
        Some(PolesInputBar {
            e_bar: &mut e_bar,
            x0_bar: &mut x0_bar,
            context_bar: &mut [],
            eta0_bar: &mut eta0_bar,
        }),
    )
    .unwrap();
    let want_grad = [
        0.006389155342568429,
        -0.0031945776712842145,
        0.3833493205541057,
        0.25556621370273713,
        0.019167466027705284,
        -0.06389155342568428,
        0.006389155342568429,
        0.019167466027705284,
        -0.006389155342568429,
        0.016126836474519377,
        -0.008063418237259689,
        0.9676101884711625,
        0.6450734589807751,
        0.04838050942355813,
        -0.16126836474519377,
        0.016126836474519377,
        0.04838050942355813,
        -0.016126836474519377,
        -0.0030211213905233765,
        0.0015105606952616883,
        -0.18126728343140258,
        -0.12084485562093505,
        -0.009063364171570129,
        0.030211213905233764,
        -0.0030211213905233765,
        -0.009063364171570129,
        0.0030211213905233765,
        0.06389155342568428,
        0.16126836474519377,
        -0.030211213905233764,
        3.6492473678241484,
        3.3746947309050164,
        4.033804469856901,
        -1.8246236839120742,
        -1.6873473654525082,
        -2.0169022349284504,
        1.0,
        -0.5,
    ];
    assert_eq!(bits(&grad), bits(&want_grad));
    assert_eq!(
        e_bar,
        [
            0.04387616727166442,
            0.030995073601390716,
            0.05756152375121552,
            0.07480430321758659,
            0.08091341500722032
        ]
    );
    assert_eq!(
        x0_bar,
        [
            0.03336824495728314,
            0.009150758502509215,
            0.042370508290579215,
            0.05174920519295489
        ]
    );
    assert_eq!(eta0_bar, [0.0, 0.0]);

    // Saved again it is a version-2 file that loads back to the same net.
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("alphanet-net-v1");
    std::fs::create_dir_all(&d).unwrap();
    let path = d.join("model.json");
    net.save_json(&path).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(
        text.starts_with(r#"{"format":"alphanet.net","format_version":2,"checksum":"fnv1a64:"#)
    );
    assert_eq!(AlphaNet::load_json(&path).unwrap(), net);
}

fn layout_3_2_2() -> InputLayout {
    InputLayout {
        env_dim: 3,
        state_dim: 2,
        context_dim: 2,
    }
}

/// `u = (l_0 - offset) .* scale` exactly, and `dL/dl_0 = dL/du .* scale` exactly: the
/// normalised net agrees bit for bit with the identity-normalised one fed `u` by hand.
#[test]
fn normalization_is_exactly_offset_then_scale_and_the_backward_chains_through_it() {
    let offset = vec![0.3, -6.0, 1.5, 0.25, -0.125, 4.0, 0.0];
    let scale = vec![2.0, 0.1, -3.0, 1.0, 1e-3, -0.5, 7.0];
    // init_scale 1: outputs well above the bounds, so both poles take the network branch
    // and the input gradient is non-zero.
    let cfg = MlpConfig {
        hidden: vec![6, 5],
        init_scale: 1.0,
    };
    let plain = AlphaNet::new(layout_3_2_2(), 2, &cfg, 11).unwrap();
    let normed = plain
        .clone()
        .with_normalization(offset.clone(), scale.clone())
        .unwrap();
    let (e, x0, c) = ([0.7, 6.5, -0.2], [1.0, -0.4], [3.0, 0.9]);
    let raw: Vec<f64> = e.iter().chain(&x0).chain(&c).copied().collect();
    let u: Vec<f64> = raw
        .iter()
        .zip(&offset)
        .zip(&scale)
        .map(|((x, a), s)| (x - a) * s)
        .collect();
    let eta0 = [1.0, -2.0];
    let (mut ws_n, mut ws_p) = (normed.workspace(), plain.workspace());
    let (mut p_n, mut p_p) = ([0.0; 2], [0.0; 2]);
    normed
        .poles(&e, &x0, &c, &eta0, 0.1, &mut ws_n, &mut p_n)
        .unwrap();
    plain
        .poles(&u[..3], &u[3..5], &u[5..], &eta0, 0.1, &mut ws_p, &mut p_p)
        .unwrap();
    assert_eq!(bits(ws_n.input()), bits(&u));
    assert_eq!(bits(&p_n), bits(&p_p));
    assert_eq!(ws_n.head().bound_active(), &[false, false]);

    let run = |net: &AlphaNet, ws: &mut AlphaNetWorkspace| {
        let mut grad = vec![0.0; net.num_params()];
        let mut bars = (vec![0.0; 3], vec![0.0; 2], vec![0.0; 2], vec![0.0; 2]);
        net.poles_backward(
            ws,
            &[0.8, -1.3],
            &mut grad,
            Some(PolesInputBar {
                e_bar: &mut bars.0,
                x0_bar: &mut bars.1,
                context_bar: &mut bars.2,
                eta0_bar: &mut bars.3,
            }),
        )
        .unwrap();
        let raw_bar: Vec<f64> = [bars.0, bars.1, bars.2].concat();
        (grad, raw_bar, bars.3)
    };
    let (grad_n, raw_bar_n, eta_bar_n) = run(&normed, &mut ws_n);
    let (grad_p, u_bar, eta_bar_p) = run(&plain, &mut ws_p);
    assert_eq!(bits(&grad_n), bits(&grad_p));
    assert_eq!(bits(&eta_bar_n), bits(&eta_bar_p));
    let chained: Vec<f64> = u_bar.iter().zip(&scale).map(|(g, s)| g * s).collect();
    assert_eq!(bits(&raw_bar_n), bits(&chained));
    assert!(raw_bar_n.iter().any(|&g| g != 0.0));
}

#[derive(Debug, Clone)]
struct Case {
    layout: InputLayout,
    hidden: Vec<usize>,
    params: Vec<f64>,
    offset: Vec<f64>,
    scale: Vec<f64>,
    /// `[e, x_0, c]`.
    raw: Vec<f64>,
    eta0: Vec<f64>,
    eps: f64,
    c: Vec<f64>,
    d_params: Vec<f64>,
    d_raw: Vec<f64>,
    d_eta: Vec<f64>,
}

fn ellipse() -> impl Strategy<Value = [f64; 5]> {
    (
        -0.3f64..0.3,
        -0.3f64..0.3,
        3.0f64..12.0,
        3.0f64..12.0,
        -1.5f64..1.5,
    )
        .prop_map(|(a, b, c, d, e)| [a, b, c, d, e])
}

/// A normalisation scale of magnitude `10^(-2..2)` and either sign.
fn scale_entry() -> impl Strategy<Value = f64> {
    (-2.0f64..2.0, any::<bool>())
        .prop_map(|(k, neg)| if neg { -10f64.powf(k) } else { 10f64.powf(k) })
}

/// Any layout with `env_dim, state_dim in 1..=6`, `context_dim in 0..=3`, order `r` in
/// `1..=3`, small nets with parameters in `(-0.5, 0.5)` (so both head branches and both
/// ReLU states occur), normalisations with extreme scales, and `eta0` of a start outside
/// a random ellipse (the chain state that gives `eta0` is independent of the net's input:
/// the net treats `eta0` as a separate input).
fn case() -> impl Strategy<Value = Case> {
    (
        1usize..=6,
        1usize..=6,
        0usize..=3,
        1usize..=3,
        prop::collection::vec(1usize..=6, 1..=2),
    )
        .prop_flat_map(|(env_dim, state_dim, context_dim, r, hidden)| {
            let layout = InputLayout {
                env_dim,
                state_dim,
                context_dim,
            };
            let input_dim = env_dim + state_dim + context_dim;
            let n_params = Mlp::param_count(input_dim, &hidden, r).unwrap();
            let v = |len, a: f64| prop::collection::vec(-a..a, len);
            (
                (
                    Just((layout, hidden)),
                    v(n_params, 0.5),
                    v(input_dim, 1.0),
                    prop::collection::vec(scale_entry(), input_dim),
                    v(input_dim, 1.5),
                ),
                (
                    ellipse(),
                    prop::collection::vec(-1.5f64..1.5, 2),
                    v(2 * r - 2, 0.5),
                    0.05f64..0.5,
                ),
                (v(r, 1.0), v(n_params, 1.0), v(input_dim, 1.0), v(r, 1.0)),
            )
                .prop_filter_map(
                    "start inside or near the obstacle",
                    move |(
                        ((layout, hidden), params, offset, scale, raw),
                        (ell, y0, dy, eps),
                        (c, d_params, d_raw, d_eta),
                    )| {
                        let chain: Vec<f64> = y0.iter().chain(&dy).copied().collect();
                        let eta0 =
                            eta_ellipse([ell[0], ell[1]], [ell[2], ell[3]], ell[4], &chain, r);
                        (eta0[0] >= 0.05).then_some(Case {
                            layout,
                            hidden,
                            params,
                            offset,
                            scale,
                            raw,
                            eta0,
                            eps,
                            c,
                            d_params,
                            d_raw,
                            d_eta,
                        })
                    },
                )
        })
}

fn net_of(case: &Case, params: &[f64]) -> AlphaNet {
    let input_dim = case.raw.len();
    let mlp = Mlp::from_params(input_dim, &case.hidden, case.c.len(), params.to_vec()).unwrap();
    AlphaNet::from_mlp(case.layout, mlp)
        .unwrap()
        .with_normalization(case.offset.clone(), case.scale.clone())
        .unwrap()
}

fn split<'a>(layout: &InputLayout, raw: &'a [f64]) -> (&'a [f64], &'a [f64], &'a [f64]) {
    (
        &raw[layout.env_range()],
        &raw[layout.state_range()],
        &raw[layout.context_range()],
    )
}

/// `c . p` and every branch taken (ReLU masks, head branches, the bounds' inner max).
fn eval(case: &Case, params: &[f64], raw: &[f64], eta0: &[f64]) -> (f64, Vec<bool>) {
    let net = net_of(case, params);
    let mut ws = net.workspace();
    let r = case.c.len();
    let mut p = vec![0.0; r];
    let (e, x0, ctx) = split(&case.layout, raw);
    net.poles(e, x0, ctx, eta0, case.eps, &mut ws, &mut p)
        .unwrap();
    let mut branches = Vec::new();
    let probe = net.mlp();
    let mut mws = probe.workspace();
    probe.forward(ws.input(), &mut mws).unwrap();
    for l in 1..probe.num_layers() {
        branches.extend(mws.activation(l).unwrap().iter().map(|&a| a > 0.0));
    }
    for i in 1..=r {
        let (b, ratio) = bound(eta0, &p, i, case.eps);
        branches.push(ws.output()[i - 1] <= b);
        branches.push(ratio > 0.0);
    }
    (case.c.iter().zip(&p).map(|(c, p)| c * p).sum(), branches)
}

fn shift(x: &[f64], d: &[f64], t: f64) -> Vec<f64> {
    x.iter().zip(d).map(|(x, d)| x + t * d).collect()
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(a, b)| a * b).sum()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(384))]

    /// One directional derivative through everything at once: parameters, the raw inputs
    /// `e`, `x_0`, `c` and `eta0` perturbed together, compared with the sum of the
    /// analytic parts. Kink filter: every ReLU and head branch must agree at the centre
    /// and both ends.
    #[test]
    fn poles_backward_matches_central_differences(case in case()) {
        let r = case.c.len();
        let l = case.layout;
        let net = net_of(&case, &case.params);
        let mut ws = net.workspace();
        let mut p = vec![0.0; r];
        let (e, x0, ctx) = split(&l, &case.raw);
        net.poles(e, x0, ctx, &case.eta0, case.eps, &mut ws, &mut p).unwrap();
        let mut grad = vec![0.0; net.num_params()];
        let mut e_bar = vec![0.0; l.env_dim];
        let mut x0_bar = vec![0.0; l.state_dim];
        let mut context_bar = vec![0.0; l.context_dim];
        let mut eta0_bar = vec![0.0; r];
        net.poles_backward(
            &mut ws,
            &case.c,
            &mut grad,
            Some(PolesInputBar {
                e_bar: &mut e_bar,
                x0_bar: &mut x0_bar,
                context_bar: &mut context_bar,
                eta0_bar: &mut eta0_bar,
            }),
        )
        .unwrap();
        let raw_bar: Vec<f64> = [&e_bar[..], &x0_bar, &context_bar].concat();
        let an = dot(&grad, &case.d_params) + dot(&raw_bar, &case.d_raw) + dot(&eta0_bar, &case.d_eta);

        let h = 1e-6;
        let at = |t: f64| {
            eval(
                &case,
                &shift(&case.params, &case.d_params, t),
                &shift(&case.raw, &case.d_raw, t),
                &shift(&case.eta0, &case.d_eta, t),
            )
        };
        let (_, b0) = at(0.0);
        let (lp, bp) = at(h);
        let (lm, bm) = at(-h);
        prop_assume!(b0 == bp && b0 == bm);
        let fd = (lp - lm) / (2.0 * h);
        let scale = 1.0 + [&grad[..], &raw_bar, &eta0_bar].iter().flat_map(|g| g.iter()).map(|g| g.abs()).sum::<f64>();
        prop_assume!(scale < 1e4);
        prop_assert!((an - fd).abs() <= 1e-6 * scale, "analytic {an}, fd {fd}, scale {scale}");

        // Without input gradients the parameter gradient is the same, bit for bit.
        let mut grad2 = vec![0.0; net.num_params()];
        net.poles_backward(&mut ws, &case.c, &mut grad2, None).unwrap();
        prop_assert_eq!(bits(&grad), bits(&grad2));
    }
}

#[test]
fn save_load_round_trip_with_context_and_normalization() {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("alphanet-net");
    std::fs::create_dir_all(&d).unwrap();
    let path = d.join("model.json");
    let layout = InputLayout {
        env_dim: 5,
        state_dim: 8,
        context_dim: 5,
    };
    let offset: Vec<f64> = (0..18).map(|i| 0.1 * f64::from(i) - 0.7).collect();
    let scale: Vec<f64> = (0..18).map(|i| (-1.5f64).powi(i % 5) / 3.0).collect();
    let net = AlphaNet::new(layout, 4, &small(&[16, 16]), 3)
        .unwrap()
        .with_normalization(offset, scale)
        .unwrap();
    net.save_json(&path).unwrap();
    let back = AlphaNet::load_json(&path).unwrap();
    assert_eq!(back, net);
    assert_eq!(bits(back.input_scale()), bits(net.input_scale()));
    assert_eq!(bits(back.input_offset()), bits(net.input_offset()));
    assert_eq!((back.layout(), back.order()), (layout, 4));
    assert_eq!(
        (
            back.env_dim(),
            back.state_dim(),
            back.context_dim(),
            back.input_dim()
        ),
        (5, 8, 5, 18)
    );

    let json = serde_json::to_string(&net).unwrap();
    assert_eq!(serde_json::from_str::<AlphaNet>(&json).unwrap(), net);

    // A version-2 bare MLP file has no layout: refused, with the way out in the message.
    Mlp::new(13, 4, &small(&[3]), 0)
        .unwrap()
        .save_json(&path)
        .unwrap();
    let err = AlphaNet::load_json(&path).unwrap_err();
    assert!(
        matches!(&err, AlphaNetError::Foreign { expected, detail, .. }
            if expected == "alphanet.net" && detail.contains("Mlp::load_json")),
        "{err}"
    );
}

#[test]
fn version_1_file_with_input_dim_5_is_not_an_alpha_net() {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("alphanet-net-v1-bad");
    std::fs::create_dir_all(&d).unwrap();
    let path = d.join("model.json");
    let mut v: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(fixture("v1_alphanet_double_integrator.json")).unwrap(),
    )
    .unwrap();
    // 5 -> 3 -> 2 has 5 * 3 + 3 + 3 * 2 + 2 = 26 parameters.
    v["input_dim"] = 5.into();
    v["params"] = serde_json::json!(vec![0.1; 26]);
    std::fs::write(&path, v.to_string()).unwrap();
    assert_eq!(Mlp::load_json(&path).unwrap().input_dim(), 5);
    let err = AlphaNet::load_json(&path).unwrap_err();
    let AlphaNetError::InvalidContent { source, .. } = &err else {
        panic!("{err}")
    };
    assert!(matches!(**source, AlphaNetError::NotAnAlphaNet(5)), "{err}");
}

#[test]
fn construction_errors_name_the_field() {
    let zero = |layout| {
        AlphaNet::new(layout, 2, &small(&[3]), 0)
            .unwrap_err()
            .to_string()
    };
    assert_eq!(
        zero(InputLayout {
            env_dim: 0,
            state_dim: 4,
            context_dim: 0
        }),
        "layout.env_dim must be at least 1, got 0"
    );
    assert_eq!(
        zero(InputLayout {
            env_dim: 5,
            state_dim: 0,
            context_dim: 3
        }),
        "layout.state_dim must be at least 1, got 0"
    );
    let ok = InputLayout {
        env_dim: 2,
        state_dim: 3,
        context_dim: 0,
    };
    assert_eq!(
        AlphaNet::new(ok, 0, &small(&[3]), 0)
            .unwrap_err()
            .to_string(),
        "order must be at least 1, got 0"
    );
    assert_eq!(
        AlphaNet::from_mlp(ok, Mlp::new(6, 2, &small(&[3]), 0).unwrap())
            .unwrap_err()
            .to_string(),
        "input layout InputLayout { env_dim: 2, state_dim: 3, context_dim: 0 } needs \
         input_dim = env_dim + state_dim + context_dim = 5, the network has input_dim = 6"
    );
    assert!(matches!(
        AlphaNet::from_legacy_mlp(Mlp::new(5, 1, &small(&[3]), 0).unwrap()),
        Err(AlphaNetError::NotAnAlphaNet(5))
    ));

    let net = AlphaNet::new(ok, 2, &small(&[3]), 0).unwrap();
    let err = net
        .clone()
        .with_normalization(vec![0.0; 4], vec![1.0; 5])
        .unwrap_err();
    assert_eq!(err.to_string(), "input_offset has length 4, expected 5");
    let err = net
        .clone()
        .with_normalization(vec![0.0; 5], vec![1.0; 6])
        .unwrap_err();
    assert_eq!(err.to_string(), "input_scale has length 6, expected 5");
    let err = net
        .clone()
        .with_normalization(vec![0.0, 0.0, f64::NAN, 0.0, 0.0], vec![1.0; 5])
        .unwrap_err();
    assert_eq!(err.to_string(), "input_offset[2] is not finite: NaN");
    for (bad, shown) in [
        (0.0, "0"),
        (-0.0, "-0"),
        (f64::INFINITY, "inf"),
        (f64::NAN, "NaN"),
    ] {
        let err = net
            .clone()
            .with_normalization(vec![0.0; 5], vec![1.0, 1.0, 1.0, bad, 1.0])
            .unwrap_err();
        assert_eq!(
            err.to_string(),
            format!("input_scale[3] must be finite and non-zero, got {shown}")
        );
    }
}

#[test]
fn call_errors_name_the_field_and_leave_no_forward() {
    let layout = InputLayout {
        env_dim: 5,
        state_dim: 4,
        context_dim: 2,
    };
    let net = AlphaNet::new(layout, 2, &small(&[4]), 0).unwrap();
    let mut ws = net.workspace();
    let mut p = [0.0; 2];
    let mut grad = vec![0.0; net.num_params()];
    let e = [0.0, 0.0, 6.0, 6.0, 0.0];
    let x0 = [1.0, 0.0, 0.0, 0.0];
    let ctx = [0.5, -0.5];
    let eta0 = [5.0, 0.0];
    assert!(matches!(
        net.poles_backward(&mut ws, &[1.0, 1.0], &mut grad, None),
        Err(AlphaNetError::BackwardBeforeForward(_))
    ));

    // A good forward, then a failing one: the failing one discards the forward pass, so
    // a backward cannot silently use the stale tape.
    /// `(e, x0, context, message)` of a call that must fail.
    type Failing<'a> = (&'a [f64], &'a [f64], &'a [f64], &'a str);
    let failing: [Failing<'_>; 6] = [
        (&e[..4], &x0, &ctx, "e has length 4, expected 5"),
        (&e, &x0[..3], &ctx, "x0 has length 3, expected 4"),
        (&e, &x0, &ctx[..1], "context has length 1, expected 2"),
        (
            &[0.0, 0.0, 6.0, f64::NAN, 0.0],
            &x0,
            &ctx,
            "e[3] is not finite: NaN",
        ),
        (
            &e,
            &[1.0, f64::INFINITY, 0.0, 0.0],
            &ctx,
            "x0[1] is not finite: inf",
        ),
        (
            &e,
            &x0,
            &[0.5, f64::NEG_INFINITY],
            "context[1] is not finite: -inf",
        ),
    ];
    for (e_in, x_in, c_in, msg) in failing {
        net.poles(&e, &x0, &ctx, &eta0, 0.1, &mut ws, &mut p)
            .unwrap();
        let err = net
            .poles(e_in, x_in, c_in, &eta0, 0.1, &mut ws, &mut p)
            .unwrap_err();
        assert_eq!(err.to_string(), msg);
        assert!(!ws.has_forward());
        assert!(matches!(
            net.poles_backward(&mut ws, &[1.0, 1.0], &mut grad, None),
            Err(AlphaNetError::BackwardBeforeForward(_))
        ));
    }

    // Finite inputs whose normalisation overflows.
    let huge = net
        .clone()
        .with_normalization(vec![0.0; 11], vec![1e300; 11])
        .unwrap();
    let mut hws = huge.workspace();
    let err = huge
        .poles(
            &e,
            &[1e10, 0.0, 0.0, 0.0],
            &ctx,
            &eta0,
            0.1,
            &mut hws,
            &mut p,
        )
        .unwrap_err();
    assert_eq!(err.to_string(), "normalized input[5] is not finite: inf");

    // A start inside the obstacle: the head refuses, and so does the backward after it.
    let err = net
        .poles(&e, &[0.0; 4], &ctx, &[-1.0, 0.0], 0.1, &mut ws, &mut p)
        .unwrap_err();
    assert!(matches!(err, AlphaNetError::Bound { i: 1, .. }), "{err}");
    assert!(grad.iter().all(|&g| g == 0.0));

    // Wrong gradient slices: refused before anything is written.
    net.poles(&e, &x0, &ctx, &eta0, 0.1, &mut ws, &mut p)
        .unwrap();
    for (which, msg) in [
        "e_bar has length 1, expected 5",
        "x0_bar has length 1, expected 4",
        "context_bar has length 1, expected 2",
        "eta0_bar has length 1, expected 2",
    ]
    .into_iter()
    .enumerate()
    {
        let mut slots = [vec![0.0; 5], vec![0.0; 4], vec![0.0; 2], vec![0.0; 2]];
        slots[which] = vec![0.0; 1];
        let [a, b, c, d] = &mut slots;
        let bars = PolesInputBar {
            e_bar: a,
            x0_bar: b,
            context_bar: c,
            eta0_bar: d,
        };
        let err = net
            .poles_backward(&mut ws, &[1.0, 1.0], &mut grad, Some(bars))
            .unwrap_err();
        assert_eq!(err.to_string(), msg);
        assert!(slots.iter().all(|v| v.iter().all(|&g| g == 0.0)));
    }
    assert!(grad.iter().all(|&g| g == 0.0));
    let err = net
        .poles_backward(&mut ws, &[1.0, 1.0], &mut grad[1..], None)
        .unwrap_err();
    assert_eq!(
        err.to_string(),
        format!(
            "grad has length {}, expected {}",
            net.num_params() - 1,
            net.num_params()
        )
    );

    let other = AlphaNet::new(layout, 2, &small(&[5]), 0).unwrap();
    let mut other_ws = other.workspace();
    let err = net
        .poles(&e, &x0, &ctx, &eta0, 0.1, &mut other_ws, &mut p)
        .unwrap_err();
    assert!(matches!(err, AlphaNetError::WorkspaceMismatch { .. }));
}
