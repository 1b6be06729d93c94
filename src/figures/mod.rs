//! Figures like the paper's (Kanetsuki & Nakata, Figures 1 to 3), drawn with `plotters`:
//! the dummy particles before and after relaxation, particles coloured by pressure, and
//! near-wall pressure against depth with the analytic line, both wall models side by side.

pub mod moving_wall;

use crate::analysis::{hydrostatic_report, HydrostaticReport};
use crate::boundary::dummy::{place_dummies_staged, spacing_stats};
use crate::geometry::{ImplicitField, Vector, Wall};
use crate::mps::Simulation;
use crate::run::{run_dim, RunError, RunOptions};
use crate::scene::plan::{correction_region, precompute_settings};
use crate::scene::Scene;
use plotters::prelude::*;
use serde::Serialize;
use std::path::Path;

type DrawResult<T> = Result<T, Box<dyn std::error::Error>>;

/// The series legend of a figure: upper left, framed, on white.
pub(crate) fn draw_legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
) -> DrawResult<()>
where
    DB::ErrorType: 'static,
{
    chart
        .configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE)
        .label_font(("sans-serif", 18))
        .position(SeriesLabelPosition::UpperLeft)
        .draw()?;
    Ok(())
}

/// The wall line `f = 0` (segments from [`wall_segments`]) in orange.
fn draw_wall<DB: DrawingBackend>(
    chart: &mut ChartContext<
        '_,
        DB,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
    segments: &[[(f64, f64); 2]],
) -> DrawResult<()>
where
    DB::ErrorType: 'static,
{
    for s in segments {
        chart.draw_series(LineSeries::new(
            s.iter().cloned(),
            RGBColor(230, 120, 0).stroke_width(2),
        ))?;
    }
    Ok(())
}

pub(crate) fn register_font() {
    static FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");
    let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
}

/// Blue (low) to red (high).
fn pressure_color(v: f64, lo: f64, hi: f64) -> HSLColor {
    let t = if hi > lo {
        ((v - lo) / (hi - lo)).clamp(0.0, 1.0)
    } else {
        0.5
    };
    HSLColor(240.0 / 360.0 * (1.0 - t), 0.9, 0.5)
}

/// One model's run, ready to draw.
pub struct ModelRun {
    pub label: String,
    pub positions: Vec<[f64; 2]>,
    pub pressure: Vec<f64>,
    pub pressure_average: Vec<f64>,
    /// Heights averaged over the same steps as `pressure_average`.
    pub height_average: Vec<f64>,
    pub near_wall: Vec<usize>,
    pub report: HydrostaticReport,
}

/// What the figure command measured.
#[derive(Serialize)]
pub struct FigureReport {
    pub flat: HydrostaticReport,
    pub corrected: HydrostaticReport,
    pub surface_raw: Spacing,
    pub surface_relaxed: Spacing,
    pub volume_raw: Spacing,
    pub volume_relaxed: Spacing,
}

/// Nearest-neighbour spacing of a dummy set, in units of `l`.
#[derive(Serialize)]
pub struct Spacing {
    pub count: usize,
    pub mean: f64,
    pub cv: f64,
    pub min: f64,
    pub close_fraction: f64,
}

fn spacing(points: &[Vector<2>], l: f64) -> Spacing {
    let s = spacing_stats(points, l);
    Spacing {
        count: s.count,
        mean: s.mean / l,
        cv: s.cv,
        min: s.min / l,
        close_fraction: s.close_fraction,
    }
}

/// Sinks a front end adds to each run of a figure command (a progress bar).
pub type ExtraSinks<'a> = &'a dyn Fn() -> Vec<Box<dyn crate::io::AnyDimSink>>;

fn model_run(
    scene: &Scene,
    model: &str,
    average: usize,
    extra: ExtraSinks,
) -> Result<ModelRun, RunError> {
    let scene = Scene::parse(
        &scene.text,
        &scene.origin,
        &scene.name,
        &[("wall.model".into(), model.into())],
    )?;
    let opts = RunOptions {
        average_last: average,
        interval: None,
        sinks: extra(),
        ..RunOptions::default()
    };
    let res = run_dim::<2>(&scene, opts)?;
    let sim: &Simulation<2, Wall<2>> = &res.simulation;
    let (report, near) = hydrostatic_report(sim, res.averages());
    let p = sim.particles();
    Ok(ModelRun {
        label: model.to_string(),
        positions: p.position.iter().map(|x| [x[0], x[1]]).collect(),
        pressure: p.pressure.clone(),
        pressure_average: res.pressure_average.unwrap_or_else(|| p.pressure.clone()),
        height_average: res
            .height_average
            .unwrap_or_else(|| p.position.iter().map(|x| x[1]).collect()),
        near_wall: near,
        report,
    })
}

/// Run a 2D case with both wall models and draw Figures 1-3 into `out`.
pub fn hydrostatic_figures(
    scene: &Scene,
    out: &Path,
    average: usize,
    extra: ExtraSinks,
) -> DrawResult<FigureReport> {
    if scene.case.dimension != 2 {
        return Err("figures are drawn for 2D cases".into());
    }
    register_font();
    std::fs::create_dir_all(out)?;
    let flat = model_run(scene, "flat", average, extra)?;
    let corrected = model_run(scene, "corrected", average, extra)?;
    let setup = scene.build::<2>()?;
    let wall = &setup.wall;
    let bounds = correction_region(scene, wall, &setup.particles, setup.settings.re);
    draw_pressure_fields(
        &out.join("fig2_pressure_field.png"),
        wall,
        &bounds,
        &[&flat, &corrected],
    )?;
    draw_near_wall(
        &out.join("fig3_near_wall_pressure.png"),
        scene,
        &[&flat, &corrected],
    )?;
    let pre = precompute_settings(scene, &setup.settings);
    let stages = place_dummies_staged(
        wall,
        &bounds.inflated(pre.dummy.thickness + setup.settings.re),
        &pre.dummy,
    );
    let l = setup.settings.spacing;
    draw_dummies(
        &out.join("fig1_dummy_particles.png"),
        wall,
        &bounds,
        &stages,
        l,
    )?;
    let report = FigureReport {
        flat: flat.report,
        corrected: corrected.report,
        surface_raw: spacing(&stages.surface_raw, l),
        surface_relaxed: spacing(&stages.surface_relaxed, l),
        volume_raw: spacing(&stages.volume_raw, l),
        volume_relaxed: spacing(&stages.volume_relaxed, l),
    };
    std::fs::write(
        out.join("report.json"),
        serde_json::to_string_pretty(&report)? + "\n",
    )?;
    Ok(report)
}

/// The wall curve `f = 0` inside `bounds`, as marching-squares segments.
fn wall_segments(wall: &Wall<2>, lo: [f64; 2], hi: [f64; 2], n: usize) -> Vec<[(f64, f64); 2]> {
    let h = [(hi[0] - lo[0]) / n as f64, (hi[1] - lo[1]) / n as f64];
    let f = |i: usize, j: usize| {
        wall.value(&Vector::<2>::new(
            lo[0] + i as f64 * h[0],
            lo[1] + j as f64 * h[1],
        ))
    };
    let mut segs = Vec::new();
    for i in 0..n {
        for j in 0..n {
            let c = [(i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)];
            let v: Vec<f64> = c.iter().map(|&(a, b)| f(a, b)).collect();
            let mut pts = Vec::new();
            for e in 0..4 {
                let (a, b) = (e, (e + 1) % 4);
                if (v[a] > 0.0) != (v[b] > 0.0) {
                    let t = v[a] / (v[a] - v[b]);
                    let pa = (lo[0] + c[a].0 as f64 * h[0], lo[1] + c[a].1 as f64 * h[1]);
                    let pb = (lo[0] + c[b].0 as f64 * h[0], lo[1] + c[b].1 as f64 * h[1]);
                    pts.push((pa.0 + t * (pb.0 - pa.0), pa.1 + t * (pb.1 - pa.1)));
                }
            }
            if pts.len() >= 2 {
                segs.push([pts[0], pts[1]]);
            }
            if pts.len() == 4 {
                segs.push([pts[2], pts[3]]);
            }
        }
    }
    segs
}

fn draw_pressure_fields(
    path: &Path,
    wall: &Wall<2>,
    bounds: &crate::geometry::Aabb<2>,
    runs: &[&ModelRun],
) -> DrawResult<()> {
    let root = BitMapBackend::new(path, (1600, 900)).into_drawing_area();
    root.fill(&WHITE)?;
    let panels = root.split_evenly((1, runs.len()));
    let hi = runs
        .iter()
        .flat_map(|r| r.pressure_average.iter().cloned())
        .fold(0.0, f64::max);
    let (x0, x1) = (bounds.min[0] - 0.01, bounds.max[0] + 0.01);
    let ymax = runs
        .iter()
        .flat_map(|r| r.positions.iter().map(|p| p[1]))
        .fold(f64::NEG_INFINITY, f64::max);
    let (y0, y1) = (bounds.min[1] - 0.01, ymax + 0.03);
    let segs = wall_segments(wall, [x0, y0], [x1, y1], 300);
    for (panel, run) in panels.iter().zip(runs) {
        let mut chart = ChartBuilder::on(panel)
            .caption(
                format!(
                    "{} model: pressure (time-averaged), 0 to {:.0} Pa",
                    run.label, hi
                ),
                ("sans-serif", 26),
            )
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d(x0..x1, y0..y1)?;
        chart
            .configure_mesh()
            .x_desc("x [m]")
            .y_desc("y [m]")
            .draw()?;
        chart.draw_series(
            run.positions
                .iter()
                .zip(&run.pressure_average)
                .map(|(p, v)| Circle::new((p[0], p[1]), 2, pressure_color(*v, 0.0, hi).filled())),
        )?;
        draw_wall(&mut chart, &segs)?;
    }
    root.present()?;
    Ok(())
}

fn draw_near_wall(path: &Path, scene: &Scene, runs: &[&ModelRun]) -> DrawResult<()> {
    let root = BitMapBackend::new(path, (1600, 800)).into_drawing_area();
    root.fill(&WHITE)?;
    let panels = root.split_evenly((1, runs.len()));
    let rho = scene.case.physics.density;
    let g = scene
        .case
        .physics
        .gravity
        .iter()
        .map(|v| v * v)
        .sum::<f64>()
        .sqrt();
    let dmax = runs.iter().map(|r| r.report.depth).fold(0.0, f64::max);
    let pmax = rho * g * dmax * 1.15;
    for (panel, run) in panels.iter().zip(runs) {
        let ys = run.report.surface_height;
        let mut chart = ChartBuilder::on(panel)
            .caption(
                format!(
                    "{}: within re of the wall, RMS {:.2}% (avg) / {:.2}% (inst) of rho g H",
                    run.label,
                    100.0 * run.report.rms_averaged,
                    100.0 * run.report.rms_instantaneous
                ),
                ("sans-serif", 22),
            )
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..dmax * 1.05, 0.0..pmax)?;
        chart
            .configure_mesh()
            .x_desc("depth y_s - y [m]")
            .y_desc("pressure [Pa]")
            .draw()?;
        chart
            .draw_series(run.near_wall.iter().map(|&i| {
                Circle::new(
                    (ys - run.positions[i][1], run.pressure[i]),
                    2,
                    RGBColor(170, 170, 170).filled(),
                )
            }))?
            .label("instantaneous (last step)")
            .legend(|(x, y)| Circle::new((x, y), 3, RGBColor(170, 170, 170).filled()));
        chart
            .draw_series(run.near_wall.iter().map(|&i| {
                Circle::new(
                    (ys - run.height_average[i], run.pressure_average[i]),
                    2,
                    BLUE.filled(),
                )
            }))?
            .label("time-averaged (at the averaged depth)")
            .legend(|(x, y)| Circle::new((x, y), 3, BLUE.filled()));
        chart
            .draw_series(LineSeries::new(
                [(0.0, 0.0), (dmax * 1.05, rho * g * dmax * 1.05)],
                RED.stroke_width(2),
            ))?
            .label("analytic rho g (y_s - y)")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], RED.stroke_width(2)));
        draw_legend(&mut chart)?;
    }
    root.present()?;
    Ok(())
}

fn draw_dummies(
    path: &Path,
    wall: &Wall<2>,
    bounds: &crate::geometry::Aabb<2>,
    stages: &crate::boundary::dummy::DummyStages<2>,
    l: f64,
) -> DrawResult<()> {
    let root = BitMapBackend::new(path, (1600, 1600)).into_drawing_area();
    root.fill(&WHITE)?;
    let panels = root.split_evenly((2, 2));
    // Zoom on a window at the bottom of the wall, 12 l wide.
    let cx = 0.5 * (bounds.min[0] + bounds.max[0]);
    let bottom = bounds.min[1];
    let (x0, x1, y0, y1) = (
        cx - 6.0 * l,
        cx + 6.0 * l,
        bottom - 8.0 * l,
        bottom + 4.0 * l,
    );
    let segs = wall_segments(wall, [x0, y0], [x1, y1], 200);
    let sets: [(&str, Vec<&Vec<Vector<2>>>); 4] = [
        (
            "(a) surface Poisson-disk sampling",
            vec![&stages.surface_raw],
        ),
        (
            "(b) after surface relaxation",
            vec![&stages.surface_relaxed],
        ),
        (
            "(c) after volume Poisson-disk sampling",
            vec![&stages.surface_relaxed, &stages.volume_raw],
        ),
        (
            "(d) after volume relaxation",
            vec![&stages.surface_relaxed, &stages.volume_relaxed],
        ),
    ];
    for (panel, (title, pts)) in panels.iter().zip(sets.iter()) {
        let mut chart = ChartBuilder::on(panel)
            .caption(*title, ("sans-serif", 26))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(x0..x1, y0..y1)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("x [m]")
            .y_desc("y [m]")
            .draw()?;
        for s in &segs {
            chart.draw_series(LineSeries::new(
                s.iter().cloned(),
                RGBColor(240, 130, 0).stroke_width(3),
            ))?;
        }
        for set in pts {
            chart.draw_series(
                set.iter()
                    .filter(|p| p[0] > x0 && p[0] < x1 && p[1] > y0 && p[1] < y1)
                    .map(|p| Circle::new((p[0], p[1]), 5, RGBColor(140, 80, 30).filled())),
            )?;
        }
    }
    root.present()?;
    Ok(())
}
