//! MLP forward/backward: hand-checked values, the ReLU kink convention, accumulation,
//! errors, seeded initialisation, and the backward against central finite differences
//! (proptest over small random architectures).

use alphanet::{AlphaNetError, Mlp, MlpConfig};
use proptest::prelude::*;

/// 2 -> 2 -> 1 with `W1 = [[1, -1], [2, 1]]`, `b1 = [b1_0, -3]`, `W2 = [[3, -2]]`, `b2 = 1`.
fn tiny(b1_0: f64) -> Mlp {
    Mlp::from_params(
        2,
        &[2],
        1,
        vec![1.0, -1.0, 2.0, 1.0, b1_0, -3.0, 3.0, -2.0, 1.0],
    )
    .expect("valid tiny net")
}

#[test]
fn hand_checked_forward_and_backward() {
    // x = [1, 2]: z1 = [-0.5, 1], a1 = [0, 1], o = 3*0 - 2*1 + 1 = -1.
    let net = tiny(0.5);
    let mut ws = net.workspace();
    assert_eq!(net.forward(&[1.0, 2.0], &mut ws).unwrap(), &[-1.0]);
    assert_eq!(ws.activation(1).unwrap(), &[0.0, 1.0]);
    let mut grad = vec![0.0; net.num_params()];
    let mut x_bar = [0.0; 2];
    net.backward(&mut ws, &[1.0], &mut grad, Some(&mut x_bar))
        .unwrap();
    // delta1 = [3, -2] masked by [0, 1] = [0, -2]; dW1 = delta1 x^T; dW2 = a1; dx = W1^T delta1.
    assert_eq!(grad, vec![0.0, 0.0, -2.0, -4.0, 0.0, -2.0, 0.0, 1.0, 1.0]);
    assert_eq!(x_bar, [-4.0, -2.0]);
}

#[test]
fn relu_derivative_at_the_kink_is_zero() {
    // b1_0 = 1 puts unit 0 exactly at z = 0: ReLU'(0) = 0, so no gradient reaches row 0.
    let net = tiny(1.0);
    let mut ws = net.workspace();
    net.forward(&[1.0, 2.0], &mut ws).unwrap();
    assert_eq!(ws.activation(1).unwrap(), &[0.0, 1.0]);
    let mut grad = vec![0.0; net.num_params()];
    net.backward(&mut ws, &[1.0], &mut grad, None).unwrap();
    assert_eq!(&grad[..2], &[0.0, 0.0]);
    assert_eq!(grad[4], 0.0);
}

#[test]
fn backward_accumulates() {
    let net = tiny(0.5);
    let mut ws = net.workspace();
    net.forward(&[1.0, 2.0], &mut ws).unwrap();
    let mut once = vec![0.0; net.num_params()];
    net.backward(&mut ws, &[1.0], &mut once, None).unwrap();
    let mut twice = vec![10.0; net.num_params()];
    let mut x_bar = [1.0, 1.0];
    net.backward(&mut ws, &[1.0], &mut twice, Some(&mut x_bar))
        .unwrap();
    net.backward(&mut ws, &[1.0], &mut twice, Some(&mut x_bar))
        .unwrap();
    for (a, b) in once.iter().zip(&twice) {
        assert_eq!(*b, 10.0 + 2.0 * a);
    }
    assert_eq!(x_bar, [1.0 - 8.0, 1.0 - 4.0]);
}

#[test]
fn layout_ranges_match_the_documented_flat_layout() {
    let net = Mlp::new(
        3,
        2,
        &MlpConfig {
            hidden: vec![4],
            init_scale: 0.04,
        },
        0,
    )
    .unwrap();
    assert_eq!(net.weight_range(0), Some(0..12));
    assert_eq!(net.bias_range(0), Some(12..16));
    assert_eq!(net.weight_range(1), Some(16..24));
    assert_eq!(net.bias_range(1), Some(24..26));
    assert_eq!(net.weight_range(2), None);
    assert_eq!(net.num_params(), 26);
    // W row-major: perturbing W_0[1][2] changes only hidden unit 1 by 1 * x_2.
    let mut probe = net.clone();
    probe.params_mut()[3 + 2] += 1.0;
    let (mut ws, mut ws_p) = (net.workspace(), probe.workspace());
    net.forward(&[0.0, 0.0, 0.5], &mut ws).unwrap();
    probe.forward(&[0.0, 0.0, 0.5], &mut ws_p).unwrap();
    let (a, b) = (ws.activation(1).unwrap(), ws_p.activation(1).unwrap());
    assert_eq!(a[0], b[0]);
    assert!((b[1] - a[1] - 0.5).abs() < 1e-15);
    assert_eq!((a[2], a[3]), (b[2], b[3]));
}

#[test]
fn default_architecture() {
    let net = Mlp::new(9, 2, &MlpConfig::default(), 3).unwrap();
    assert_eq!(net.layer_sizes(), &[9, 100, 100, 2]);
    assert_eq!(net.hidden_sizes(), &[100, 100]);
    assert_eq!(
        (net.input_dim(), net.output_dim(), net.num_layers()),
        (9, 2, 3)
    );
    assert_eq!(net.num_params(), 11_302);
}

#[test]
fn same_seed_same_params_different_seed_different_params() {
    let cfg = MlpConfig::default();
    let a = Mlp::new(9, 2, &cfg, 11).unwrap();
    let b = Mlp::new(9, 2, &cfg, 11).unwrap();
    let c = Mlp::new(9, 2, &cfg, 12).unwrap();
    let bits = |m: &Mlp| m.params().iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&a), bits(&b));
    assert_ne!(a.params(), c.params());
    assert!(
        a.params()
            .iter()
            .zip(c.params())
            .filter(|(x, y)| x == y)
            .count()
            < 10
    );
}

#[test]
fn initialisation_is_uniform_in_zero_to_scale() {
    for scale in [0.04, 2.5] {
        let cfg = MlpConfig {
            hidden: vec![100, 100],
            init_scale: scale,
        };
        let net = Mlp::new(9, 2, &cfg, 5).unwrap();
        let p = net.params();
        assert!(p.iter().all(|&w| w > 0.0 && w < scale));
        // Mean of 11302 U(0, s) draws: s/2 with std s/sqrt(12 * 11302) ~ 0.0027 s.
        let mean = p.iter().sum::<f64>() / p.len() as f64;
        assert!(
            (mean / scale - 0.5).abs() < 0.02,
            "mean {mean} for scale {scale}"
        );
    }
}

/// Pins the generator and the draw order: a change here breaks reproducing old runs. The
/// values were checked against an independent (Python) implementation of SplitMix64
/// seeding + xoshiro256++ + rand's `Open01` mantissa construction.
#[test]
fn initialisation_regression_seed_0() {
    let net = Mlp::new(
        2,
        1,
        &MlpConfig {
            hidden: vec![2],
            init_scale: 1.0,
        },
        0,
    )
    .unwrap();
    let expected = [
        0.3245752680314068,
        0.38223929651167354,
        0.3596172076473553,
        0.011455508934653635,
        0.49527006868383106,
        0.020565239559745874,
        0.8572473990158934,
        0.8455088078683693,
        0.294885672661202,
    ];
    assert_eq!(net.params(), &expected);
    let scaled = Mlp::new(
        2,
        1,
        &MlpConfig {
            hidden: vec![2],
            init_scale: 0.04,
        },
        0,
    )
    .unwrap();
    assert_eq!(scaled.params()[0], 0.04 * expected[0]);
}

#[test]
fn construction_errors_name_the_problem() {
    let err = Mlp::new(
        9,
        2,
        &MlpConfig {
            hidden: vec![100, 0],
            init_scale: 0.04,
        },
        0,
    )
    .unwrap_err();
    assert!(
        matches!(&err, AlphaNetError::ZeroDimension { what } if what == "hidden[1]"),
        "{err}"
    );
    assert_eq!(err.to_string(), "hidden[1] must be at least 1, got 0");
    let err = Mlp::new(0, 2, &MlpConfig::default(), 0).unwrap_err();
    assert!(matches!(&err, AlphaNetError::ZeroDimension { what } if what == "input_dim"));
    let err = Mlp::new(9, 0, &MlpConfig::default(), 0).unwrap_err();
    assert!(matches!(&err, AlphaNetError::ZeroDimension { what } if what == "output_dim"));
    for scale in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        let cfg = MlpConfig {
            hidden: vec![3],
            init_scale: scale,
        };
        assert!(matches!(
            Mlp::new(2, 1, &cfg, 0),
            Err(AlphaNetError::InvalidInitScale(_))
        ));
    }
    let err = Mlp::from_params(2, &[2], 1, vec![0.0; 8]).unwrap_err();
    assert!(matches!(
        err,
        AlphaNetError::LengthMismatch {
            what: "params",
            expected: 9,
            found: 8
        }
    ));
    let mut p = vec![0.0; 9];
    p[3] = f64::NAN;
    let err = Mlp::from_params(2, &[2], 1, p).unwrap_err();
    assert!(matches!(
        err,
        AlphaNetError::NonFinite {
            what: "params",
            index: 3,
            ..
        }
    ));
}

#[test]
fn call_errors_name_the_problem() {
    let net = tiny(0.5);
    let mut ws = net.workspace();
    let mut grad = vec![0.0; net.num_params()];
    assert!(matches!(
        net.backward(&mut ws, &[1.0], &mut grad, None),
        Err(AlphaNetError::BackwardBeforeForward(_))
    ));
    let err = net.forward(&[1.0], &mut ws).unwrap_err();
    assert!(matches!(
        err,
        AlphaNetError::LengthMismatch {
            what: "input",
            expected: 2,
            found: 1
        }
    ));
    assert_eq!(err.to_string(), "input has length 1, expected 2");
    let err = net.forward(&[1.0, f64::INFINITY], &mut ws).unwrap_err();
    assert!(matches!(
        err,
        AlphaNetError::NonFinite {
            what: "input",
            index: 1,
            ..
        }
    ));
    assert_eq!(err.to_string(), "input[1] is not finite: inf");

    net.forward(&[1.0, 2.0], &mut ws).unwrap();
    let err = net
        .backward(&mut ws, &[1.0], &mut grad[..8], None)
        .unwrap_err();
    assert!(matches!(
        err,
        AlphaNetError::LengthMismatch { what: "grad", .. }
    ));
    let err = net
        .backward(&mut ws, &[1.0, 2.0], &mut grad, None)
        .unwrap_err();
    assert!(matches!(
        err,
        AlphaNetError::LengthMismatch { what: "o_bar", .. }
    ));
    let err = net
        .backward(&mut ws, &[f64::NAN], &mut grad, None)
        .unwrap_err();
    assert!(matches!(
        err,
        AlphaNetError::NonFinite { what: "o_bar", .. }
    ));
    let mut short = [0.0; 1];
    let err = net
        .backward(&mut ws, &[1.0], &mut grad, Some(&mut short))
        .unwrap_err();
    assert!(matches!(
        err,
        AlphaNetError::LengthMismatch {
            what: "input_bar",
            ..
        }
    ));
    assert!(
        grad.iter().all(|&g| g == 0.0),
        "nothing is written on error"
    );

    let other = Mlp::new(
        2,
        1,
        &MlpConfig {
            hidden: vec![3],
            init_scale: 0.1,
        },
        0,
    )
    .unwrap();
    let mut other_ws = other.workspace();
    let err = net.forward(&[1.0, 2.0], &mut other_ws).unwrap_err();
    assert!(
        matches!(err, AlphaNetError::WorkspaceMismatch { .. }),
        "{err}"
    );

    // Non-finite parameters surface as a non-finite output, not a silent NaN.
    let mut broken = net.clone();
    broken.params_mut()[8] = f64::NAN;
    let mut bws = broken.workspace();
    let err = broken.forward(&[1.0, 2.0], &mut bws).unwrap_err();
    assert!(matches!(
        err,
        AlphaNetError::NonFinite { what: "output", .. }
    ));
    assert!(!bws.has_forward());
}

/// A small random architecture with parameters, an input, a loss weight `c` (the loss is
/// `c . o`), and directions in parameter and input space.
#[derive(Debug, Clone)]
struct Case {
    input_dim: usize,
    hidden: Vec<usize>,
    output_dim: usize,
    params: Vec<f64>,
    input: Vec<f64>,
    c: Vec<f64>,
    d_params: Vec<f64>,
    d_input: Vec<f64>,
}

fn case() -> impl Strategy<Value = Case> {
    (
        1usize..=6,
        prop::collection::vec(1usize..=7, 0..=3),
        1usize..=4,
    )
        .prop_flat_map(|(input_dim, hidden, output_dim)| {
            let mut sizes = vec![input_dim];
            sizes.extend(&hidden);
            sizes.push(output_dim);
            let n_params: usize = sizes.windows(2).map(|w| w[0] * w[1] + w[1]).sum();
            let v = |n| prop::collection::vec(-1.0f64..1.0, n);
            (
                Just((input_dim, hidden, output_dim)),
                v(n_params),
                prop::collection::vec(-2.0f64..2.0, input_dim),
                v(output_dim),
                v(n_params),
                v(input_dim),
            )
                .prop_map(
                    |((input_dim, hidden, output_dim), params, input, c, d_params, d_input)| Case {
                        input_dim,
                        hidden,
                        output_dim,
                        params,
                        input,
                        c,
                        d_params,
                        d_input,
                    },
                )
        })
}

fn eval(case: &Case, params: &[f64], input: &[f64]) -> (f64, Vec<Vec<bool>>) {
    let net = Mlp::from_params(
        case.input_dim,
        &case.hidden,
        case.output_dim,
        params.to_vec(),
    )
    .unwrap();
    let mut ws = net.workspace();
    let o = net.forward(input, &mut ws).unwrap().to_vec();
    let loss = o.iter().zip(&case.c).map(|(o, c)| o * c).sum();
    let masks = (1..net.num_layers())
        .map(|l| ws.activation(l).unwrap().iter().map(|&a| a > 0.0).collect())
        .collect();
    (loss, masks)
}

fn shifted(x: &[f64], d: &[f64], t: f64) -> Vec<f64> {
    x.iter().zip(d).map(|(x, d)| x + t * d).collect()
}

const H: f64 = 1e-6;

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    /// `grad . d` against `(L(theta + h d) - L(theta - h d)) / 2h`, and the same for the
    /// input. Kink filter: a case is discarded (prop_assume) unless every hidden ReLU has
    /// the same on/off pattern at both perturbed points as at the centre, i.e. the central
    /// difference does not straddle a kink; between kinks the net is polynomial along the
    /// line, so the tolerance can be tight.
    #[test]
    fn backward_matches_central_differences(case in case()) {
        let net = Mlp::from_params(case.input_dim, &case.hidden, case.output_dim, case.params.clone())
            .unwrap();
        let mut ws = net.workspace();
        net.forward(&case.input, &mut ws).unwrap();
        let mut grad = vec![0.0; net.num_params()];
        let mut x_bar = vec![0.0; case.input_dim];
        net.backward(&mut ws, &case.c, &mut grad, Some(&mut x_bar)).unwrap();

        let (_, m0) = eval(&case, &case.params, &case.input);
        let (lp, mp) = eval(&case, &shifted(&case.params, &case.d_params, H), &case.input);
        let (lm, mm) = eval(&case, &shifted(&case.params, &case.d_params, -H), &case.input);
        let (xp, mxp) = eval(&case, &case.params, &shifted(&case.input, &case.d_input, H));
        let (xm, mxm) = eval(&case, &case.params, &shifted(&case.input, &case.d_input, -H));
        prop_assume!(m0 == mp && m0 == mm && m0 == mxp && m0 == mxm);

        let fd = (lp - lm) / (2.0 * H);
        let an: f64 = grad.iter().zip(&case.d_params).map(|(g, d)| g * d).sum();
        prop_assert!((an - fd).abs() <= 1e-6 * (1.0 + an.abs()), "params: analytic {an}, fd {fd}");

        let fd_x = (xp - xm) / (2.0 * H);
        let an_x: f64 = x_bar.iter().zip(&case.d_input).map(|(g, d)| g * d).sum();
        prop_assert!((an_x - fd_x).abs() <= 1e-6 * (1.0 + an_x.abs()), "input: analytic {an_x}, fd {fd_x}");
    }

    /// Without `input_bar` the parameter gradient is the same, bit for bit.
    #[test]
    fn input_gradient_is_optional(case in case()) {
        let net = Mlp::from_params(case.input_dim, &case.hidden, case.output_dim, case.params.clone())
            .unwrap();
        let mut ws = net.workspace();
        net.forward(&case.input, &mut ws).unwrap();
        let mut g1 = vec![0.0; net.num_params()];
        let mut g2 = vec![0.0; net.num_params()];
        let mut x_bar = vec![0.0; case.input_dim];
        net.backward(&mut ws, &case.c, &mut g1, None).unwrap();
        net.backward(&mut ws, &case.c, &mut g2, Some(&mut x_bar)).unwrap();
        prop_assert_eq!(g1, g2);
    }
}

/// `output_bound` by hand: `tiny(0.5)` has row sums `|W1| = [2, 3]`, `|b1| = [0.5, 3]`,
/// `|W2| = 5`, `|b2| = 1`.
#[test]
fn output_bound_by_hand() {
    let net = tiny(0.5);
    // B1 = max(2 * 1 + 0.5, 3 * 1 + 3) = 6, B2 = 5 * 6 + 1.
    assert_eq!(net.output_bound(1.0), 31.0);
    // B1 = max(4.5, 9) = 9, B2 = 46; the sign of the input bound does not matter.
    assert_eq!(net.output_bound(2.0), 46.0);
    assert_eq!(net.output_bound(-2.0), 46.0);
    assert_eq!(net.output_bound(0.0), 5.0 * 3.0 + 1.0);
    // Attained when every layer has one unit and every weight is positive:
    // x = [2, 2]: z1 = 0.5 * 2 + 0.25 * 2 + 1 = 2.5, o = 2 * 2.5 + 0.25.
    let line = Mlp::from_params(2, &[1], 1, vec![0.5, 0.25, 1.0, 2.0, 0.25]).unwrap();
    let mut ws = line.workspace();
    assert_eq!(line.forward(&[2.0, 2.0], &mut ws).unwrap(), &[5.25]);
    assert_eq!(line.output_bound(2.0), 5.25);
    // Not finite in, not finite out: a NaN parameter is not hidden by the maximum.
    assert_eq!(line.output_bound(f64::INFINITY), f64::INFINITY);
    let mut broken = tiny(0.5);
    broken.params_mut()[6] = f64::NAN;
    assert!(broken.output_bound(1.0).is_nan());
    let mut broken = tiny(0.5);
    broken.params_mut()[0] = f64::NAN;
    assert!(broken.output_bound(1.0).is_nan());
    // Overflowing weights give an infinite bound, never a finite one.
    let mut huge = tiny(0.5);
    huge.params_mut()[6] = 1e308;
    assert_eq!(huge.output_bound(1e10), f64::INFINITY);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    /// Every output of every input in the box is within the bound (inputs at the corners
    /// of the box and inside it; scales from 1e-3 to 1e3).
    #[test]
    fn output_bound_holds_on_the_box(case in case(), scale_exp in -3i32..=3, corner in any::<bool>()) {
        let net = Mlp::from_params(case.input_dim, &case.hidden, case.output_dim, case.params.clone())
            .unwrap();
        let x_max = 10f64.powi(scale_exp);
        // `case.input` is in [-2, 2]: scaled into the box, or pushed to its corners.
        let input: Vec<f64> = case
            .input
            .iter()
            .map(|&v| if corner { x_max.copysign(v) } else { 0.5 * v * x_max })
            .collect();
        let bound = net.output_bound(x_max);
        let mut ws = net.workspace();
        let out = net.forward(&input, &mut ws).unwrap();
        for &o in out {
            prop_assert!(o.abs() <= bound * (1.0 + 1e-12), "|{o}| > {bound}");
        }
    }
}
