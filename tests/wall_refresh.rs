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
    let o: Vec<(String, String)> = [
        ("schedule", "[]"),
        ("wall.max_step_displacement", "1.0"),
        ("wall.correction.refresh", mode),
        ("wall.correction.refresh_lag", &LAG.to_string()),
    ]
    .iter()
    .map(|(k, v)| (k.to_string(), v.to_string()))
    .collect();
    Scene::load(Path::new("cases/piston_tank.toml"), &o).unwrap()
}

/// A runner of `mode` that took 10 steps and then the piston's change (applied by the next
/// step).
fn changed(mode: &str) -> Runner<2> {
    let mut r = Runner::<2>::new(&scene(mode)).unwrap();
    r.run_steps(10).unwrap();
    r.set_params(&[("piston".to_string(), MOVE)]).unwrap();
    r
}

fn grid(r: &Runner<2>) -> u64 {
    r.simulation().correction().unwrap().fingerprint()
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
    for k in 0..LAG {
        r.step().unwrap();
        let w = r.wall_stats();
        assert_eq!(
            w.correction,
            CorrectionSource::Estimate,
            "step {k} after the change"
        );
        assert_eq!(w.exact_arrivals, 0);
        assert!(w.estimated_nodes > 0);
        assert!(r.last_update().unwrap().nodes_estimated > 0);
        assert_ne!(grid(&r), before, "the estimate moved no node");
        assert_ne!(grid(&r), exact, "the exact values arrived early");
    }
    r.step().unwrap();
    let w = r.wall_stats().clone();
    eprintln!("{w:?}");
    assert_eq!(w.correction, CorrectionSource::Exact);
    assert_eq!((w.exact_arrivals, w.estimated_steps), (1, LAG));
    assert_eq!(grid(&r), exact, "the merged grid is not the blocking run's");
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
    let mut r = changed("lagged");
    r.run_steps(LAG / 2).unwrap();
    let state = r.state();
    assert!(state.refresh.job.is_some(), "no refresh under way");
    let bytes = state.to_bytes();
    let mut resumed = Runner::<2>::restore(
        &scene("lagged"),
        imps::mps::SimState::from_bytes(&bytes).unwrap(),
    )
    .unwrap();
    assert_eq!(resumed.wall_stats().correction, CorrectionSource::Estimate);
    r.run_steps(LAG).unwrap();
    resumed.run_steps(LAG).unwrap();
    assert_eq!(resumed.wall_stats().correction, CorrectionSource::Exact);
    assert_eq!(grid(&resumed), grid(&r));
    assert!(
        positions(&resumed) == positions(&r),
        "the resumed run differs"
    );

    // The same through a rollback in place (an FMU's fmi3SetFMUState).
    let mut rolled = changed("lagged");
    rolled.run_steps(LAG + 5).unwrap();
    rolled
        .set_state(imps::mps::SimState::from_bytes(&bytes).unwrap())
        .unwrap();
    rolled.run_steps(LAG).unwrap();
    assert!(
        positions(&rolled) == positions(&r),
        "the rolled-back run differs"
    );
}
