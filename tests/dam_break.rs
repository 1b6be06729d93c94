//! The dam-break cases (collapse of a water column, Koshizuka & Oka 1996 geometry): the
//! surge front `Z/L` against `T = t sqrt(2 g / L)` compared with the experiments of Martin &
//! Moyce (1952, a = 2.25 in) and Koshizuka et al. (1995), and with the original MPS
//! computation of Koshizuka & Oka (1996). The data are read from `data/dambreak/` in the
//! repository. Run in release mode (`cargo test --release --test dam_break`).
//!
//! What the bounds catch (measured on the 2D case by re-timing its own front curve, as a
//! solver whose gravity is off by a factor would give it): a front that does not move has an
//! RMS error of 1.45 against Martin & Moyce and 1.08 against Koshizuka et al.; gravity 20%
//! too strong gives 0.51 and 0.51. Gravity too weak brings the front closer to the
//! experiments (which lag every computation, see below), so the RMS bound alone cannot
//! catch it: the lead of the simulation over the experiments and the RMS against the
//! original MPS computation do (gravity 20% too weak: RMS 0.10 against Martin & Moyce but a
//! lead of only 0.06, and RMS 0.21 against Koshizuka & Oka; half the gravity: lead -0.5).
//!
//! Every computation, MPS and VOF alike, runs ahead of the experiments, mostly by a time
//! offset (the experiments' gate or membrane takes time to clear the column): after the best
//! time shift the RMS error drops from about 0.3 to 0.04-0.1 of L.

use imps::analysis::dam_break::{
    compare, default_data_dir, front_position, interpolate, load_datasets, run_dam_break,
    DamBreakRun, DataKind, Dataset, FrontSample, FrontSettings,
};
use imps::geometry::Vector;
use imps::run::RunOptions;
use imps::scene::Scene;
use std::path::{Path, PathBuf};
#[cfg(feature = "cli")]
use std::process::Command;

fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("data/dambreak")
}

fn datasets() -> Vec<Dataset> {
    load_datasets(&data_dir()).expect("the data files in data/dambreak/ load")
}

fn run(case: &str, sets: &[(&str, &str)]) -> DamBreakRun {
    let sets: Vec<(String, String)> = sets
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    let scene = Scene::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join(case), &sets)
        .expect("case file loads");
    run_dam_break(&scene, RunOptions::default(), &datasets()).expect("run completes")
}

/// Bounds on the errors of `Z/L`.
struct Bounds {
    /// RMS against Martin & Moyce (2.25 in) and Koshizuka et al. (1995).
    rms_mm: f64,
    rms_k95: f64,
    /// RMS against them after the best time shift.
    shifted_mm: f64,
    shifted_k95: f64,
    /// RMS against Koshizuka & Oka's MPS computation.
    rms_mps: f64,
}

fn check(label: &str, run: &DamBreakRun, b: &Bounds) {
    let r = &run.report;
    for c in &r.comparisons {
        eprintln!(
            "{label}: vs {}: {} points, RMS {:.3}, max {:.3}, mean {:+.3}, lead T {:+.3} (RMS after shift {:.3})",
            c.dataset, c.points, c.rms, c.max_abs, c.mean, c.lead_t, c.rms_after_shift
        );
    }
    eprintln!(
        "{label}: {} particles, wall hit at T = {:?}, {:.1} s, {:.2} us/particle-step",
        r.particles, r.wall_hit_t, r.summary.wall_seconds, r.summary.us_per_particle_step
    );
    assert_eq!(r.summary.escaped, 0, "{label}: particles left the tank");
    assert_eq!(r.summary.non_finite, 0, "{label}: non-finite fields");
    assert_eq!(
        r.summary.ppe_unconverged_steps, 0,
        "{label}: PPE did not converge"
    );
    // The column is released from rest at Z = L.
    let first = run.curve.first().expect("a front curve");
    assert!(first.big_t == 0.0 && (first.z_over_l - 1.0).abs() < 1e-9);
    // The front reaches the far wall (Z/L = 4) at T = 2.93 (2D) and 3.02 (3D);
    // Koshizuka & Oka's MPS at T = 2.95.
    let hit = r.wall_hit_t.expect("the front reaches the far wall");
    assert!((2.7..3.2).contains(&hit), "{label}: wall hit at T = {hit}");
    for (name, rms, shifted, min_points) in [
        ("martin_moyce_1952_225", b.rms_mm, b.shifted_mm, 12),
        ("koshizuka_etal_1995", b.rms_k95, b.shifted_k95, 8),
    ] {
        let c = r.against(name).expect("compared");
        assert!(
            c.points >= min_points,
            "{label} vs {name}: {} points",
            c.points
        );
        assert!(c.rms < rms, "{label} vs {name}: RMS {:.3} >= {rms}", c.rms);
        assert!(
            c.rms_after_shift < shifted,
            "{label} vs {name}: RMS after a time shift {:.3} >= {shifted}",
            c.rms_after_shift
        );
        // Ahead of the experiments by a time offset of the order of their gate opening.
        assert!(
            (0.1..0.4).contains(&c.lead_t) && c.mean > 0.0,
            "{label} vs {name}: lead T {:.3}, mean {:.3}",
            c.lead_t,
            c.mean
        );
    }
    let mps = r.against("koshizuka_oka_1996").expect("compared");
    assert!(
        mps.points > 50 && mps.rms < b.rms_mps,
        "{label} vs Koshizuka & Oka 1996: RMS {:.3} over {} points",
        mps.rms,
        mps.points
    );
}

/// The 2D case, l = L/40 (3200 particles, 1500 steps), with both wall models. Measured
/// (flat / corrected): RMS against Martin & Moyce 0.285 / 0.265, against Koshizuka et al.
/// 0.308 / 0.292; lead 0.24 / 0.225 and 0.295 / 0.285, RMS after that shift 0.039 / 0.047
/// and 0.108 / 0.101; RMS against Koshizuka & Oka's MPS 0.018 / 0.022. The bounds leave
/// about 0.05 (one sixth) over the measured RMS, well under the 0.5 of a 20% error in g.
#[test]
fn dam_break_2d_front_follows_the_experiments() {
    let bounds = Bounds {
        rms_mm: 0.34,
        rms_k95: 0.36,
        shifted_mm: 0.08,
        shifted_k95: 0.15,
        rms_mps: 0.06,
    };
    for model in ["flat", "corrected"] {
        let r = run("cases/dam_break_2d.toml", &[("wall.model", model)]);
        assert_eq!(r.report.wall_model, model);
        check(&format!("2D {model}"), &r, &bounds);
    }
}

/// The 3D case, l = L/20 in a channel L/2 wide (7200 particles, 750 steps, corrected
/// model). Measured: RMS against Martin & Moyce 0.209, against Koshizuka et al. 0.242 (lead
/// 0.175 and 0.25, RMS after the shift 0.070 and 0.075), against Koshizuka & Oka's MPS
/// 0.087: a little behind the 2D front (the 2D case at the same l = L/20 is 0.04 behind
/// Koshizuka & Oka, the 3D one 0.02 behind that).
#[test]
fn dam_break_3d_front_follows_the_experiments() {
    let r = run("cases/dam_break_3d.toml", &[]);
    check(
        "3D",
        &r,
        &Bounds {
            rms_mm: 0.28,
            rms_k95: 0.32,
            shifted_mm: 0.10,
            shifted_k95: 0.15,
            rms_mps: 0.14,
        },
    );
}

fn settings(l: f64) -> FrontSettings {
    FrontSettings {
        origin: 0.0,
        far_wall: 4.0,
        floor: 0.0,
        width: 1.0,
        spacing: l,
        band: 3.5 * l,
        neighbour_radius: 2.0 * l,
        min_neighbours: 2,
        wall_hit_margin: 1.5 * l,
        gravity: 9.81,
    }
}

/// The front is the leading particle of the connected surge near the floor: a lone particle
/// or a pair splashed ahead, and particles high above the floor, do not count.
#[test]
fn front_ignores_splashed_and_lifted_particles() {
    let l = 0.1;
    let mut p: Vec<Vector<2>> = Vec::new();
    for i in 1..=10 {
        for j in 1..=3 {
            p.push(Vector::<2>::new(i as f64 * l, j as f64 * l));
        }
    }
    let s = settings(l);
    assert!((front_position(&p, &s).unwrap() - 1.0).abs() < 1e-12);
    // A lone droplet and a pair ahead, near the floor.
    p.push(Vector::<2>::new(2.0, l));
    p.push(Vector::<2>::new(3.0, l));
    p.push(Vector::<2>::new(3.0 + l, l));
    // A connected blob ahead but high above the floor.
    for k in 0..4 {
        p.push(Vector::<2>::new(2.5 + 0.5 * l * k as f64, 1.0));
    }
    assert!((front_position(&p, &s).unwrap() - 1.0).abs() < 1e-12);
    // Three particles together near the floor are a surge.
    p.push(Vector::<2>::new(3.0 + 0.5 * l, 1.5 * l));
    assert!((front_position(&p, &s).unwrap() - (3.0 + l)).abs() < 1e-12);
}

/// The comparison's RMS, max, mean and time shift on a curve with a known offset.
#[test]
fn comparison_of_a_shifted_curve() {
    let curve: Vec<FrontSample> = (0..=300)
        .map(|k| {
            let t = k as f64 * 0.01;
            FrontSample {
                step: k,
                t,
                big_t: t,
                front: 1.0 + t,
                z_over_l: 1.0 + t,
            }
        })
        .collect();
    assert_eq!(interpolate(&curve, -1.0), Some(1.0));
    assert!((interpolate(&curve, 1.234).unwrap() - 2.234).abs() < 1e-12);
    assert_eq!(interpolate(&curve, 3.5), None);
    // The data lag the curve by 0.2 in T: Z/L = 1 + (T - 0.2).
    let data = Dataset {
        name: "lagging".into(),
        label: "lagging".into(),
        kind: DataKind::Experiment,
        points: (0..10)
            .map(|k| {
                let t = 0.5 + 0.25 * k as f64;
                [t, 0.8 + t]
            })
            .collect(),
    };
    let c = compare(&curve, &data, 2.5);
    assert_eq!(c.points, 9, "points up to T = 2.5 only");
    assert!((c.rms - 0.2).abs() < 1e-9 && (c.max_abs - 0.2).abs() < 1e-9);
    assert!((c.mean - 0.2).abs() < 1e-9);
    assert!((c.lead_t - 0.2).abs() < 1e-9 && c.rms_after_shift < 1e-9);
}

/// The library's default data directory is the repository's, and every file parses.
#[test]
fn data_files_load_from_the_repository() {
    assert_eq!(default_data_dir(), data_dir());
    let files = datasets();
    assert_eq!(files.len(), 5);
    let rows: Vec<usize> = files.iter().map(|d| d.points.len()).collect();
    assert_eq!(rows, [14, 6, 9, 70, 67]);
    let mm = &files[0];
    assert_eq!(mm.name, "martin_moyce_1952_225");
    assert_eq!(mm.points[0], [0.4102792213051577, 1.108973906772953]);
    assert!(load_datasets(Path::new("no/such/dir")).is_err());
}

/// `imps dam-break` writes `front.csv`, `report.json` and `front.png` and prints the
/// report.
#[test]
#[cfg(feature = "cli")]
fn cli_dam_break_writes_its_files() {
    let out = std::env::temp_dir().join(format!("imps-dam-break-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let o = Command::new(env!("CARGO_BIN_EXE_imps"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args([
            "dam-break",
            "cases/dam_break_2d.toml",
            "--steps",
            "20",
            "--set",
            "wall.model=flat",
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .expect("imps runs");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let printed: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON report");
    let csv = std::fs::read_to_string(out.join("front.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("t,T,front,Z_over_L"));
    assert_eq!(lines.count(), 21, "the initial state and 20 steps");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["comparisons"], printed["comparisons"]);
    assert_eq!(report["comparisons"].as_array().unwrap().len(), 5);
    assert_eq!(report["summary"]["steps"], 20);
    let png = std::fs::read(out.join("front.png")).unwrap();
    assert!(png.starts_with(b"\x89PNG"));
}

/// A missing data directory is an error before anything runs (exit status 2).
#[test]
#[cfg(feature = "cli")]
fn cli_dam_break_rejects_a_missing_data_dir() {
    let o = Command::new(env!("CARGO_BIN_EXE_imps"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args([
            "dam-break",
            "cases/dam_break_2d.toml",
            "--steps",
            "1",
            "--data",
            "no/such/dir",
        ])
        .output()
        .expect("imps runs");
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("martin_moyce_1952_225.csv"));
}
