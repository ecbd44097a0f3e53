//! Forward-mode AD: dual arithmetic and every elementary function against closed forms and
//! central finite differences, nested duals (second derivatives, Hessian-vector products),
//! Taylor series against known expansions and against derivatives of every order from
//! nested duals, gradients of Taylor coefficients, and integer powers.

mod common;

use common::{assert_all_close, close, fd, fd_gradient};
use dynamics::ad::{Dual, Scalar, Taylor, jacobian, seed};
use proptest::prelude::*;

/// The elementary functions of [`Scalar`], applied generically.
#[derive(Debug, Clone, Copy)]
enum Op {
    Sqrt,
    Exp,
    Ln,
    Sin,
    Cos,
    SinCosSum,
    Tanh,
    Atan,
    Recip,
    Square,
    Powi(i32),
}

const OPS: [Op; 15] = [
    Op::Sqrt,
    Op::Exp,
    Op::Ln,
    Op::Sin,
    Op::Cos,
    Op::SinCosSum,
    Op::Tanh,
    Op::Atan,
    Op::Recip,
    Op::Square,
    Op::Powi(0),
    Op::Powi(1),
    Op::Powi(5),
    Op::Powi(-1),
    Op::Powi(-3),
];

impl Op {
    fn apply<S: Scalar>(self, x: S) -> S {
        match self {
            Op::Sqrt => x.sqrt(),
            Op::Exp => x.exp(),
            Op::Ln => x.ln(),
            Op::Sin => x.sin(),
            Op::Cos => x.cos(),
            // Both halves of `sin_cos`, weighted so that neither can stand in for the other.
            Op::SinCosSum => {
                let (s, c) = x.sin_cos();
                s + c * 3.0
            }
            Op::Tanh => x.tanh(),
            Op::Atan => x.atan(),
            Op::Recip => x.recip(),
            Op::Square => x.square(),
            Op::Powi(n) => x.powi(n),
        }
    }

    /// The closed-form first derivative.
    fn d1(self, x: f64) -> f64 {
        match self {
            Op::Sqrt => 0.5 / x.sqrt(),
            Op::Exp => x.exp(),
            Op::Ln => 1.0 / x,
            Op::Sin => x.cos(),
            Op::Cos => -x.sin(),
            Op::SinCosSum => x.cos() - 3.0 * x.sin(),
            Op::Tanh => 1.0 / x.cosh().powi(2),
            Op::Atan => 1.0 / (1.0 + x * x),
            Op::Recip => -1.0 / (x * x),
            Op::Square => 2.0 * x,
            Op::Powi(n) => f64::from(n) * x.powi(n - 1),
        }
    }

    /// The closed-form second derivative.
    fn d2(self, x: f64) -> f64 {
        match self {
            Op::Sqrt => -0.25 * x.powf(-1.5),
            Op::Exp => x.exp(),
            Op::Ln => -1.0 / (x * x),
            Op::Sin => -x.sin(),
            Op::Cos => -x.cos(),
            Op::SinCosSum => -x.sin() - 3.0 * x.cos(),
            Op::Tanh => -2.0 * x.tanh() / x.cosh().powi(2),
            Op::Atan => -2.0 * x / (1.0 + x * x).powi(2),
            Op::Recip => 2.0 / x.powi(3),
            Op::Square => 2.0,
            Op::Powi(n) => f64::from(n * (n - 1)) * x.powi(n - 2),
        }
    }

    /// A point of the domain from `t in [0, 1]`, away from singularities and in both signs
    /// where the function allows.
    fn point(self, t: f64) -> f64 {
        match self {
            Op::Sqrt | Op::Ln => 0.05 + 4.0 * t,
            Op::Recip | Op::Powi(_) if t < 0.5 => -2.5 + 4.0 * t,
            Op::Recip | Op::Powi(_) => 0.5 + 4.0 * (t - 0.5),
            _ => -3.0 + 6.0 * t,
        }
    }
}

/// Numbers whose innermost mixed derivative part is the `k`-th derivative: `f64` (k = 0)
/// and `Dual<S, 1>` seeded with a fresh infinitesimal on top of `S`, so that evaluating
/// `f` on `x + e_1 + ... + e_k` leaves `f^(k)(x)` as the coefficient of `e_1 ... e_k`.
trait Nested: Scalar {
    fn var(x: f64) -> Self;
    fn top(&self) -> f64;
}

impl Nested for f64 {
    fn var(x: f64) -> Self {
        x
    }
    fn top(&self) -> f64 {
        *self
    }
}

impl<S: Nested> Nested for Dual<S, 1> {
    fn var(x: f64) -> Self {
        Dual::new(S::var(x), [S::one()])
    }
    fn top(&self) -> f64 {
        self.eps[0].top()
    }
}

type D1 = Dual<f64, 1>;
type D2 = Dual<D1, 1>;
type D3 = Dual<D2, 1>;
type D4 = Dual<D3, 1>;
type D5 = Dual<D4, 1>;

/// `[f(x), f'(x), ..., f^(5)(x)]` from nested duals; `$f` is pasted once per nesting depth
/// so that a closure is inferred for each scalar type.
macro_rules! derivatives_of {
    ($f:expr, $x:expr) => {{
        let x: f64 = $x;
        [
            $f(<f64 as Nested>::var(x)).top(),
            $f(D1::var(x)).top(),
            $f(D2::var(x)).top(),
            $f(D3::var(x)).top(),
            $f(D4::var(x)).top(),
            $f(D5::var(x)).top(),
        ]
    }};
}

type Dual2 = Dual<f64, 2>;

/// A binary-operation case: the dual computation, the same on `f64`, its closed-form
/// gradient in `(x, y)`; `c` is a plain `f64` operand.
type BinaryCase = (
    &'static str,
    fn(Dual2, Dual2, f64) -> Dual2,
    fn(f64, f64, f64) -> f64,
    fn(f64, f64, f64) -> [f64; 2],
);

const BINARY: [BinaryCase; 13] = [
    (
        "x + y",
        |x, y, _| x + y,
        |x, y, _| x + y,
        |_, _, _| [1.0, 1.0],
    ),
    (
        "x - y",
        |x, y, _| x - y,
        |x, y, _| x - y,
        |_, _, _| [1.0, -1.0],
    ),
    ("x * y", |x, y, _| x * y, |x, y, _| x * y, |x, y, _| [y, x]),
    (
        "x / y",
        |x, y, _| x / y,
        |x, y, _| x / y,
        |x, y, _| [1.0 / y, -x / (y * y)],
    ),
    ("-x", |x, _, _| -x, |x, _, _| -x, |_, _, _| [-1.0, 0.0]),
    (
        "y + c",
        |_, y, c| y + c,
        |_, y, c| y + c,
        |_, _, _| [0.0, 1.0],
    ),
    (
        "x - c",
        |x, _, c| x - c,
        |x, _, c| x - c,
        |_, _, _| [1.0, 0.0],
    ),
    (
        "y * c",
        |_, y, c| y * c,
        |_, y, c| y * c,
        |_, _, c| [0.0, c],
    ),
    (
        "x / c",
        |x, _, c| x / c,
        |x, _, c| x / c,
        |_, _, c| [1.0 / c, 0.0],
    ),
    (
        "x += y",
        |mut x, y, _| {
            x += y;
            x
        },
        |x, y, _| x + y,
        |_, _, _| [1.0, 1.0],
    ),
    (
        "x -= y",
        |mut x, y, _| {
            x -= y;
            x
        },
        |x, y, _| x - y,
        |_, _, _| [1.0, -1.0],
    ),
    (
        "x *= y",
        |mut x, y, _| {
            x *= y;
            x
        },
        |x, y, _| x * y,
        |x, y, _| [y, x],
    ),
    (
        "(x y - c) / (x + y^2)",
        |x, y, c| (x * y - c) / (x + y * y),
        |x, y, c| (x * y - c) / (x + y * y),
        |x, y, c| {
            let den = x + y * y;
            [
                (y * den - (x * y - c)) / (den * den),
                (x * den - (x * y - c) * 2.0 * y) / (den * den),
            ]
        },
    ),
];

fn nonzero(lo: f64, hi: f64) -> impl Strategy<Value = f64> {
    prop_oneof![lo..hi, -hi..-lo]
}

proptest! {
    #![proptest_config(common::proptest_config(256, "tests/ad.proptest-regressions"))]

    #[test]
    fn dual_arithmetic_matches_closed_forms_and_fd(
        x in 0.5f64..3.0,
        y in nonzero(0.5, 3.0),
        c in nonzero(0.25, 4.0),
    ) {
        for (name, dual, plain, grad) in BINARY {
            let out = dual(Dual::variable(x, 0), Dual::variable(y, 1), c);
            prop_assert!(close(out.re, plain(x, y, c), 1e-15), "{name}: value {}", out.re);
            let want = grad(x, y, c);
            let fdg = fd_gradient(|p| plain(p[0], p[1], c), &[x, y], 1e-6);
            for k in 0..2 {
                let e = out.eps[k];
                prop_assert!(close(e, want[k], 1e-14), "{name}: d/dx{k} {e} vs {}", want[k]);
                prop_assert!(close(e, fdg[k], 1e-7), "{name}: d/dx{k} {e} vs fd {}", fdg[k]);
            }
        }
    }

    /// Every elementary function on a 3-direction dual: value, the chain rule into every
    /// direction, the closed-form derivative and central differences.
    #[test]
    fn dual_elementary_functions_match_closed_forms_and_fd(
        op in prop::sample::select(OPS.to_vec()),
        t in 0.0f64..=1.0,
        dir in prop::array::uniform3(-2.0f64..2.0),
    ) {
        let x = op.point(t);
        let out = op.apply(Dual::<f64, 3>::new(x, dir));
        prop_assert!(close(out.re, op.apply(x), 1e-15), "{op:?}({x}) = {}", out.re);
        let d = op.d1(x);
        let d_fd = fd(|y| op.apply(y), x, 1e-6 * (1.0 + x.abs()));
        prop_assert!(close(d, d_fd, 1e-7), "{op:?}: closed form {d} vs fd {d_fd}");
        for (j, (e, v)) in out.eps.iter().zip(dir).enumerate() {
            prop_assert!(close(*e, d * v, 1e-13), "{op:?}({x}) eps[{j}] = {e} vs {}", d * v);
        }
    }

    /// `Dual<Dual<f64, 1>, 1>` seeded as `x + e_1 + e_2`: both first-order parts are `f'`,
    /// the mixed part is `f''`, equal to the closed form and to central differences of the
    /// dual derivative.
    #[test]
    fn nested_duals_give_second_derivatives(
        op in prop::sample::select(OPS.to_vec()),
        t in 0.0f64..=1.0,
    ) {
        let x = op.point(t);
        let out = op.apply(D2::var(x));
        let d1 = op.apply(D1::var(x)).eps[0];
        prop_assert!(close(out.re.re, op.apply(x), 1e-15));
        prop_assert!(close(out.re.eps[0], d1, 1e-15));
        prop_assert!(close(out.eps[0].re, d1, 1e-15));
        let d2 = out.eps[0].eps[0];
        prop_assert!(close(d2, op.d2(x), 1e-12), "{op:?}({x}): f'' {d2} vs {}", op.d2(x));
        let d2_fd = fd(|y| op.apply(D1::var(y)).eps[0], x, 1e-6 * (1.0 + x.abs()));
        prop_assert!(close(d2, d2_fd, 1e-6), "{op:?}({x}): f'' {d2} vs fd {d2_fd}");
    }
}

/// A smooth function of three variables that uses every operation.
fn wiggly<S: Scalar>(x: &[S; 3]) -> S {
    let r = (x[0] * x[0] + x[1] * x[1] + x[2] * x[2] + 1.0).sqrt();
    x[0] * x[1].square() * x[2].sin() + (x[0] * x[2] * 0.5).exp() / (x[1].square() + 1.0)
        - (x[0].square() + 1.0).ln() * x[1].tanh() * x[2].atan() * r
        + x[1].cos() * (x[2] * 2.0 + 4.0).recip()
        + (r + 1.0).powi(-2)
}

/// `x0^2 x1 + sin(x1 x2)`, with its Hessian in closed form below.
fn simple<S: Scalar>(x: &[S; 3]) -> S {
    x[0].square() * x[1] + (x[1] * x[2]).sin()
}

fn simple_hessian(x: &[f64; 3]) -> [[f64; 3]; 3] {
    let (s, c) = (x[1] * x[2]).sin_cos();
    let h12 = c - x[1] * x[2] * s;
    [
        [2.0 * x[1], 2.0 * x[0], 0.0],
        [2.0 * x[0], -x[2] * x[2] * s, h12],
        [0.0, h12, -x[1] * x[1] * s],
    ]
}

/// Gradients inside, a direction outside (Hessian-vector products).
type Hv = Dual<Dual<f64, 3>, 1>;
/// A direction inside, gradients outside.
type HvT = Dual<Dual<f64, 1>, 3>;

fn gradient(f: fn(&[Dual<f64, 3>; 3]) -> Dual<f64, 3>, x: &[f64; 3]) -> [f64; 3] {
    f(&seed(x)).eps
}

/// `(f, grad f, grad f . v, H v)` from one evaluation on `Dual<Dual<f64, 3>, 1>`: the inner
/// duals carry the gradient, the outer one the direction `v`.
fn hvp(f: fn(&[Hv; 3]) -> Hv, x: &[f64; 3], v: &[f64; 3]) -> (f64, [f64; 3], f64, [f64; 3]) {
    let xs: [Hv; 3] =
        std::array::from_fn(|i| Dual::new(Dual::variable(x[i], i), [Dual::constant(v[i])]));
    let out = f(&xs);
    (out.re.re, out.re.eps, out.eps[0].re, out.eps[0].eps)
}

/// `H v` from the other nesting, `Dual<Dual<f64, 1>, 3>`: the inner dual carries the
/// direction, the outer duals the gradient.
fn hvp_transposed(f: fn(&[HvT; 3]) -> HvT, x: &[f64; 3], v: &[f64; 3]) -> [f64; 3] {
    let xs: [HvT; 3] = std::array::from_fn(|i| Dual::variable(Dual::new(x[i], [v[i]]), i));
    f(&xs).eps.map(|e| e.eps[0])
}

proptest! {
    #![proptest_config(common::proptest_config(256, "tests/ad.proptest-regressions"))]

    #[test]
    fn hessian_vector_products_match_fd_of_gradients(
        x in prop::array::uniform3(-1.5f64..1.5),
        v in prop::array::uniform3(-1.0f64..1.0),
    ) {
        let (f, g, gv, hv) = hvp(wiggly, &x, &v);
        prop_assert!(close(f, wiggly(&x), 1e-15));
        let g_ref = gradient(wiggly, &x);
        let g_fd = fd_gradient(|p| wiggly(&[p[0], p[1], p[2]]), &x, 1e-6);
        for i in 0..3 {
            prop_assert!(close(g[i], g_ref[i], 1e-15));
            prop_assert!(close(g[i], g_fd[i], 1e-7), "grad[{i}] {} vs fd {}", g[i], g_fd[i]);
        }
        prop_assert!(close(gv, common::dot(&g, &v), 1e-14));
        // d/ds grad f(x + s v) at s = 0 by central differences of the dual gradient.
        let h = 1e-5;
        let at = |s: f64| gradient(wiggly, &std::array::from_fn(|i| x[i] + s * v[i]));
        let (gp, gm) = (at(h), at(-h));
        let hv_t = hvp_transposed(wiggly, &x, &v);
        for i in 0..3 {
            let fdi = (gp[i] - gm[i]) / (2.0 * h);
            prop_assert!(close(hv[i], fdi, 1e-7), "(Hv)[{i}] {} vs fd {fdi}", hv[i]);
            prop_assert!(close(hv[i], hv_t[i], 1e-13), "(Hv)[{i}] {} vs {}", hv[i], hv_t[i]);
        }
    }

    #[test]
    fn hessian_vector_products_match_the_closed_form(
        x in prop::array::uniform3(-2.0f64..2.0),
        v in prop::array::uniform3(-1.0f64..1.0),
    ) {
        let hess = simple_hessian(&x);
        let want: Vec<f64> = hess.iter().map(|row| common::dot(row, &v)).collect();
        let (_, _, _, hv) = hvp(simple, &x, &v);
        assert_all_close(&hv, &want, 1e-14, "H v");
        assert_all_close(&hvp_transposed(simple, &x, &v), &want, 1e-14, "H v (transposed nesting)");
    }

    #[test]
    fn jacobian_matches_fd(x in prop::array::uniform3(-2.0f64..2.0)) {
        let f = |x: &[f64]| [x[0] * x[1].exp(), (x[2] * x[0]).sin() - x[1] / (x[2].square() + 1.0)];
        let (val, jac) = jacobian(&x, |x| {
            [x[0] * x[1].exp(), (x[2] * x[0]).sin() - x[1] / (x[2].square() + 1.0)]
        });
        assert_all_close(&val, &f(&x), 1e-15, "value");
        for (i, row) in jac.iter().enumerate() {
            let g = fd_gradient(|p| f(p)[i], &x, 1e-6);
            assert_all_close(row, &g, 1e-7, "jacobian row");
        }
    }
}

#[test]
fn seeding_constants_and_values() {
    let s = seed(&[1.5, -2.0]);
    assert_eq!(s[0], Dual::new(1.5, [1.0, 0.0]));
    assert_eq!(s[1], Dual::new(-2.0, [0.0, 1.0]));
    // An index past the directions is a constant.
    assert_eq!(Dual::<f64, 2>::variable(1.5, 2), Dual::constant(1.5));
    assert_eq!(Dual::<f64, 2>::from_f64(3.0), Dual::new(3.0, [0.0, 0.0]));
    assert_eq!(Dual::<f64, 2>::zero(), Dual::new(0.0, [0.0, 0.0]));
    assert_eq!(Dual::<f64, 2>::one(), Dual::new(1.0, [0.0, 0.0]));
    // `re` of nested types is the innermost value.
    let nested = D3::var(0.75);
    assert_eq!(nested.re(), 0.75);
    assert_eq!(Taylor::<D2, 3>::variable(D2::var(-0.5)).re(), -0.5);
    assert_eq!(Taylor::<f64, 1>::variable(2.0).c, [2.0]);
    assert_eq!(Taylor::<f64, 3>::variable(2.0).c, [2.0, 1.0, 0.0]);
    assert_eq!(Taylor::<f64, 3>::from_f64(2.0).c, [2.0, 0.0, 0.0]);
    assert_eq!(Taylor::<f64, 3>::constant(-1.0).c, [-1.0, 0.0, 0.0]);
}

/// `1 / k!` for `k < 8`.
fn inv_fact(k: usize) -> f64 {
    1.0 / (1..=k).product::<usize>() as f64
}

#[test]
fn taylor_known_series() {
    type T = Taylor<f64, 8>;
    let t = T::variable(0.0);
    let one_plus_t = T::variable(1.0);
    let one_minus_t = -t + 1.0;
    let exp: [f64; 8] = std::array::from_fn(inv_fact);
    let sin: [f64; 8] = std::array::from_fn(|k| match k % 4 {
        1 => inv_fact(k),
        3 => -inv_fact(k),
        _ => 0.0,
    });
    let cos: [f64; 8] = std::array::from_fn(|k| match k % 4 {
        0 => inv_fact(k),
        2 => -inv_fact(k),
        _ => 0.0,
    });
    let ln1p: [f64; 8] = std::array::from_fn(|k| match k {
        0 => 0.0,
        k if k % 2 == 1 => 1.0 / k as f64,
        k => -1.0 / k as f64,
    });
    // (1/2 choose k).
    let sqrt1p = [
        1.0,
        0.5,
        -1.0 / 8.0,
        1.0 / 16.0,
        -5.0 / 128.0,
        7.0 / 256.0,
        -21.0 / 1024.0,
        33.0 / 2048.0,
    ];
    let tanh = [
        0.0,
        1.0,
        0.0,
        -1.0 / 3.0,
        0.0,
        2.0 / 15.0,
        0.0,
        -17.0 / 315.0,
    ];
    let atan = [0.0, 1.0, 0.0, -1.0 / 3.0, 0.0, 1.0 / 5.0, 0.0, -1.0 / 7.0];
    let (s, c) = t.sin_cos();
    let cases: [(&str, T, [f64; 8]); 11] = [
        ("exp(t)", t.exp(), exp),
        ("sin(t)", t.sin(), sin),
        ("cos(t)", t.cos(), cos),
        ("sin_cos(t).0", s, sin),
        ("sin_cos(t).1", c, cos),
        ("ln(1 + t)", one_plus_t.ln(), ln1p),
        ("sqrt(1 + t)", one_plus_t.sqrt(), sqrt1p),
        ("1 / (1 - t)", T::one() / one_minus_t, [1.0; 8]),
        ("recip(1 - t)", one_minus_t.recip(), [1.0; 8]),
        ("tanh(t)", t.tanh(), tanh),
        ("atan(t)", t.atan(), atan),
    ];
    for (name, got, want) in cases {
        assert_all_close(&got.c, &want, 1e-16, name);
    }
    // The k-th derivative at t = 0 is k! c_k: exp(2 + t) has every derivative e^2.
    let e2 = T::variable(2.0).exp();
    for k in 0..8 {
        assert!(
            close(e2.derivative(k), 2f64.exp(), 1e-15),
            "k = {k}: {}",
            e2.derivative(k)
        );
    }
}

#[test]
fn taylor_arithmetic_exact_cases() {
    type T = Taylor<f64, 5>;
    let t = T::variable(0.0);
    let (p, m) = (t + 1.0, -t + 1.0);
    assert_eq!((p * m).c, [1.0, 0.0, -1.0, 0.0, 0.0]);
    assert_eq!(((p * p) / p).c, [1.0, 1.0, 0.0, 0.0, 0.0]);
    assert_eq!((p - m).c, [0.0, 2.0, 0.0, 0.0, 0.0]);
    assert_eq!((p + m).c, [2.0, 0.0, 0.0, 0.0, 0.0]);
    assert_eq!((p * 3.0 - 1.0).c, [2.0, 3.0, 0.0, 0.0, 0.0]);
    assert_eq!((p / 4.0).c, [0.25, 0.25, 0.0, 0.0, 0.0]);
    let mut a = p;
    a += m;
    a -= t;
    a *= p;
    // (2 - t)(1 + t) = 2 + t - t^2.
    assert_eq!(a.c, [2.0, 1.0, -1.0, 0.0, 0.0]);
    assert_eq!(
        T::new([1.0, 2.0, 3.0, 4.0, 5.0]).c,
        [1.0, 2.0, 3.0, 4.0, 5.0]
    );
}

fn poly() -> impl Strategy<Value = [f64; 6]> {
    prop::array::uniform6(-2.0f64..2.0)
}

/// A smooth function of one variable that uses every operation (domain `x > 0`).
fn composite<S: Scalar>(x: S) -> S {
    let a = (x.square() + 1.0).sqrt();
    let b = (x * 0.5).exp() / a;
    let (s, c) = x.sin_cos();
    let d = (a + 1.0).ln() * s - c * 0.3;
    b * d + x.tanh() * (x * 2.0).atan() - x.recip().powi(2) + x.powi(-3) * 0.1 + x.cos()
}

proptest! {
    #![proptest_config(common::proptest_config(256, "tests/ad.proptest-regressions"))]

    /// Series arithmetic against the direct convolution, and division as its inverse.
    #[test]
    fn taylor_arithmetic_matches_convolution(a in poly(), b in poly(), c in nonzero(0.25, 4.0)) {
        type T = Taylor<f64, 6>;
        let (ta, mut tb) = (T::new(a), T::new(b));
        // Keep the divisor's constant term away from zero.
        tb.c[0] = if b[0] >= 0.0 { b[0] + 1.0 } else { b[0] - 1.0 };
        let b = tb.c;
        let conv: Vec<f64> = (0..6).map(|k| (0..=k).map(|j| a[j] * b[k - j]).sum()).collect();
        assert_all_close(&(ta * tb).c, &conv, 1e-15, "a b");
        assert_all_close(&((ta * tb) / tb).c, &a, 1e-10, "(a b) / b");
        let q = ta / tb;
        assert_all_close(&(q * tb).c, &a, 1e-10, "(a / b) b");
        let sum: Vec<f64> = (0..6).map(|k| a[k] + b[k]).collect();
        let diff: Vec<f64> = (0..6).map(|k| a[k] - b[k]).collect();
        assert_all_close(&(ta + tb).c, &sum, 0.0, "a + b");
        assert_all_close(&(ta - tb).c, &diff, 0.0, "a - b");
        assert_all_close(&(-ta).c, &a.map(|v| -v), 0.0, "-a");
        assert_all_close(&(ta * c).c, &a.map(|v| v * c), 0.0, "a c");
        assert_all_close(&(ta / c).c, &a.map(|v| v / c), 0.0, "a / c");
        let mut shifted = a;
        shifted[0] += c;
        assert_all_close(&(ta + c).c, &shifted, 0.0, "a + c");
        shifted[0] = a[0] - c;
        assert_all_close(&(ta - c).c, &shifted, 0.0, "a - c");
    }

    /// Every operation on `x + t` gives `c_k = f^(k)(x) / k!` with the derivatives from
    /// nested duals, up to the fifth.
    #[test]
    fn taylor_coefficients_match_nested_dual_derivatives(
        op in prop::sample::select(OPS.to_vec()),
        t in 0.0f64..=1.0,
    ) {
        let x = op.point(t);
        let series = op.apply(Taylor::<f64, 6>::variable(x));
        let want = derivatives_of!(|y| op.apply(y), x);
        let got: [f64; 6] = std::array::from_fn(|k| series.derivative(k));
        prop_assert!(close(want[1], op.d1(x), 1e-13));
        if let Some(msg) = common::mismatch(&got, &want, 1e-10) {
            return Err(TestCaseError::fail(format!("{op:?}({x}): {msg}")));
        }
    }

    #[test]
    fn taylor_of_a_composite_matches_nested_dual_derivatives(x in 0.2f64..2.0) {
        let series = composite(Taylor::<f64, 6>::variable(x));
        let want = derivatives_of!(composite, x);
        let got: [f64; 6] = std::array::from_fn(|k| series.derivative(k));
        if let Some(msg) = common::mismatch(&got, &want, 1e-10) {
            return Err(TestCaseError::fail(format!("composite({x}): {msg}")));
        }
        let d1_fd = fd(composite, x, 1e-6);
        prop_assert!(close(got[1], d1_fd, 1e-7), "{} vs fd {d1_fd}", got[1]);
    }

    /// `Taylor<Dual<f64, 2>, K>`: the coefficients of `F(a(t))`, `a(t) = x + y t + x y t^2`,
    /// carry their gradients in `(x, y)`; those match central differences of the
    /// coefficients computed on `Taylor<f64, K>`.
    #[test]
    fn taylor_coefficient_gradients_match_fd(x in 0.3f64..1.5, y in -1.0f64..1.0) {
        fn series<S: Scalar>(x: S, y: S) -> Taylor<S, 5> {
            let a = Taylor::new([x, y, x * y, S::zero(), S::zero()]);
            composite(a) + (a * Taylor::constant(y)).exp() * a.sqrt()
        }
        let dual = series(Dual::<f64, 2>::variable(x, 0), Dual::variable(y, 1));
        let plain = series(x, y);
        for k in 0..5 {
            prop_assert!(close(dual.c[k].re, plain.c[k], 1e-15));
            let g = fd_gradient(|p| series(p[0], p[1]).c[k], &[x, y], 1e-6);
            if let Some(msg) = common::mismatch(&dual.c[k].eps, &g, 1e-6) {
                return Err(TestCaseError::fail(format!("grad c_{k}: {msg}")));
            }
        }
    }

    /// Integer powers of both signs on duals: `x^n` and `n x^(n-1)`.
    #[test]
    fn dual_powi_of_both_signs(n in -6i32..=6, x in nonzero(0.3, 2.5)) {
        let out = Dual::<f64, 1>::variable(x, 0).powi(n);
        prop_assert!(close(out.re, x.powi(n), 1e-14), "{x}^{n} = {}", out.re);
        let d = f64::from(n) * x.powi(n - 1);
        prop_assert!(close(out.eps[0], d, 1e-13), "d/dx {x}^{n} = {} vs {d}", out.eps[0]);
        prop_assert!(close(out.eps[0], fd(|y| y.powi(n), x, 1e-6), 1e-7));
        let series = Taylor::<f64, 6>::variable(x).powi(n);
        let want = derivatives_of!(|y| Scalar::powi(y, n), x);
        let got: [f64; 6] = std::array::from_fn(|k| series.derivative(k));
        if let Some(msg) = common::mismatch(&got, &want, 1e-10) {
            return Err(TestCaseError::fail(format!("({x} + t)^{n}: {msg}")));
        }
    }
}

#[test]
fn powi_exact_cases() {
    type T = Taylor<f64, 6>;
    let t = T::variable(0.0);
    // (1 - t)^-2 = sum (k + 1) t^k.
    assert_eq!((-t + 1.0).powi(-2).c, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
    assert_eq!((t + 1.0).powi(3).c, [1.0, 3.0, 3.0, 1.0, 0.0, 0.0]);
    assert_eq!((t + 1.0).powi(0).c, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    assert_eq!((t + 2.0).powi(-1), (t + 2.0).recip());
    // x^0 = 1 with a zero derivative, also at x = 0.
    assert_eq!(
        Dual::<f64, 1>::variable(0.0, 0).powi(0),
        Dual::new(1.0, [0.0])
    );
    assert_eq!(
        Dual::<f64, 1>::variable(-2.0, 0).powi(-2),
        Dual::new(0.25, [0.25])
    );
    assert_eq!(
        Dual::<f64, 1>::variable(-2.0, 0).powi(3),
        Dual::new(-8.0, [12.0])
    );
}

/// Ulps between two finite values of the same sign (or both zero).
fn ulps(a: f64, b: f64) -> u64 {
    (a.to_bits() as i64 - b.to_bits() as i64).unsigned_abs()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(4096))]

    /// `Scalar::tanh` on `f64` (`exp`-based from `|x| = 0.35` on) within 4 ulp of
    /// `f64::tanh`, on both sides of the switch, and exactly `+-1` where it saturates.
    #[test]
    fn f64_tanh_is_within_a_few_ulp_of_std(
        x in prop_oneof![-0.36f64..0.36, -3.0f64..3.0, -40.0f64..40.0, 0.3499f64..0.3501],
    ) {
        let (got, want) = (Scalar::tanh(x), x.tanh());
        prop_assert!(ulps(got, want) <= 4, "tanh({x}): {got} vs std {want}");
    }
}

#[test]
fn f64_tanh_special_values() {
    for x in [0.0, -0.0, 0.35, -0.35, 1.0, 20.0, 400.0, f64::INFINITY] {
        let (got, want) = (Scalar::tanh(x), x.tanh());
        assert!(ulps(got, want) <= 4, "tanh({x}): {got} vs std {want}");
        assert_eq!(Scalar::tanh(-x), -got, "odd at {x}");
    }
    assert_eq!(Scalar::tanh(400.0), 1.0);
    assert_eq!(Scalar::tanh(f64::NEG_INFINITY), -1.0);
    assert!(Scalar::tanh(f64::NAN).is_nan());
}
