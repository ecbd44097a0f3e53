use dynamics::{DoubleIntegrator2D, IntegratorChain, System, Unicycle};
use ecbf::*;

#[test]
fn chain_fast_equals_generic() {
    let di = DoubleIntegrator2D::new(0.02).unwrap();
    let obs = Ellipse::new([0.1, -0.2, 6.0, 4.0, 0.4]).unwrap();
    let x = [-0.8, 0.3, 0.7, -0.2];
    let a = lie(&di, &obs, &x, 2, 1e-3).unwrap();
    let b = lie_generic(&di, &obs, &x, 2, 1e-3).unwrap();
    println!("{a:?}\n{b:?}");
    for k in 0..2 {
        assert!((a.eta[k] - b.eta[k]).abs() < 1e-12);
    }
    assert!((a.lf_r - b.lf_r).abs() < 1e-12);
    let qi = IntegratorChain::<8, 2>::new(0.02).unwrap();
    let x8 = [-0.8, 0.3, 0.7, -0.2, 0.5, 0.1, -0.3, 0.2];
    let a = lie(&qi, &obs, &x8, 4, 0.0).unwrap();
    let b = lie_generic(&qi, &obs, &x8, 4, 0.0).unwrap();
    println!("{a:?}\n{b:?}");
    let mut bar = Lie::<2>::zeros(4).unwrap();
    bar.eta[..4].copy_from_slice(&[0.3, -0.2, 0.5, 0.1]);
    bar.lf_r = 0.7;
    bar.lg = [0.2, -0.4];
    let va = lie_vjp_x(&qi, &obs, &x8, &bar).unwrap();
    let vb = lie_vjp_x_generic(&qi, &obs, &x8, &bar).unwrap();
    println!("{va:?}\n{vb:?}");
    for i in 0..8 {
        assert!((va[i] - vb[i]).abs() < 1e-10);
    }
}

#[test]
fn unicycle_generic() {
    let car = Unicycle::new(0.02, 1).unwrap();
    let obs = Ellipse::new([0.1, -0.2, 6.0, 4.0, 0.4]).unwrap();
    let x = [-0.8, 0.3, 0.5, 0.7];
    let l = lie(&car, &obs, &x, 2, 0.0).unwrap();
    println!("{l:?}");
    // h'' by FD of the flow with u = e_j
    let h = |x: &[f64; 4]| Barrier::<4>::h(&obs, x);
    let eps = 1e-4;
    for j in 0..2 {
        let mut u = [0.0; 2];
        u[j] = 1.0;
        let xp = car.state_at(&x, &u, eps);
        let xm_f = car.state_at(&x, &[0.0, 0.0], eps);
        let _ = (xp, xm_f);
    }
    let f = car.vector_field(&x, &[0.0, 0.0]);
    // h' = grad h . f
    let d = 1e-6;
    let mut g = 0.0;
    for i in 0..4 {
        let mut xp = x;
        let mut xm = x;
        xp[i] += d;
        xm[i] -= d;
        g += (h(&xp) - h(&xm)) / (2.0 * d) * f[i];
    }
    assert!((g - l.eta[1]).abs() < 1e-6, "{g} {}", l.eta[1]);
    let mut bar = Lie::<2>::zeros(2).unwrap();
    bar.eta[..2].copy_from_slice(&[0.3, -0.2]);
    bar.lf_r = 0.7;
    bar.lg = [0.2, -0.4];
    let v = lie_vjp_x(&car, &obs, &x, &bar).unwrap();
    let s = |x: &[f64; 4]| {
        let l = lie(&car, &obs, x, 2, 0.0).unwrap();
        0.3 * l.eta[0] - 0.2 * l.eta[1] + 0.7 * l.lf_r + 0.2 * l.lg[0] - 0.4 * l.lg[1]
    };
    for i in 0..4 {
        let mut xp = x;
        let mut xm = x;
        xp[i] += d;
        xm[i] -= d;
        let fd = (s(&xp) - s(&xm)) / (2.0 * d);
        assert!((fd - v[i]).abs() < 1e-6, "{i}: {fd} {}", v[i]);
    }
    let mut tb = [0.0; 5];
    lie_vjp_theta(&car, &obs, &x, &bar, &mut tb).unwrap();
    for i in 0..5 {
        let mut ep = obs.e();
        let mut em = obs.e();
        ep[i] += d;
        em[i] -= d;
        let sp = {
            let o = Ellipse::new(ep).unwrap();
            let l = lie(&car, &o, &x, 2, 0.0).unwrap();
            0.3 * l.eta[0] - 0.2 * l.eta[1] + 0.7 * l.lf_r + 0.2 * l.lg[0] - 0.4 * l.lg[1]
        };
        let sm = {
            let o = Ellipse::new(em).unwrap();
            let l = lie(&car, &o, &x, 2, 0.0).unwrap();
            0.3 * l.eta[0] - 0.2 * l.eta[1] + 0.7 * l.lf_r + 0.2 * l.lg[0] - 0.4 * l.lg[1]
        };
        let fd = (sp - sm) / (2.0 * d);
        assert!((fd - tb[i]).abs() < 1e-6, "theta {i}: {fd} {}", tb[i]);
    }
}
