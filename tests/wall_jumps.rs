//! Wall jumps (issue 13): a parameter change that would move the wall by more than
//! `wall.max_step_displacement` (0.05 l by default) at the fluid in one step is applied in
//! parts, one per step (`WallDriver::limit`), so a controller's jump into the fluid pushes
//! the particles ahead of the wall instead of overtaking them. Without the limit (and
//! without the step guard, whose retries with a smaller dt rescue some of them) the same
//! jumps diverge within a few steps, which each test checks too, so it would catch a
//! limit that stopped working. A retreat has its own limit, `wall.max_step_retreat`
//! (0.25 l by default).

use imps::run::{RunError, Runner};
use imps::scene::Scene;
use std::path::Path;

fn scene(case: &str, overrides: &[(&str, &str)]) -> Scene {
    let o: Vec<(String, String)> = overrides
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    Scene::load(Path::new(case), &o).unwrap()
}

/// What a run with one jump did.
struct Jumped {
    /// The error that ended the run early, if any.
    error: Option<String>,
    value: f64,
    escaped: usize,
    non_finite: usize,
    max_speed: f64,
    limited_steps: usize,
    max_displacement: f64,
}

/// `before` steps, one `set_params` of `param` to `value` (a controller's put), `after`
/// steps.
fn jump(scene: &Scene, param: &str, value: f64, before: usize, after: usize) -> Jumped {
    let mut runner = Runner::<2>::new(scene).unwrap();
    let mut error = None;
    let step = |runner: &mut Runner<2>, n: usize| -> Result<(), RunError> {
        for _ in 0..n {
            runner.step()?;
        }
        Ok(())
    };
    if let Err(e) = step(&mut runner, before) {
        panic!("the run failed before the jump: {e}");
    }
    runner.set_params(&[(param.to_string(), value)]).unwrap();
    if let Err(e) = step(&mut runner, after) {
        error = Some(e.to_string());
    }
    let s = runner.summary();
    let w = runner.wall_stats();
    Jumped {
        error,
        value: runner.simulation().wall().params().get(param).unwrap(),
        escaped: s.escaped,
        non_finite: s.non_finite,
        max_speed: s.max_speed,
        limited_steps: w.limited_steps,
        max_displacement: w.max_displacement,
    }
}

fn check(name: &str, j: &Jumped, target: f64, parts: usize, limit: f64, v_max: f64) {
    eprintln!(
        "{name}: {:?}; wall at {:.5}, {} limited steps, largest step {:.2e} m, max speed {:.3} m/s, \
         escaped {}",
        j.error, j.value, j.limited_steps, j.max_displacement, j.max_speed, j.escaped
    );
    assert!(j.error.is_none(), "{name}: {}", j.error.clone().unwrap());
    assert_eq!((j.escaped, j.non_finite), (0, 0), "{name}: particles lost");
    assert!(
        (j.value - target).abs() < 1e-9,
        "{name}: the wall is at {}",
        j.value
    );
    // The jump was applied in parts of at most the limit: at least as many as the change of
    // the parameter needs, a few more where the wall distance changes faster than the
    // parameter (first-order distance at a rounded corner: 11 parts for 8 on the piston).
    assert!(
        j.limited_steps + 1 >= parts && j.limited_steps < 2 * parts,
        "{name}: {} limited steps for {parts} parts",
        j.limited_steps
    );
    assert!(
        j.max_displacement <= limit * 1.05,
        "{name}: a step moved the wall {}",
        j.max_displacement
    );
    // The fluid is pushed, not flung: slower than the fall from the tank's depth.
    assert!(j.max_speed < v_max, "{name}: max speed {} m/s", j.max_speed);
}

const CIRCLE: &str = "cases/hydrostatic_circle.toml";

/// The paper's circle with `model` (300 relaxation iterations for the corrected one).
fn circle(model: &str) -> Scene {
    scene(
        CIRCLE,
        &[
            ("wall.model", model),
            ("wall.correction.surface_iterations", "300"),
            ("wall.correction.volume_iterations", "300"),
        ],
    )
}

/// The paper's circle, settled for 300 steps: the radius jumps from 0.4 to 0.39 (one l
/// into the fluid) in one put; both wall models run on for 200 steps with every particle
/// inside, the wall reaching 0.39 in 20 parts of 0.05 l.
#[test]
fn a_radius_jump_of_one_spacing_into_the_fluid_runs_on() {
    // sqrt(2 g H) for H = 0.4 m.
    let v_fall = (2.0 * 9.81 * 0.4f64).sqrt();
    for model in ["flat", "corrected"] {
        let sc = circle(model);
        let j = jump(&sc, "radius", 0.39, 300, 200);
        check(
            &format!("circle {model}"),
            &j,
            0.39,
            20,
            0.05 * 0.01,
            v_fall,
        );
    }
    // The same put applied at once diverges (without the step guard, which retries).
    unlimited_jump_diverges(CIRCLE, &[("wall.model", "flat")], "radius", 0.39);
}

/// A retreat (the wall moving away from the fluid) overtakes no particle, so it has its
/// own, larger limit, `wall.max_step_retreat` (0.25 l): on the paper's circle settled for
/// 300 steps, a `radius` step from 0.4 to 0.402 (0.2 l, issue 14's controller change) is
/// taken in the next step, and one from 0.4 to 0.41 (1 l) in 4 parts, after which the
/// fluid falls after the wall and both models run on (the step guard catches the fall's
/// impact, as it would a real one). Would catch a retreat held to the approach limit
/// (0.05 l: 4 and 20 parts) or not limited at all (1 part).
#[test]
fn a_retreat_is_taken_at_its_own_larger_limit() {
    let v_fall = (2.0 * 9.81 * 0.4f64).sqrt();
    for model in ["flat", "corrected"] {
        let sc = circle(model);
        let small = jump(&sc, "radius", 0.402, 300, 30);
        check(
            &format!("circle {model} +0.2 l"),
            &small,
            0.402,
            1,
            0.002,
            v_fall,
        );
        let large = jump(&sc, "radius", 0.41, 300, 200);
        check(
            &format!("circle {model} +1 l"),
            &large,
            0.41,
            4,
            0.0025,
            v_fall,
        );
    }
}

/// A front end that applies the queued changes at a step boundary before stepping
/// (`imps serve` does, to reject what the wall refuses) moves the wall by one part of a
/// limited change per step, not two: the step does not apply them again.
#[test]
fn applying_the_changes_before_the_step_moves_the_wall_once() {
    let sc = scene(CIRCLE, &[("wall.model", "flat")]);
    let mut runner = Runner::<2>::new(&sc).unwrap();
    runner.run_steps(5).unwrap();
    // 0.4 -> 0.398: 0.2 l into the fluid, 4 parts of 0.05 l (0.0005 m).
    runner.set_params(&[("radius".to_string(), 0.398)]).unwrap();
    let radius = |r: &Runner<2>| r.simulation().wall().params().get("radius").unwrap();
    for k in 1..=4 {
        runner.apply_pending().unwrap();
        runner.step().unwrap();
        let want = 0.4 - 0.0005 * k as f64;
        assert!(
            (radius(&runner) - want).abs() < 2e-5,
            "after {k} steps the wall is at {}, not {want}",
            radius(&runner)
        );
    }
    assert_eq!(runner.wall_stats().limited_steps, 3);
}

/// The piston tank (l = 5 mm), settled for 300 steps without its schedule: the piston
/// jumps 2 mm (0.4 l) into the water in one put; both models run on.
#[test]
fn a_two_millimetre_piston_jump_runs_on() {
    let case = "cases/piston_tank.toml";
    let v_fall = (2.0 * 9.81 * 0.1f64).sqrt();
    for model in ["flat", "corrected"] {
        let sc = scene(case, &[("schedule", "[]"), ("wall.model", model)]);
        let j = jump(&sc, "piston", 0.002, 300, 200);
        check(
            &format!("piston {model}"),
            &j,
            0.002,
            8,
            0.05 * 0.005,
            v_fall,
        );
    }
    unlimited_jump_diverges(case, &[("schedule", "[]")], "piston", 0.002);
}

/// The control of each test: without the wall's step limit and without the step guard
/// the same jump (after the same 300 settling steps) diverges within 50 steps.
fn unlimited_jump_diverges(case: &str, overrides: &[(&str, &str)], param: &str, value: f64) {
    let mut o = overrides.to_vec();
    o.extend([
        ("wall.max_step_displacement", "1000"),
        ("numerics.guard.enabled", "false"),
    ]);
    let j = jump(&scene(case, &o), param, value, 300, 50);
    assert!(
        j.error.is_some(),
        "the unlimited jump ran on: the test shows nothing"
    );
}

/// A part of the wall far from every particle that a put moves into the fluid: an
/// obstacle (a disc of radius 2 cm) jumps from 1 m outside the paper's circle to its middle,
/// where the particles are far from the wall before the change. The step limit sees them
/// (`Simulation::wall_distances_changed` bounds far particles by blocks, and must not
/// bound these): the first step takes only a part of the jump. Would catch a block bound
/// that cleared the particles the obstacle lands on (the whole jump in one step).
#[test]
fn an_obstacle_jumping_from_far_away_into_the_fluid_is_limited() {
    let sc = scene(
        CIRCLE,
        &[
            ("wall.model", "flat"),
            (
                "wall.params.a",
                "{ value = 1.0, min = -2.0, max = 2.0, unit = \"m\" }",
            ),
            (
                "wall.shape.f",
                "\"min(radius^2 - x^2 - y^2, (x - a)^2 + (y + 0.2)^2 - 0.0004)\"",
            ),
        ],
    );
    let mut runner = Runner::<2>::new(&sc).unwrap();
    for _ in 0..5 {
        runner.step().unwrap();
    }
    runner.set_params(&[("a".to_string(), 0.0)]).unwrap();
    runner.step().unwrap();
    let a = runner.simulation().wall().params().get("a").unwrap();
    let w = runner.wall_stats();
    eprintln!("after one step: a = {a}, {} limited steps", w.limited_steps);
    assert!(w.limited_steps >= 1, "the jump was not limited");
    assert!(a > 0.1, "the obstacle reached x = {a} m in one step");
}
