//! SVG figures (plotters, SVG backend, no system fonts): trajectories in the plane with the
//! obstacles' boundaries `h(y) = 0` drawn, and the applied control inputs against time, for
//! several labelled runs (the paper's Figures 1-5). A figure is a stack of rows
//! ([`Panel`]s), each a trajectory chart beside its control-input chart. Spatial systems
//! are drawn projected on the `(x, y)` plane (ellipsoids and spheres by their central
//! cross-section); walls as their boundary line.

use std::path::Path;

use ecbf::ShapeKind;
use plotters::prelude::*;

use crate::{Error, Result};

/// One labelled run to draw.
#[derive(Clone, Debug)]
pub struct Series {
    /// Legend label, e.g. `"Ours (loss 61.2)"`.
    pub label: String,
    /// Positions `y_t`, one per sample.
    pub positions: Vec<[f64; 2]>,
    /// Applied controls `u_t` (one per step), for the control-input panel.
    pub controls: Vec<[f64; 2]>,
}

/// What a row shows besides the runs.
#[derive(Clone, Debug)]
pub struct Scene {
    /// Title above the row's trajectory chart.
    pub title: String,
    /// Obstacles: shape and parameters.
    pub obstacles: Vec<(ShapeKind, Vec<f64>)>,
    /// Goal position.
    pub goal: [f64; 2],
    /// Control period, for the time axis.
    pub dt: f64,
}

const COLORS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

fn draw_err(e: impl std::fmt::Display) -> Error {
    Error::Plot(e.to_string())
}

/// The boundary of an obstacle in the `(x, y)` plane: a closed polygon, or for walls the
/// line `n . y = offset |n|` (as two far points, `true` in the second field).
pub fn shape_outline(kind: ShapeKind, e: &[f64], points: usize) -> (Vec<(f64, f64)>, bool) {
    let circle = |cx: f64, cy: f64, a1: f64, a2: f64| {
        ellipse_outline(&[cx, cy, 1.0 / (a1 * a1), 1.0 / (a2 * a2), 0.0], points)
    };
    match kind {
        ShapeKind::Ellipse if e.len() == 5 => (
            ellipse_outline(&[e[0], e[1], e[2], e[3], e[4]], points),
            false,
        ),
        ShapeKind::Ellipsoid if e.len() == 6 => (
            circle(e[0], e[1], 1.0 / e[3].sqrt(), 1.0 / e[4].sqrt()),
            false,
        ),
        ShapeKind::Circle if e.len() == 3 => (circle(e[0], e[1], e[2], e[2]), false),
        ShapeKind::Sphere if e.len() == 4 => (circle(e[0], e[1], e[3], e[3]), false),
        ShapeKind::HalfPlane | ShapeKind::HalfSpace if e.len() >= 3 => {
            let d = e.len() - 1;
            let norm = e[..d]
                .iter()
                .map(|v| v * v)
                .sum::<f64>()
                .sqrt()
                .max(f64::MIN_POSITIVE);
            let (nx, ny) = (e[0] / norm, e[1] / norm);
            let (px, py) = (e[d] * nx, e[d] * ny);
            (
                vec![
                    (px - 100.0 * ny, py + 100.0 * nx),
                    (px + 100.0 * ny, py - 100.0 * nx),
                ],
                true,
            )
        }
        _ => {
            let mut v: Vec<(f64, f64)> = e.chunks_exact(2).map(|c| (c[0], c[1])).collect();
            if let Some(&f) = v.first() {
                v.push(f);
            }
            (v, false)
        }
    }
}

/// Boundary of the ellipse `h = 0`: `y = c + R(theta)^T diag(1/sqrt(l)) [cos s, sin s]`.
pub fn ellipse_outline(e: &[f64; 5], points: usize) -> Vec<(f64, f64)> {
    let (sn, cs) = e[4].sin_cos();
    let (a1, a2) = (1.0 / e[2].sqrt(), 1.0 / e[3].sqrt());
    (0..=points)
        .map(|k| {
            let s = std::f64::consts::TAU * k as f64 / points as f64;
            let (w0, w1) = (a1 * s.cos(), a2 * s.sin());
            // R^T = [[c, s], [-s, c]].
            (e[0] + cs * w0 + sn * w1, e[1] - sn * w0 + cs * w1)
        })
        .collect()
}

/// One row of a figure: a scene and the runs drawn in it.
#[derive(Clone, Debug)]
pub struct Panel {
    /// Obstacles, goal, time step, title.
    pub scene: Scene,
    /// The runs.
    pub runs: Vec<Series>,
}

/// Width of a figure in pixels.
const WIDTH: u32 = 1200;
/// Height of one row in pixels.
const ROW_HEIGHT: u32 = 520;
/// Height of the figure title band.
const TITLE_HEIGHT: u32 = 40;

/// Writes an SVG with one row per panel: trajectories with obstacles (left), controls
/// against time (right; solid `u_x`, dashed `u_y`), under a figure title.
pub fn figure(path: &Path, title: &str, panels: &[Panel]) -> Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| Error::Io {
            path: dir.display().to_string(),
            message: e.to_string(),
        })?;
    }
    let rows = panels.len().max(1) as u32;
    let root = SVGBackend::new(path, (WIDTH, TITLE_HEIGHT + rows * ROW_HEIGHT)).into_drawing_area();
    root.fill(&WHITE).map_err(draw_err)?;
    let root = root.titled(title, ("sans-serif", 24)).map_err(draw_err)?;
    let areas = root.split_evenly((panels.len().max(1), 1));
    for (panel, area) in panels.iter().zip(areas) {
        draw_row(&area, &panel.scene, &panel.runs)?;
    }
    root.present().map_err(draw_err)?;
    Ok(())
}

/// Writes a one-row figure (see [`figure`]).
pub fn trajectory_figure(path: &Path, scene: &Scene, runs: &[Series]) -> Result<()> {
    figure(
        path,
        &scene.title,
        &[Panel {
            scene: scene.clone(),
            runs: runs.to_vec(),
        }],
    )
}

fn draw_row<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    scene: &Scene,
    runs: &[Series],
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let (left, right) = area.split_horizontally(560);

    let mut xs: Vec<f64> = vec![scene.goal[0]];
    let mut ys: Vec<f64> = vec![scene.goal[1]];
    for r in runs {
        xs.extend(r.positions.iter().map(|p| p[0]));
        ys.extend(r.positions.iter().map(|p| p[1]));
    }
    let outlines: Vec<(Vec<(f64, f64)>, bool)> = scene
        .obstacles
        .iter()
        .map(|(k, e)| shape_outline(*k, e, 120))
        .collect();
    for (o, _) in outlines.iter().filter(|(_, line)| !line) {
        xs.extend(o.iter().map(|p| p.0));
        ys.extend(o.iter().map(|p| p.1));
    }
    let (x0, x1) = bounds(&xs);
    let (y0, y1) = bounds(&ys);
    // Equal aspect: widen the shorter axis.
    let span = (x1 - x0).max(y1 - y0) * 1.1;
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let mut chart = ChartBuilder::on(&left)
        .caption(&scene.title, ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(
            cx - span / 2.0..cx + span / 2.0,
            cy - span / 2.0..cy + span / 2.0,
        )
        .map_err(draw_err)?;
    chart
        .configure_mesh()
        .x_desc("position x")
        .y_desc("position y")
        .draw()
        .map_err(draw_err)?;
    for (j, (o, line)) in outlines.into_iter().enumerate() {
        let label = format!("obstacle {}", j + 1);
        if !line {
            chart
                .draw_series(std::iter::once(Polygon::new(
                    o.clone(),
                    RGBColor(120, 160, 220).mix(0.35),
                )))
                .map_err(draw_err)?;
        }
        chart
            .draw_series(LineSeries::new(o, RGBColor(40, 70, 140).stroke_width(2)))
            .map_err(draw_err)?
            .label(label)
            .legend(|(x, y)| {
                Rectangle::new(
                    [(x, y - 5), (x + 18, y + 5)],
                    RGBColor(120, 160, 220).filled(),
                )
            });
    }
    for (i, r) in runs.iter().enumerate() {
        let color = COLORS[i % COLORS.len()];
        chart
            .draw_series(LineSeries::new(
                r.positions.iter().map(|p| (p[0], p[1])),
                color.stroke_width(2),
            ))
            .map_err(draw_err)?
            .label(r.label.clone())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
            });
        if let Some(s) = r.positions.first() {
            chart
                .draw_series(std::iter::once(Circle::new(
                    (s[0], s[1]),
                    4,
                    color.filled(),
                )))
                .map_err(draw_err)?;
        }
    }
    chart
        .draw_series(std::iter::once(Cross::new(
            (scene.goal[0], scene.goal[1]),
            6,
            BLACK.stroke_width(2),
        )))
        .map_err(draw_err)?
        .label("goal")
        .legend(|(x, y)| Cross::new((x + 9, y), 5, BLACK.stroke_width(2)));
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperLeft)
        .draw()
        .map_err(draw_err)?;

    let t_end = runs
        .iter()
        .map(|r| r.controls.len())
        .max()
        .unwrap_or(1)
        .max(1) as f64
        * scene.dt;
    let us: Vec<f64> = runs
        .iter()
        .flat_map(|r| r.controls.iter().flat_map(|u| [u[0], u[1]]))
        .collect();
    let (u0, u1) = bounds(&us);
    let mut uchart = ChartBuilder::on(&right)
        .caption(
            "control input u(t): solid u_x, dashed u_y (colours as left)",
            ("sans-serif", 20),
        )
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..t_end, u0..u1)
        .map_err(draw_err)?;
    uchart
        .configure_mesh()
        .x_desc("time [s]")
        .y_desc("u")
        .draw()
        .map_err(draw_err)?;
    for (i, r) in runs.iter().enumerate() {
        let color = COLORS[i % COLORS.len()];
        let ux = r
            .controls
            .iter()
            .enumerate()
            .map(|(k, u)| (k as f64 * scene.dt, u[0]));
        uchart
            .draw_series(LineSeries::new(ux, color.stroke_width(2)))
            .map_err(draw_err)?;
        let uy: Vec<(f64, f64)> = r
            .controls
            .iter()
            .enumerate()
            .map(|(k, u)| (k as f64 * scene.dt, u[1]))
            .collect();
        uchart
            .draw_series(DashedLineSeries::new(uy, 6, 4, color.stroke_width(2)))
            .map_err(draw_err)?;
    }
    Ok(())
}

fn bounds(v: &[f64]) -> (f64, f64) {
    let lo = v
        .iter()
        .copied()
        .filter(|x| x.is_finite())
        .fold(f64::INFINITY, f64::min);
    let hi = v
        .iter()
        .copied()
        .filter(|x| x.is_finite())
        .fold(f64::NEG_INFINITY, f64::max);
    if !lo.is_finite() || !hi.is_finite() {
        return (-1.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-3);
    (lo - pad, hi + pad)
}
