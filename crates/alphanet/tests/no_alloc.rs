//! The hot path allocates nothing: with its workspace built, [`AlphaNet::poles`],
//! [`AlphaNet::poles_backward`] (with and without input gradients, through a non-trivial
//! layout and normalisation) and [`Adam::step`] (both of its passes) make no heap
//! allocation. The counting global allocator of `alloc_count` (a pass-through to the system
//! allocator, counting per thread) measures it.

use alloc_count::allocations;
use alphanet::{Adam, AdamConfig, AlphaNet, InputLayout, MlpConfig, PolesInputBar};

#[global_allocator]
static GLOBAL: alloc_count::Counting = alloc_count::Counting;

#[test]
fn poles_backward_and_adam_step_allocate_nothing() {
    let layout = InputLayout {
        env_dim: 5,
        state_dim: 8,
        context_dim: 5,
    };
    let net = AlphaNet::new(layout, 4, &MlpConfig::default(), 7)
        .unwrap()
        .with_normalization(vec![0.1; 18], vec![0.5; 18])
        .unwrap();
    let mut ws = net.workspace();
    let mut adam = Adam::new(net.num_params(), AdamConfig::default()).unwrap();
    let mut params = net.params().to_vec();
    let mut grad = vec![0.0; net.num_params()];
    let (mut e_bar, mut x0_bar, mut c_bar, mut eta_bar) = ([0.0; 5], [0.0; 8], [0.0; 5], [0.0; 4]);
    let e = [0.1, -0.05, 6.0, 4.0, 0.3];
    // Quadruple integrator moving at speed 3 toward the circle h = 6 |y|^2 - 1.
    let x0 = [-1.0, 0.1, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    let ctx = [0.4, 0.2, 5.0, 7.0, -0.3];
    // eta0 = [h, h', h'', h'''] at x0: the first bound (about 7.2) binds, so its VJP
    // runs; the last (b_4 = eps) does not.
    let eta0 = [5.06, -36.0, 108.0, 0.0];
    let mut p = [0.0; 4];
    let mut run = || {
        net.poles(&e, &x0, &ctx, &eta0, 0.01, &mut ws, &mut p)
            .unwrap();
        net.poles_backward(&mut ws, &[1.0, -0.5, 0.25, 2.0], &mut grad, None)
            .unwrap();
        net.poles_backward(
            &mut ws,
            &[1.0, -0.5, 0.25, 2.0],
            &mut grad,
            Some(PolesInputBar {
                e_bar: &mut e_bar,
                x0_bar: &mut x0_bar,
                context_bar: &mut c_bar,
                eta0_bar: &mut eta_bar,
            }),
        )
        .unwrap();
        adam.step(&mut params, &grad).unwrap();
    };
    run();
    let n = allocations(|| {
        for _ in 0..5 {
            run();
        }
    });
    assert_eq!(n, 0, "{n} allocations in 5 evaluations");
    let active = ws.head().bound_active();
    assert!(active[0] && !active[3], "{active:?}");
    assert!(x0_bar.iter().any(|&g| g != 0.0));
    assert!(eta_bar.iter().any(|&g| g != 0.0));
}
