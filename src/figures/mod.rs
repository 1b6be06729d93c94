//! Figures like the paper's (Kanetsuki & Nakata, Figures 1 to 3), drawn with `plotters`:
//! the dummy particles before and after relaxation, particles coloured by pressure, and
//! near-wall pressure against depth with the analytic line, both wall models side by side.
//! Plots of positions are drawn at equal aspect (`SpatialLayout::chart`, one metre the
//! same number of pixels along x and y), and every colour-coded one has a colour bar with
//! its unit (`draw_colour_bar`).

pub mod moving_wall;

use crate::analysis::{hydrostatic_report, HydrostaticReport};
use crate::boundary::dummy::{place_dummies_staged, spacing_stats};
use crate::geometry::{ImplicitField, Vector, Wall};
use crate::mps::Simulation;
use crate::run::{run_dim, RunError, RunOptions};
use crate::scene::plan::{correction_region, precompute_settings};
use crate::scene::Scene;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use serde::Serialize;
use std::path::Path;

type DrawResult<T> = Result<T, Box<dyn std::error::Error>>;

/// A chart with metres on both axes.
pub(crate) type Chart2d<'a, DB> = ChartContext<
    'a,
    DB,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

/// Ranges containing `x` and `y` (metres) that a plotting area of `pixels` (width,
/// height) shows at equal aspect, one metre the same number of pixels along both axes:
/// the range with more pixels per metre is widened about its centre.
pub(crate) fn equal_aspect_ranges(
    x: (f64, f64),
    y: (f64, f64),
    pixels: (u32, u32),
) -> (std::ops::Range<f64>, std::ops::Range<f64>) {
    let (w, h) = (f64::from(pixels.0.max(1)), f64::from(pixels.1.max(1)));
    let (dx, dy) = ((x.1 - x.0).max(1e-12), (y.1 - y.0).max(1e-12));
    // Metres per pixel: the larger of the two fits both ranges.
    let scale = (dx / w).max(dy / h);
    let widen = |(a, b): (f64, f64), span: f64| {
        let c = 0.5 * (a + b);
        (c - 0.5 * span)..(c + 0.5 * span)
    };
    (widen(x, scale * w), widen(y, scale * h))
}

/// The layout of a spatial (x-y) panel: caption font size, margin and label areas, in
/// pixels.
#[derive(Clone, Copy, Debug)]
pub(crate) struct SpatialLayout {
    pub caption: u32,
    pub margin: u32,
    pub x_label: u32,
    pub y_label: u32,
}

impl SpatialLayout {
    /// The panel height that shows `x` by `y` at equal aspect in a panel `width` pixels
    /// wide, about (the caption's height is estimated; [`SpatialLayout::chart`] pads the
    /// ranges for the rest).
    pub fn height_for(&self, width: u32, x: (f64, f64), y: (f64, f64)) -> u32 {
        let plot_w = width.saturating_sub(2 * self.margin + self.y_label) as f64;
        let plot_h = plot_w * (y.1 - y.0) / (x.1 - x.0).max(1e-12);
        plot_h.ceil() as u32 + 2 * self.margin + self.x_label + self.caption * 3 / 2
    }

    /// A chart titled `caption` on `area` whose ranges contain `x` and `y` at equal aspect
    /// ([`equal_aspect_ranges`] on the chart's own plotting area).
    pub fn chart<'a, DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, plotters::coord::Shift>,
        caption: &str,
        x: (f64, f64),
        y: (f64, f64),
    ) -> DrawResult<Chart2d<'a, DB>>
    where
        DB::ErrorType: 'static,
    {
        let m = self.margin;
        let area = area
            .clone()
            .margin(m, m, m, m)
            .titled(caption, ("sans-serif", self.caption))?;
        let mut builder = ChartBuilder::on(&area);
        builder
            .x_label_area_size(self.x_label)
            .y_label_area_size(self.y_label);
        // Building draws nothing: a first chart measures the plotting area.
        let pixels = builder
            .build_cartesian_2d(x.0..x.1, y.0..y.1)?
            .plotting_area()
            .dim_in_pixel();
        let (xr, yr) = equal_aspect_ranges(x, y, pixels);
        Ok(builder.build_cartesian_2d(xr, yr)?)
    }
}

/// A vertical colour bar in `column` spanning the pixel rows `rows` (absolute, as a
/// chart's `plotting_area().get_pixel_range().1`): a gradient strip of `colour` from `lo`
/// (bottom) to `hi`, tick labels on its right and `label` (the quantity and its unit,
/// "p [Pa]") above it.
pub(crate) fn draw_colour_bar<DB: DrawingBackend, C: Color>(
    column: &DrawingArea<DB, plotters::coord::Shift>,
    rows: std::ops::Range<i32>,
    (lo, hi): (f64, f64),
    colour: impl Fn(f64) -> C,
    label: &str,
) -> DrawResult<()>
where
    DB::ErrorType: 'static,
{
    let hi = if hi > lo { hi } else { lo + 1.0 };
    let (w, _) = column.dim_in_pixel();
    let top = column.get_pixel_range().1.start;
    let (left, strip) = (12, 26);
    let title =
        TextStyle::from(("sans-serif", 20).into_font()).pos(Pos::new(HPos::Left, VPos::Bottom));
    column.draw_text(label, &title, (left, rows.start - top - 8))?;
    let area = column.clone().shrink(
        (left, rows.start - top),
        (w.saturating_sub(left as u32), rows.len() as u32),
    );
    let mut chart = ChartBuilder::on(&area)
        .right_y_label_area_size(w.saturating_sub(left as u32 + strip))
        .build_cartesian_2d(0.0..1.0, lo..hi)?;
    let n = 200;
    chart.draw_series((0..n).map(|k| {
        let a = lo + (hi - lo) * k as f64 / n as f64;
        let b = lo + (hi - lo) * (k + 1) as f64 / n as f64;
        Rectangle::new([(0.0, a), (1.0, b)], colour(0.5 * (a + b)).filled())
    }))?;
    // As many decimals as a tick step of about an eighth of the range needs.
    let decimals = (-((hi - lo) / 8.0).log10().floor()).max(0.0) as usize;
    chart
        .configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .x_labels(0)
        .y_labels(8)
        .set_all_tick_mark_size(6)
        .y_label_formatter(&|v| format!("{v:.decimals$}"))
        .label_style(("sans-serif", 16))
        .draw()?;
    chart.draw_series(std::iter::once(Rectangle::new(
        [(0.0, lo), (1.0, hi)],
        BLACK.stroke_width(1),
    )))?;
    Ok(())
}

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
    chart: &mut Chart2d<'_, DB>,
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

/// Particles coloured by time-averaged pressure, one panel per run at equal aspect, with a
/// colour bar (Pa) for all of them.
fn draw_pressure_fields(
    path: &Path,
    wall: &Wall<2>,
    bounds: &crate::geometry::Aabb<2>,
    runs: &[&ModelRun],
) -> DrawResult<()> {
    let layout = SpatialLayout {
        caption: 26,
        margin: 15,
        x_label: 45,
        y_label: 60,
    };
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
    let (panel_w, bar_w) = (800, 130);
    let height = layout
        .height_for(panel_w, (x0, x1), (y0, y1))
        .clamp(400, 1400);
    let root =
        BitMapBackend::new(path, (panel_w * runs.len() as u32 + bar_w, height)).into_drawing_area();
    root.fill(&WHITE)?;
    let (main, column) = root.split_horizontally(panel_w * runs.len() as u32);
    let panels = main.split_evenly((1, runs.len()));
    let mut rows = 0..0;
    for (panel, run) in panels.iter().zip(runs) {
        let mut chart = layout.chart(
            panel,
            &format!("{} model: pressure (time-averaged)", run.label),
            (x0, x1),
            (y0, y1),
        )?;
        let (xr, yr) = (chart.x_range(), chart.y_range());
        let segs = wall_segments(wall, [xr.start, yr.start], [xr.end, yr.end], 300);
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
        rows = chart.plotting_area().get_pixel_range().1;
    }
    draw_colour_bar(
        &column,
        rows,
        (0.0, hi),
        |v| pressure_color(v, 0.0, hi),
        "p [Pa]",
    )?;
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
    let layout = SpatialLayout {
        caption: 26,
        margin: 15,
        x_label: 40,
        y_label: 60,
    };
    for (panel, (title, pts)) in panels.iter().zip(sets.iter()) {
        let mut chart = layout.chart(panel, title, (x0, x1), (y0, y1))?;
        let (xr, yr) = (chart.x_range(), chart.y_range());
        let (x0, x1, y0, y1) = (xr.start, xr.end, yr.start, yr.end);
        let segs = wall_segments(wall, [x0, y0], [x1, y1], 200);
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn equal_aspect_ranges_pad_the_shorter_range() {
        // 0.8 m by 0.4 m on a square area: y is widened to 0.8 m about its centre.
        let (x, y) = equal_aspect_ranges((-0.4, 0.4), (-0.4, 0.0), (500, 500));
        assert_eq!(x, -0.4..0.4);
        assert!((y.start + 0.6).abs() < 1e-12 && (y.end - 0.2).abs() < 1e-12);
        // A wide area: x is widened.
        let (x, y) = equal_aspect_ranges((0.0, 1.0), (0.0, 1.0), (400, 200));
        assert!((x.start + 0.5).abs() < 1e-12 && (x.end - 1.5).abs() < 1e-12);
        assert_eq!(y, 0.0..1.0);
    }

    /// A metre is as many pixels along x as along y on a chart of [`SpatialLayout::chart`],
    /// whatever the panel's shape.
    #[test]
    fn spatial_charts_are_drawn_at_equal_aspect() {
        register_font();
        let layout = SpatialLayout {
            caption: 20,
            margin: 10,
            x_label: 35,
            y_label: 50,
        };
        for (w, h) in [(600, 300), (400, 900), (800, 800)] {
            let mut buf = vec![0u8; (w * h * 3) as usize];
            let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
            let chart = layout
                .chart(&root, "caption", (-0.4, 0.4), (-0.4, 0.03))
                .unwrap();
            let (xr, yr) = (chart.x_range(), chart.y_range());
            assert!(xr.start <= -0.4 && xr.end >= 0.4 && yr.start <= -0.4 && yr.end >= 0.03);
            let a = chart.backend_coord(&(0.0, 0.0));
            let b = chart.backend_coord(&(0.3, 0.3));
            let (px, py) = ((b.0 - a.0) as f64, (a.1 - b.1) as f64);
            assert!(
                (px - py).abs() <= 2.0,
                "{w}x{h}: 0.3 m is {px} px along x, {py} px along y"
            );
        }
    }
}
