//! Hydrostatic checks of the paper's test (Kanetsuki & Nakata, Figures 2 and 3): pressure
//! against `rho g (y_s - y)` on fluid particles near the wall, and the near-wall
//! nearest-neighbour spacing (particle clustering).

use crate::geometry::ImplicitField;
use crate::mps::Simulation;
use crate::neighbors::NeighborList;
use serde::Serialize;

/// Per-particle time averages over the last steps of a run: pressure and height (the last
/// coordinate). MPS pressure is noisy step to step, and the particles keep a slow jitter
/// (a few mm over 100 steps): the averaged pressure is compared with the analytic pressure
/// at the averaged height, the time average of `rho g (y_s - y)` along the particle's path.
#[derive(Clone, Copy, Debug)]
pub struct Averages<'a> {
    pub pressure: &'a [f64],
    pub height: &'a [f64],
}

/// Figures of a hydrostatic state.
#[derive(Clone, Debug, Default, Serialize)]
pub struct HydrostaticReport {
    /// Free-surface height `y_s`: mean of `y_avg + p_avg / (rho g)` over the particles of
    /// the first rung of the fit's ladder ([`SurfaceFit`]) that holds enough of them;
    /// on a large tank, the bulk (farther than `re` from the wall, deeper than `2 re`).
    pub surface_height: f64,
    /// Tank depth `H = y_s - y_bottom` (`y_bottom`: lowest wall point under the fluid).
    pub depth: f64,
    /// Particles within `re` of the wall and deeper than `re` below `y_s`.
    pub near_wall: usize,
    /// RMS of `p - rho g (y_s - y)` over them, as a fraction of `rho g H`
    /// (instantaneous pressure of the last step).
    pub rms_instantaneous: f64,
    /// The same with the time-averaged pressure against `rho g (y_s - y_avg)` at the
    /// particle's time-averaged height (when the averages are available).
    pub rms_averaged: f64,
    /// Mean signed error (bias) of the averaged pressure, fraction of `rho g H`.
    pub bias_averaged: f64,
    /// RMS error of the averaged pressure in the bulk (particles used for `y_s`; 0 when
    /// the fit fell back to the top particle).
    pub rms_bulk: f64,
    /// Near-wall particles whose nearest neighbour is closer than `0.8 l`.
    pub close_count: usize,
    pub close_fraction: f64,
    /// Mean nearest-neighbour distance of near-wall particles, in `l`.
    pub mean_nn_near_wall: f64,
    /// Standard deviation of that distance, in `l`: how even the near-wall spacing is.
    pub std_nn_near_wall: f64,
    /// Mean and standard deviation of the correction `C_i` over particles closer than
    /// `1.5 l` to the wall (1 for the flat model).
    pub correction_mean: f64,
    pub correction_std: f64,
    /// The wall's lowest point, estimated as the lowest foot `x - d n` of the near-wall
    /// particles (the apex of a V-shaped tank, the bottom of a circle).
    pub bottom_point: Vec<f64>,
    /// Near-wall particles (as in `near_wall`) within `2 re` of `bottom_point`, and the
    /// RMS error and bias of their averaged pressure (fraction of `rho g H`).
    pub bottom_count: usize,
    pub rms_bottom: f64,
    pub bias_bottom: f64,
    /// Mean correction `C_i` over them (1 for the flat model).
    pub correction_bottom: f64,
    /// Which rung of the ladder fitted `surface_height`: `"bulk"`, `"relaxed"`, `"deep"`
    /// or `"top_particle"` ([`SurfaceFit`]).
    pub surface_fit: SurfaceFit,
    /// Particles the fit averaged over (0 for `"top_particle"`).
    pub surface_fit_particles: usize,
}

/// How the free-surface height `y_s` was fitted. Each rung averages `y_avg + p_avg /
/// (rho g)` over the particles farther than a wall distance from the wall and deeper than
/// a depth below `y_s`, starting from the top particle's height and iterating 3 times
/// (the set depends on `y_s`). The first rung whose set below the top particle holds at
/// least [`SURFACE_FIT_MIN_PARTICLES`] particles is used (an iteration whose set falls
/// below that count stops the refinement at the previous estimate), so a small tank (the
/// sphere of `r = 10 l`, whose bulk is empty) still gets a fitted `y_s`:
///
/// | rung | wall distance | depth below `y_s` |
/// |---|---|---|
/// | `bulk` | `> re` | `> 2 re` |
/// | `relaxed` | `> re / 2` | `> re` |
/// | `deep` | any | `> re` |
/// | `top_particle` | (no fit: `y_s` is the top particle's height) | |
///
/// `relaxed` and `deep` overlap the near-wall set the report measures (within `re` of the
/// wall, deeper than `re`): `deep` contains it, so the near-wall bias is then partly fitted
/// away; `relaxed` shares only particles between `re / 2` and `re` from the wall.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SurfaceFit {
    Bulk,
    Relaxed,
    Deep,
    #[default]
    TopParticle,
}

impl SurfaceFit {
    /// The rungs that fit, in the order tried: `(rung, minimum wall distance, minimum
    /// depth below y_s)`, lengths in metres for the support radius `re`.
    fn ladder(re: f64) -> [(SurfaceFit, f64, f64); 3] {
        [
            (SurfaceFit::Bulk, re, 2.0 * re),
            (SurfaceFit::Relaxed, 0.5 * re, re),
            (SurfaceFit::Deep, f64::NEG_INFINITY, re),
        ]
    }

    /// The name written in the report (`"bulk"`, ...).
    pub fn as_str(self) -> &'static str {
        match self {
            SurfaceFit::Bulk => "bulk",
            SurfaceFit::Relaxed => "relaxed",
            SurfaceFit::Deep => "deep",
            SurfaceFit::TopParticle => "top_particle",
        }
    }
}

/// The fewest particles a rung of [`SurfaceFit`] must hold to fit `y_s`.
pub const SURFACE_FIT_MIN_PARTICLES: usize = 10;

/// The free-surface fit of [`SurfaceFit`]: `(y_s, rung, particles used)`, from the
/// particles' wall distances `dist`, heights `y` (selection) and the averaged heights and
/// pressures `y_av`, `p_av` (fit).
fn fit_surface(
    dist: &[f64],
    y: &[f64],
    y_av: &[f64],
    p_av: &[f64],
    rho_g: f64,
    re: f64,
) -> (f64, SurfaceFit, Vec<usize>) {
    let top = y.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let select = |d_min: f64, depth: f64, ys: f64| -> Vec<usize> {
        (0..y.len())
            .filter(|&i| dist[i] > d_min && y[i] < ys - depth)
            .collect()
    };
    let mean = |set: &[usize]| {
        set.iter().map(|&i| y_av[i] + p_av[i] / rho_g).sum::<f64>() / set.len() as f64
    };
    for (fit, d_min, depth) in SurfaceFit::ladder(re) {
        let mut set = select(d_min, depth, top);
        if set.len() < SURFACE_FIT_MIN_PARTICLES {
            continue;
        }
        let mut ys = mean(&set);
        for _ in 1..3 {
            let next = select(d_min, depth, ys);
            if next.len() < SURFACE_FIT_MIN_PARTICLES {
                break;
            }
            ys = mean(&next);
            set = next;
        }
        return (ys, fit, set);
    }
    (top, SurfaceFit::TopParticle, Vec::new())
}

/// Pressure figures of the near-wall particles within `radius` of a point (a corner).
#[derive(Clone, Debug, Default, Serialize)]
pub struct PointFigures {
    pub count: usize,
    /// RMS error and bias of the averaged pressure against `rho g (y_s - y)`, fraction of
    /// `rho g H` (`H`, `y_s` of the report).
    pub rms: f64,
    pub bias: f64,
    /// Mean correction `C_i` over them (1 for the flat model).
    pub correction_mean: f64,
}

/// [`PointFigures`] of the particles `near` (indices from [`hydrostatic_report`]) within
/// `radius` of `point`.
pub fn point_figures<const D: usize, F: ImplicitField<D>>(
    sim: &Simulation<D, F>,
    avg: Option<Averages<'_>>,
    report: &HydrostaticReport,
    near: &[usize],
    point: &crate::geometry::Vector<D>,
    radius: f64,
) -> PointFigures {
    let s = sim.settings();
    let g = s.gravity_norm();
    let parts = sim.particles();
    let (p, y) = heights(sim, avg);
    let set: Vec<usize> = near
        .iter()
        .copied()
        .filter(|&i| (parts.position[i] - point).norm() < radius)
        .collect();
    if set.is_empty() {
        return PointFigures::default();
    }
    let scale = s.density * g * report.depth;
    let err: Vec<f64> = set
        .iter()
        .map(|&i| (p[i] - s.density * g * (report.surface_height - y[i])) / scale)
        .collect();
    let k = set.len() as f64;
    PointFigures {
        count: set.len(),
        rms: (err.iter().map(|e| e * e).sum::<f64>() / k).sqrt(),
        bias: err.iter().sum::<f64>() / k,
        correction_mean: set
            .iter()
            .map(|&i| sim.wall_samples()[i].correction)
            .sum::<f64>()
            / k,
    }
}

/// The pressure and height the averaged figures use: the time averages when given, else
/// the last step's.
fn heights<'a, const D: usize, F: ImplicitField<D>>(
    sim: &'a Simulation<D, F>,
    avg: Option<Averages<'a>>,
) -> (&'a [f64], std::borrow::Cow<'a, [f64]>) {
    match avg {
        Some(a) => (a.pressure, a.height.into()),
        None => (
            &sim.particles().pressure,
            sim.particles()
                .position
                .iter()
                .map(|x| x[D - 1])
                .collect::<Vec<_>>()
                .into(),
        ),
    }
}

/// Indices of near-wall particles and the report for a simulation at rest, using the
/// time averages when given (else the last step's pressure and positions).
pub fn hydrostatic_report<const D: usize, F: ImplicitField<D>>(
    sim: &Simulation<D, F>,
    avg: Option<Averages<'_>>,
) -> (HydrostaticReport, Vec<usize>) {
    let s = sim.settings();
    let (l, re, rho) = (s.spacing, s.re, s.density);
    let g = s.gravity_norm();
    let up = D - 1;
    let parts = sim.particles();
    let n = parts.len();
    let p_inst = &parts.pressure;
    let (p_av, y_av) = heights(sim, avg);
    let dist: Vec<f64> = sim.wall_samples().iter().map(|w| w.distance).collect();
    let y: Vec<f64> = parts.position.iter().map(|x| x[up]).collect();
    let (ys, surface_fit, bulk) = fit_surface(&dist, &y, &y_av, p_av, rho * g, re);
    let y_bottom = (0..n)
        .map(|i| y[i] - dist[i].clamp(0.0, re))
        .fold(f64::INFINITY, f64::min);
    let depth = ys - y_bottom;
    let scale = rho * g * depth;
    let near: Vec<usize> = (0..n).filter(|&i| dist[i] < re && y[i] < ys - re).collect();
    let rms = |p: &[f64], y: &[f64], set: &[usize]| -> f64 {
        if set.is_empty() {
            return 0.0;
        }
        let s2: f64 = set
            .iter()
            .map(|&i| (p[i] - rho * g * (ys - y[i])).powi(2))
            .sum();
        (s2 / set.len() as f64).sqrt() / scale
    };
    let bias = if near.is_empty() {
        0.0
    } else {
        near.iter()
            .map(|&i| p_av[i] - rho * g * (ys - y_av[i]))
            .sum::<f64>()
            / near.len() as f64
            / scale
    };
    let mut nl = NeighborList::new();
    nl.build(&parts.position, 2.0 * l);
    let nn = |i: usize| -> f64 {
        nl.of(i)
            .iter()
            .map(|&j| (parts.position[j as usize] - parts.position[i]).norm())
            .fold(2.0 * l, f64::min)
    };
    let nns: Vec<f64> = near.iter().map(|&i| nn(i)).collect();
    let close_count = nns.iter().filter(|&&d| d < 0.8 * l).count();
    let mean_nn = if nns.is_empty() {
        0.0
    } else {
        nns.iter().sum::<f64>() / nns.len() as f64 / l
    };
    let first: Vec<f64> = (0..n)
        .filter(|&i| dist[i] < 1.5 * l)
        .map(|i| sim.wall_samples()[i].correction)
        .collect();
    let c_mean = first.iter().sum::<f64>() / first.len().max(1) as f64;
    let c_std = (first.iter().map(|c| (c - c_mean).powi(2)).sum::<f64>()
        / first.len().max(1) as f64)
        .sqrt();
    let samples = sim.wall_samples();
    let bottom = near
        .iter()
        .map(|&i| parts.position[i] - samples[i].normal * samples[i].distance)
        .min_by(|a, b| a[up].total_cmp(&b[up]));
    let mut report = HydrostaticReport {
        correction_mean: c_mean,
        correction_std: c_std,
        surface_height: ys,
        depth,
        near_wall: near.len(),
        rms_instantaneous: rms(p_inst, &y, &near),
        rms_averaged: rms(p_av, &y_av, &near),
        bias_averaged: bias,
        rms_bulk: rms(p_av, &y_av, &bulk),
        surface_fit,
        surface_fit_particles: bulk.len(),
        close_count,
        close_fraction: if near.is_empty() {
            0.0
        } else {
            close_count as f64 / near.len() as f64
        },
        mean_nn_near_wall: mean_nn,
        std_nn_near_wall: if nns.is_empty() {
            0.0
        } else {
            (nns.iter().map(|d| (d / l - mean_nn).powi(2)).sum::<f64>() / nns.len() as f64).sqrt()
        },
        ..HydrostaticReport::default()
    };
    if let Some(b) = bottom {
        let f = point_figures(sim, avg, &report, &near, &b, 2.0 * re);
        report.bottom_point = b.iter().copied().collect();
        report.bottom_count = f.count;
        report.rms_bottom = f.rms;
        report.bias_bottom = f.bias;
        report.correction_bottom = f.correction_mean;
    }
    (report, near)
}

/// `near_wall.csv`: one row per near-wall particle of the report, with columns the
/// position, the time-averaged height `h_avg`, the wall distance `d` and correction `C`,
/// the time-averaged pressure `p_avg`, the analytic `rho g (y_s - h_avg)` and the error as
/// a fraction of `rho g H`.
pub fn write_near_wall<const D: usize, F: ImplicitField<D>>(
    path: &std::path::Path,
    sim: &Simulation<D, F>,
    avg: Option<Averages<'_>>,
    report: &HydrostaticReport,
    near: &[usize],
) -> std::io::Result<()> {
    use std::io::Write;
    let s = sim.settings();
    let g = s.gravity_norm();
    let scale = s.density * g * report.depth;
    let (p, h) = heights(sim, avg);
    let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
    let axes = ["x", "y", "z"];
    writeln!(
        w,
        "{},h_avg,d,C,p_avg,p_analytic,error",
        axes[..D].join(",")
    )?;
    for &i in near {
        let x = sim.particles().position[i];
        let ws = &sim.wall_samples()[i];
        let exact = s.density * g * (report.surface_height - h[i]);
        for k in 0..D {
            write!(w, "{},", x[k])?;
        }
        writeln!(
            w,
            "{},{},{},{},{},{}",
            h[i],
            ws.distance,
            ws.correction,
            p[i],
            exact,
            (p[i] - exact) / scale
        )?;
    }
    w.flush()
}

/// Run a scene and report its hydrostatic figures together with the run summary.
pub fn run_hydrostatic(
    scene: &crate::scene::Scene,
    opts: crate::run::RunOptions,
) -> Result<serde_json::Value, crate::run::RunError> {
    fn one<const D: usize>(
        scene: &crate::scene::Scene,
        opts: crate::run::RunOptions,
    ) -> Result<serde_json::Value, crate::run::RunError> {
        let out = crate::run::resolve(scene, &opts).out;
        let res = crate::run::run_dim::<D>(scene, opts)?;
        let (report, near) = hydrostatic_report(&res.simulation, res.averages());
        if let Some(dir) = &out {
            write_near_wall(
                &dir.join("near_wall.csv"),
                &res.simulation,
                res.averages(),
                &report,
                &near,
            )?;
        }
        Ok(serde_json::json!({ "hydrostatic": report, "summary": res.summary }))
    }
    crate::with_dimension!(scene.case.dimension, D => one::<D>(scene, opts))
}
