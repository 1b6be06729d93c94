//! A study's PNG figures (plotters): the error against the time per step with the Pareto
//! front, the convergence with `l` and its fitted order, the phase split of the step, and
//! the spread of the error over the starts.

use super::table::{convergence, pareto, Combo, Study};
use crate::figures::{draw_legend, register_font};
use plotters::coord::ranged1d::SegmentValue;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::{Path, PathBuf};

type DrawResult<T> = Result<T, Box<dyn std::error::Error>>;

/// The colours of series and phases, in order.
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// What the primary error is, for axis captions.
fn error_caption(primary: &str) -> &'static str {
    match primary {
        "front_rms" => "front RMS error [Z/L]",
        _ => "near-wall RMS error of time-averaged p [% of rho g H]",
    }
}

/// The primary error as plotted: percent for the hydrostatic fractions, `Z/L` as is.
fn scale(primary: &str) -> f64 {
    if primary == "front_rms" {
        1.0
    } else {
        100.0
    }
}

/// A range with a margin. Log axes are drawn as linear axes of `log10` values with ticks
/// labelled by [`tick`]: plotters' log axes label only decades, which a narrow range lacks.
fn padded(lo: f64, hi: f64) -> (f64, f64) {
    let m = ((hi - lo) * 0.1).max(hi.abs() * 0.05).max(1e-3);
    (lo - m, hi + m)
}

/// A tick label with three significant digits.
fn tick(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let digits = (2 - v.abs().log10().floor() as i32).max(0) as usize;
    format!("{v:.digits$}")
}

/// Error against milliseconds per step, every combination labelled by its settings, the
/// Pareto front joined and marked.
fn draw_error_vs_time(
    path: &Path,
    combos: &[Combo],
    keys: &[String],
    primary: &str,
) -> DrawResult<()> {
    let k = scale(primary);
    let pts: Vec<(f64, f64, &Combo)> = combos
        .iter()
        .filter_map(|c| Some((c.seconds_per_step * 1e3, c.figure(primary)?.mean * k, c)))
        .filter(|p| p.0 > 0.0)
        .collect();
    let front = pareto(combos, primary);
    let root = BitMapBackend::new(path, (1100, 750)).into_drawing_area();
    root.fill(&WHITE)?;
    let pts: Vec<(f64, f64, &Combo)> = pts.into_iter().map(|(x, y, c)| (x.log10(), y, c)).collect();
    let (x0, x1) = padded(
        pts.iter().map(|p| p.0).fold(f64::INFINITY, f64::min),
        pts.iter().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max),
    );
    let (y0, y1) = padded(
        pts.iter().map(|p| p.1).fold(f64::INFINITY, f64::min),
        pts.iter().map(|p| p.1).fold(0.0, f64::max),
    );
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Accuracy against time per step (Pareto front joined)",
            ("sans-serif", 22),
        )
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(x0..x1, y0.max(0.0)..y1)?;
    chart
        .configure_mesh()
        .x_desc("time per step [ms] (log scale; median of repeats)")
        .x_label_formatter(&|v| tick(10f64.powf(*v)))
        .y_desc(error_caption(primary))
        .label_style(("sans-serif", 15))
        .draw()?;
    let mut line: Vec<(f64, f64)> = pts
        .iter()
        .filter(|p| front.contains(&p.2.combo))
        .map(|p| (p.0, p.1))
        .collect();
    line.sort_by(|a, b| a.0.total_cmp(&b.0));
    chart
        .draw_series(LineSeries::new(line, RGBColor(214, 39, 40).stroke_width(2)))?
        .label("Pareto front")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RGBColor(214, 39, 40)));
    let mid = 0.5 * (x0 + x1);
    for (x, y, c) in &pts {
        let on = front.contains(&c.combo);
        let colour = if on {
            RGBColor(214, 39, 40)
        } else {
            RGBColor(31, 119, 180)
        };
        chart.draw_series(std::iter::once(Circle::new((*x, *y), 6, colour.filled())))?;
        // Labels run away from the nearer side, so none is cut at the right edge.
        let side = if *x > mid { HPos::Right } else { HPos::Left };
        let style = ("sans-serif", 14)
            .into_font()
            .color(&BLACK)
            .pos(Pos::new(side, VPos::Top));
        chart.draw_series(std::iter::once(Text::new(
            format!(" {} ", c.label_with(keys)),
            (*x, *y),
            style,
        )))?;
    }
    draw_legend(&mut chart)?;
    root.present()?;
    Ok(())
}

/// Error against `l`, log-log, one series per setting of the other keys, with the fitted
/// order in the legend and the spread over starts as error bars.
fn draw_convergence(
    path: &Path,
    study: &Study,
    combos: &[Combo],
    primary: &str,
) -> DrawResult<bool> {
    let series = convergence(&study.plan, combos, primary);
    if series.iter().all(|s| s.points.len() < 2) {
        return Ok(false);
    }
    let k = scale(primary);
    let all: Vec<&(f64, f64, f64)> = series.iter().flat_map(|s| &s.points).collect();
    let lg = |v: f64| v.max(1e-12).log10();
    let (x0, x1) = padded(
        all.iter().map(|p| lg(p.0)).fold(f64::INFINITY, f64::min),
        all.iter()
            .map(|p| lg(p.0))
            .fold(f64::NEG_INFINITY, f64::max),
    );
    let low = |p: &(f64, f64, f64)| lg((p.1 - p.2).max(p.1 * 0.5) * k);
    let high = |p: &(f64, f64, f64)| lg((p.1 + p.2) * k);
    let (y0, y1) = padded(
        all.iter().map(|p| low(p)).fold(f64::INFINITY, f64::min),
        all.iter()
            .map(|p| high(p))
            .fold(f64::NEG_INFINITY, f64::max),
    );
    let root = BitMapBackend::new(path, (1000, 700)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Convergence with the particle spacing l",
            ("sans-serif", 22),
        )
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    chart
        .configure_mesh()
        .x_label_formatter(&|v| tick(10f64.powf(*v)))
        .y_label_formatter(&|v| tick(10f64.powf(*v)))
        .x_desc("particle spacing l [m] (log scale)")
        .y_desc(format!("{} (log scale)", error_caption(primary)))
        .label_style(("sans-serif", 15))
        .draw()?;
    for (i, s) in series.iter().enumerate() {
        let colour = PALETTE[i % PALETTE.len()];
        let label = match s.order {
            Some(p) => format!("{} (fitted order {p:.2})", s.series),
            None => s.series.clone(),
        };
        chart
            .draw_series(LineSeries::new(
                s.points.iter().map(|p| (lg(p.0), lg(p.1 * k))),
                colour.stroke_width(2),
            ))?
            .label(label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
            });
        chart.draw_series(s.points.iter().map(|p| {
            ErrorBar::new_vertical(lg(p.0), low(p), lg(p.1 * k), high(p), colour.filled(), 10)
        }))?;
    }
    draw_legend(&mut chart)?;
    root.present()?;
    Ok(true)
}

/// Horizontal rows, one per combination, labelled by its settings; `draw` fills them.
fn rows_chart<'a, 'b: 'a>(
    root: &'a DrawingArea<BitMapBackend<'b>, plotters::coord::Shift>,
    title: &str,
    x_desc: &str,
    labels: &'a [String],
    x_range: (f64, f64),
) -> DrawResult<
    ChartContext<
        'a,
        BitMapBackend<'b>,
        Cartesian2d<
            plotters::coord::types::RangedCoordf64,
            plotters::coord::ranged1d::SegmentedCoord<plotters::coord::types::RangedCoordusize>,
        >,
    >,
> {
    let width = labels.iter().map(|l| l.len()).max().unwrap_or(4) as u32 * 8 + 20;
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 22))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(width.min(600))
        .build_cartesian_2d(
            x_range.0..x_range.1,
            (0..labels.len().max(1) - 1).into_segmented(),
        )?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_labels(labels.len().max(1))
        .y_label_formatter(&|v| match v {
            SegmentValue::CenterOf(i) => labels.get(*i).cloned().unwrap_or_default(),
            _ => String::new(),
        })
        .disable_y_mesh()
        .label_style(("sans-serif", 14))
        .draw()?;
    Ok(chart)
}

/// The height of a figure of `rows` rows.
fn rows_height(rows: usize) -> u32 {
    (140 + 34 * rows as u32).clamp(300, 2400)
}

/// Stacked bars of the step's phases (median milliseconds per step), one bar per
/// combination.
fn draw_phases(path: &Path, combos: &[Combo], keys: &[String]) -> DrawResult<()> {
    let mut names: Vec<String> = combos
        .iter()
        .flat_map(|c| c.phases.keys().cloned())
        .collect();
    names.sort();
    names.dedup();
    let labels: Vec<String> = combos.iter().map(|c| c.label_with(keys)).collect();
    let total = combos
        .iter()
        .map(|c| c.phases.values().sum::<f64>() * 1e3)
        .fold(0.0, f64::max);
    let root = BitMapBackend::new(path, (1100, rows_height(combos.len()) + 60)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = rows_chart(
        &root,
        "Where a step's time goes",
        "milliseconds per step (median of repeats)",
        &labels,
        // Room on the right for the legend, clear of the longest bar.
        (0.0, (total * 1.6).max(1e-6)),
    )?;
    for (p, name) in names.iter().enumerate() {
        let colour = PALETTE[p % PALETTE.len()];
        let bars: Vec<Rectangle<(f64, SegmentValue<usize>)>> = combos
            .iter()
            .enumerate()
            .map(|(i, c)| {
                let before: f64 = names[..p]
                    .iter()
                    .filter_map(|n| c.phases.get(n))
                    .sum::<f64>()
                    * 1e3;
                let own = c.phases.get(name).copied().unwrap_or(0.0) * 1e3;
                let mut r = Rectangle::new(
                    [
                        (before, SegmentValue::Exact(i)),
                        (before + own, SegmentValue::Exact(i + 1)),
                    ],
                    colour.filled(),
                );
                r.set_margin(4, 4, 0, 0);
                r
            })
            .collect();
        chart
            .draw_series(bars)?
            .label(name.clone())
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 14, y + 5)], colour.filled()));
    }
    chart
        .configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE)
        .label_font(("sans-serif", 14))
        .position(SeriesLabelPosition::UpperRight)
        .draw()?;
    root.present()?;
    Ok(())
}

/// The error of each combination over its starts: the mean with the range as a bar.
fn draw_spread(
    path: &Path,
    combos: &[Combo],
    keys: &[String],
    primary: &str,
    starts: usize,
) -> DrawResult<()> {
    let k = scale(primary);
    let labels: Vec<String> = combos.iter().map(|c| c.label_with(keys)).collect();
    let hi = combos
        .iter()
        .filter_map(|c| c.figure(primary))
        .map(|s| s.max * k)
        .fold(0.0, f64::max);
    let root = BitMapBackend::new(path, (1100, rows_height(combos.len()) + 60)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = rows_chart(
        &root,
        &format!("Spread of the error over {starts} initial lattice(s): mean, min to max"),
        error_caption(primary),
        &labels,
        (0.0, (hi * 1.15).max(1e-9)),
    )?;
    chart.draw_series(combos.iter().enumerate().filter_map(|(i, c)| {
        let s = c.figure(primary)?;
        Some(ErrorBar::new_horizontal(
            SegmentValue::CenterOf(i),
            s.min * k,
            s.mean * k,
            s.max * k,
            RGBColor(31, 119, 180).filled().stroke_width(2),
            12,
        ))
    }))?;
    root.present()?;
    Ok(())
}

/// Draw the study's figures into `dir`; returns the files written.
pub fn draw_all(study: &Study, dir: &Path) -> DrawResult<Vec<PathBuf>> {
    register_font();
    let combos: Vec<Combo> = study.combos();
    let mut written = Vec::new();
    if combos.iter().all(|c| c.ok == 0) {
        return Ok(written);
    }
    let ok: Vec<Combo> = combos.iter().filter(|c| c.ok > 0).cloned().collect();
    let phases = dir.join("phases.png");
    let keys = study.plan.label_keys();
    draw_phases(&phases, &ok, &keys)?;
    written.push(phases);
    if let Some(primary) = study.primary() {
        let with: Vec<Combo> = ok
            .iter()
            .filter(|c| c.figure(primary).is_some())
            .cloned()
            .collect();
        if !with.is_empty() {
            let p = dir.join("error_vs_time.png");
            draw_error_vs_time(&p, &with, &keys, primary)?;
            written.push(p);
            let p = dir.join("spread.png");
            draw_spread(&p, &with, &keys, primary, study.plan.starts)?;
            written.push(p);
            let p = dir.join("convergence.png");
            if draw_convergence(&p, study, &with, primary)? {
                written.push(p);
            }
        }
    }
    Ok(written)
}
