//! The stability suite (issue 13): hard cases, each run long enough to show the failure it
//! targets, each asserting that
//! - no field is ever non-finite,
//! - no particle gets behind the wall farther than a stated tolerance (in `l`),
//! - the kinetic energy stays below what gravity and the wall can supply: the potential
//!   energy released since the start, `M g . (x_c(t) - x_c(0))`, plus `½ M (2 U)²` for a
//!   wall moving at up to `U`, plus a slack of 1% of `M |g| H` (`H` the fluid's initial
//!   height; it covers the pressure energy the compressibility stores),
//! - the PPE converges at every step it is accepted (the step guard retries the others),
//!
//! and reporting the figures issue 13 asks for (worst penetration, energy ratio, PPE
//! iterations, the guard's retries and smallest `dt`) on stderr
//! (`cargo test --release --test stability -- --nocapture`). Run in release mode.
//!
//! The cases: the 30-degree wedge (`cases/wedge_tank_30.toml`) and the box tank with sharp
//! corners at the paper's `dt` (`cases/box_tank.toml`) with both wall models, which
//! diverge without the corner terms (docs/method.md "Corners"); a thin-walled container
//! (`cases/thin_wall_tank.toml`) and a thin baffle between two water levels
//! (`cases/baffle_tank.toml`); a fast piston and a rotating tank
//! (`cases/rotating_tank.toml`); a scheduled step of the circle's radius into the fluid; a
//! time step twice the case's (only the guard's retries carry it); fluid seeded touching
//! and slightly inside the wall; a 3D box tank (`cases/box_tank_3d.toml`); a dam break
//! hitting the far wall; and 50,000 steps of a small circle.

use imps::geometry::{ImplicitField, Vector};
use imps::io::summary::Summary;
use imps::mps::wall_terms::wall_distance;
use imps::mps::{Simulation, StepError};
use imps::run::RunError;
use imps::runner::Runner;
use imps::scene::Scene;
use std::path::Path;

fn scene(case: &str, overrides: &[(&str, &str)]) -> Scene {
    let o: Vec<(String, String)> = overrides
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    Scene::load(Path::new(case), &o).unwrap_or_else(|e| panic!("{case}: {e}"))
}

/// What a hard case did.
#[derive(Debug)]
struct Figures {
    summary: Summary,
    /// The farthest any particle got behind the wall, in `l` (0: none), over the sampled
    /// steps from `judge_from` on.
    penetration: f64,
    /// The largest kinetic energy over what could be supplied, from `judge_from` on, and
    /// over the whole run.
    energy_ratio: f64,
    energy_peak: f64,
}

/// The farthest behind the wall any particle is, in `l`.
fn penetration<const D: usize, F: ImplicitField<D>>(sim: &Simulation<D, F>) -> f64 {
    let s = sim.settings();
    let tol = 1e-6 * s.spacing;
    sim.particles()
        .position
        .iter()
        .map(|x| -wall_distance(sim.wall(), x, s.distance, tol).0)
        .fold(0.0, f64::max)
        / s.spacing
}

fn mass_and_centre<const D: usize, F: ImplicitField<D>>(
    sim: &Simulation<D, F>,
) -> (f64, Vector<D>) {
    let s = sim.settings();
    let p = &sim.particles().position;
    let m = s.density * s.spacing.powi(D as i32) * p.len() as f64;
    let c = p.iter().fold(Vector::<D>::zeros(), |a, x| a + x) / p.len() as f64;
    (m, c)
}

fn kinetic<const D: usize, F: ImplicitField<D>>(sim: &Simulation<D, F>) -> f64 {
    imps::observables::kinetic_energy(sim)
}

/// Run `steps` steps of `scene`, sampling every `every` steps; `wall_speed` is the wall's
/// largest speed `U`; penetration and energy are judged from step `judge_from` on.
fn run<const D: usize>(
    name: &str,
    scene: &Scene,
    steps: usize,
    every: usize,
    wall_speed: f64,
    judge_from: usize,
) -> Figures {
    let mut r = Runner::<D>::new(scene).unwrap_or_else(|e| panic!("{name}: {e}"));
    let sim = r.simulation();
    let s = sim.settings();
    let g = Vector::<D>::from_column_slice(&s.gravity);
    let (m, c0) = mass_and_centre(sim);
    let heights = sim
        .particles()
        .position
        .iter()
        .map(|x| -x.dot(&g.normalize()));
    let (lo, hi) = heights.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), h| {
        (a.min(h), b.max(h))
    });
    let slack = 0.01 * m * g.norm() * (hi - lo + s.spacing);
    let supplied_by_wall = 0.5 * m * (2.0 * wall_speed).powi(2);
    let (mut pen, mut ratio, mut peak) = (0.0f64, 0.0f64, 0.0f64);
    let mut sample = |sim: &Simulation<D, imps::geometry::Wall<D>>, step: usize| {
        let (_, c) = mass_and_centre(sim);
        let released = (m * g.dot(&(c - c0))).max(0.0);
        let r = kinetic(sim) / (released + supplied_by_wall + slack);
        peak = peak.max(r);
        if step >= judge_from {
            ratio = ratio.max(r);
            pen = pen.max(penetration(sim));
        }
        let nf = sim.non_finite();
        assert_eq!(
            nf, 0,
            "{name}: {nf} particles with non-finite fields at step {step}"
        );
    };
    sample(r.simulation(), 0);
    for k in 1..=steps {
        if let Err(e) = r.step() {
            panic!("{name}: step {k}: {e}");
        }
        if k % every == 0 || k == steps {
            sample(r.simulation(), k);
        }
    }
    let summary = r.finish().unwrap().summary;
    let f = Figures {
        summary,
        penetration: pen,
        energy_ratio: ratio,
        energy_peak: peak,
    };
    let s = &f.summary;
    eprintln!(
        "| {name} | {} | {:.3} | {:.3} ({:.3}) | {:.1} / {} | {} ({} steps) | {:.3e} | {:.3} |",
        s.steps,
        f.penetration,
        f.energy_ratio,
        f.energy_peak,
        s.ppe_iterations_mean,
        s.ppe_iterations_max,
        s.guard_retries,
        s.guard_retried_steps,
        s.min_dt,
        s.median_speed,
    );
    f
}

/// The properties every hard case must have: finite (checked while running), behind the
/// wall by at most `tolerance` l, energy bounded, every accepted PPE converged.
fn check(name: &str, f: &Figures, tolerance: f64) {
    let s = &f.summary;
    assert!(s.error.is_none(), "{name}: {:?}", s.error);
    assert!(
        f.penetration <= tolerance,
        "{name}: a particle got {:.3} l behind the wall (tolerance {tolerance} l)",
        f.penetration
    );
    assert!(
        f.energy_ratio < 1.0,
        "{name}: kinetic energy {:.2} times what gravity and the wall supplied",
        f.energy_ratio
    );
    assert_eq!(s.ppe_unconverged_steps, 0, "{name}: unconverged PPE steps");
    assert!(
        s.ppe_iterations_max < 2000,
        "{name}: PPE at its iteration limit"
    );
}

/// The 30-degree wedge at rest: without the corner terms both models diverged from the
/// apex at this dt; now neither needs the guard.
#[test]
fn thirty_degree_wedge() {
    for model in ["flat", "corrected"] {
        let name = format!("30-degree wedge, {model}");
        let sc = scene("cases/wedge_tank_30.toml", &[("wall.model", model)]);
        let f = run::<2>(&name, &sc, 15000, 100, 0.0, 0);
        check(&name, &f, 0.0);
        assert_eq!(f.summary.escaped, 0);
    }
}

/// The box tank with sharp corners at the paper's dt = 0.003 s: without the corner terms
/// it diverged from a corner with either model (and the guard only delayed it).
#[test]
fn box_tank_with_sharp_corners() {
    for model in ["flat", "corrected"] {
        let name = format!("box tank, {model}");
        let sc = scene("cases/box_tank.toml", &[("wall.model", model)]);
        let f = run::<2>(&name, &sc, 3000, 50, 0.0, 0);
        check(&name, &f, 0.0);
        assert!(f.summary.median_speed < 0.05, "{name}: not at rest");
    }
}

/// A container whose wall is a sixth of `re` thick, with both models.
#[test]
fn thin_walled_container() {
    for model in ["flat", "corrected"] {
        let name = format!("thin wall, {model}");
        let sc = scene("cases/thin_wall_tank.toml", &[("wall.model", model)]);
        let f = run::<2>(&name, &sc, 3000, 50, 0.0, 0);
        check(&name, &f, 0.0);
        assert!(f.summary.median_speed < 0.05, "{name}: not at rest");
    }
}

/// A plate half a spacing thick between two water levels (`cases/baffle_tank.toml`), with
/// both models: no particle gets through it and the levels stay apart. The corrected model
/// let 17 of 432 particles through and did not settle (median speed 0.40 m/s, 25 retries)
/// until corner nodes held `K` instead of `C` (docs/method.md "Corners").
#[test]
fn thin_baffle_between_two_levels() {
    for model in ["flat", "corrected"] {
        let name = format!("thin baffle, {model}");
        let sc = scene("cases/baffle_tank.toml", &[("wall.model", model)]);
        let left = |sim: &Simulation<2, imps::geometry::Wall<2>>| {
            let p = &sim.particles().position;
            p.iter().filter(|x| x.x < 0.2).count()
        };
        let mut r = Runner::<2>::new(&sc).unwrap();
        let (n, l0) = (r.simulation().particles().len(), left(r.simulation()));
        for k in 1..=3000 {
            r.step().unwrap_or_else(|e| panic!("{name}: step {k}: {e}"));
            if k % 100 == 0 {
                assert_eq!(
                    left(r.simulation()),
                    l0,
                    "{name}: step {k}: particles crossed the plate"
                );
            }
        }
        let sim = r.simulation();
        let top = |right: bool| {
            let p = &sim.particles().position;
            p.iter()
                .filter(|x| (x.x >= 0.2) == right)
                .map(|x| x.y)
                .fold(f64::MIN, f64::max)
        };
        assert!(
            top(false) > 0.2 && top(true) < 0.12,
            "{name}: levels {} and {}",
            top(false),
            top(true)
        );
        assert_eq!(sim.particles().len(), n);
        drop(r);
        let f = run::<2>(&name, &sc, 3000, 50, 0.0, 0);
        check(&name, &f, 0.0);
        assert!(f.summary.median_speed < 0.05, "{name}: not at rest");
    }
}

/// Fast and rotating walls: the piston pushed 0.08 m in 0.8 s (up to 0.16 m/s, twice the
/// case's speed), and the box tank rocking by 0.05 rad at 1 Hz.
#[test]
fn fast_and_rotating_walls() {
    let text = std::fs::read_to_string("cases/piston_tank.toml").unwrap();
    let (start, end) = ("start = 0.6\nend = 2.6", "start = 0.45\nend = 1.25");
    assert!(text.contains(start), "the piston's ramp changed");
    let fast = text.replace(start, end);
    let sc = Scene::parse(&fast, "piston_tank.toml", "piston_tank", &[]).unwrap();
    let u = std::f64::consts::FRAC_PI_2 * 0.08 / 0.8;
    let f = run::<2>("fast piston, corrected", &sc, 1000, 20, u, 0);
    check("fast piston", &f, 0.25);
    let sc = scene("cases/rotating_tank.toml", &[]);
    let u = 0.05 * 2.0 * std::f64::consts::PI * 0.2 * std::f64::consts::SQRT_2;
    let f = run::<2>("rotating tank, flat", &sc, 2000, 20, u, 0);
    check("rotating tank", &f, 0.25);
}

/// A scheduled step of the circle's radius by -0.01 (half a spacing at l = 0.02) into the
/// fluid at t = 1.5 s, applied in parts by the wall's step limit.
#[test]
fn scheduled_wall_jump_into_the_fluid() {
    let step = "[{ param = \"radius\", type = \"table\", times = [0.0, 1.5], values = [0.4, 0.39], interpolation = \"step\" }]";
    let effects = "[\"gravity\", \"collision\", \"compressibility\", \"moving_wall\"]";
    let sc = scene(
        "cases/hydrostatic_circle.toml",
        &[
            ("wall.model", "flat"),
            ("effects", effects),
            ("schedule", step),
            ("numerics.spacing", "0.02"),
            ("numerics.dt", "0.006"),
            ("start.settle_steps", "150"),
        ],
    );
    let f = run::<2>("radius step, flat", &sc, 600, 10, 0.0, 0);
    // The fall of the wall into the fluid supplies energy the bound does not count: the
    // wall moved 0.01 m at up to 0.05 l per step (0.17 m/s).
    check("radius step", &f, 0.25);
    let u = f.summary.wall_updates.as_ref().expect("the wall moved");
    assert!(u.limited_steps > 0, "the jump was not spread over steps");
}

/// Twice the case's dt on the tight circle without the settling ramp (the largest stable
/// dt of that start lies between 0.005 and 0.006 s): without the guard it diverges within
/// a few steps (tests/rerun.rs); with it the run goes on, the guard retrying steps at
/// smaller dt and growing it back under its Courant limit. The collapse of the unsettled
/// lattice at this dt throws particles about: in the first steps the kinetic energy peaks
/// at about 40 times the bound (measured), which is reported, not asserted; from step 300
/// on the bound holds (0.8 measured) and the fluid comes to rest.
#[test]
fn time_step_beyond_the_limit_is_carried_by_the_guard() {
    let sc = scene(
        "cases/hydrostatic_circle_tight.toml",
        &[
            ("wall.model", "flat"),
            ("numerics.dt", "0.006"),
            ("start.settle_steps", "0"),
        ],
    );
    let f = run::<2>("dt 0.006 (twice), flat", &sc, 1500, 10, 0.0, 300);
    check("dt twice", &f, 0.25);
    let s = &f.summary;
    assert!(s.median_speed < 0.05, "not at rest: {} m/s", s.median_speed);
    assert!(
        s.guard_retries > 0,
        "the guard did nothing: the test shows nothing"
    );
    assert!(
        s.min_dt < 0.006 && s.min_dt >= 0.006 / 64.0,
        "min dt {}",
        s.min_dt
    );
}

/// The same start with MPS-Basic's relaxation of the PPE source (`gamma = 0.2`,
/// `numerics.ppe.source_relaxation`): stable at twice the dt without a single retry.
#[test]
fn a_relaxed_ppe_source_carries_twice_the_time_step_without_retries() {
    let sc = scene(
        "cases/hydrostatic_circle_tight.toml",
        &[
            ("wall.model", "flat"),
            ("numerics.dt", "0.006"),
            ("start.settle_steps", "0"),
            ("numerics.ppe.source_relaxation", "0.2"),
        ],
    );
    let f = run::<2>("dt 0.006, source relaxation 0.2", &sc, 1500, 10, 0.0, 0);
    check("relaxed source", &f, 0.0);
    assert_eq!(f.summary.guard_retries, 0);
    assert!(f.summary.median_speed < 0.05, "not at rest");
    for bad in ["0", "1.5", "-0.2"] {
        let o = [(
            "numerics.ppe.source_relaxation".to_string(),
            bad.to_string(),
        )];
        let e = Scene::load(Path::new("cases/hydrostatic_circle_tight.toml"), &o)
            .and_then(|s| s.build::<2>().map(|_| ()))
            .expect_err(bad)
            .to_string();
        assert!(e.contains("source_relaxation"), "{e}");
    }
}

/// Fluid seeded touching the wall and 0.2 l inside it: the particles behind the wall are
/// put back in front of it (`Simulation::reinsert`) and stay there. Without the guard the
/// first step diverges (the first rows are crowded after the move); with it the first
/// step is taken at dt / 64, and its velocities `error / dt` give a kinetic energy of
/// about 1600 times the bound in the first steps (measured; reported, not asserted).
/// From step 300 (the end of the settling ramp) on the bound holds.
#[test]
fn fluid_seeded_touching_and_inside_the_wall() {
    for model in ["flat", "corrected"] {
        let name = format!("seeded inside, {model}");
        // The lattice at (k + 0.8) l: its first row and column lie 0.2 l inside the wall.
        let sc = scene(
            "cases/box_tank.toml",
            &[
                ("wall.model", model),
                ("fluid.lattice_offset", "[0.8, 0.8]"),
                ("fluid.wall_clearance", "-0.25"),
            ],
        );
        let r = Runner::<2>::new(&sc).unwrap();
        let start = penetration(r.simulation());
        assert!(start > 0.19, "{name}: seeded only {start} l inside");
        drop(r);
        let f = run::<2>(&name, &sc, 1500, 10, 0.0, 300);
        check(&name, &f, 0.0);
    }
}

/// A 3D tank with edges and corners (flat model; the corrected one, tried at l = 0.02, is as
/// stable).
#[test]
fn three_dimensional_box_tank() {
    let sc = scene("cases/box_tank_3d.toml", &[]);
    let f = run::<3>("3D box tank, flat", &sc, 1500, 50, 0.0, 0);
    check("3D box tank", &f, 0.0);
    // Measured 0.026 m/s (at l = 0.02, five layers deep, 0.13 m/s: too coarse to settle).
    assert!(f.summary.median_speed < 0.05, "not at rest");
}

/// The dam break until the front has hit the far wall and climbed it (t = 0.6 s), at
/// twice the case's spacing.
#[test]
fn dam_break_hitting_the_wall() {
    for model in ["flat", "corrected"] {
        let name = format!("dam break, {model}");
        let sc = scene(
            "cases/dam_break_2d.toml",
            &[
                ("wall.model", model),
                ("numerics.spacing", "0.0073"),
                ("numerics.dt", "4e-4"),
                ("output.interval", "0"),
            ],
        );
        let f = run::<2>(&name, &sc, 1500, 25, 0.0, 0);
        check(&name, &f, 0.25);
    }
}

/// 50,000 steps of the paper's circle at l = 0.04 (150 s).
#[test]
fn fifty_thousand_steps() {
    let sc = scene(
        "cases/hydrostatic_circle.toml",
        &[
            ("wall.model", "corrected"),
            ("numerics.spacing", "0.04"),
            ("numerics.dt", "0.003"),
        ],
    );
    let f = run::<2>("50,000 steps, corrected", &sc, 50_000, 500, 0.0, 0);
    check("50,000 steps", &f, 0.0);
}

/// The guard's last resort: allowed a single halving, a step that still fails ends the run
/// with a diagnostic naming the step, the particle and its position, and leaves the
/// state before the step (finite) as the run's last.
#[test]
fn the_guard_names_the_failing_step_and_particle() {
    let sc = scene(
        "cases/hydrostatic_circle_tight.toml",
        &[
            ("wall.model", "flat"),
            ("numerics.dt", "0.012"),
            ("start.settle_steps", "0"),
            ("numerics.guard.min_dt", "0.5"),
        ],
    );
    let mut r = Runner::<2>::new(&sc).unwrap();
    let e = (0..200)
        .find_map(|_| r.step().err())
        .expect("the run fails");
    match &e {
        RunError::Step(StepError::Guard {
            step,
            culprit,
            retries,
            dt,
            ..
        }) => {
            // The last attempt was at or above the floor (0.006 s), its half below.
            assert!(*retries <= 1 && *dt >= 0.006 && dt / 2.0 < 0.006, "dt {dt}");
            assert_eq!(culprit.position.len(), 2);
            assert_eq!(r.simulation().step_count() + 1, *step);
        }
        e => panic!("not the guard's error: {e}"),
    }
    let msg = e.to_string();
    assert!(msg.contains("particle") && msg.contains("guard") && msg.contains("diverged"));
    assert_eq!(r.simulation().non_finite(), 0, "the state kept is finite");
}
