//! The features of an episode that the eval examples split or compare episodes by.

use trainer::sampler::Episode;

/// The features of an episode (every obstacle's parameters, then `x_0`) and their names
/// (an ellipse's parameters are `(cx, cy, l1, l2, theta)`; other shapes' are numbered).
pub fn features(cfg: &trainer::Config, ep: &Episode) -> (Vec<f64>, Vec<String>) {
    const ELLIPSE: [&str; 5] = ["cx", "cy", "l1", "l2", "theta"];
    let ellipse = |j: usize| {
        cfg.env()
            .obstacles
            .get(j)
            .is_some_and(|o| o.shape == "ellipse" && ep.envs[j].len() == ELLIPSE.len())
    };
    let mut f = Vec::new();
    let mut names = Vec::new();
    for (j, e) in ep.envs.iter().enumerate() {
        for (k, v) in e.iter().enumerate() {
            f.push(*v);
            names.push(if ellipse(j) {
                format!("obstacle {j} {}", ELLIPSE[k])
            } else {
                format!("obstacle {j} parameter {k}")
            });
        }
    }
    for (k, v) in ep.x0.iter().enumerate() {
        f.push(*v);
        names.push(format!("x0[{k}]"));
    }
    // Interactions no single raw feature shows: where a planar ellipse sits relative to
    // the straight path from the start to the goal (its signed distance from that line,
    // the distance's size, and the size in units of the mean semi-axis: below about 1 the
    // obstacle blocks the path head-on).
    let goal = &cfg.task().goal;
    if goal.len() == 2 && ep.x0.len() >= 2 {
        let (sx, sy) = (ep.x0[0], ep.x0[1]);
        let (dx, dy) = (goal[0] - sx, goal[1] - sy);
        let len = dx.hypot(dy);
        for (j, e) in ep.envs.iter().enumerate() {
            if !ellipse(j) || len == 0.0 {
                continue;
            }
            let off = (dx * (e[1] - sy) - dy * (e[0] - sx)) / len;
            let semi = 0.5 * (1.0 / e[2].sqrt() + 1.0 / e[3].sqrt());
            for (v, what) in [
                (off, "offset"),
                (off.abs(), "|offset|"),
                (off.abs() / semi, "|offset|/semi"),
            ] {
                f.push(v);
                names.push(format!("obstacle {j} {what}"));
            }
        }
    }
    (f, names)
}
