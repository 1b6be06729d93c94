//! A changed wall's `C_m` off the stepping thread (issue 14, `src/wall_driver/refresh.rs`):
//! the step after a change runs at once on the estimate, and the exact values, computed
//! on the refresh thread, replace it: `lagged` exactly `refresh_lag` steps after the
//! change, `when_ready` as soon as they are done, with the same values a `blocking` run
//! computes before its step. A saved state taken while a refresh is under way continues
//! bit for bit.

use imps::run::Runner;
use imps::scene::Scene;
use imps::wall_driver::CorrectionSource;
use std::path::Path;
use std::time::{Duration, Instant};

const LAG: usize = 20;
/// 0.8 l: beyond the piston tank's recompute tolerance (0.5 l), in one step.
const MOVE: f64 = 0.004;

fn scene(mode: &str) -> Scene {
    scene_with(mode, "fresh")
}

/// The piston tank with the refresh `mode` and the refresh's `dummies` (`fresh`, `follow`).
fn scene_with(mode: &str, dummies: &str) -> Scene {
    let o: Vec<(String, String)> = [
        ("schedule", "[]"),
        ("wall.max_step_displacement", "1.0"),
        ("wall.correction.refresh", mode),
        ("wall.correction.refresh_lag", &LAG.to_string()),
        ("wall.correction.refresh_dummies", dummies),
    ]
    .iter()
    .map(|(k, v)| (k.to_string(), v.to_string()))
    .collect();
    Scene::load(Path::new("cases/piston_tank.toml"), &o).unwrap()
}

/// A runner of `mode` that took 10 steps and then the piston's change (applied by the next
/// step).
fn changed(mode: &str) -> Runner<2> {
    changed_in(&scene(mode))
}

fn changed_in(scene: &Scene) -> Runner<2> {
    let mut r = Runner::<2>::new(scene).unwrap();
    r.run_steps(10).unwrap();
    r.set_params(&[("piston".to_string(), MOVE)]).unwrap();
    r
}

fn grid(r: &Runner<2>) -> u64 {
    r.simulation().correction().unwrap().fingerprint()
}

/// Particles within the kernel's reach of the wall whose `C` is not the grid's value at
/// their position (those that read the estimate where the old wall was as far away).
fn shifted_reads(r: &Runner<2>) -> usize {
    let sim = r.simulation();
    let (grid, re) = (sim.correction().unwrap(), sim.settings().re);
    sim.particles()
        .position
        .iter()
        .zip(sim.wall_samples())
        .filter(|(x, w)| {
            (0.0..re).contains(&w.distance)
                && (sim.correction_at(x).unwrap() - grid.eval(x)).abs() > 1e-9
        })
        .count()
}

fn positions(r: &Runner<2>) -> Vec<u64> {
    let p = &r.simulation().particles().position;
    p.iter()
        .flat_map(|x| x.iter().map(|v| v.to_bits()))
        .collect()
}

/// The grid a blocking run has right after the change.
fn blocking_grid() -> u64 {
    let mut b = changed("blocking");
    b.step().unwrap();
    let w = b.wall_stats();
    assert_eq!(w.correction, CorrectionSource::Exact);
    assert!(w.recomputes == 1 && w.nodes_recomputed > 0, "{w:?}");
    grid(&b)
}

#[test]
fn lagged_refresh_arrives_after_the_lag_with_the_blocking_values() {
    let exact = blocking_grid();
    let mut r = changed("lagged");
    let before = grid(&r);
    assert_ne!(before, exact, "the change moved no node");
    for k in 0..LAG {
        r.step().unwrap();
        let w = r.wall_stats();
        assert_eq!(
            w.correction,
            CorrectionSource::Estimate,
            "step {k} after the change"
        );
        assert_eq!(w.exact_arrivals, 0);
        // The grid is the last exact one, which the particles near the moved piston read
        // where the old wall was as far away; the stepping thread writes no node.
        assert_eq!(grid(&r), before, "the exact values arrived early");
        assert!(
            shifted_reads(&r) > 0,
            "step {k}: no particle reads the estimate"
        );
    }
    r.step().unwrap();
    let w = r.wall_stats().clone();
    eprintln!("{w:?}");
    assert_eq!(w.correction, CorrectionSource::Exact);
    assert_eq!((w.exact_arrivals, w.estimated_steps), (1, LAG));
    assert!(w.estimated_nodes > 0, "the refresh found no moved node");
    assert_eq!(grid(&r), exact, "the merged grid is not the blocking run's");
    assert_eq!(shifted_reads(&r), 0, "the exact grid is read shifted");
    assert!(
        w.last_estimate_gap > 0.0 && w.last_estimate_gap < 0.2,
        "{w:?}"
    );
    assert!(w.last_refresh_latency > 0.0);
}

#[test]
fn when_ready_never_waits_and_merges_the_blocking_values() {
    let exact = blocking_grid();
    let mut r = changed("when_ready");
    let t0 = Instant::now();
    r.step().unwrap();
    assert_eq!(r.wall_stats().correction, CorrectionSource::Estimate);
    while r.wall_stats().exact_arrivals == 0 {
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "no refresh arrived"
        );
        std::thread::sleep(Duration::from_millis(5));
        r.step().unwrap();
    }
    let w = r.wall_stats();
    assert_eq!(w.correction, CorrectionSource::Exact);
    assert_eq!(w.refresh_wait_seconds, 0.0, "a when_ready step waited");
    assert_eq!(grid(&r), exact);
}

#[test]
fn a_state_saved_during_a_refresh_continues_bit_for_bit() {
    // With fresh dummies, and with dummies that follow the wall (the state then holds them).
    for dummies in ["fresh", "follow"] {
        let scene = scene_with("lagged", dummies);
        let mut r = changed_in(&scene);
        r.run_steps(LAG / 2).unwrap();
        let state = r.state();
        assert!(state.refresh.job.is_some(), "no refresh under way");
        assert_eq!(state.refresh.dummies.is_some(), dummies == "follow");
        let bytes = state.to_bytes();
        let saved = || imps::mps::SimState::from_bytes(&bytes).unwrap();
        let mut resumed = Runner::<2>::restore(&scene, saved()).unwrap();
        assert_eq!(resumed.wall_stats().correction, CorrectionSource::Estimate);
        // Two refreshes: the one under way, then the next from the dummies it placed.
        for runner in [&mut r, &mut resumed] {
            runner.run_steps(LAG).unwrap();
            runner
                .set_params(&[("piston".to_string(), 2.0 * MOVE)])
                .unwrap();
            runner.run_steps(LAG + 2).unwrap();
        }
        assert_eq!(resumed.wall_stats().correction, CorrectionSource::Exact);
        assert_eq!(resumed.wall_stats().exact_arrivals, 2, "{dummies}");
        assert_eq!(grid(&resumed), grid(&r), "{dummies}");
        assert!(
            positions(&resumed) == positions(&r),
            "{dummies}: the resumed run differs"
        );

        // The same through a rollback in place (an FMU's fmi3SetFMUState).
        let mut rolled = changed_in(&scene);
        rolled.run_steps(LAG + 5).unwrap();
        rolled.set_state(saved()).unwrap();
        rolled.run_steps(LAG).unwrap();
        rolled
            .set_params(&[("piston".to_string(), 2.0 * MOVE)])
            .unwrap();
        rolled.run_steps(LAG + 2).unwrap();
        assert!(
            positions(&rolled) == positions(&r),
            "{dummies}: the rolled-back run differs"
        );
    }
}

/// How a grid for the changed tight circle is come by.
#[derive(Clone, Copy, PartialEq)]
enum Grid {
    /// Precomputed from scratch for the changed radius.
    Fresh,
    /// The changed radius's refresh, its dummies following the wall (`follow`).
    Refreshed,
    /// The immediate estimate, before the refresh arrives.
    Estimate,
}

/// The tight circle (r = 0.15 m, 3000 relaxation iterations) with its radius changed by
/// `dr`, its grid come by as `how`, the dummies drawn with `seed`.
fn circle(dr: f64, seed: u64, how: Grid) -> Runner<2> {
    let (r, seed) = (format!("{}", 0.15 + dr), seed.to_string());
    let mode = if how == Grid::Estimate {
        "lagged"
    } else {
        "blocking"
    };
    let mut o: Vec<(&str, &str)> = vec![
        (
            "effects",
            r#"["gravity", "collision", "compressibility", "moving_wall"]"#,
        ),
        ("wall.max_step_displacement", "100"),
        ("wall.max_step_retreat", "100"),
        ("wall.correction.refresh", mode),
        ("wall.correction.refresh_dummies", "follow"),
        ("wall.correction.seed", &seed),
    ];
    if how == Grid::Fresh {
        o.push(("wall.params.radius.value", &r));
    }
    let o: Vec<(String, String)> = o
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    let scene = Scene::load(Path::new("cases/hydrostatic_circle_tight.toml"), &o).unwrap();
    let mut runner = Runner::<2>::new(&scene).unwrap();
    if how != Grid::Fresh {
        runner
            .set_params(&[("radius".to_string(), 0.15 + dr)])
            .unwrap();
        runner.apply_pending().unwrap();
        let want = if how == Grid::Estimate {
            CorrectionSource::Estimate
        } else {
            CorrectionSource::Exact
        };
        assert_eq!(runner.wall_stats().correction, want);
    }
    runner
}

/// RMS difference of the `C` two runs read (`Simulation::correction_at`: the estimate
/// reads its grid where the old wall was as far away) at the grid nodes in front of `b`'s
/// wall within `0.5 l .. 2 l` of it, where the wall terms weigh it most.
fn rms_difference(a: &Runner<2>, b: &Runner<2>) -> f64 {
    use imps::geometry::ImplicitField;
    let (sa, sb) = (a.simulation(), b.simulation());
    let wall = sb.wall();
    let l = sb.settings().spacing;
    let (mut sum, mut n) = (0.0, 0);
    for (x, _) in sb.correction().unwrap().nodes() {
        let (d, _) = wall.distance_normal(&x);
        if wall.value(&x) > 0.0 && (0.5 * l..2.0 * l).contains(&d) {
            let (ca, cb) = (sa.correction_at(&x).unwrap(), sb.correction_at(&x).unwrap());
            sum += (ca - cb).powi(2);
            n += 1;
        }
    }
    assert!(n > 100, "{n} nodes near the wall");
    (sum / n as f64).sqrt()
}

/// Against a precomputation of the changed circle from scratch (seed 2), for a small
/// (0.7%) and a large (13%) radius change: the estimate and the refresh whose dummies
/// follow the wall (1000 relaxation iterations, against 3000 from scratch) are as close
/// to it as another precomputation from scratch (seed 1) is, and the estimate is closer
/// than the grid of the unchanged wall.
#[test]
fn estimate_and_followed_refresh_are_as_good_as_a_fresh_precomputation() {
    for dr in [0.001, 0.02] {
        let reference = circle(dr, 2, Grid::Fresh);
        let rms = |g: Grid| rms_difference(&circle(dr, 1, g), &reference);
        let noise = rms(Grid::Fresh);
        let (refreshed, estimate) = (rms(Grid::Refreshed), rms(Grid::Estimate));
        let unchanged = rms_difference(&circle(0.0, 1, Grid::Fresh), &reference);
        eprintln!(
            "radius +{dr}: RMS of C against seed 2: seed 1 {noise:.4}, refreshed {refreshed:.4}, \
             estimate {estimate:.4}, unchanged wall {unchanged:.4}"
        );
        assert!(
            refreshed < 1.5 * noise,
            "radius +{dr}: refreshed {refreshed}, seeds {noise}"
        );
        assert!(
            estimate < 1.5 * noise,
            "radius +{dr}: estimate {estimate}, seeds {noise}"
        );
        if dr > 0.01 {
            assert!(
                estimate < unchanged,
                "radius +{dr}: the estimate moved nothing"
            );
        }
    }
}

/// The estimate evaluates only the nodes the wall can have reached (the old band, then
/// margins grown from the largest shift found): it gives every node that a scan of all
/// nodes gives in the band, for a piston move of 2.5 l (several margins) and a radius step.
#[test]
fn the_estimate_band_misses_no_node_a_full_scan_finds() {
    use imps::mps::wall_terms::wall_distance;
    let tight = Scene::load(Path::new("cases/hydrostatic_circle_tight.toml"), &[]).unwrap();
    for (scene, param, value) in [(scene("lagged"), "piston", 0.0125), (tight, "radius", 0.16)] {
        let r = Runner::<2>::new(&scene).unwrap();
        let sim = r.simulation();
        let grid = sim.correction().unwrap();
        let mut wall = sim.wall().clone();
        wall.set_param(param, value).unwrap();
        let (est, l, re) = (
            sim.settings().distance,
            sim.settings().spacing,
            sim.settings().re,
        );
        let signed = |x: &imps::geometry::Vector<2>| wall_distance(&wall, x, est, 1e-6 * l);
        let h = scene.case.wall.correction.grid_spacing * l;
        let band = (re, re + 2.0 * h);
        let order = grid.distance_order();
        let banded = grid.moved(&signed, band, 0.0, &order);
        let all = grid.moved(&signed, (f64::INFINITY, f64::INFINITY), 0.0, &order);
        let nodes: Vec<_> = grid.nodes().map(|(x, _)| x).collect();
        let found: std::collections::HashSet<usize> = banded.iter().copied().collect();
        let mut missed = 0;
        for id in &all {
            let s = signed(&nodes[*id]).0;
            if s > -band.0 && s < band.1 && !found.contains(id) {
                missed += 1;
            }
        }
        assert!(banded.len() > 100, "{param}: {} nodes", banded.len());
        assert_eq!(missed, 0, "{param}: {missed} nodes missed of {}", all.len());
    }
}
