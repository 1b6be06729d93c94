//! The command-line contract: `imps run CASE [--steps N] [--set KEY=VALUE]... [--out DIR]
//! [--average-last K]`, the files it writes, and one-line errors for bad case files.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn imps(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_imps"))
        .args(args)
        .output()
        .expect("imps runs")
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("imps-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn read_json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

#[test]
fn run_writes_final_csv_and_summary() {
    let out = tmp("run");
    let o = imps(&[
        "run",
        "cases/hydrostatic_circle_tight.toml",
        "--steps",
        "30",
        "--out",
        out.to_str().unwrap(),
        "--average-last",
        "5",
        "--set",
        "wall.model=flat",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let csv = std::fs::read_to_string(out.join("final.csv")).unwrap();
    let mut lines = csv.lines();
    // The contract columns first, then the averages and the id (appended, never reordered).
    assert_eq!(lines.next(), Some("x,y,vx,vy,p,n,p_avg,x_avg,y_avg,id"));
    let rows: Vec<&str> = lines.collect();
    let s = read_json(&out.join("summary.json"));
    assert_eq!(s["steps"], 30);
    assert_eq!(rows.len() as u64, s["particles"].as_u64().unwrap());
    assert!(rows.iter().all(|r| r.split(',').count() == 10));
    // Ids are the particles 0..n, each once; the averaged position is near the final one.
    let mut ids: Vec<u64> = rows
        .iter()
        .map(|r| r.rsplit(',').next().unwrap().parse().unwrap())
        .collect();
    ids.sort_unstable();
    assert!(ids.iter().enumerate().all(|(k, &i)| k as u64 == i));
    for r in &rows {
        let v: Vec<f64> = r.split(',').map(|c| c.parse().unwrap()).collect();
        assert!(
            (v[0] - v[7]).abs() < 0.01 && (v[1] - v[8]).abs() < 0.01,
            "{r}"
        );
    }
    for key in [
        "wall_seconds",
        "ppe_iterations_mean",
        "max_speed",
        "escaped",
        "non_finite",
    ] {
        assert!(s.get(key).is_some(), "summary.json lacks `{key}`");
    }
    assert_eq!(s["wall_model"], "flat");
    assert_eq!(s["escaped"], 0);
    assert_eq!(s["non_finite"], 0);
    let phases = s["seconds_per_phase"].as_object().unwrap();
    assert!(phases.contains_key("ppe_solve") && phases.contains_key("collision"));
    // The scene has no viscosity: its phase did not run.
    assert!(!phases.contains_key("viscosity"));
    assert!(out.join("case.toml").exists());
}

#[test]
fn run_without_average_has_the_plain_columns() {
    let out = tmp("plain");
    let o = imps(&[
        "run",
        "cases/hydrostatic_circle_tight.toml",
        "--steps",
        "3",
        "--out",
        out.to_str().unwrap(),
        "-q",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let csv = std::fs::read_to_string(out.join("final.csv")).unwrap();
    assert_eq!(csv.lines().next(), Some("x,y,vx,vy,p,n,id"));
    assert_eq!(
        read_json(&out.join("summary.json"))["wall_model"],
        "corrected"
    );
}

/// The case files under `cases/` and `cases/bench/`.
fn case_files() -> Vec<std::path::PathBuf> {
    let mut files = Vec::new();
    for dir in ["cases", "cases/bench"] {
        for entry in std::fs::read_dir(dir).unwrap() {
            let p = entry.unwrap().path();
            if p.extension().is_some_and(|e| e == "toml") {
                files.push(p);
            }
        }
    }
    files
}

#[test]
fn every_case_passes_check() {
    for p in case_files() {
        let o = imps(&["check", p.to_str().unwrap()]);
        assert!(
            o.status.success(),
            "{}: {}",
            p.display(),
            String::from_utf8_lossy(&o.stderr)
        );
    }
}

/// A malformed case gets one line naming the file, line and key, and exit status 2.
fn expect_error(name: &str, from: &str, to: &str, needle: &str) {
    expect_error_in(
        "cases/hydrostatic_circle_tight.toml",
        name,
        from,
        to,
        needle,
    );
}

fn expect_error_in(case: &str, name: &str, from: &str, to: &str, needle: &str) {
    let base = std::fs::read_to_string(case).unwrap();
    assert!(
        base.contains(from),
        "{name}: test setup, `{from}` not in the base case"
    );
    let text = base.replacen(from, to, 1);
    let dir = tmp(name);
    let path = dir.join("case.toml");
    std::fs::write(&path, text).unwrap();
    // `imps run` refuses it with the same status before stepping.
    let o = imps(&["run", path.to_str().unwrap(), "-q", "--steps", "1"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "run, {name}: {err}");
    let o = imps(&["check", path.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{name}: {err}");
    let line = err.trim();
    assert_eq!(line.lines().count(), 1, "{name}: not one line: {err}");
    assert!(
        line.contains(needle),
        "{name}: `{line}` does not mention `{needle}`"
    );
    let has_line_number = line
        .split_once(".toml:")
        .and_then(|(_, rest)| rest.split(':').next())
        .is_some_and(|n| n.parse::<usize>().is_ok());
    assert!(has_line_number, "{name}: no line number in `{line}`");
}

#[test]
fn malformed_case_files_get_clear_errors() {
    expect_error(
        "unknown_key",
        "\ndt = 0.003\n",
        "\ndt = 0.003\nsteppes = 3\n",
        "steppes",
    );
    expect_error("wrong_type", "\ndt = 0.003\n", "\ndt = \"fast\"\n", "dt");
    expect_error("re_below_l", "\nre = 3.1\n", "\nre = 0.8\n", "numerics.re");
    expect_error(
        "negative_density",
        "density = 1000.0",
        "density = -1000.0",
        "physics.density",
    );
    expect_error(
        "empty_region",
        "regions = [{ type = \"half_space\", point = [0.0, 0.0], normal = [0.0, -1.0] }]",
        "regions = []",
        "fluid.regions",
    );
    expect_error(
        "region_outside_wall",
        "regions = [{ type = \"half_space\", point = [0.0, 0.0], normal = [0.0, -1.0] }]",
        "regions = [{ type = \"circle\", center = [1.0, 1.0], radius = 0.1 }]",
        "fluid.regions",
    );
    expect_error(
        "bad_expression",
        "f = \"radius^2 - x^2 - y^2\"",
        "f = \"radius^2 - x^2 -* y^2\"",
        "wall.shape",
    );
    expect_error(
        "unknown_parameter",
        "f = \"radius^2 - x^2 - y^2\"",
        "f = \"radus^2 - x^2 - y^2\"",
        "radus",
    );
    expect_error(
        "bad_model",
        "model = \"corrected\"",
        "model = \"curved\"",
        "curved",
    );
    expect_error(
        "collision_beyond_re",
        "\nre = 3.1\n",
        "\nre = 3.1\ncollision = { distance = 3.2 }\n",
        "numerics.collision.distance",
    );
    expect_error(
        "refresh_momentum_one",
        "[wall.correction]\n",
        "[wall.correction]\nrefresh_momentum = 1.0\n",
        "wall.correction.refresh_momentum",
    );
}

#[test]
fn malformed_schedules_get_clear_errors() {
    let case = "cases/piston_tank.toml";
    let e = |name, from, to, needle| expect_error_in(case, name, from, to, needle);
    e(
        "schedule_unknown_param",
        "param = \"piston\"",
        "param = \"pistn\"",
        "pistn",
    );
    e(
        "schedule_without_effect",
        ", \"moving_wall\"]",
        "]",
        "moving_wall",
    );
    e(
        "schedule_out_of_range",
        "to = 0.08",
        "to = 0.5",
        "outside its range",
    );
    e(
        "schedule_backwards_ramp",
        "end = 2.6",
        "end = 0.1",
        "must exceed",
    );
    e(
        "schedule_unknown_motion",
        "type = \"ramp\"",
        "type = \"jump\"",
        "jump",
    );
}

#[test]
fn bad_command_line_values_are_rejected() {
    let o = imps(&["run", "cases/hydrostatic_circle_tight.toml", "--steps", "0"]);
    assert_eq!(o.status.code(), Some(2));
    let o = imps(&[
        "run",
        "cases/hydrostatic_circle_tight.toml",
        "--set",
        "wall.model=sideways",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("sideways"));
    let o = imps(&["run", "cases/no_such_case.toml"]);
    assert_eq!(o.status.code(), Some(2));
}

/// The same scene with and without viscosity: the viscosity phase costs time in one and is
/// absent from the other (a disabled effect's code does not run).
#[test]
fn viscosity_phase_runs_only_when_asked_for() {
    let with = tmp("visc_on");
    let o = imps(&[
        "run",
        "cases/hydrostatic_circle_tight.toml",
        "--steps",
        "20",
        "-q",
        "--out",
        with.to_str().unwrap(),
        "--set",
        "effects=[\"gravity\", \"viscosity\", \"collision\", \"compressibility\"]",
        "--set",
        "physics.viscosity=1e-6",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = read_json(&with.join("summary.json"));
    assert!(s["seconds_per_phase"]["viscosity"].as_f64().unwrap() > 0.0);
    assert!(s["effects"]
        .as_array()
        .unwrap()
        .iter()
        .any(|e| e == "viscosity"));
    let without = tmp("visc_off");
    let o = imps(&[
        "run",
        "cases/hydrostatic_circle_tight.toml",
        "--steps",
        "20",
        "-q",
        "--out",
        without.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    let s = read_json(&without.join("summary.json"));
    assert!(s["seconds_per_phase"].get("viscosity").is_none());
    assert!(!s["effects"]
        .as_array()
        .unwrap()
        .iter()
        .any(|e| e == "viscosity"));
}

/// Collision and wall motion are phases of their own: off, they leave no trace in the
/// summary (no time, no counters).
#[test]
fn collision_and_wall_motion_cost_nothing_when_off() {
    let dir = tmp("no_collision");
    let o = imps(&[
        "run",
        "cases/hydrostatic_circle_tight.toml",
        "--steps",
        "20",
        "-q",
        "--out",
        dir.to_str().unwrap(),
        "--set",
        "effects=[\"gravity\", \"compressibility\"]",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = read_json(&dir.join("summary.json"));
    assert!(s["seconds_per_phase"].get("collision").is_none());
    assert!(s.get("wall_updates").is_none());
    let dir = tmp("moving");
    let o = imps(&[
        "run",
        "cases/piston_tank.toml",
        "--steps",
        "20",
        "-q",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = read_json(&dir.join("summary.json"));
    assert!(s["seconds_per_phase"]["collision"].as_f64().unwrap() > 0.0);
    assert!(s["wall_updates"]["updates"].as_u64().is_some());
}

/// Every case runs (a few steps) with `imps run`; the million-particle benchmark at the
/// spacing and step of `cases/dam_break_3d.toml` (7,200 particles: at its own size the
/// precomputation and three steps take minutes and 8 GB).
#[test]
fn every_case_runs() {
    for p in case_files() {
        let mut args = vec!["run", p.to_str().unwrap(), "--steps", "3", "-q"];
        if p.ends_with("dam_break_3d_1m.toml") {
            args.extend([
                "--set",
                "numerics.spacing=0.0073",
                "--set",
                "numerics.dt=4e-4",
            ]);
        }
        let o = imps(&args);
        assert!(
            o.status.success(),
            "{}: {}",
            p.display(),
            String::from_utf8_lossy(&o.stderr)
        );
    }
}

/// A run that diverges stops with an error and a non-zero status, and still leaves its
/// summary (with the error and the steps completed) and its last state behind.
#[test]
fn a_diverged_run_leaves_its_summary_and_last_state() {
    let dir = tmp("diverged");
    let o = imps(&[
        "run",
        "cases/hydrostatic_circle_tight.toml",
        "--set",
        "wall.model=flat",
        "--set",
        "numerics.dt=0.03",
        "--set",
        "start.settle_steps=0",
        "--steps",
        "200",
        "-q",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("diverged"));
    let s = read_json(&dir.join("summary.json"));
    assert!(s["error"].as_str().unwrap().contains("diverged"));
    assert!(s["steps"].as_u64().unwrap() < 200);
    let rows = std::fs::read_to_string(dir.join("final.csv")).unwrap();
    assert_eq!(
        rows.lines().count() as u64,
        1 + s["particles"].as_u64().unwrap()
    );
}

/// `imps hydrostatic --out DIR`: the JSON report on stdout and `near_wall.csv`, whose rows
/// are the report's near-wall particles, with the averaged pressure compared at each
/// particle's averaged height (not its last one).
#[test]
fn hydrostatic_writes_the_near_wall_rows_of_its_report() {
    let out = tmp("hydrostatic");
    let o = imps(&[
        "hydrostatic",
        "cases/hydrostatic_circle_tight.toml",
        "--steps",
        "400",
        "--average-last",
        "50",
        "--set",
        "wall.model=flat",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let h = &report["hydrostatic"];
    let csv = std::fs::read_to_string(out.join("near_wall.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("x,y,h_avg,d,C,p_avg,p_analytic,error"));
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len() as u64, h["near_wall"].as_u64().unwrap());
    let ys = h["surface_height"].as_f64().unwrap();
    let scale = 1000.0 * 9.81 * h["depth"].as_f64().unwrap();
    let mut s2 = 0.0;
    for r in &rows {
        let (y, h_avg, d, p_avg, exact, err) = (r[1], r[2], r[3], r[5], r[6], r[7]);
        assert!(
            d < 0.031 && y < ys - 0.031,
            "row {r:?} is not near the wall"
        );
        assert!((exact - 1000.0 * 9.81 * (ys - h_avg)).abs() < 1e-6 * scale);
        assert!((err - (p_avg - exact) / scale).abs() < 1e-9);
        s2 += err * err;
    }
    let rms = (s2 / rows.len() as f64).sqrt();
    assert!((rms - h["rms_averaged"].as_f64().unwrap()).abs() < 1e-9);
    // The particles still move after 400 steps: averaged and last heights differ.
    assert!(rows.iter().any(|r| (r[1] - r[2]).abs() > 1e-5));
    assert!(out.join("final.csv").exists() && out.join("summary.json").exists());
}

/// A PNG's width and height, from its header.
fn png_size(p: &Path) -> (u32, u32) {
    let b = std::fs::read(p).unwrap();
    assert_eq!(&b[1..4], b"PNG", "{} is not a PNG", p.display());
    let be = |i: usize| u32::from_be_bytes(b[i..i + 4].try_into().unwrap());
    (be(16), be(20))
}

/// `imps figures` on a hydrostatic case (a few steps) and on a moving-wall case: the PNGs
/// and `report.json`. The spatial plots are drawn at equal aspect, so the figure of the
/// half-filled circle is about twice as wide as a panel is tall.
#[test]
fn figures_are_written() {
    let out = tmp("figures");
    let o = imps(&[
        "figures",
        "cases/hydrostatic_circle_tight.toml",
        "--set",
        "numerics.steps=20",
        "--average-last",
        "10",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [
        "fig1_dummy_particles.png",
        "fig2_pressure_field.png",
        "fig3_near_wall_pressure.png",
    ] {
        let (w, h) = png_size(&out.join(f));
        assert!(w > 0 && h > 0, "{f}");
    }
    let (w, h) = png_size(&out.join("fig2_pressure_field.png"));
    assert!(h < w / 2, "fig2 is {w}x{h}: not at equal aspect");
    let report = read_json(&out.join("report.json"));
    assert_eq!(report["corrected"]["surface_fit"], "bulk");
    let out = tmp("figures-moving");
    let o = imps(&[
        "figures",
        "cases/piston_tank.toml",
        "--set",
        "numerics.steps=20",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in ["moving_wall_snapshots.png", "moving_wall_timeline.png"] {
        let (w, h) = png_size(&out.join(f));
        assert!(w > 0 && h > 0, "{f}");
    }
    assert!(out.join("report.json").exists());
}

/// `imps bench`: one row per case and thread count, the medians of `--repeat` runs (each a
/// process at its thread count), with the phase split, the PPE iterations and the peak
/// memory in `--json`; a missing case and a zero thread count are errors naming them.
#[test]
fn bench_reports_medians_per_case_and_thread_count() {
    let out = tmp("bench");
    let json = out.join("bench.json");
    let case = "cases/bench/dam_break_mps_basic_l025.toml";
    let o = imps(&[
        "bench",
        case,
        "--steps",
        "20",
        "--repeat",
        "2",
        "--threads",
        "1,2",
        "--quiet",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let table = String::from_utf8_lossy(&o.stdout);
    assert_eq!(
        table.lines().filter(|l| l.contains(case)).count(),
        2,
        "{table}"
    );
    let doc = read_json(&json);
    let rows = doc["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2);
    for (row, threads) in rows.iter().zip([1, 2]) {
        assert_eq!(row["threads"], threads);
        assert_eq!(row["runs"], 2);
        assert_eq!(row["steps"], 20);
        assert_eq!(row["particles"], 200);
        let us = row["us_per_particle_step"].as_f64().unwrap();
        let (lo, hi) = (
            row["us_per_particle_step_min"].as_f64().unwrap(),
            row["us_per_particle_step_max"].as_f64().unwrap(),
        );
        assert!(us > 0.0 && lo <= us && us <= hi, "{row}");
        assert!(row["ppe_iterations_mean"].as_f64().unwrap() >= 1.0);
        assert!(row["phase_seconds_per_step"]["ppe_solve"].as_f64().unwrap() > 0.0);
        assert!(
            row["peak_memory_bytes"].as_u64().unwrap() > 1 << 20,
            "{row}"
        );
    }
    assert!(doc["machine"]["logical_cpus"].as_u64().unwrap() >= 1);

    let o = imps(&["bench", "cases/no_such_case.toml", "--steps", "5"]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("no_such_case.toml") && err.contains("not found"),
        "{err}"
    );
    let o = imps(&["bench", case, "--threads", "0"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--threads"));
}
