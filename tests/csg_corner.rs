//! The CSG sharp-corner case of issue 3, `cases/wedge_tank.toml`: a 90-degree V (two
//! half-spaces) limited by two vertical half-spaces, filled to a depth of 0.25 m, against
//! its reference `rho g (y_s - y)`. Both wall models must settle and follow the analytic
//! line near the wall and near the apex; the corrected model's `C` must see the second
//! wall inside the concave corner (`C > 1`), close to a lattice reference. Run in release
//! mode (`cargo test --release --test csg_corner`: two runs of each case's full length,
//! about 35 s in all on two cores).
//!
//! The 60-degree variant (`cases/wedge_tank_60.toml`) is the last test.
//!
//! Measured over four initial lattices before the corners' `C_m` came from the continuum
//! (`tools/model_spread.sh cases/wedge_tank.toml --average-last 150`, fractions of
//! `rho g H`; see docs/method.md):
//!
//! | model | near-wall RMS | within 2 re of the apex | mean C there |
//! |---|---|---|---|
//! | flat | 2.19 (2.00-2.46) | 2.61 (2.51-2.67) | 1 |
//! | corrected | 2.47 (2.36-2.63) | 2.79 (2.21-3.26) | 1.11 (1.105-1.113) |
//!
//! The corrected model was *not* better then; the bounds below were set on figures taken
//! against the particles' final heights (corrected 2.97 / 3.88), 0.4 points (whole wall)
//! and 0.8 points (apex) over that worst lattice. With the continuum at corners it is
//! better than the flat one on every corner case
//! (`corrected_model_beats_the_flat_one_in_corners`). Dropping the
//! mirrored gradient wall term (`wall.gradient = "push"`) raises the near-wall RMS to
//! 13.7% and the apex's to 16%; the mirrored Laplacian term is within noise on this tank
//! (`wall.laplacian = "none"`: 2.2% flat, 3.0% corrected), so these bounds do not see it.

use imps::analysis::{hydrostatic_report, HydrostaticReport};
use imps::boundary::continuum::ContinuumSums;
use imps::boundary::FlatWallTable;
use imps::geometry::{ImplicitField, Vector};
use imps::kernel::weight;
use imps::run::{build_simulation, run_dim, RunOptions};
use imps::scene::Scene;
use std::f64::consts::FRAC_1_SQRT_2;
use std::path::Path;

const CASE: &str = "cases/wedge_tank.toml";
const L: f64 = 0.01;
const RE: f64 = 3.1 * L;

fn scene(model: &str) -> Scene {
    scene_of(CASE, model)
}

fn scene_of(case: &str, model: &str) -> Scene {
    Scene::load(
        Path::new(case),
        &[("wall.model".to_string(), model.to_string())],
    )
    .expect("case loads")
}

struct Outcome {
    report: HydrostaticReport,
    escaped: usize,
    non_finite: usize,
    median_speed: f64,
}

fn run(model: &str) -> Outcome {
    run_case(CASE, model, 150)
}

fn run_case(case: &str, model: &str, average_last: usize) -> Outcome {
    let opts = RunOptions {
        average_last,
        ..RunOptions::default()
    };
    let res = run_dim::<2>(&scene_of(case, model), opts).expect("run completes");
    let (report, _) = hydrostatic_report(&res.simulation, res.averages());
    eprintln!(
        "{case} {model}: near-wall RMS {:.2}% ({}), apex RMS {:.2}% ({}) at {:?}, C there {:.3}, median speed {:.4} m/s",
        100.0 * report.rms_averaged,
        report.near_wall,
        100.0 * report.rms_bottom,
        report.bottom_count,
        report.bottom_point,
        report.correction_bottom,
        res.summary.median_speed
    );
    Outcome {
        report,
        escaped: res.summary.escaped,
        non_finite: res.summary.non_finite,
        median_speed: res.summary.median_speed,
    }
}

#[test]
fn wedge_tank_both_models_settle_and_follow_the_analytic_line() {
    for model in ["flat", "corrected"] {
        let o = run(model);
        let r = &o.report;
        assert_eq!(o.escaped, 0, "{model}: particles left the tank");
        assert_eq!(o.non_finite, 0, "{model}: non-finite fields");
        // At rest relative to sqrt(2 g H) = 2.2 m/s: measured median speeds 0.028 (flat)
        // and 0.042 m/s (corrected), the residual jitter; a collapse or a flow is far above.
        let v_ref = (2.0 * 9.81 * r.depth).sqrt();
        assert!(
            o.median_speed < 0.025 * v_ref,
            "{model}: not at rest, median speed {} m/s",
            o.median_speed
        );
        assert!(
            (r.depth - 0.24).abs() < 0.02,
            "{model}: depth {} m",
            r.depth
        );
        assert!(r.near_wall > 100, "{model}: {} near-wall", r.near_wall);
        assert!(
            r.rms_averaged < 0.035,
            "{model}: near-wall RMS {:.2}% of rho g H",
            100.0 * r.rms_averaged
        );
        // The lowest wall point found by the report is the apex (within about l).
        let b = &r.bottom_point;
        assert!(
            b.len() == 2 && b[0].hypot(b[1]) < 1.5 * L,
            "{model}: bottom point {b:?}"
        );
        assert!(
            r.bottom_count >= 15,
            "{model}: {} at the apex",
            r.bottom_count
        );
        assert!(
            r.rms_bottom < 0.05,
            "{model}: RMS within 2 re of the apex {:.2}%",
            100.0 * r.rms_bottom
        );
        if model == "corrected" {
            // Inside the concave corner the wall is closer than the nearest plane alone
            // says: C > 1 (measured 1.105-1.113 on average over the apex particles).
            assert!(
                r.correction_bottom > 1.05,
                "C at the apex {}",
                r.correction_bottom
            );
        } else {
            assert_eq!(r.correction_bottom, 1.0);
        }
    }
}

/// Wall density of a 90-degree corner at the origin on a lattice reference: a square
/// lattice of spacing `l` aligned with both walls, with rows on the walls through the apex,
/// filling the solid (`i <= 0` or `j <= 0` in the walls' frame). Far from the apex it is
/// the flat table's lattice.
fn corner_lattice_density(x: &Vector<2>) -> f64 {
    let t1 = Vector::<2>::new(FRAC_1_SQRT_2, FRAC_1_SQRT_2);
    let t2 = Vector::<2>::new(-FRAC_1_SQRT_2, FRAC_1_SQRT_2);
    let k = (RE / L).ceil() as i64 + 1;
    let (u, v) = (x.dot(&t1) / L, x.dot(&t2) / L);
    let mut sum = 0.0;
    for i in (u.floor() as i64 - k)..=(u.ceil() as i64 + k) {
        for j in (v.floor() as i64 - k)..=(v.ceil() as i64 + k) {
            if i > 0 && j > 0 {
                continue;
            }
            let r = (t1 * (i as f64 * L) + t2 * (j as f64 * L) - x).norm();
            if r > 0.0 {
                sum += weight(r, RE);
            }
        }
    }
    sum
}

/// The correction `C = n_w / W(d_1)` a particle at `x` gets from the grid: near a corner
/// the grid holds `K = Z / sum_k W(d_k)` over the corner's surfaces within `re`
/// (`CorrectionGrid`), so `C = K sum_k W(d_k) / W(d_1)`.
fn particle_c(
    grid: &imps::boundary::CorrectionGrid<2>,
    wall: &impl ImplicitField<2>,
    x: &Vector<2>,
) -> f64 {
    let table = FlatWallTable::new::<2>(L, RE, 0.2 * L);
    let (d1, n) = wall.distance_normal(x);
    let w1 = table.density(d1);
    let mut near = imps::geometry::Surfaces::new();
    let total = if wall.corner_surfaces(x, RE, &mut near) {
        near.others(&n).fold(w1, |t, (d, _)| t + table.density(d))
    } else {
        w1
    };
    grid.eval(x) * total / w1
}

#[test]
fn correction_grid_sees_both_walls_in_the_apex() {
    let (sim, _) = build_simulation::<2>(&scene("corrected")).expect("case builds");
    let wall = sim.wall();
    // With `min` of half-spaces, |f| / |grad f| is the exact distance to the nearest plane
    // (the foot of which lies on the wall: every corner is concave from the fluid).
    for i in 0..40 {
        for j in 0..30 {
            let x = Vector::<2>::new(-0.195 + 0.01 * i as f64, 0.005 + 0.01 * j as f64);
            let exact = ((x[1] - x[0]) * FRAC_1_SQRT_2)
                .min((x[1] + x[0]) * FRAC_1_SQRT_2)
                .min(0.2 - x[0].abs());
            if exact > 0.0 {
                let (d, _) = wall.distance_normal(&x);
                assert!((d - exact).abs() < 1e-12, "{x:?}: {d} vs {exact}");
            }
        }
    }
    let grid = sim.correction().expect("corrected model has a grid");
    let table = FlatWallTable::new::<2>(L, RE, 0.2 * L);
    // On the bisector, at distance d from both walls: the second wall is as close as the
    // first. Measured C: 1.76, 1.65, 1.58, 1.60 at d = 0.75, 1, 1.5, 2 l; the lattice
    // reference gives 1.70 at d = l. (Before the surface relaxation let the two faces
    // repel each other, surface dummies piled up on the apex and C at d = l was 2.29.)
    for (dl, lo) in [(0.75, 1.4), (1.0, 1.4), (1.5, 1.4), (2.0, 1.3)] {
        let x = Vector::<2>::new(0.0, dl * L / FRAC_1_SQRT_2);
        let c = particle_c(grid, wall, &x);
        assert!(c > lo && c < 2.1, "C = {c} on the bisector at d = {dl} l");
    }
    let x = Vector::<2>::new(0.0, L / FRAC_1_SQRT_2);
    let c_ref = corner_lattice_density(&x) / table.mean_density(L);
    let c = particle_c(grid, wall, &x);
    assert!(
        (c / c_ref - 1.0).abs() < 0.06,
        "C = {c} at d = l on the bisector, lattice reference {c_ref}"
    );
    // Along the slope, away from the corners (6 to 14 l from the apex), the wall is flat:
    // C = 1 (measured mean 1.000, points within 0.01).
    let along = Vector::<2>::new(FRAC_1_SQRT_2, FRAC_1_SQRT_2);
    let inward = Vector::<2>::new(-FRAC_1_SQRT_2, FRAC_1_SQRT_2);
    for dl in [0.75, 1.0, 1.5, 2.0] {
        let cs: Vec<f64> = (0..17)
            .map(|k| grid.eval(&(along * ((6.0 + 0.5 * k as f64) * L) + inward * (dl * L))))
            .collect();
        let mean = cs.iter().sum::<f64>() / cs.len() as f64;
        let worst = cs.iter().map(|c| (c - 1.0).abs()).fold(0.0, f64::max);
        assert!(
            (mean - 1.0).abs() < 0.01 && worst < 0.03,
            "slope at d = {dl} l: mean C {mean}, worst |C - 1| {worst}"
        );
    }
}

/// The 60-degree variant (`cases/wedge_tank_60.toml`, `dt = 0.001`). Before the corner
/// terms (docs/method.md "Corners") the flat model diverged from the apex on every initial
/// lattice tried, the corrected one stayed stable (near-wall RMS 6.2-7.6%). With them
/// both are stable (default lattice: flat 3.17%, apex 3.74%; corrected 5.63%, apex
/// 10.8%, C there 1.15). Asserted: both models stable and bounded.
#[test]
fn sixty_degree_wedge_both_models_stay_stable() {
    let case = "cases/wedge_tank_60.toml";
    let c = run_case(case, "corrected", 300);
    let r = &c.report;
    assert_eq!(c.escaped, 0, "corrected: particles left the tank");
    assert_eq!(c.non_finite, 0, "corrected: non-finite fields");
    let v_ref = (2.0 * 9.81 * r.depth).sqrt();
    assert!(
        (r.depth - 0.24).abs() < 0.02,
        "corrected: depth {} m",
        r.depth
    );
    // Measured median speed 0.073 m/s (0.034 sqrt(2 g H)).
    assert!(
        c.median_speed < 0.05 * v_ref,
        "corrected: median speed {} m/s",
        c.median_speed
    );
    assert!(r.near_wall > 50 && r.bottom_count >= 10);
    assert!(
        r.rms_averaged < 0.10 && r.rms_bottom < 0.17,
        "corrected: near-wall RMS {:.2}%, apex {:.2}%",
        100.0 * r.rms_averaged,
        100.0 * r.rms_bottom
    );
    assert!(
        r.correction_bottom > 1.05,
        "C at the apex {}",
        r.correction_bottom
    );
    // The flat model, once unstable here, now settles too.
    let f = run_case(case, "flat", 300);
    assert_eq!(f.escaped + f.non_finite, 0, "flat: escaped or non-finite");
    assert!(
        f.median_speed < 0.05 * v_ref,
        "flat: median speed {} m/s",
        f.median_speed
    );
    assert!(
        f.report.rms_averaged < 0.06,
        "flat: near-wall RMS {:.2}%",
        100.0 * f.report.rms_averaged
    );
}

/// The wedge tank's four planes `(point, unit normal into the fluid)`.
fn wedge_planes() -> [(Vector<2>, Vector<2>); 4] {
    let r = FRAC_1_SQRT_2;
    [
        (Vector::<2>::zeros(), Vector::<2>::new(-r, r)),
        (Vector::<2>::zeros(), Vector::<2>::new(r, r)),
        (Vector::<2>::new(-0.2, 0.0), Vector::<2>::new(1.0, 0.0)),
        (Vector::<2>::new(0.2, 0.0), Vector::<2>::new(-1.0, 0.0)),
    ]
}

/// `C` of the cell-picture solid (docs/method.md "Corners") at `x`, `s` from the nearest
/// plane along `n`, by a Cartesian quadrature of spacing `l / 50`, independent of the
/// solver's ray integration: the solid is everything within `l / 2` in front of the
/// wall or behind it, and fluid space from which no step of `l / 2` (360 directions)
/// gets `l` from the wall; the reference is the same sum behind a flat wall.
fn cell_picture_c(x: &Vector<2>, n: &Vector<2>, s: f64) -> f64 {
    let planes = wedge_planes();
    let dist = |y: &Vector<2>| {
        planes
            .iter()
            .map(|(p, m)| (y - p).dot(m))
            .fold(f64::INFINITY, f64::min)
    };
    let solid = |y: &Vector<2>| {
        let d = dist(y);
        if d < 0.5 * L {
            return true;
        }
        if d >= L {
            return false;
        }
        !(0..360).any(|a| {
            let t = (a as f64).to_radians();
            dist(&(y + Vector::<2>::new(t.cos(), t.sin()) * (0.5 * L))) >= L
        })
    };
    let h = L / 50.0;
    let k = (RE / h).ceil() as i64;
    let (mut z, mut w) = (0.0, 0.0);
    for i in -k..=k {
        for j in -k..=k {
            let e = Vector::<2>::new(i as f64 * h, j as f64 * h);
            let r = e.norm();
            if r == 0.0 || r >= RE {
                continue;
            }
            let y = x + e;
            if solid(&y) {
                z += weight(r, RE);
            }
            if e.dot(n) < -(s - 0.5 * L) {
                w += weight(r, RE);
            }
        }
    }
    z / w
}

/// Nodes near a corner take `C` from the continuum integral over the cell-picture solid
/// (`wall.correction.corners = "continuum"`, the default), nodes near a lone plane take
/// exactly 1. Before, every node took the dummies' sum averaged over a window along the
/// wall, which blurred a corner's peak: in the 135-degree corner, one spacing from both
/// walls, 1.14 against 1.40 for the solid `f <= 0` (1.31 here for the cell picture), and
/// the particle there was taken for free surface (-12% of `rho g H`).
#[test]
fn corner_nodes_take_the_continuum_integral() {
    let (sim, _) = build_simulation::<2>(&scene("corrected")).expect("case builds");
    let grid = sim.correction().expect("corrected model has a grid");
    let wall = sim.wall();
    let distance = |y: &Vector<2>| wall.distance_normal(y);
    let continuum = ContinuumSums::<2>::new(RE, L);
    let r = FRAC_1_SQRT_2;
    // One spacing from the slope y = x and from the side x = 0.2; on the apex's bisector.
    let pocket = Vector::<2>::new(0.2 - L, 0.2 - L + L / r);
    let apex = Vector::<2>::new(0.0, L / r);
    let cases = [
        ("135-degree corner", pocket, Vector::<2>::new(-1.0, 0.0)),
        ("apex", apex, Vector::<2>::new(r, r)),
    ];
    let mut reference = Vec::new();
    for (name, x, n) in cases {
        let want = cell_picture_c(&x, &n, L);
        let direct = continuum.ratios(wall, &distance, &x, L, &n).density;
        assert!(
            (direct / want - 1.0).abs() < 0.015,
            "{name}: continuum C = {direct}, cell-picture reference {want}"
        );
        // The grid (spacing l / 2) holds `K = Z / sum_k W(d_k)` near a corner, smooth
        // across the bisector: 1.371 against 1.375 in the 135-degree corner. A grid of
        // `C = Z / W(d_1)` itself, which has a kink there, gave 1.297.
        let got = particle_c(grid, wall, &x);
        eprintln!("{name}: grid C {got}, continuum {direct}, cell-picture reference {want}");
        assert!(
            (got / want - 1.0).abs() < 0.03,
            "{name}: grid C = {got}, cell-picture reference {want}"
        );
        reference.push(want);
    }
    // The lattice's own value on the apex's bisector (`corner_lattice_density`): measured
    // 1.732 against 1.696 (the solid `f <= 0` gives 1.83).
    let table = FlatWallTable::new::<2>(L, RE, 0.2 * L);
    let lattice = corner_lattice_density(&apex) / table.mean_density(L);
    assert!(
        (reference[1] / lattice - 1.0).abs() < 0.03,
        "apex: cell picture {} against the lattice's {lattice}",
        reference[1]
    );
    // Along the slopes, away from the corners: exactly one.
    let along = Vector::<2>::new(r, r);
    let inward = Vector::<2>::new(-r, r);
    for k in 0..17 {
        let x = along * ((8.0 + 0.5 * k as f64) * L) + inward * L;
        assert_eq!(grid.eval(&x), 1.0, "slope at {x:?}");
    }
    // The dummies' windowed sum misses the corner's peak.
    let sc = Scene::load(
        Path::new(CASE),
        &[("wall.correction.corners".to_string(), "dummies".to_string())],
    )
    .expect("case loads");
    let (sim, _) = build_simulation::<2>(&sc).expect("case builds");
    let c = particle_c(sim.correction().unwrap(), sim.wall(), &pocket);
    assert!(
        c < 0.92 * reference[0],
        "dummies: C = {c} in the 135-degree corner, reference {}",
        reference[0]
    );
}

/// Issue 13's corner accuracy, with `C_m` from the continuum at corners (the default):
/// on the 30-degree wedge the corrected model is below 3% of `rho g H` and more accurate
/// than the flat one; on the 60-degree wedge and the box it is within the flat model's
/// spread (bounds only; the 90-degree wedge is the next test). Measured over four initial
/// lattices (docs/method.md "Corners"), near-wall RMS, corrected against flat: 30 degrees
/// 1.84-2.11% against 3.62-4.15%, 60 degrees 2.71-3.08% against 2.91-3.04%, the box
/// 0.78-0.86% against 0.77-0.94%. Here the default lattice, time-averaged over the last
/// 3000 steps (1500 for the box; the 30-degree wedge, which never quite comes to rest: the
/// last 10000 of 15000). With the dummies at corners (`wall.correction.corners =
/// "dummies"`) the corrected model was worse than the flat one on each of these (on the
/// 30-degree wedge 4.72% against 3.89%, the last 3000 steps).
#[test]
fn corner_accuracy_of_the_corrected_model() {
    for (case, average, bound, ranked) in [
        ("cases/wedge_tank_30.toml", 10000, 0.03, true),
        ("cases/wedge_tank_60.toml", 3000, 0.032, false),
        ("cases/box_tank.toml", 1500, 0.0095, false),
    ] {
        let c = run_case(case, "corrected", average);
        assert_eq!(c.escaped + c.non_finite, 0, "{case}: escaped or non-finite");
        let rc = c.report.rms_averaged;
        assert!(
            rc < bound,
            "{case}: corrected near-wall RMS {:.2}% (bound {:.1}%)",
            100.0 * rc,
            100.0 * bound
        );
        if ranked {
            let rf = run_case(case, "flat", average).report.rms_averaged;
            assert!(
                rc < rf,
                "{case}: near-wall RMS corrected {:.2}%, flat {:.2}%",
                100.0 * rc,
                100.0 * rf
            );
        }
    }
}

/// The 90-degree wedge over the four initial lattices of `tools/model_spread.sh`: the
/// corrected model's mean near-wall RMS is below the flat model's. Measured (the last
/// 3000 steps averaged): corrected 0.93 / 0.96 / 0.81 / 1.16%, mean 0.97%; flat 1.17 /
/// 1.14 / 1.02 / 1.09%, mean 1.10% (lattice by lattice the last is 0.07 points above).
/// With the dummies at corners: 1.73-2.26%; with the continuum but a grid of `C` instead
/// of `K` (docs/method.md "Corners"): 1.00-1.25%, mean 1.12%.
#[test]
fn ninety_degree_wedge_corrected_below_flat_over_four_lattices() {
    let mean = |model: &str| {
        let lattices = ["0.5, 0.5", "0.3, 0.5", "0.7, 0.5", "0.5, 0.3"];
        let sum: f64 = lattices
            .iter()
            .map(|off| {
                let sc = Scene::load(
                    Path::new(CASE),
                    &[
                        ("wall.model".to_string(), model.to_string()),
                        ("fluid.lattice_offset".to_string(), format!("[{off}]")),
                    ],
                )
                .expect("case loads");
                let opts = RunOptions {
                    average_last: 3000,
                    ..RunOptions::default()
                };
                let res = run_dim::<2>(&sc, opts).expect("run completes");
                assert_eq!(
                    res.summary.escaped + res.summary.non_finite,
                    0,
                    "{model} [{off}]"
                );
                let (report, _) = hydrostatic_report(&res.simulation, res.averages());
                eprintln!(
                    "{model} [{off}]: near-wall RMS {:.2}%",
                    100.0 * report.rms_averaged
                );
                report.rms_averaged
            })
            .sum();
        sum / lattices.len() as f64
    };
    let (c, f) = (mean("corrected"), mean("flat"));
    assert!(
        c < f,
        "mean near-wall RMS over four lattices: corrected {:.3}%, flat {:.3}%",
        100.0 * c,
        100.0 * f
    );
}
