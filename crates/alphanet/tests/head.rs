//! The bounded head: its poles always satisfy the validity bounds, its
//! backward matches central finite differences away from kinks, hand-checked values, the
//! tie convention, and errors. The bounds are recomputed here by an independent oracle
//! from the polynomial form of the `v_i` family.

use alphanet::{AlphaNetError, HeadTape, head_backward, head_forward};
use proptest::prelude::*;

mod common;
use common::{bound, bound_error_scale, eta_ellipse, v, v_magnitude};

#[derive(Debug, Clone)]
struct Case {
    eta0: Vec<f64>,
    o: Vec<f64>,
    eps: f64,
    c: Vec<f64>,
    d_o: Vec<f64>,
    d_eta: Vec<f64>,
}

/// Random valid ellipses and starts outside them (`h(x_0) >= 0.02`), random higher
/// derivatives of the start (entries in `(-speed, speed)`), random network outputs (often
/// below their bounds), `eps` either the default 0.1 or in `(eps_min, 1)`.
fn case(speed: f64, eps_min: f64) -> impl Strategy<Value = Case> {
    (1usize..=4).prop_flat_map(move |r| {
        let n = 2 * r;
        (
            (
                -0.5f64..0.5,
                -0.5f64..0.5,
                3.0f64..12.0,
                3.0f64..12.0,
                -3.2f64..3.2,
            ),
            prop::collection::vec(-2.0f64..2.0, 2),
            prop::collection::vec(-speed..speed, n - 2),
            prop::collection::vec(-3.0f64..15.0, r),
            prop_oneof![Just(0.1), eps_min..1.0],
            prop::collection::vec(-1.0f64..1.0, r),
            prop::collection::vec(-1.0f64..1.0, r),
            prop::collection::vec(-1.0f64..1.0, r),
        )
            .prop_filter_map(
                "start inside or near the obstacle",
                move |(env, y0, dy, o, eps, c, d_o, d_eta)| {
                    let x0: Vec<f64> = y0.iter().chain(&dy).copied().collect();
                    let eta0 = eta_ellipse([env.0, env.1], [env.2, env.3], env.4, &x0, r);
                    (eta0[0] >= 0.02).then_some(Case {
                        eta0,
                        o,
                        eps,
                        c,
                        d_o,
                        d_eta,
                    })
                },
            )
    })
}

fn run(eta0: &[f64], o: &[f64], eps: f64) -> (Vec<f64>, HeadTape) {
    let mut tape = HeadTape::new(o.len()).unwrap();
    let mut p = vec![0.0; o.len()];
    head_forward(o, eta0, eps, &mut p, &mut tape).unwrap();
    (p, tape)
}

/// Every branch of the head (outer max and the inner `max(ratio, 0)`) at `(eta0, o)`.
fn branches(eta0: &[f64], o: &[f64], eps: f64) -> Vec<(bool, bool)> {
    let (p, _) = run(eta0, o, eps);
    (1..=o.len())
        .map(|i| {
            let (b, ratio) = bound(eta0, &p, i, eps);
            (o[i - 1] <= b, ratio > 0.0)
        })
        .collect()
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(a, b)| a * b).sum()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    /// The head's output satisfies every validity bound recomputed from the output itself
    /// (exactly, with `ecbf::validity_bound`, the definition the QP and the trainer use),
    /// the bounds agree with the independent oracle up to their conditioning, the poles
    /// equal `o_i` wherever `o_i` clears its bound, and `v_i(x_0) >= eps v_{i-1}(x_0) > 0`
    /// for `i < r`.
    #[test]
    fn output_always_satisfies_the_validity_bounds(case in case(1.5, 0.01)) {
        let r = case.o.len();
        let (p, tape) = run(&case.eta0, &case.o, case.eps);
        for i in 1..=r {
            let k = i - 1;
            let b_exact = ecbf::validity_bound(i, &case.eta0, &p, case.eps).unwrap();
            prop_assert!(p[k] >= b_exact, "p_{i} = {} < b_{i} = {b_exact}", p[k]);
            prop_assert_eq!(tape.bounds()[k], b_exact);
            prop_assert!(p[k] >= case.eps);
            // The oracle sums the same cancelling terms in another order: compare up to
            // their rounding error.
            let (b, _) = bound(&case.eta0, &p, i, case.eps);
            let tol = 1e-13 * bound_error_scale(&case.eta0, &p, i);
            prop_assert!((b_exact - b).abs() <= tol, "b_{i}: {b_exact} vs oracle {b}, tol {tol}");
            prop_assert_eq!(p[k], if case.o[k] > b_exact { case.o[k] } else { b_exact });
            prop_assert_eq!(tape.bound_active()[k], case.o[k] <= b_exact);
        }
        // v_i = v_{i-1}' + p_i v_{i-1} >= eps v_{i-1} > 0, up to the rounding of the
        // oracle's cancelling sum (at p_i = b_i it is exactly eps v_{i-1} in real
        // arithmetic). Starts racing towards the obstacle give bounds up to ~1e9 whose
        // polynomial terms cancel beyond f64 precision; positivity is asserted wherever the
        // oracle can certify it.
        let mut v_prev = case.eta0[0];
        for i in 1..r {
            let vi = v(&case.eta0, &p[..i]);
            let tol = 1e-13 * v_magnitude(&case.eta0, &p[..i]);
            prop_assert!(vi >= case.eps * v_prev - tol, "v_{i} = {vi} < eps v_{} = {}", i - 1, case.eps * v_prev);
            if tol < 0.5 * case.eps * v_prev {
                prop_assert!(vi > 0.0, "v_{i}(x0) = {vi}");
            }
            v_prev = vi;
        }
        prop_assert_eq!(tape.poles(), &p[..]);
    }

    /// `o_bar . d_o + eta0_bar . d_eta` against the central difference of `c . p` along
    /// `(d_o, d_eta)`. Kink filter: the case is discarded unless every branch (outer max
    /// and the bound's inner max) is the same at both perturbed points as at the centre.
    /// Milder starts (speeds below 0.5, eps >= 0.05) keep the bounds' ratios
    /// well-conditioned enough for a finite difference; cases whose gradient still exceeds
    /// 1e4 (a nearly vanishing v_{i-1}) are discarded too.
    #[test]
    fn backward_matches_central_differences(case in case(0.5, 0.05)) {
        let r = case.o.len();
        let h = 1e-6;
        let (_, mut tape) = run(&case.eta0, &case.o, case.eps);
        let mut o_bar = vec![0.0; r];
        let mut eta_bar = vec![0.0; r];
        head_backward(&mut tape, &case.c, &mut o_bar, Some(&mut eta_bar)).unwrap();
        let an = dot(&o_bar, &case.d_o) + dot(&eta_bar, &case.d_eta);

        let shift = |t: f64| -> (Vec<f64>, Vec<f64>) {
            (
                case.eta0.iter().zip(&case.d_eta).map(|(e, d)| e + t * d).collect(),
                case.o.iter().zip(&case.d_o).map(|(o, d)| o + t * d).collect(),
            )
        };
        let (ep, op) = shift(h);
        let (em, om) = shift(-h);
        let b0 = branches(&case.eta0, &case.o, case.eps);
        prop_assume!(b0 == branches(&ep, &op, case.eps) && b0 == branches(&em, &om, case.eps));
        let (pp, _) = run(&ep, &op, case.eps);
        let (pm, _) = run(&em, &om, case.eps);
        let fd = (dot(&case.c, &pp) - dot(&case.c, &pm)) / (2.0 * h);
        let scale = 1.0 + o_bar.iter().chain(&eta_bar).map(|g| g.abs()).sum::<f64>();
        prop_assume!(scale < 1e4);
        prop_assert!((an - fd).abs() <= 1e-6 * scale, "analytic {an}, fd {fd}, scale {scale}");
    }
}

#[test]
fn hand_checked_order_two() {
    // eta0 = [h, h'] = [1, -2], eps = 0.1: b_1 = -h'/h + eps = 2.1, b_2 = eps.
    let mut tape = HeadTape::new(2).unwrap();
    let mut p = [0.0; 2];
    head_forward(&[1.0, 3.0], &[1.0, -2.0], 0.1, &mut p, &mut tape).unwrap();
    assert!((p[0] - 2.1).abs() < 1e-15);
    assert_eq!(p[1], 3.0);
    assert_eq!(tape.bound_active(), &[true, false]);
    // p_1 = b_1 = -h'/h + eps: db_1/dh = h'/h^2 = -2, db_1/dh' = -1/h = -1.
    let mut o_bar = [0.0; 2];
    let mut eta_bar = [0.0; 2];
    head_backward(&mut tape, &[1.0, 1.0], &mut o_bar, Some(&mut eta_bar)).unwrap();
    assert_eq!(o_bar, [0.0, 1.0]);
    assert!(
        (eta_bar[0] + 2.0).abs() < 1e-14 && (eta_bar[1] + 1.0).abs() < 1e-14,
        "{eta_bar:?}"
    );

    // h' > 0: the inner max clamps the ratio to 0, so b_1 = eps and nothing reaches eta0.
    head_forward(&[-1.0, -1.0], &[1.0, 2.0], 0.1, &mut p, &mut tape).unwrap();
    assert_eq!(p, [0.1, 0.1]);
    let (mut o_bar, mut eta_bar) = ([0.0; 2], [0.0; 2]);
    head_backward(&mut tape, &[1.0, 1.0], &mut o_bar, Some(&mut eta_bar)).unwrap();
    assert_eq!((o_bar, eta_bar), ([0.0; 2], [0.0; 2]));
}

#[test]
fn hand_checked_order_three_chains_through_earlier_poles() {
    // eta0 = [h, h', h''] = [1, -1, 0.5], eps = 0.1, o = [4, -1, 2]:
    // b_1 = 1 + 0.1 = 1.1 < 4, so p_1 = 4; v_1 = h' + p_1 h = 3, v_1' = h'' + p_1 h' = -3.5,
    // b_2 = 3.5 / 3 + 0.1 > -1, so p_2 = b_2 and dp_2/dp_1 = -(h' v_1 - v_1' h) / v_1^2
    // = -(-3 + 3.5) / 9 = -1/18.
    let mut tape = HeadTape::new(3).unwrap();
    let mut p = [0.0; 3];
    let eta0 = [1.0, -1.0, 0.5];
    head_forward(&[4.0, -1.0, 2.0], &eta0, 0.1, &mut p, &mut tape).unwrap();
    assert_eq!(p[0], 4.0);
    assert!((p[1] - (3.5 / 3.0 + 0.1)).abs() < 1e-15);
    assert_eq!(p[2], 2.0);
    let mut o_bar = [0.0; 3];
    head_backward(&mut tape, &[0.0, 1.0, 0.0], &mut o_bar, None).unwrap();
    assert!((o_bar[0] + 1.0 / 18.0).abs() < 1e-15, "{o_bar:?}");
    assert_eq!((o_bar[1], o_bar[2]), (0.0, 0.0));
}

#[test]
fn tie_takes_the_bound_branch() {
    // o_1 == b_1 exactly (b_1 = 2.1 as above): p_1 = b_1, and the gradient goes to the
    // bound, not to o_1 (ReLU'(0) = 0 in ReLU(o - b) + b).
    let mut tape = HeadTape::new(2).unwrap();
    let mut p = [0.0; 2];
    let b1 = 2.0 / 1.0 + 0.1;
    head_forward(&[b1, 0.1], &[1.0, -2.0], 0.1, &mut p, &mut tape).unwrap();
    assert_eq!(tape.bounds(), &[b1, 0.1]);
    assert_eq!(tape.bound_active(), &[true, true]);
    let mut o_bar = [0.0; 2];
    let mut eta_bar = [0.0; 2];
    head_backward(&mut tape, &[1.0, 1.0], &mut o_bar, Some(&mut eta_bar)).unwrap();
    assert_eq!(o_bar, [0.0, 0.0]);
    assert!(eta_bar[0] != 0.0);
}

#[test]
fn backward_accumulates() {
    let mut tape = HeadTape::new(2).unwrap();
    let mut p = [0.0; 2];
    head_forward(&[1.0, 3.0], &[1.0, -2.0], 0.1, &mut p, &mut tape).unwrap();
    let mut o_bar = [1.0, 1.0];
    let mut eta_bar = [1.0, 1.0];
    head_backward(&mut tape, &[1.0, 1.0], &mut o_bar, Some(&mut eta_bar)).unwrap();
    head_backward(&mut tape, &[1.0, 1.0], &mut o_bar, Some(&mut eta_bar)).unwrap();
    assert_eq!(o_bar, [1.0, 3.0]);
    assert!((eta_bar[0] - (1.0 - 4.0)).abs() < 1e-14 && (eta_bar[1] - (1.0 - 2.0)).abs() < 1e-14);
}

#[test]
fn errors_are_typed() {
    let mut tape = HeadTape::new(2).unwrap();
    let mut p = [0.0; 2];
    let mut o_bar = [0.0; 2];
    assert!(matches!(
        head_backward(&mut tape, &[1.0, 1.0], &mut o_bar, None),
        Err(AlphaNetError::BackwardBeforeForward(_))
    ));
    // Start inside (h < 0) or on (h = 0) the obstacle.
    for h in [-0.5, 0.0] {
        let err = head_forward(&[1.0, 1.0], &[h, 0.0], 0.1, &mut p, &mut tape).unwrap_err();
        assert!(
            matches!(err, AlphaNetError::Bound { i: 1, .. }),
            "h = {h}: {err}"
        );
        assert!(!tape.has_forward());
    }
    for eps in [0.0, -0.1, f64::NAN] {
        let err = head_forward(&[1.0, 1.0], &[1.0, 0.0], eps, &mut p, &mut tape).unwrap_err();
        assert!(matches!(err, AlphaNetError::InvalidEps(_)), "{err}");
    }
    let err = head_forward(&[1.0], &[1.0, 0.0], 0.1, &mut p, &mut tape).unwrap_err();
    assert!(matches!(
        err,
        AlphaNetError::LengthMismatch {
            what: "o",
            expected: 2,
            found: 1
        }
    ));
    let err = head_forward(&[1.0, 1.0], &[1.0, f64::NAN], 0.1, &mut p, &mut tape).unwrap_err();
    assert!(matches!(
        err,
        AlphaNetError::NonFinite {
            what: "eta0",
            index: 1,
            ..
        }
    ));
    let err = head_forward(&[1.0, 1.0], &[1.0, 0.0], 0.1, &mut p[..1], &mut tape).unwrap_err();
    assert!(matches!(
        err,
        AlphaNetError::LengthMismatch { what: "p_out", .. }
    ));
    assert!(matches!(
        HeadTape::new(0),
        Err(AlphaNetError::ZeroDimension { .. })
    ));

    head_forward(&[1.0, 1.0], &[1.0, 0.0], 0.1, &mut p, &mut tape).unwrap();
    let err = head_backward(&mut tape, &[1.0, f64::INFINITY], &mut o_bar, None).unwrap_err();
    assert!(matches!(
        err,
        AlphaNetError::NonFinite { what: "p_bar", .. }
    ));
    let mut short = [0.0; 1];
    let err = head_backward(&mut tape, &[1.0, 1.0], &mut o_bar, Some(&mut short)).unwrap_err();
    assert!(matches!(
        err,
        AlphaNetError::LengthMismatch {
            what: "eta0_bar",
            ..
        }
    ));
    assert_eq!(o_bar, [0.0, 0.0]);
}

/// A quadruple-integrator start 2.6 ms from a small obstacle (the `eta0` of a fuzzed
/// `simulate` run): clamping each pole to its bound needs `p = (3.8e3, 1.4e8, 2.0e17)`, and
/// `v_3 = eps v_2 > 0` cancels to zero in f64. The error says that the bounds are beyond
/// f64, not that the poles are below them.
#[test]
fn bounds_beyond_f64_are_told_apart_from_poles_below_them() {
    let eta0 = [
        0.022_292_609_452_246_87,
        -84.377_402_972_446_89,
        3_651.194_858_834_182_5,
        -12_796.121_158_767_437,
    ];
    let mut tape = HeadTape::new(4).unwrap();
    let mut p = [0.0; 4];
    for o in [[0.0; 4], [1.0, 1.0, 1.0, 50.0]] {
        let err = head_forward(&o, &eta0, 0.1, &mut p, &mut tape).unwrap_err();
        let AlphaNetError::BoundUnresolved {
            i,
            prev,
            pole,
            value,
        } = err
        else {
            panic!("{o:?}: {err}");
        };
        assert_eq!((i, prev, value), (4, 3, 0.0), "{o:?}");
        assert!((pole / 2.005_842_352_427e17 - 1.0).abs() < 1e-9, "{pole:e}");
        let text = err.to_string();
        assert!(
            text.contains("b_4") && text.contains("p_3 at its validity bound 2.00584235"),
            "{text}"
        );
        assert!(!tape.has_forward());
    }
    // Poles above the bounds leave v_i well above rounding: accepted as they are.
    let o = [1e4, 1e9, 1e18, 1.0];
    head_forward(&o, &eta0, 0.1, &mut p, &mut tape).unwrap();
    assert_eq!(p, o);
    assert_eq!(tape.bound_active(), &[false; 4]);
}
