//! The moving-wall case (`cases/piston_tank.toml`): a piston driven by a scheduled wall
//! parameter. Checks that a parameter change recomputes `C_m` only where the wall moved
//! and as a full precomputation would, and that the water, pushed slowly, stays
//! hydrostatic at the depth mass conservation gives.

use imps::analysis::hydrostatic_report;
use imps::run::{build_simulation, run_dim, RunOptions, Runner};
use imps::scene::Scene;
use std::path::Path;

const CASE: &str = "cases/piston_tank.toml";

fn scene(overrides: &[(&str, &str)]) -> Scene {
    let o: Vec<(String, String)> = overrides
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    Scene::load(Path::new(CASE), &o).unwrap()
}

/// `C` at the grid nodes matching `pick`.
fn grid_values(
    sim: &imps::mps::Simulation<2, imps::geometry::Wall<2>>,
    pick: impl Fn(f64, f64) -> bool,
) -> Vec<f64> {
    sim.correction()
        .unwrap()
        .nodes()
        .filter(|(x, _)| pick(x[0], x[1]))
        .map(|(_, c)| c)
        .collect()
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// Moving the piston from 0 to 0.03 m recomputes the nodes near it, leaves the others
/// untouched (bit for bit), and gives near the piston what a precomputation of the moved
/// wall from scratch gives (the dummies are random, so up to sampling noise).
#[test]
fn a_parameter_change_recomputes_c_only_where_the_wall_moved() {
    // The whole move in one update (no step limit), recomputed before the step (not off
    // the stepping thread, tests/wall_refresh.rs): this test is about where C changes.
    let base = scene(&[
        ("schedule", "[]"),
        ("wall.max_step_displacement", "1000"),
        ("wall.correction.refresh", "blocking"),
    ]);
    let mut runner = Runner::<2>::new(&base).unwrap();
    let far = |x: f64, _y: f64| x > 0.15;
    let before_far = grid_values(runner.simulation(), far);
    // The change a controller makes, applied at once (at this step boundary).
    runner.set_params(&[("piston".to_string(), 0.03)]).unwrap();
    let up = runner.apply_pending().unwrap().expect("an update");
    let sim = runner.simulation();
    let total = sim.correction().unwrap().len();
    eprintln!(
        "recomputed {} of {total} nodes in {:.3} s",
        up.nodes_recomputed, up.recompute_seconds
    );
    assert!(
        up.nodes_recomputed > 0,
        "no recompute after the piston moved"
    );
    assert!(
        up.nodes_recomputed < total / 3,
        "{} of {total} nodes recomputed: not local",
        up.nodes_recomputed
    );
    assert_eq!(runner.wall_stats().recomputes, 1);
    assert_eq!(
        grid_values(sim, far),
        before_far,
        "nodes far from the piston changed"
    );

    let fresh_scene = scene(&[("wall.params.piston.value", "0.03")]);
    let (fresh, _) = build_simulation::<2>(&fresh_scene).unwrap();
    let l = 0.005;
    // Along the piston face, away from the corner: C ~ 1 in both.
    let face = |x: f64, y: f64| (x - 0.03 - l).abs() < 0.3 * l && y > 0.05 && y < 0.2;
    let (a, b) = (grid_values(sim, face), grid_values(&fresh, face));
    eprintln!("face: moved {:.4}, fresh {:.4}", mean(&a), mean(&b));
    // One set of random dummies (300 relaxation iterations) puts C on a flat face at
    // 1 +- 0.04 (measured: 1.000 moved, 1.038 fresh, 1.035 before the move at x = 0).
    assert!(!a.is_empty() && (mean(&a) - mean(&b)).abs() < 0.06);
    assert!((mean(&a) - 1.0).abs() < 0.05);
    // The rounded corner between piston and floor is concave from the fluid: C above 1.
    let corner = |x: f64, y: f64| x > 0.03 + 0.5 * l && x < 0.05 && y > 0.5 * l && y < 0.02;
    let (a, b) = (grid_values(sim, corner), grid_values(&fresh, corner));
    eprintln!("corner: moved {:.4}, fresh {:.4}", mean(&a), mean(&b));
    assert!(mean(&a) > 1.01 && (mean(&a) - mean(&b)).abs() < 0.06);
}

/// The full schedule: the piston moves in by 0.08 m over 2 s. The run stays stable, the
/// recomputes are counted and local, and the settled water has the depth of the same area
/// in the shorter tank, with hydrostatic pressure along the walls.
#[test]
fn pushed_water_stays_hydrostatic_at_the_depth_mass_conservation_gives() {
    let opts = |steps| RunOptions {
        steps: Some(steps),
        average_last: 200,
        ..Default::default()
    };
    let sc = scene(&[]);
    // Before the piston moves (it starts at 0.6 s = step 400).
    let start = run_dim::<2>(&sc, opts(400)).unwrap();
    let (r0, _) = hydrostatic_report(&start.simulation, start.averages());
    let end = run_dim::<2>(&sc, opts(2400)).unwrap();
    let (r1, _) = hydrostatic_report(&end.simulation, end.averages());
    let s = &end.summary;
    let up = s.wall_updates.as_ref().expect("wall updates reported");
    eprintln!(
        "y_s: {:.5} -> {:.5} m; near-wall RMS {:.2}% (bulk {:.2}%); {} updates, {} recomputes \
         ({} nodes, {:.2} s); max speed {:.3}, median {:.4} m/s",
        r0.surface_height,
        r1.surface_height,
        100.0 * r1.rms_averaged,
        100.0 * r1.rms_bulk,
        up.updates,
        up.recomputes,
        up.nodes_recomputed,
        up.recompute_seconds,
        s.max_speed,
        s.median_speed
    );
    assert_eq!((s.escaped, s.non_finite), (0, 0));
    let piston = end.simulation.wall().params().get("piston").unwrap();
    assert!(
        (piston - 0.08).abs() < 1e-12,
        "the schedule ended at {piston}"
    );
    // Mass conservation: the area y_s (0.4 - x_p) is kept (measured: 0.2% apart).
    let (a0, a1) = (r0.surface_height * 0.4, r1.surface_height * (0.4 - piston));
    assert!(
        (a1 / a0 - 1.0).abs() < 0.01,
        "fluid area {a0:.6} before, {a1:.6} after"
    );
    // Measured 1.2% of rho g H near the walls (bulk 0.7%) against the analytic pressure at
    // the time-averaged heights; a missing wall term gives 13% and more.
    assert!(r1.rms_averaged < 0.03, "near-wall RMS {}", r1.rms_averaged);
    assert!(
        up.recomputes > 10,
        "the moving piston was recomputed {} times",
        up.recomputes
    );
    assert!(
        up.nodes_recomputed < up.recomputes * up.grid_nodes / 3,
        "recomputes are not local"
    );
    assert!(s.effects.iter().any(|e| e == "moving_wall"));
}
