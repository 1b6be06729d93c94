//! Collapse of a water column (dam break): the surge-front position against time, compared
//! with experiments and reference computations (data in `data/dambreak/`, see its README).
//!
//! Conventions: the column stands against the wall at the low end of the first axis (`x`)
//! of the wall's bounding box, the last axis points up (gravity along `-z`, or `-y` in 2D)
//! and the floor is the low end of that axis. With `L` the initial column width and `g`
//! the magnitude of gravity, the curve is `Z/L` against `T = t sqrt(2 g / L)`, where `Z` is
//! the front measured from that wall.
//!
//! The front is the largest `x` over fluid particles whose centre is within `band` of the
//! floor and that have at least `min_neighbours` other fluid particles within
//! `neighbour_radius`: a particle splashed ahead of the surge, alone or in a pair, does not
//! count. It is recorded by a [`FrontTracker`], a [`Sink`] fed every output frame by the
//! stepping core ([`crate::runner::Runner`]), which hands it back at the end.
//!
//! The reference curves are read from CSV files ([`load_datasets`], by default from
//! [`default_data_dir`]).

use crate::geometry::Vector;
use crate::io::summary::Summary;
use crate::io::{Frame, Sink, SinkResult};
use crate::run::{RunError, RunOptions, Runner};
use crate::scene::Scene;
use serde::Serialize;
use std::path::Path;

/// How the front is found, in metres (derived from the scene by [`FrontSettings::of`]).
#[derive(Clone, Debug, Serialize)]
pub struct FrontSettings {
    /// `x` of the wall the column stands against.
    pub origin: f64,
    /// `x` of the far wall.
    pub far_wall: f64,
    /// Height of the floor (last axis).
    pub floor: f64,
    /// Initial column width `L`: largest initial particle `x` minus `origin`.
    pub width: f64,
    /// Particle spacing `l`.
    pub spacing: f64,
    /// Candidates: particle centres less than this above the floor (`3.5 l`: the three
    /// particle rows nearest the floor, whose centres sit at `l`, `2l`, `3l`).
    pub band: f64,
    /// Radius within which a candidate's neighbours are counted (`2 l`).
    pub neighbour_radius: f64,
    /// Other fluid particles a candidate needs within `neighbour_radius` (2).
    pub min_neighbours: usize,
    /// The front has hit the far wall once it is within this of it (`1.5 l`; a particle
    /// resting against the wall has its centre at `l`).
    pub wall_hit_margin: f64,
    /// `|g|` [m/s^2].
    pub gravity: f64,
}

impl FrontSettings {
    /// The settings of a built dam-break scene: the wall's bounding box gives the walls
    /// and the floor, the initial particles the column width.
    pub fn of<const D: usize>(
        scene: &Scene,
        wall: &crate::geometry::Wall<D>,
        positions: &[Vector<D>],
        spacing: f64,
        gravity: &[f64; D],
    ) -> Result<Self, RunError> {
        let b = scene.domain_bounds(wall).ok_or_else(|| {
            RunError::Scene(scene.error_at(
                "wall.shape",
                "the dam-break analysis needs a bounded wall (or `wall.bounds`)",
            ))
        })?;
        let up = D - 1;
        let x_max = positions
            .iter()
            .map(|x| x[0])
            .fold(f64::NEG_INFINITY, f64::max);
        let width = x_max - b.min[0];
        if !(width.is_finite() && width > 0.0) {
            return Err(RunError::Scene(scene.error_at(
                "fluid.regions",
                "the dam-break analysis found no column",
            )));
        }
        Ok(Self {
            origin: b.min[0],
            far_wall: b.max[0],
            floor: b.min[up],
            width,
            spacing,
            band: 3.5 * spacing,
            neighbour_radius: 2.0 * spacing,
            min_neighbours: 2,
            wall_hit_margin: 1.5 * spacing,
            gravity: gravity.iter().map(|g| g * g).sum::<f64>().sqrt(),
        })
    }

    /// `sqrt(2 g / L)`, the factor from `t` to `T`.
    pub fn time_scale(&self) -> f64 {
        (2.0 * self.gravity / self.width).sqrt()
    }
}

/// The front `Z` (measured from `origin`, metres) of a particle set, `None` when no
/// particle qualifies.
pub fn front_position<const D: usize>(positions: &[Vector<D>], s: &FrontSettings) -> Option<f64> {
    let up = D - 1;
    let mut candidates: Vec<(f64, usize)> = positions
        .iter()
        .enumerate()
        .filter(|(_, x)| x[up] - s.floor < s.band)
        .map(|(i, x)| (x[0], i))
        .collect();
    candidates.sort_by(|a, b| b.0.total_cmp(&a.0));
    let r2 = s.neighbour_radius * s.neighbour_radius;
    candidates.into_iter().find_map(|(x, i)| {
        let xi = positions[i];
        let neighbours = positions
            .iter()
            .enumerate()
            .filter(|&(j, xj)| j != i && (xj - xi).norm_squared() < r2)
            .take(s.min_neighbours)
            .count();
        (neighbours >= s.min_neighbours).then_some(x - s.origin)
    })
}

/// One point of the front curve.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct FrontSample {
    pub step: usize,
    /// Time [s].
    pub t: f64,
    /// `T = t sqrt(2 g / L)`.
    #[serde(rename = "T")]
    pub big_t: f64,
    /// Front `Z` [m] from the column's wall.
    pub front: f64,
    /// `Z / L`.
    #[serde(rename = "Z_over_L")]
    pub z_over_l: f64,
}

/// A [`Sink`] recording the front of every frame it receives (and of the final state);
/// the run hands it back with the curve ([`FrontTracker::curve`]).
pub struct FrontTracker {
    pub settings: FrontSettings,
    curve: Vec<FrontSample>,
}

impl FrontTracker {
    pub fn new(settings: FrontSettings) -> Self {
        Self {
            settings,
            curve: Vec::new(),
        }
    }

    /// The recorded curve.
    pub fn curve(&self) -> &[FrontSample] {
        &self.curve
    }

    /// Record the front of `positions` at `step`, `time` (skipped when no particle
    /// qualifies, or when `step` is already recorded).
    pub fn record<const D: usize>(&mut self, step: usize, time: f64, positions: &[Vector<D>]) {
        let curve = &mut self.curve;
        if curve.last().is_some_and(|s| s.step == step) {
            return;
        }
        if let Some(front) = front_position(positions, &self.settings) {
            curve.push(FrontSample {
                step,
                t: time,
                big_t: time * self.settings.time_scale(),
                front,
                z_over_l: front / self.settings.width,
            });
        }
    }
}

impl<const D: usize> Sink<D> for FrontTracker {
    fn name(&self) -> String {
        "dam-break front".into()
    }

    fn frame(&mut self, frame: &Frame<D>) -> SinkResult {
        self.record(frame.step, frame.time, &frame.particles.position);
        Ok(())
    }

    fn finish(&mut self, frame: &Frame<D>, _summary: &Summary) -> SinkResult {
        self.record(frame.step, frame.time, &frame.particles.position);
        Ok(())
    }
}

/// What a reference curve is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DataKind {
    Experiment,
    Numerical,
}

/// A reference curve `Z/L` against `T`.
#[derive(Clone, Debug, Serialize)]
pub struct Dataset {
    /// File stem in `data/dambreak/`.
    pub name: String,
    pub label: String,
    pub kind: DataKind,
    /// `[T, Z/L]`, in the file's order.
    pub points: Vec<[f64; 2]>,
}

impl Dataset {
    /// Parse a CSV with a header row and columns `t, z` (spaces after commas allowed).
    pub fn parse(name: &str, label: &str, kind: DataKind, text: &str) -> Result<Self, String> {
        let mut points = Vec::new();
        for (k, line) in text.lines().enumerate().skip(1) {
            let line = line.trim();
            if line.is_empty() {
                continue;
            }
            let cols: Vec<&str> = line.split(',').map(str::trim).collect();
            let num = |c: Option<&&str>| -> Result<f64, String> {
                c.ok_or_else(|| format!("{name}: line {}: missing column", k + 1))?
                    .parse::<f64>()
                    .map_err(|e| format!("{name}: line {}: {e}", k + 1))
            };
            points.push([num(cols.first())?, num(cols.get(1))?]);
        }
        if points.is_empty() {
            return Err(format!("{name}: no data rows"));
        }
        Ok(Self {
            name: name.to_string(),
            label: label.to_string(),
            kind,
            points,
        })
    }
}

/// The reference curves: file stem, label, kind.
pub const DATASETS: [(&str, &str, DataKind); 5] = [
    (
        "martin_moyce_1952_225",
        "Martin & Moyce 1952, a = 2.25 in (exp.)",
        DataKind::Experiment,
    ),
    (
        "martin_moyce_1952_1125",
        "Martin & Moyce 1952, a = 1.125 in (exp.)",
        DataKind::Experiment,
    ),
    (
        "koshizuka_etal_1995",
        "Koshizuka et al. 1995 (exp.)",
        DataKind::Experiment,
    ),
    (
        "koshizuka_oka_1996",
        "Koshizuka & Oka 1996 (MPS)",
        DataKind::Numerical,
    ),
    (
        "hirt_nichols_1981",
        "Hirt & Nichols 1981 (SOLA-VOF)",
        DataKind::Numerical,
    ),
];

/// `data/dambreak/` of the source tree this crate was built from. The data are read at run
/// time, not compiled in: they are under GPL-3.0-or-later (see its README), the crate is not.
pub fn default_data_dir() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("data/dambreak")
}

/// The reference curves of [`DATASETS`] read from the CSV files in `dir`.
pub fn load_datasets(dir: &Path) -> Result<Vec<Dataset>, String> {
    DATASETS
        .iter()
        .map(|(name, label, kind)| {
            let path = dir.join(format!("{name}.csv"));
            let text =
                std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
            Dataset::parse(name, label, *kind, &text)
        })
        .collect()
}

/// The simulated `Z/L` at `T` by linear interpolation (1 before the release, `None` after
/// the curve ends).
pub fn interpolate(curve: &[FrontSample], big_t: f64) -> Option<f64> {
    let first = curve.first()?;
    if big_t <= first.big_t {
        return Some(if big_t < 0.0 { 1.0 } else { first.z_over_l });
    }
    let k = curve.partition_point(|s| s.big_t < big_t);
    let b = curve.get(k)?;
    let a = &curve[k - 1];
    let w = (big_t - a.big_t) / (b.big_t - a.big_t);
    Some(a.z_over_l + w * (b.z_over_l - a.z_over_l))
}

/// Errors of the simulated curve at one dataset's points.
#[derive(Clone, Debug, Serialize)]
pub struct Comparison {
    pub dataset: String,
    pub label: String,
    pub kind: DataKind,
    /// Data points compared (those with `T` up to `compared_up_to_T`).
    pub points: usize,
    /// RMS of `Z/L (sim) - Z/L (data)` over them.
    pub rms: f64,
    /// Largest `|Z/L (sim) - Z/L (data)|`.
    pub max_abs: f64,
    /// Mean of `Z/L (sim) - Z/L (data)` (positive: the simulated front is ahead).
    pub mean: f64,
    /// The time shift `s` minimising the RMS of `Z/L (sim)(T - s) - Z/L (data)(T)`, `s` in
    /// [-0.5, 0.5] by 0.005 (positive: the simulation runs ahead by `s`), and that RMS.
    pub lead_t: f64,
    pub rms_after_shift: f64,
}

/// Compare the simulated curve with `data` at the data points with `T <= t_limit`.
pub fn compare(curve: &[FrontSample], data: &Dataset, t_limit: f64) -> Comparison {
    let used: Vec<[f64; 2]> = data
        .points
        .iter()
        .copied()
        .filter(|p| p[0] <= t_limit)
        .filter(|p| interpolate(curve, p[0]).is_some())
        .collect();
    let errors: Vec<f64> = used
        .iter()
        .map(|p| interpolate(curve, p[0]).unwrap_or(f64::NAN) - p[1])
        .collect();
    let n = errors.len();
    let rms_of = |e: &[f64]| {
        if e.is_empty() {
            f64::NAN
        } else {
            (e.iter().map(|v| v * v).sum::<f64>() / e.len() as f64).sqrt()
        }
    };
    let mut best = (0.0, rms_of(&errors));
    for k in -100..=100 {
        let s = k as f64 * 0.005;
        let e: Vec<f64> = used
            .iter()
            .filter(|p| p[0] - s <= t_limit)
            .filter_map(|p| interpolate(curve, p[0] - s).map(|z| z - p[1]))
            .collect();
        let r = rms_of(&e);
        if e.len() == n && r < best.1 {
            best = (s, r);
        }
    }
    Comparison {
        dataset: data.name.clone(),
        label: data.label.clone(),
        kind: data.kind,
        points: n,
        rms: rms_of(&errors),
        max_abs: errors.iter().fold(0.0, |m: f64, e| m.max(e.abs())),
        mean: if n == 0 {
            f64::NAN
        } else {
            errors.iter().sum::<f64>() / n as f64
        },
        lead_t: best.0,
        rms_after_shift: best.1,
    }
}

/// The first `T` at which the front is within the settings' margin of the far wall.
pub fn wall_hit_time(curve: &[FrontSample], s: &FrontSettings) -> Option<f64> {
    let reach = s.far_wall - s.origin - s.wall_hit_margin;
    curve.iter().find(|p| p.front >= reach).map(|p| p.big_t)
}

/// The figures of one dam-break run.
#[derive(Clone, Debug, Serialize)]
pub struct DamBreakReport {
    pub case: String,
    pub dimension: usize,
    pub wall_model: String,
    pub particles: usize,
    pub front_settings: FrontSettings,
    /// `T` at which the front reached the far wall (none if it did not).
    #[serde(rename = "wall_hit_T")]
    pub wall_hit_t: Option<f64>,
    /// The comparison uses data points up to this `T`: the wall hit, or the end of the run.
    #[serde(rename = "compared_up_to_T")]
    pub compared_up_to_t: f64,
    /// The simulated `Z/L` at `T` = 1, 2 and 2.5 (`null` beyond the run).
    #[serde(rename = "Z_over_L_at_T")]
    pub z_at_t: Vec<[Option<f64>; 2]>,
    pub comparisons: Vec<Comparison>,
    pub summary: Summary,
}

impl DamBreakReport {
    /// The comparison against the dataset `name`.
    pub fn against(&self, name: &str) -> Option<&Comparison> {
        self.comparisons.iter().find(|c| c.dataset == name)
    }
}

/// A dam-break run: the report and the front curve.
pub struct DamBreakRun {
    pub report: DamBreakReport,
    pub curve: Vec<FrontSample>,
}

/// Run a dam-break scene and compare its front with `datasets`. The front is recorded
/// every `output.interval` steps (every step when the case sets 0). `opts.out` writes
/// `final.csv`, `summary.json` and `case.toml` as `imps run` does.
pub fn run_dam_break(
    scene: &Scene,
    opts: RunOptions,
    datasets: &[Dataset],
) -> Result<DamBreakRun, RunError> {
    let every_step;
    let scene = if scene.case.output.interval == 0 {
        every_step = Scene::parse(
            &scene.text,
            &scene.origin,
            &scene.name,
            &[("output.interval".into(), "1".into())],
        )?;
        &every_step
    } else {
        scene
    };
    crate::with_dimension!(scene.case.dimension, D => run_dim::<D>(scene, opts, datasets))
}

fn run_dim<const D: usize>(
    scene: &Scene,
    opts: RunOptions,
    datasets: &[Dataset],
) -> Result<DamBreakRun, RunError> {
    let runner = Runner::<D>::new(scene)?;
    let sim = runner.simulation();
    let settings = FrontSettings::of(
        scene,
        sim.wall(),
        &sim.particles().position,
        sim.settings().spacing,
        &sim.settings().gravity,
    )?;
    let mut tracker = FrontTracker::new(settings.clone());
    tracker.record(sim.step_count(), sim.time(), &sim.particles().position);
    let mut res = crate::run::run_runner(scene, runner, opts, vec![Box::new(tracker)])?;
    let curve = res
        .outputs
        .take_sink::<FrontTracker>()
        .map(|t| t.curve)
        .unwrap_or_default();
    let wall_hit_t = wall_hit_time(&curve, &settings);
    let end = curve.last().map(|s| s.big_t).unwrap_or(0.0);
    let limit = wall_hit_t.unwrap_or(end).min(end);
    let report = DamBreakReport {
        case: scene.name.clone(),
        dimension: D,
        wall_model: res.summary.wall_model.clone(),
        particles: res.summary.particles,
        front_settings: settings,
        wall_hit_t,
        compared_up_to_t: limit,
        z_at_t: [1.0, 2.0, 2.5]
            .iter()
            .map(|&t| {
                [
                    Some(t),
                    (t <= end).then(|| interpolate(&curve, t)).flatten(),
                ]
            })
            .collect(),
        comparisons: datasets.iter().map(|d| compare(&curve, d, limit)).collect(),
        summary: res.summary,
    };
    Ok(DamBreakRun { report, curve })
}

type DrawResult<T> = Result<T, Box<dyn std::error::Error>>;

/// Write `front.csv` (`t,T,front,Z_over_L`), `report.json` and (with the `figures`
/// feature) `front.png` into `dir`.
pub fn write_outputs(run: &DamBreakRun, datasets: &[Dataset], dir: &Path) -> DrawResult<()> {
    std::fs::create_dir_all(dir)?;
    let mut csv = String::from("t,T,front,Z_over_L\n");
    for s in &run.curve {
        csv.push_str(&format!("{},{},{},{}\n", s.t, s.big_t, s.front, s.z_over_l));
    }
    std::fs::write(dir.join("front.csv"), csv)?;
    std::fs::write(
        dir.join("report.json"),
        serde_json::to_string_pretty(&run.report)? + "\n",
    )?;
    #[cfg(feature = "figures")]
    draw_front(&dir.join("front.png"), run, datasets)?;
    #[cfg(not(feature = "figures"))]
    let _ = datasets;
    Ok(())
}

/// The simulated front against the reference curves.
#[cfg(feature = "figures")]
pub fn draw_front(path: &Path, run: &DamBreakRun, datasets: &[Dataset]) -> DrawResult<()> {
    use plotters::prelude::*;
    crate::figures::register_font();
    let root = BitMapBackend::new(path, (1200, 850)).into_drawing_area();
    root.fill(&WHITE)?;
    let t_max = run
        .curve
        .last()
        .map(|s| s.big_t)
        .unwrap_or(3.5)
        .max(3.5)
        .ceil();
    let r = &run.report;
    let caption = match r.against("martin_moyce_1952_225") {
        Some(c) => format!(
            "{} ({}D, {} wall, {} particles): RMS Z/L error {:.3} vs Martin & Moyce 2.25 in",
            r.case, r.dimension, r.wall_model, r.particles, c.rms
        ),
        None => format!("{} ({}D)", r.case, r.dimension),
    };
    let mut chart = ChartBuilder::on(&root)
        .caption(caption, ("sans-serif", 24))
        .margin(20)
        .x_label_area_size(50)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..t_max, 0.8..4.2)?;
    chart
        .configure_mesh()
        .x_desc("T = t sqrt(2g/L)")
        .y_desc("Z/L")
        .label_style(("sans-serif", 18))
        .draw()?;
    let far = (r.front_settings.far_wall - r.front_settings.origin) / r.front_settings.width;
    chart.draw_series(LineSeries::new(
        [(0.0, far), (t_max, far)],
        RGBColor(120, 120, 120).stroke_width(1),
    ))?;
    let colours = [
        RGBColor(200, 30, 30),
        RGBColor(230, 120, 0),
        RGBColor(30, 140, 30),
        RGBColor(120, 60, 170),
        RGBColor(0, 150, 170),
    ];
    for (k, d) in datasets.iter().enumerate() {
        let c = colours[k % colours.len()];
        match d.kind {
            DataKind::Experiment => {
                chart
                    .draw_series(
                        d.points
                            .iter()
                            .map(|p| Circle::new((p[0], p[1]), 5, c.filled())),
                    )?
                    .label(d.label.clone())
                    .legend(move |(x, y)| Circle::new((x + 10, y), 5, c.filled()));
            }
            DataKind::Numerical => {
                chart
                    .draw_series(LineSeries::new(
                        d.points.iter().map(|p| (p[0], p[1])),
                        c.stroke_width(2),
                    ))?
                    .label(d.label.clone())
                    .legend(move |(x, y)| {
                        PathElement::new([(x, y), (x + 20, y)], c.stroke_width(2))
                    });
            }
        }
    }
    chart
        .draw_series(LineSeries::new(
            run.curve.iter().map(|s| (s.big_t, s.z_over_l)),
            BLUE.stroke_width(3),
        ))?
        .label(format!(
            "imps ({}D, l = L/{:.0})",
            r.dimension,
            r.front_settings.width / r.front_settings.spacing
        ))
        .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLUE.stroke_width(3)));
    if let Some(t) = r.wall_hit_t {
        chart.draw_series(LineSeries::new(
            [(t, 0.8), (t, 4.2)],
            RGBColor(120, 120, 120).stroke_width(1),
        ))?;
    }
    crate::figures::draw_legend(&mut chart)?;
    root.present()?;
    Ok(())
}
