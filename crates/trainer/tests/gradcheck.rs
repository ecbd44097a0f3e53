//! BPTT gradients of the whole pipeline against central finite differences.

use trainer::Config;
use trainer::gradcheck::{GradcheckOptions, gradcheck};
use trainer::rollout::QpKind;
use trainer::train::TrainState;

fn cfg(name: &str) -> Config {
    let dir = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../configs");
    Config::load(&dir.join(name)).unwrap()
}

fn check(name: &str, kind: QpKind) {
    let c = cfg(name);
    let state = TrainState::new(&c).unwrap();
    let opts = GradcheckOptions {
        kind,
        ..GradcheckOptions::default()
    };
    let res = gradcheck(&c, &state, &opts).unwrap();
    let worst = res.iter().map(|d| d.relative_error).fold(0.0, f64::max);
    for d in &res {
        eprintln!("{name} {kind:?}: {d:?}");
    }
    assert!(
        res.iter().any(|d| d.analytic.abs() > 1e-3),
        "all gradients vanish: {res:?}"
    );
    assert!(worst < 1e-5, "{name}: worst relative error {worst}");
}

#[test]
fn double_integrator_slack() {
    check("double_integrator.toml", QpKind::Slack);
}

#[test]
fn quadruple_integrator_slack() {
    check("quadruple_integrator.toml", QpKind::Slack);
}

#[test]
fn multiple_obstacles_hard() {
    check("multiple_obstacles.toml", QpKind::Hard);
}
