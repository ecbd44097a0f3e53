//! The alpha-net (MLP + bounded head): poles are valid, the backward from `dL/dp` to the
//! parameters and inputs matches central finite differences, save/load, and errors.

use alphanet::{AlphaNet, AlphaNetError, ENV_DIM, Mlp, MlpConfig, PolesInputBar};
use proptest::prelude::*;

mod common;
use common::{bound, eta_ellipse};

#[test]
fn default_net_shape_and_valid_poles() {
    let net = AlphaNet::new(4, 2, &MlpConfig::default(), 1).unwrap();
    assert_eq!(
        (net.state_dim(), net.order(), net.num_params()),
        (4, 2, 11_302)
    );
    assert_eq!(net.mlp().layer_sizes(), &[9, 100, 100, 2]);
    let e = [0.1, -0.05, 6.0, 4.0, 0.3];
    let x0 = [-1.0, 0.1, 0.3, -0.1];
    let eta0 = eta_ellipse([e[0], e[1]], [e[2], e[3]], e[4], &x0, 2);
    let mut ws = net.workspace();
    let mut p = [0.0; 2];
    net.poles(&e, &x0, &eta0, 0.1, &mut ws, &mut p).unwrap();
    for i in 1..=2 {
        assert!(p[i - 1] >= bound(&eta0, &p, i, 0.1).0);
    }
    assert_eq!(ws.head().poles(), &p);
    assert_eq!(ws.output().len(), 2);
}

#[derive(Debug, Clone)]
struct Case {
    n: usize,
    hidden: Vec<usize>,
    params: Vec<f64>,
    e: [f64; ENV_DIM],
    x0: Vec<f64>,
    eps: f64,
    c: Vec<f64>,
    d_params: Vec<f64>,
    d_e: [f64; ENV_DIM],
    d_x0: Vec<f64>,
    d_eta: Vec<f64>,
}

fn env() -> impl Strategy<Value = [f64; ENV_DIM]> {
    (
        -0.3f64..0.3,
        -0.3f64..0.3,
        3.0f64..12.0,
        3.0f64..12.0,
        -1.5f64..1.5,
    )
        .prop_map(|(a, b, c, d, e)| [a, b, c, d, e])
}

fn unit5() -> impl Strategy<Value = [f64; ENV_DIM]> {
    prop::array::uniform5(-1.0f64..1.0)
}

/// Planar chains of order r = 1..3 (n = 2r), small nets with parameters in (-0.5, 0.5)
/// so that both head branches and both ReLU states occur, starts outside the ellipse.
fn case() -> impl Strategy<Value = Case> {
    (1usize..=3, prop::collection::vec(1usize..=6, 1..=2)).prop_flat_map(|(r, hidden)| {
        let n = 2 * r;
        let mut sizes = vec![ENV_DIM + n];
        sizes.extend(&hidden);
        sizes.push(r);
        let n_params: usize = sizes.windows(2).map(|w| w[0] * w[1] + w[1]).sum();
        let v = |len, a: f64| prop::collection::vec(-a..a, len);
        (
            (Just(hidden), v(n_params, 0.5), env()),
            (
                prop::collection::vec(-1.5f64..1.5, 2),
                v(n - 2, 0.5),
                0.05f64..0.5,
            ),
            (v(r, 1.0), v(n_params, 1.0), unit5(), v(n, 1.0), v(r, 1.0)),
        )
            .prop_filter_map(
                "start inside or near the obstacle",
                move |((hidden, params, e), (y0, dy, eps), (c, d_params, d_e, d_x0, d_eta))| {
                    let x0: Vec<f64> = y0.iter().chain(&dy).copied().collect();
                    let eta0 = eta_ellipse([e[0], e[1]], [e[2], e[3]], e[4], &x0, r);
                    (eta0[0] >= 0.05).then_some(Case {
                        n,
                        hidden,
                        params,
                        e,
                        x0,
                        eps,
                        c,
                        d_params,
                        d_e,
                        d_x0,
                        d_eta,
                    })
                },
            )
    })
}

fn net_of(case: &Case, params: &[f64]) -> AlphaNet {
    let r = case.c.len();
    AlphaNet::from_mlp(
        Mlp::from_params(ENV_DIM + case.n, &case.hidden, r, params.to_vec()).unwrap(),
    )
    .unwrap()
}

fn eta0_of(case: &Case) -> Vec<f64> {
    let e = case.e;
    eta_ellipse([e[0], e[1]], [e[2], e[3]], e[4], &case.x0, case.c.len())
}

/// `c . p` and every branch taken (ReLU masks, head branches, the bounds' inner max).
fn eval(
    case: &Case,
    params: &[f64],
    e: &[f64; ENV_DIM],
    x0: &[f64],
    eta0: &[f64],
) -> (f64, Vec<bool>) {
    let net = net_of(case, params);
    let mut ws = net.workspace();
    let r = case.c.len();
    let mut p = vec![0.0; r];
    net.poles(e, x0, eta0, case.eps, &mut ws, &mut p).unwrap();
    let mut branches = Vec::new();
    let probe = net.mlp();
    let mut mws = probe.workspace();
    let input: Vec<f64> = e.iter().chain(x0).copied().collect();
    probe.forward(&input, &mut mws).unwrap();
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

    /// One directional derivative through everything at once: parameters, `e`, `x_0` and
    /// `eta0` perturbed together, compared with the sum of the four analytic parts.
    /// Kink filter: every ReLU and head branch must agree at the centre and both ends.
    #[test]
    fn poles_backward_matches_central_differences(case in case()) {
        let r = case.c.len();
        let eta0 = eta0_of(&case);
        let net = net_of(&case, &case.params);
        let mut ws = net.workspace();
        let mut p = vec![0.0; r];
        net.poles(&case.e, &case.x0, &eta0, case.eps, &mut ws, &mut p).unwrap();
        let mut grad = vec![0.0; net.num_params()];
        let mut e_bar = [0.0; ENV_DIM];
        let mut x0_bar = vec![0.0; case.n];
        let mut eta0_bar = vec![0.0; r];
        net.poles_backward(
            &mut ws,
            &case.c,
            &mut grad,
            Some(PolesInputBar { e_bar: &mut e_bar, x0_bar: &mut x0_bar, eta0_bar: &mut eta0_bar }),
        )
        .unwrap();
        let an = dot(&grad, &case.d_params) + dot(&e_bar, &case.d_e) + dot(&x0_bar, &case.d_x0)
            + dot(&eta0_bar, &case.d_eta);

        let h = 1e-6;
        let at = |t: f64| {
            let e: [f64; ENV_DIM] = shift(&case.e, &case.d_e, t).try_into().unwrap();
            eval(
                &case,
                &shift(&case.params, &case.d_params, t),
                &e,
                &shift(&case.x0, &case.d_x0, t),
                &shift(&eta0, &case.d_eta, t),
            )
        };
        let (_, b0) = at(0.0);
        let (lp, bp) = at(h);
        let (lm, bm) = at(-h);
        prop_assume!(b0 == bp && b0 == bm);
        let fd = (lp - lm) / (2.0 * h);
        let scale = 1.0 + [&grad[..], &e_bar, &x0_bar, &eta0_bar].iter().flat_map(|g| g.iter()).map(|g| g.abs()).sum::<f64>();
        prop_assume!(scale < 1e4);
        prop_assert!((an - fd).abs() <= 1e-6 * scale, "analytic {an}, fd {fd}, scale {scale}");

        // Without input gradients the parameter gradient is the same, bit for bit.
        let mut grad2 = vec![0.0; net.num_params()];
        net.poles_backward(&mut ws, &case.c, &mut grad2, None).unwrap();
        prop_assert_eq!(grad, grad2);
    }
}

#[test]
fn save_load_round_trip_and_wrong_input_dim() {
    let d = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("alphanet-net");
    std::fs::create_dir_all(&d).unwrap();
    let path = d.join("model.json");
    let net = AlphaNet::new(
        8,
        4,
        &MlpConfig {
            hidden: vec![16, 16],
            init_scale: 0.04,
        },
        3,
    )
    .unwrap();
    net.save_json(&path).unwrap();
    let back = AlphaNet::load_json(&path).unwrap();
    assert_eq!(back, net);
    assert_eq!((back.state_dim(), back.order()), (8, 4));

    Mlp::new(5, 2, &MlpConfig::default(), 0)
        .unwrap()
        .save_json(&path)
        .unwrap();
    let err = AlphaNet::load_json(&path).unwrap_err();
    let AlphaNetError::InvalidContent { source, .. } = &err else {
        panic!("{err}")
    };
    assert!(matches!(**source, AlphaNetError::NotAnAlphaNet(5)), "{err}");

    let json = serde_json::to_string(&net).unwrap();
    assert_eq!(serde_json::from_str::<AlphaNet>(&json).unwrap(), net);
}

#[test]
fn errors_are_typed() {
    assert!(matches!(
        AlphaNet::new(0, 2, &MlpConfig::default(), 0),
        Err(AlphaNetError::ZeroDimension { .. })
    ));
    let net = AlphaNet::new(
        4,
        2,
        &MlpConfig {
            hidden: vec![4],
            init_scale: 0.04,
        },
        0,
    )
    .unwrap();
    let mut ws = net.workspace();
    let mut p = [0.0; 2];
    let mut grad = vec![0.0; net.num_params()];
    let e = [0.0, 0.0, 6.0, 6.0, 0.0];
    assert!(matches!(
        net.poles_backward(&mut ws, &[1.0, 1.0], &mut grad, None),
        Err(AlphaNetError::BackwardBeforeForward(_))
    ));
    let err = net
        .poles(&e, &[1.0, 0.0, 0.0], &[5.0, 0.0], 0.1, &mut ws, &mut p)
        .unwrap_err();
    assert!(matches!(
        err,
        AlphaNetError::LengthMismatch {
            what: "x0",
            expected: 4,
            found: 3
        }
    ));
    let err = net
        .poles(
            &[0.0, 0.0, 6.0, f64::NAN, 0.0],
            &[1.0, 0.0, 0.0, 0.0],
            &[5.0, 0.0],
            0.1,
            &mut ws,
            &mut p,
        )
        .unwrap_err();
    assert!(matches!(
        err,
        AlphaNetError::NonFinite {
            what: "input",
            index: 3,
            ..
        }
    ));

    // A start inside the obstacle: the head refuses, and so does the backward after it.
    net.poles(&e, &[1.0, 0.0, 0.0, 0.0], &[5.0, 0.0], 0.1, &mut ws, &mut p)
        .unwrap();
    let err = net
        .poles(
            &e,
            &[0.0, 0.0, 0.0, 0.0],
            &[-1.0, 0.0],
            0.1,
            &mut ws,
            &mut p,
        )
        .unwrap_err();
    assert!(matches!(err, AlphaNetError::Bound { i: 1, .. }), "{err}");
    assert!(matches!(
        net.poles_backward(&mut ws, &[1.0, 1.0], &mut grad, None),
        Err(AlphaNetError::BackwardBeforeForward(_))
    ));
    assert!(grad.iter().all(|&g| g == 0.0));

    let other = AlphaNet::new(
        4,
        2,
        &MlpConfig {
            hidden: vec![5],
            init_scale: 0.04,
        },
        0,
    )
    .unwrap();
    let mut other_ws = other.workspace();
    let err = net
        .poles(
            &e,
            &[1.0, 0.0, 0.0, 0.0],
            &[5.0, 0.0],
            0.1,
            &mut other_ws,
            &mut p,
        )
        .unwrap_err();
    assert!(matches!(err, AlphaNetError::WorkspaceMismatch { .. }));
    assert!(matches!(
        AlphaNet::from_mlp(Mlp::new(5, 1, &MlpConfig::default(), 0).unwrap()),
        Err(AlphaNetError::NotAnAlphaNet(5))
    ));
}
