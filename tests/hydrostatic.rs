//! The paper's hydrostatic test (Kanetsuki & Nakata, Sec. 4) and its tight variant, with
//! both wall models: stability over the full 5000 steps, and the near-wall pressure against
//! `rho g (y_s - y)` (time-averaged over the last 100 steps, at each particle's
//! time-averaged height) on particles within `re` of the wall and deeper than `re`. Run in
//! release mode (`cargo test --release`).

use imps::analysis::{hydrostatic_report, Averages, HydrostaticReport, SurfaceFit};
use imps::mps::Simulation;
use imps::run::{run_dim, RunOptions};
use imps::scene::Scene;
use std::path::Path;

struct Outcome {
    report: HydrostaticReport,
    escaped: usize,
    non_finite: usize,
    median_speed: f64,
}

/// Print a run's figures (shown with `--nocapture`; the note quotes them).
fn describe(label: &str, report: &HydrostaticReport, median_speed: f64) {
    eprintln!(
        "{label}: near-wall RMS {:.2}% avg / {:.2}% inst of rho g H, bias {:.2}%, close {}/{}, nearest neighbour {:.3} +- {:.3} l, median speed {:.4} m/s, C {:.3}",
        100.0 * report.rms_averaged,
        100.0 * report.rms_instantaneous,
        100.0 * report.bias_averaged,
        report.close_count,
        report.near_wall,
        report.mean_nn_near_wall,
        report.std_nn_near_wall,
        median_speed,
        report.correction_mean
    );
}

fn run(case: &str, model: &str) -> Outcome {
    run_with(case, model, &[])
}

fn run_with(case: &str, model: &str, extra: &[(&str, &str)]) -> Outcome {
    let mut sets = vec![("wall.model".to_string(), model.to_string())];
    sets.extend(extra.iter().map(|(k, v)| (k.to_string(), v.to_string())));
    let scene = Scene::load(Path::new(case), &sets).expect("case file loads");
    let opts = RunOptions {
        average_last: 100,
        ..RunOptions::default()
    };
    let res = run_dim::<2>(&scene, opts).expect("run completes");
    let (report, _) = hydrostatic_report(&res.simulation, res.averages());
    describe(
        &format!("{case} {model} {extra:?}"),
        &report,
        res.summary.median_speed,
    );
    Outcome {
        report,
        escaped: res.summary.escaped,
        non_finite: res.summary.non_finite,
        median_speed: res.summary.median_speed,
    }
}

fn check_case(case: &str) -> (Outcome, Outcome) {
    let flat = run(case, "flat");
    let corrected = run(case, "corrected");
    for (name, o) in [("flat", &flat), ("corrected", &corrected)] {
        assert_eq!(o.escaped, 0, "{case} {name}: particles left the wall");
        assert_eq!(o.non_finite, 0, "{case} {name}: non-finite fields");
        // At rest relative to the collapse speed sqrt(2 g H) (2.8 m/s for H = 0.4 m): the
        // particles keep a small jitter (about 1% of it); the fluid does not flow.
        let v_ref = (2.0 * 9.81 * o.report.depth).sqrt();
        assert!(
            o.median_speed < 0.015 * v_ref,
            "{case} {name}: not at rest, median speed {} m/s",
            o.median_speed
        );
        assert!(
            o.report.near_wall > 50,
            "{case} {name}: too few near-wall particles"
        );
        // The near-wall pressure follows the analytic line.
        assert!(
            o.report.rms_averaged < 0.03,
            "{case} {name}: near-wall RMS error {:.2}% of rho g H",
            100.0 * o.report.rms_averaged
        );
        // No clustering: near-wall particles keep their spacing.
        assert!(
            o.report.close_fraction < 0.05,
            "{case} {name}: {} of {} near-wall particles have a neighbour closer than 0.8 l",
            o.report.close_count,
            o.report.near_wall
        );
    }
    // The corrected wall density sees the curved wall: C > 1 inside the circle.
    assert!(corrected.report.correction_mean > 1.0);
    (flat, corrected)
}

/// The paper's claim on its own case (r = 40 l): the corrected model follows the analytic
/// line more closely than the flat one. The flat model's first layer (d < 1.5 l) is
/// under-pressured: the flat table misses the wall density the curved wall adds (C = 1.04
/// at d = l). Over eight starts (four lattices, two PPE preconditioners) the corrected
/// model is ahead on every one (docs/method.md); this is the default lattice.
#[test]
fn paper_case_corrected_model_beats_flat() {
    let (flat, corrected) = check_case("cases/hydrostatic_circle.toml");
    assert!(
        corrected.report.rms_averaged < flat.report.rms_averaged,
        "corrected {:.2}% vs flat {:.2}%",
        100.0 * corrected.report.rms_averaged,
        100.0 * flat.report.rms_averaged
    );
    // Spacing: neither model has near-wall particles closer than 0.8 l, but the flat
    // model's first layers are squeezed towards the wall (mean nearest-neighbour distance
    // 0.981-0.987 l over eight lattices, the corrected model 0.987-0.999 l, larger on each).
    assert!(corrected.report.close_count <= flat.report.close_count);
    assert!(
        corrected.report.mean_nn_near_wall > flat.report.mean_nn_near_wall,
        "near-wall nearest neighbour: corrected {:.3} l vs flat {:.3} l",
        corrected.report.mean_nn_near_wall,
        flat.report.mean_nn_near_wall
    );
}

/// The tight circle (r = 15 l, C = 1.075 at the bottom): the corrected model beats the flat
/// one on each of two initial lattices. Neither model clusters near the wall with the
/// mirrored wall terms (no near-wall particle has a neighbour closer than 0.8 l), so the
/// spacing criterion can only be "no worse".
#[test]
fn tight_case_corrected_model_beats_flat() {
    let case = "cases/hydrostatic_circle_tight.toml";
    let (flat, corrected) = check_case(case);
    let offset = [("fluid.lattice_offset", "[0.7, 0.5]")];
    let flat2 = run_with(case, "flat", &offset);
    let corrected2 = run_with(case, "corrected", &offset);
    for (f, c) in [(&flat, &corrected), (&flat2, &corrected2)] {
        assert!(
            c.report.rms_averaged < f.report.rms_averaged,
            "corrected {:.2}% vs flat {:.2}%",
            100.0 * c.report.rms_averaged,
            100.0 * f.report.rms_averaged
        );
        assert!(c.report.rms_averaged < 0.03);
        assert!(c.report.close_count <= f.report.close_count);
    }
}

/// The 3D counterpart, sized for the test suite (1000 of the case's steps): both models
/// stay stable and follow `rho g (z_s - z)` near the wall, the corrected one more closely
/// (over four initial lattices: 2.7% against 4.9% of `rho g R`, better on each;
/// `tools/model_spread.sh cases/hydrostatic_sphere.toml --steps 1000`).
#[test]
fn sphere_case_is_stable_and_the_corrected_model_beats_flat() {
    let mut rms = Vec::new();
    for model in ["flat", "corrected"] {
        let scene = Scene::load(
            Path::new("cases/hydrostatic_sphere.toml"),
            &[("wall.model".to_string(), model.to_string())],
        )
        .expect("case loads");
        let opts = RunOptions {
            steps: Some(1000),
            average_last: 100,
            ..RunOptions::default()
        };
        let res = run_dim::<3>(&scene, opts).expect("run completes");
        let (report, _) = hydrostatic_report(&res.simulation, res.averages());
        describe(
            &format!("sphere {model}"),
            &report,
            res.summary.median_speed,
        );
        assert_eq!(res.summary.escaped, 0, "{model}: particles left the wall");
        assert_eq!(res.summary.non_finite, 0, "{model}: non-finite fields");
        assert!(report.near_wall > 100);
        assert!(
            report.rms_averaged < 0.07,
            "3D {model} near-wall RMS {}",
            report.rms_averaged
        );
        rms.push(report.rms_averaged);
    }
    assert!(
        rms[1] < rms[0] && rms[1] < 0.05,
        "corrected {} vs flat {}",
        rms[1],
        rms[0]
    );
}

/// The free-surface fit on an exact hydrostatic field: the case's initial lattice with
/// `p = rho g (y_s - y)` for a surface half a spacing above the top particle, given as the
/// time averages. `(report, analytic y_s, l)`.
fn synthetic_report<const D: usize>(case: &str) -> (HydrostaticReport, f64, f64) {
    let scene = Scene::load(
        Path::new(case),
        &[("wall.model".to_string(), "flat".to_string())],
    )
    .expect("case loads");
    let setup = scene.build::<D>().expect("case builds");
    let sim = Simulation::new(setup.settings, setup.wall, None, setup.particles);
    let s = sim.settings();
    let (l, rho_g) = (s.spacing, s.density * s.gravity_norm());
    let height: Vec<f64> = sim.particles().position.iter().map(|x| x[D - 1]).collect();
    let ys = height.iter().cloned().fold(f64::NEG_INFINITY, f64::max) + 0.5 * l;
    let pressure: Vec<f64> = height.iter().map(|y| rho_g * (ys - y)).collect();
    let avg = Averages {
        pressure: &pressure,
        height: &height,
    };
    (hydrostatic_report(&sim, Some(avg)).0, ys, l)
}

/// Issue 12: the sphere (`r = 10 l`) has no bulk (farther than `re` from the wall and
/// deeper than `2 re`), and `y_s` used to stay at the top particle's height, half a
/// spacing low here (a near-wall error of `l / (2 H)`, 5% of `rho g H`, on an exact
/// field). The fit falls back to the relaxed set and finds `y_s`; the paper's circle keeps
/// the bulk fit.
#[test]
fn surface_fit_finds_the_surface_on_small_tanks() {
    for (case, fit, report) in [
        (
            "cases/hydrostatic_sphere.toml",
            SurfaceFit::Relaxed,
            synthetic_report::<3>("cases/hydrostatic_sphere.toml"),
        ),
        (
            "cases/hydrostatic_circle.toml",
            SurfaceFit::Bulk,
            synthetic_report::<2>("cases/hydrostatic_circle.toml"),
        ),
    ] {
        let (r, ys, l) = report;
        eprintln!(
            "{case}: fit {} over {} particles, y_s {:.5} (analytic {ys:.5}), near-wall RMS {:.2e}",
            r.surface_fit.as_str(),
            r.surface_fit_particles,
            r.surface_height,
            r.rms_averaged
        );
        assert_eq!(r.surface_fit, fit, "{case}");
        assert!(r.surface_fit_particles >= 10, "{case}");
        assert!(
            (r.surface_height - ys).abs() < 0.05 * l,
            "{case}: y_s {} against {ys}",
            r.surface_height
        );
        assert!(
            r.rms_averaged < 1e-3,
            "{case}: near-wall RMS {}",
            r.rms_averaged
        );
    }
}
