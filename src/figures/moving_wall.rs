//! Figures of a moving-wall case (2D): snapshots of the pressure field and of the `C_m`
//! grid at three times of the schedule, and a timeline of the scheduled parameters with the
//! partial recomputes of `C_m` (when, how many nodes, how long).

use super::{
    draw_colour_bar, draw_wall, pressure_color, register_font, wall_segments, DrawResult,
    SpatialLayout,
};
use crate::geometry::{Aabb, Wall};
use crate::io::summary::Summary;
use crate::io::{Frame, Sink, SinkResult, StepView};
use crate::mps::Simulation;
use crate::runner::Runner;
use crate::scene::plan::correction_region;
use crate::scene::Scene;
use crate::wall_driver::{WallUpdate, WallUpdateStats};
use plotters::prelude::*;
use serde::Serialize;
use std::path::Path;

/// One snapshot.
struct Snapshot {
    time: f64,
    wall: Wall<2>,
    particles: Vec<(f64, f64, f64)>,
    /// Grid nodes where `C` differs from 1 by more than 0.01: `(x, y, C)`.
    correction: Vec<(f64, f64, f64)>,
}

/// What `report.json` holds.
#[derive(Serialize)]
pub struct MovingWallReport {
    pub steps: usize,
    pub wall_seconds: f64,
    pub stats: WallUpdateStats,
    /// Every update that recomputed `C_m`: time, parameters, nodes and seconds.
    pub recomputes: Vec<WallUpdate>,
}

fn snapshot(sim: &Simulation<2, Wall<2>>) -> Snapshot {
    let p = sim.particles();
    Snapshot {
        time: sim.time(),
        wall: sim.wall().clone(),
        particles: (0..p.len())
            .map(|i| (p.position[i][0], p.position[i][1], p.pressure[i]))
            .collect(),
        correction: sim
            .correction()
            .map(|g| {
                g.nodes()
                    .filter(|(_, c)| (c - 1.0).abs() > 0.01)
                    .map(|(x, c)| (x[0], x[1], c))
                    .collect()
            })
            .unwrap_or_default(),
    }
}

/// Records the scheduled parameters after every step and the updates that recomputed
/// `C_m`.
#[derive(Default)]
struct Timeline {
    /// `(time at the step's start, parameters during the step)`.
    series: Vec<(f64, Vec<f64>)>,
    recomputes: Vec<WallUpdate>,
}

impl Sink<2> for Timeline {
    fn name(&self) -> String {
        "moving-wall timeline".into()
    }

    fn step(&mut self, view: &StepView<2>) -> SinkResult {
        let t0 = view.stats.time - view.stats.dt;
        self.series.push((t0, view.params.values().to_vec()));
        Ok(())
    }

    fn wall_update(&mut self, u: &WallUpdate) -> SinkResult {
        if u.nodes_recomputed > 0 {
            self.recomputes.push(u.clone());
        }
        Ok(())
    }

    fn finish(&mut self, _frame: &Frame<2>, _summary: &Summary) -> SinkResult {
        Ok(())
    }
}

/// Run a scheduled 2D case and draw `moving_wall_snapshots.png` and
/// `moving_wall_timeline.png` into `out`, with `report.json`.
pub fn moving_wall_figures(
    scene: &Scene,
    out: &Path,
    extra: super::ExtraSinks,
) -> DrawResult<MovingWallReport> {
    if scene.case.dimension != 2 || scene.case.schedule.is_empty() {
        return Err("moving-wall figures are drawn for 2D cases with a [[schedule]]".into());
    }
    register_font();
    std::fs::create_dir_all(out)?;
    let mut runner = Runner::<2>::new(scene)?;
    let sim = runner.simulation();
    let bounds = correction_region(scene, sim.wall(), sim.particles(), sim.settings().re);
    runner.add_sink(Box::new(Timeline::default()));
    for s in extra() {
        runner.add_any_sink(s);
    }
    let steps = scene.case.numerics.steps;
    let mut shots = vec![snapshot(runner.simulation())];
    let t0 = std::time::Instant::now();
    runner.run_steps(steps / 2)?;
    shots.push(snapshot(runner.simulation()));
    runner.run_steps(steps - steps / 2)?;
    shots.push(snapshot(runner.simulation()));
    let mut finished = runner.finish()?;
    let timeline = finished
        .take_sink::<Timeline>()
        .ok_or("the timeline sink is missing")?;
    let report = MovingWallReport {
        steps,
        wall_seconds: t0.elapsed().as_secs_f64(),
        stats: runner.wall_stats().clone(),
        recomputes: timeline.recomputes,
    };
    draw_snapshots(&out.join("moving_wall_snapshots.png"), &bounds, &shots)?;
    let sim = runner.simulation();
    let names: Vec<String> = sim.wall().params().names().map(str::to_string).collect();
    draw_timeline(
        &out.join("moving_wall_timeline.png"),
        scene,
        &names,
        &timeline.series,
        &report.recomputes,
    )?;
    std::fs::write(
        out.join("report.json"),
        serde_json::to_string_pretty(&report)? + "\n",
    )?;
    Ok(report)
}

/// Pressure (top row) and `C` of the grid (bottom row) at each snapshot, at equal aspect,
/// with a colour bar per row (Pa; `C` is dimensionless).
fn draw_snapshots(path: &Path, bounds: &Aabb<2>, shots: &[Snapshot]) -> DrawResult<()> {
    let layout = SpatialLayout {
        caption: 20,
        margin: 10,
        x_label: 35,
        y_label: 50,
    };
    let (c_lo, c_hi) = (0.9, 1.3);
    let hi = shots
        .iter()
        .flat_map(|s| s.particles.iter().map(|p| p.2))
        .fold(1.0, f64::max);
    let ymax = shots
        .iter()
        .flat_map(|s| s.particles.iter().map(|p| p.1))
        .fold(bounds.min[1], f64::max);
    let (x0, x1) = (bounds.min[0], bounds.max[0]);
    let (y0, y1) = (bounds.min[1], (ymax + 0.05).min(bounds.max[1]));
    let (cell_w, bar_w) = (600, 130);
    let cell_h = layout
        .height_for(cell_w, (x0, x1), (y0, y1))
        .clamp(200, 900);
    let n = shots.len() as u32;
    let root = BitMapBackend::new(path, (cell_w * n + bar_w, 2 * cell_h)).into_drawing_area();
    root.fill(&WHITE)?;
    let (main, column) = root.split_horizontally(cell_w * n);
    let cells = main.split_evenly((2, shots.len()));
    let mut rows = [0..0, 0..0];
    for (col, shot) in shots.iter().enumerate() {
        for (row, span) in rows.iter_mut().enumerate() {
            let caption = if row == 0 {
                format!("t = {:.2} s: pressure", shot.time)
            } else {
                format!("t = {:.2} s: C on the grid (dimensionless)", shot.time)
            };
            let mut chart = layout.chart(
                &cells[row * shots.len() + col],
                &caption,
                (x0, x1),
                (y0, y1),
            )?;
            let (xr, yr) = (chart.x_range(), chart.y_range());
            let segs = wall_segments(&shot.wall, [xr.start, yr.start], [xr.end, yr.end], 300);
            chart
                .configure_mesh()
                .x_desc("x [m]")
                .y_desc("y [m]")
                .draw()?;
            if row == 0 {
                chart.draw_series(shot.particles.iter().map(|&(x, y, p)| {
                    Circle::new((x, y), 2, pressure_color(p, 0.0, hi).filled())
                }))?;
            } else {
                chart.draw_series(shot.correction.iter().map(|&(x, y, c)| {
                    Circle::new((x, y), 1, pressure_color(c, c_lo, c_hi).filled())
                }))?;
            }
            draw_wall(&mut chart, &segs)?;
            *span = chart.plotting_area().get_pixel_range().1;
        }
    }
    draw_colour_bar(
        &column,
        rows[0].clone(),
        (0.0, hi),
        |v| pressure_color(v, 0.0, hi),
        "p [Pa]",
    )?;
    draw_colour_bar(
        &column,
        rows[1].clone(),
        (c_lo, c_hi),
        |c| pressure_color(c, c_lo, c_hi),
        "C [-]",
    )?;
    root.present()?;
    Ok(())
}

/// The scheduled parameters against time, with a mark per recompute (its cost in ms on
/// the lower axis).
fn draw_timeline(
    path: &Path,
    scene: &Scene,
    names: &[String],
    series: &[(f64, Vec<f64>)],
    recomputes: &[WallUpdate],
) -> DrawResult<()> {
    let root = BitMapBackend::new(path, (1200, 800)).into_drawing_area();
    root.fill(&WHITE)?;
    let (top, bottom) = root.split_vertically(450);
    let t_end = series.last().map_or(1.0, |s| s.0).max(1e-9);
    let scheduled: Vec<usize> = names
        .iter()
        .enumerate()
        .filter(|(_, n)| scene.case.schedule.iter().any(|s| &s.param == *n))
        .map(|(i, _)| i)
        .collect();
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for (_, v) in series {
        for &i in &scheduled {
            lo = lo.min(v[i]);
            hi = hi.max(v[i]);
        }
    }
    let pad = ((hi - lo) * 0.1).max(1e-6);
    let mut chart = ChartBuilder::on(&top)
        .caption("scheduled wall parameters", ("sans-serif", 24))
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..t_end, (lo - pad)..(hi + pad))?;
    chart
        .configure_mesh()
        .x_desc("t [s]")
        .y_desc("value")
        .draw()?;
    for (k, &i) in scheduled.iter().enumerate() {
        let color = Palette99::pick(k).to_rgba();
        chart
            .draw_series(LineSeries::new(
                series.iter().map(|(t, v)| (*t, v[i])),
                color.stroke_width(2),
            ))?
            .label(names[i].clone())
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], color));
        // A mark on the curve where C_m was recomputed.
        chart.draw_series(recomputes.iter().map(|u| {
            let v = u.params.get(i).map_or(0.0, |p| p.1);
            Circle::new((u.time, v), 3, RED.filled())
        }))?;
    }
    chart
        .configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE.mix(0.8))
        .draw()?;
    let cost_hi = recomputes
        .iter()
        .map(|u| 1e3 * u.recompute_seconds)
        .fold(1.0, f64::max);
    let mut chart = ChartBuilder::on(&bottom)
        .caption(
            format!(
                "C_m recomputes: {} (red marks above), cost per recompute [ms]",
                recomputes.len()
            ),
            ("sans-serif", 22),
        )
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..t_end, 0.0..cost_hi * 1.1)?;
    chart.configure_mesh().x_desc("t [s]").y_desc("ms").draw()?;
    chart.draw_series(recomputes.iter().map(|u| {
        Rectangle::new(
            [
                (u.time - 0.003 * t_end, 0.0),
                (u.time + 0.003 * t_end, 1e3 * u.recompute_seconds),
            ],
            BLUE.filled(),
        )
    }))?;
    root.present()?;
    Ok(())
}
