//! Running a case: build the simulation from a scene (with the corrected model's
//! precomputation), step it, and feed the sinks. The CLI's `imps run` is a thin wrapper
//! over [`run_case`]; tests and other front ends call the same functions.

use crate::boundary::dummy::{Arrangement, DummySettings};
use crate::boundary::{
    precompute, CorrectionBand, FlatCalibration, FlatWallTable, PrecomputeSettings,
};
use crate::geometry::{Aabb, Vector, Wall};
use crate::io::csv::FinalCsv;
use crate::io::summary::{PrecomputeSummary, RunFacts, StepTally, Summary, SummaryJson};
use crate::io::{Frame, Sink};
use crate::mps::wall_terms::wall_distance;
use crate::mps::{Particles, Settings, Simulation, StepError, WallModelKind};
use crate::scene::schema::ArrangementName;
use crate::scene::{Scene, SceneError};
use crate::wall_driver::WallDriver;
use std::path::PathBuf;
use std::time::Instant;

/// Options of one run.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Steps to run (default: the case's `numerics.steps`).
    pub steps: Option<usize>,
    /// Average each particle's pressure over the last K steps (`p_avg`), 0 for none.
    pub average_last: usize,
    /// Directory for `final.csv`, `summary.json` and `case.toml`.
    pub out: Option<PathBuf>,
    /// Show a progress bar (it hides itself when stderr is not a terminal).
    pub progress: bool,
}

#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("{0}")]
    Scene(#[from] SceneError),
    #[error("{0}")]
    Step(#[from] StepError),
    #[error("output: {0}")]
    Io(#[from] std::io::Error),
    #[error("wall schedule: {0}")]
    Wall(crate::geometry::ParamError),
}

/// The result of a run: its summary and the final particle state with the averaged
/// pressure (when requested).
pub struct RunResult<const D: usize> {
    pub summary: Summary,
    pub simulation: Simulation<D, Wall<D>>,
    pub pressure_average: Option<Vec<f64>>,
    /// Each particle's height (its last coordinate) averaged over the same steps as
    /// `pressure_average`: the analytic hydrostatic pressure `rho g (y_s - y)` is linear in
    /// `y`, so its time average along a particle's path is taken at this height.
    pub height_average: Option<Vec<f64>>,
}

impl<const D: usize> RunResult<D> {
    /// The time averages, when the run kept them.
    pub fn averages(&self) -> Option<crate::analysis::Averages<'_>> {
        match (&self.pressure_average, &self.height_average) {
            (Some(p), Some(y)) => Some(crate::analysis::Averages {
                pressure: p,
                height: y,
            }),
            _ => None,
        }
    }
}

/// Precomputation settings of a scene.
pub fn precompute_settings<const D: usize>(
    scene: &Scene,
    settings: &Settings<D>,
) -> PrecomputeSettings {
    let c = &scene.case.wall.correction;
    let l = settings.spacing;
    let mut dummy = DummySettings::new(l, c.thickness * settings.re);
    dummy.surface_iterations = c.surface_iterations;
    dummy.volume_iterations = c.volume_iterations;
    dummy.seed = c.seed;
    PrecomputeSettings {
        arrangement: match c.arrangement {
            ArrangementName::Poisson => Arrangement::PoissonRelaxed,
            ArrangementName::PoissonRaw => Arrangement::PoissonRaw,
            ArrangementName::UniformGrid => Arrangement::UniformGrid,
        },
        grid_spacing: c.grid_spacing * l,
        band: CorrectionBand {
            d_lo: c.band[0] * l,
            d_hi: c.band[1] * l,
        },
        dummy,
        calibrate: c.calibrate,
        smoothing: c.smoothing * l,
    }
}

/// The box where the corrected model needs `C_m`: the wall's bounds when it is bounded,
/// else the fluid's bounding box grown by a margin.
pub fn correction_region<const D: usize>(
    scene: &Scene,
    wall: &Wall<D>,
    particles: &Particles<D>,
    re: f64,
) -> Aabb<D> {
    if let Some(b) = scene.domain_bounds(wall) {
        return b;
    }
    let mut lo = Vector::<D>::repeat(f64::INFINITY);
    let mut hi = Vector::<D>::repeat(f64::NEG_INFINITY);
    for x in &particles.position {
        for k in 0..D {
            lo[k] = lo[k].min(x[k]);
            hi[k] = hi[k].max(x[k]);
        }
    }
    Aabb::new(lo, hi).inflated(2.0 * re)
}

/// The corrected model's precomputation of a run: its summary and what a later partial
/// recompute (a moved wall) reuses.
pub struct Precomputation {
    pub summary: PrecomputeSummary,
    pub settings: PrecomputeSettings,
    pub calibration: FlatCalibration,
}

/// Build the simulation of a scene, running the precomputation for the corrected model.
pub fn build_simulation<const D: usize>(
    scene: &Scene,
) -> Result<(Simulation<D, Wall<D>>, Option<Precomputation>), SceneError> {
    let setup = scene.build::<D>()?;
    let s = &setup.settings;
    let mut pre_summary = None;
    let correction = if s.wall_model == WallModelKind::Corrected {
        let table = FlatWallTable::new::<D>(s.spacing, s.re, s.table_min_distance * s.spacing);
        let region = correction_region(scene, &setup.wall, &setup.particles, s.re);
        let pre = precompute_settings(scene, s);
        let (wall, est, tol) = (&setup.wall, s.distance, 1e-6 * s.spacing);
        let dist = |x: &Vector<D>| {
            let (d, n) = wall_distance(wall, x, est, tol);
            (d.abs(), n)
        };
        let out = precompute(&setup.wall, dist, &table, &region, &pre);
        pre_summary = Some(Precomputation {
            summary: PrecomputeSummary {
                dummy_particles: out.dummy_count,
                grid_nodes: out.grid.len(),
                dummy_seconds: out.dummy_seconds,
                grid_seconds: out.grid_seconds,
            },
            settings: pre,
            calibration: out.calibration,
        });
        Some(out.grid)
    } else {
        None
    };
    let sim = Simulation::new(setup.settings, setup.wall, correction, setup.particles);
    Ok((sim, pre_summary))
}

/// The wall driver of a scene: its schedule and, for the corrected model, the recompute
/// plan of its precomputation.
pub fn wall_driver<const D: usize>(
    scene: &Scene,
    sim: &Simulation<D, Wall<D>>,
    precompute: Option<&Precomputation>,
) -> WallDriver {
    let schedule = scene
        .case
        .schedule
        .iter()
        .map(|s| {
            let init = sim.wall().params().get(&s.param).unwrap_or(0.0);
            (s.param.clone(), s.motion.clone(), init)
        })
        .collect();
    let tol = scene.case.wall.correction.recompute_tolerance * sim.settings().spacing;
    let plan = precompute.map(|p| (p.settings.clone(), p.calibration.clone()));
    WallDriver::new(sim, schedule, plan, tol)
}

/// Run a built simulation for `steps` steps, feeding `sinks`.
pub fn run_simulation<const D: usize>(
    scene: &Scene,
    mut sim: Simulation<D, Wall<D>>,
    precompute: Option<Precomputation>,
    opts: &RunOptions,
    sinks: &mut [Box<dyn Sink<D>>],
) -> Result<RunResult<D>, RunError> {
    let mut driver = wall_driver(scene, &sim, precompute.as_ref());
    let steps = opts.steps.unwrap_or(scene.case.numerics.steps);
    let interval = scene.case.output.interval;
    let n = sim.particles().len();
    let k_avg = opts.average_last.min(steps);
    let mut p_sum = vec![0.0; if k_avg > 0 { n } else { 0 }];
    let mut y_sum = p_sum.clone();
    let bar = if opts.progress {
        let pb = indicatif::ProgressBar::new(steps as u64);
        pb.set_style(
            indicatif::ProgressStyle::with_template(
                "{elapsed_precise} [{bar:40}] {pos}/{len} steps ({per_sec}, eta {eta}) {msg}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        Some(pb)
    } else {
        None
    };
    let mut tally = StepTally::default();
    let t0 = Instant::now();
    // A failed step ends the loop; the sinks still get the summary (with the error) and the
    // last state, so a diverged run leaves its evidence behind.
    let mut failure: Option<RunError> = None;
    for k in 0..steps {
        match driver.before_step(&mut sim) {
            Ok(Some(update)) => {
                for s in sinks.iter_mut() {
                    s.wall_update(&update)?;
                }
            }
            Ok(None) => {}
            Err(e) => {
                failure = Some(RunError::Wall(e));
                break;
            }
        }
        let st = match sim.step() {
            Ok(st) => st,
            Err(e) => {
                failure = Some(e.into());
                break;
            }
        };
        tally.add(&st);
        if k_avg > 0 && k + k_avg >= steps {
            let parts = sim.particles();
            for (s, p) in p_sum.iter_mut().zip(&parts.pressure) {
                *s += p;
            }
            for (s, x) in y_sum.iter_mut().zip(&parts.position) {
                *s += x[D - 1];
            }
        }
        if interval > 0 && st.step % interval == 0 && !sinks.is_empty() {
            let frame = Frame::of(&sim);
            for s in sinks.iter_mut() {
                s.frame(&frame)?;
            }
        }
        if let Some(pb) = &bar {
            pb.inc(1);
            if k % 50 == 0 {
                pb.set_message(format!(
                    "max |v| {:.3} m/s, PPE {} it",
                    st.max_speed, st.ppe_iterations
                ));
            }
        }
    }
    let wall_seconds = t0.elapsed().as_secs_f64();
    if let Some(pb) = bar {
        pb.finish_and_clear();
    }
    let mean = |sum: &[f64]| -> Option<Vec<f64>> {
        (k_avg > 0 && failure.is_none()).then(|| sum.iter().map(|s| s / k_avg as f64).collect())
    };
    let avg = mean(&p_sum);
    let height_average = mean(&y_sum);
    let summary = Summary::of(
        &sim,
        &tally,
        RunFacts {
            case: scene.name.clone(),
            wall_seconds,
            step_seconds: wall_seconds,
            precompute: precompute.map(|p| p.summary),
            wall_updates: driver.is_scheduled().then(|| driver.stats.clone()),
            error: failure.as_ref().map(|e| e.to_string()),
        },
    );
    let frame = Frame {
        step: sim.step_count(),
        time: sim.time(),
        particles: sim.particles(),
        pressure_average: avg.as_deref(),
    };
    for sink in sinks.iter_mut() {
        sink.finish(&frame, &summary)?;
    }
    if let Some(e) = failure {
        return Err(e);
    }
    Ok(RunResult {
        summary,
        simulation: sim,
        pressure_average: avg,
        height_average,
    })
}

/// Build and run a scene of dimension `D` with the sinks `--out` asks for.
pub fn run_dim<const D: usize>(scene: &Scene, opts: &RunOptions) -> Result<RunResult<D>, RunError> {
    let (sim, pre) = build_simulation::<D>(scene)?;
    let mut sinks = out_sinks::<D>(scene, opts)?;
    run_simulation(scene, sim, pre, opts, &mut sinks)
}

/// The sinks `--out DIR` asks for (`final.csv`, `summary.json`), after saving the case as
/// `DIR/case.toml`; none without `--out`.
pub fn out_sinks<const D: usize>(
    scene: &Scene,
    opts: &RunOptions,
) -> std::io::Result<Vec<Box<dyn Sink<D>>>> {
    let mut sinks: Vec<Box<dyn Sink<D>>> = Vec::new();
    if let Some(dir) = &opts.out {
        std::fs::create_dir_all(dir)?;
        std::fs::write(dir.join("case.toml"), &scene.text)?;
        sinks.push(Box::new(FinalCsv {
            path: dir.join("final.csv"),
        }));
        sinks.push(Box::new(SummaryJson {
            path: dir.join("summary.json"),
        }));
    }
    Ok(sinks)
}

/// Build and run a scene of either dimension; returns its summary.
pub fn run_case(scene: &Scene, opts: &RunOptions) -> Result<Summary, RunError> {
    Ok(match scene.case.dimension {
        2 => run_dim::<2>(scene, opts)?.summary,
        _ => run_dim::<3>(scene, opts)?.summary,
    })
}
