//! Building a run from a validated scene: the simulation with the corrected model's
//! precomputation (dummy particles, then the `C_m` grid: Kanetsuki & Nakata, Sec. 3 and
//! 2.2), and the wall driver with its schedule and recompute plan.

use crate::boundary::dummy::DummyParticles;
use crate::boundary::{
    calibration, precompute, FlatCalibration, FlatWallTable, PrecomputeSettings,
};
use crate::geometry::{Vector, Wall};
use crate::io::summary::PrecomputeSummary;
use crate::mps::wall_terms::wall_distance;
use crate::mps::Simulation;
use crate::scene::{Scene, SceneError, Setup};
use crate::wall_driver::WallDriver;

/// The corrected model's precomputation of a run: its summary and what a later partial
/// recompute (a moved wall) reuses.
pub struct Precomputation {
    pub summary: PrecomputeSummary,
    pub settings: PrecomputeSettings,
    pub calibration: FlatCalibration,
}

/// The dummies before relaxation and as used, surface first (empty for the flat model),
/// and how many are on the surface.
pub(super) type Dummies<const D: usize> = (Vec<Vector<D>>, Vec<Vector<D>>, usize);

/// The scene's setup, its simulation, the precomputation and its dummies (corrected
/// model).
#[allow(clippy::type_complexity)]
pub(super) fn build<const D: usize>(
    scene: &Scene,
) -> Result<
    (
        Setup<D>,
        Simulation<D, Wall<D>>,
        Option<Precomputation>,
        Dummies<D>,
    ),
    SceneError,
> {
    let mut setup = scene.build::<D>()?;
    let s = &setup.settings;
    let mut pre_summary = None;
    let mut dummies = (Vec::new(), Vec::new(), 0);
    let correction = match &setup.precompute {
        Some(plan) => {
            let table = FlatWallTable::new::<D>(s.spacing, s.re, s.table_min_distance * s.spacing);
            let (wall, est, tol) = (&setup.wall, s.distance, 1e-6 * s.spacing);
            let dist = |x: &Vector<D>| {
                let (d, n) = wall_distance(wall, x, est, tol);
                (d.abs(), n)
            };
            let out = precompute(&setup.wall, dist, &table, &plan.region, &plan.settings);
            pre_summary = Some(Precomputation {
                summary: PrecomputeSummary {
                    dummy_particles: out.dummy_count,
                    grid_nodes: out.grid.len(),
                    dummy_seconds: out.dummy_seconds,
                    grid_seconds: out.grid_seconds,
                },
                settings: plan.settings.clone(),
                calibration: out.calibration,
            });
            dummies = (out.dummies_raw, out.dummies, out.surface_count);
            Some(out.grid)
        }
        None => None,
    };
    let particles = std::mem::take(&mut setup.particles);
    let sim = Simulation::new(
        setup.settings.clone(),
        setup.wall.clone(),
        correction,
        particles,
    );
    Ok((setup, sim, pre_summary, dummies))
}

/// Build the simulation of a scene, running the precomputation for the corrected model
/// (for tests and benchmarks that step a simulation by hand; front ends use a
/// [`super::Runner`]).
pub fn build_simulation<const D: usize>(
    scene: &Scene,
) -> Result<(Simulation<D, Wall<D>>, Option<Precomputation>), SceneError> {
    build(scene).map(|(_, sim, pre, _)| (sim, pre))
}

/// The recompute plan of a restored run (its grid comes with the state): the settings and
/// the calibration, which is seeded and so the same as the original run's.
pub(super) fn recompute_plan<const D: usize>(
    setup: &Setup<D>,
    sim: &Simulation<D, Wall<D>>,
) -> Option<Precomputation> {
    let plan = setup.precompute.as_ref()?;
    Some(Precomputation {
        summary: PrecomputeSummary::default(),
        settings: plan.settings.clone(),
        calibration: calibration::<D>(sim.table(), &plan.settings),
    })
}

/// The wall driver of a run: the scene's schedule and, for the corrected model, the
/// recompute plan of its precomputation.
pub(super) fn driver<const D: usize>(
    setup: &Setup<D>,
    sim: &Simulation<D, Wall<D>>,
    precompute: Option<&Precomputation>,
    dummies: Option<DummyParticles<D>>,
) -> WallDriver<D> {
    let plan = precompute.map(|p| (p.settings.clone(), p.calibration.clone()));
    WallDriver::new(
        sim,
        setup.schedule.clone(),
        plan,
        setup.recompute_tolerance,
        setup.refresh,
        dummies,
    )
    .with_max_step(setup.max_step_displacement, setup.max_step_retreat)
}
