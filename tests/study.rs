//! `imps study` end to end on a tiny study (two values of one key, a few steps): local
//! jobs, emitted jobs run one by one and collected, the report, and bad input. The
//! contract: `study.csv` has one row per run and a column per swept key, the plots are
//! PNG files, a run that diverges is a `failed` row (the study goes on), and the same plan
//! gives the same accuracy bits however its runs are scheduled.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn imps(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_imps"))
        .args(args)
        .output()
        .expect("imps runs")
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("imps-study-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// The tiny study's arguments: the paper's circle at l = 0.04 (about 150 particles), a
/// short relaxation, 60 steps, two starts.
fn tiny(out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "study",
        "cases/hydrostatic_circle.toml",
        "--sweep",
        "wall.model=flat,corrected",
        "--set",
        "numerics.spacing=0.04",
        "--set",
        "wall.correction.surface_iterations=20",
        "--set",
        "wall.correction.volume_iterations=20",
        "--set",
        "start.settle_steps=30",
        "--steps",
        "80",
        "--average-last",
        "20",
        "--starts",
        "2",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    imps(&args)
}

/// `study.csv` as a header and rows of fields (no field of these studies is quoted).
fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let head: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    let rows = lines
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    (head, rows)
}

fn column<'a>(head: &[String], rows: &'a [Vec<String>], name: &str) -> Vec<&'a str> {
    let k = head
        .iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("no column {name} in {head:?}"));
    rows.iter().map(|r| r[k].as_str()).collect()
}

fn is_png(path: &Path) -> bool {
    std::fs::read(path).is_ok_and(|b| b.len() > 1000 && b.starts_with(b"\x89PNG"))
}

#[test]
fn a_tiny_study_runs_locally_and_as_emitted_jobs_with_the_same_results() {
    let local = tmp("local");
    let o = tiny(&local, &["--jobs", "2"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(report["runs"], 4);
    assert_eq!(report["ok"], 4);

    let (head, rows) = read_csv(&local.join("study.csv"));
    assert_eq!(rows.len(), 4, "one row per run (2 models x 2 starts)");
    assert!(rows.iter().all(|r| r.len() == head.len()));
    for col in [
        "index",
        "start",
        "repeat",
        "wall.model",
        "status",
        "near_wall_rms",
        "bulk_rms",
        "first_layer_bias",
        "near_wall_spacing",
        "stable",
        "precompute_seconds",
        "seconds_per_step",
        "us_per_particle_step",
        "ppe_iterations_mean",
        "peak_memory_mb",
        "threads",
        "phase_ppe_solve",
    ] {
        column(&head, &rows, col);
    }
    let mut models = column(&head, &rows, "wall.model");
    models.sort();
    assert_eq!(models, ["corrected", "corrected", "flat", "flat"]);
    assert!(column(&head, &rows, "status").iter().all(|s| *s == "ok"));
    for e in column(&head, &rows, "near_wall_rms") {
        let e: f64 = e.parse().unwrap();
        assert!(e > 0.0 && e < 0.5, "near-wall RMS {e} of rho g H");
    }
    // The flat model has no precomputation; the corrected one does.
    for (m, p) in models_and(&head, &rows, "precompute_seconds") {
        assert_eq!(m == "flat", p == 0.0, "{m}: precompute {p} s");
    }
    // Start 0 keeps the case's lattice; start 1 has an offset of its own.
    let offsets = column(&head, &rows, "lattice_offset");
    assert_eq!(offsets.iter().filter(|o| o.is_empty()).count(), 2);
    for plot in ["error_vs_time", "spread", "phases"] {
        assert!(is_png(&local.join(format!("{plot}.png"))), "{plot}.png");
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(local.join("study.json")).unwrap()).unwrap();
    assert!(json["machine"]["cpu"]
        .as_str()
        .is_some_and(|s| !s.is_empty()));
    assert_eq!(json["combos"].as_array().unwrap().len(), 2);
    assert!(!json["pareto"].as_array().unwrap().is_empty());

    // The same plan as emitted jobs, run one at a time as a batch engine would, then
    // collected: the same accuracy, bit for bit.
    let emitted = tmp("emitted");
    let jobs = emitted.with_extension("jobs");
    let o = tiny(&emitted, &["--emit-jobs", jobs.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let lines: Vec<String> = std::fs::read_to_string(&jobs)
        .unwrap()
        .lines()
        .map(String::from)
        .collect();
    assert_eq!(lines.len(), 4, "one command per run");
    assert!(!emitted.join("study.csv").exists(), "nothing ran yet");
    for line in lines.iter().rev() {
        let s = Command::new("sh").arg("-c").arg(line).status().unwrap();
        assert!(s.success(), "{line}");
    }
    let o = imps(&["study", "--collect", emitted.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (head2, rows2) = read_csv(&emitted.join("study.csv"));
    assert_eq!(head2, head);
    assert_eq!(
        column(&head2, &rows2, "near_wall_rms"),
        column(&head, &rows, "near_wall_rms")
    );
    assert!(is_png(&emitted.join("error_vs_time.png")));

    // The report of both directories.
    let doc = tmp("report");
    let md = doc.join("accuracy.md");
    let o = imps(&[
        "study",
        "--report",
        local.to_str().unwrap(),
        emitted.to_str().unwrap(),
        "-o",
        md.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&md).unwrap();
    assert!(text.contains("| `model` | particles |"), "{text}");
    assert!(text.contains("Pareto front"), "{text}");
    assert!(
        text.contains("`model` = `corrected` against `flat`"),
        "{text}"
    );
    let links: Vec<&str> = text
        .split("](")
        .skip(1)
        .filter_map(|s| s.split(')').next())
        .collect();
    assert_eq!(links.len(), 6, "three plots per study: {links:?}");
    for l in links {
        assert!(is_png(&doc.join(l)), "{l}");
    }
}

fn models_and(head: &[String], rows: &[Vec<String>], col: &str) -> Vec<(String, f64)> {
    column(head, rows, "wall.model")
        .into_iter()
        .zip(column(head, rows, col))
        .map(|(m, v)| (m.to_string(), v.parse().unwrap()))
        .collect()
}

#[test]
fn a_diverging_setting_is_a_failed_row_and_the_study_goes_on() {
    let out = tmp("diverge");
    let o = imps(&[
        "study",
        "cases/hydrostatic_circle.toml",
        "--sweep",
        "numerics.dt=0.003,2.0",
        "--set",
        "wall.model=flat",
        "--set",
        "numerics.spacing=0.04",
        "--steps",
        "40",
        "--average-last",
        "10",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (head, rows) = read_csv(&out.join("study.csv"));
    let status = column(&head, &rows, "status");
    let dt = column(&head, &rows, "numerics.dt");
    let by_dt: Vec<(&str, &str)> = dt.into_iter().zip(status).collect();
    assert!(by_dt.contains(&("0.003", "ok")), "{by_dt:?}");
    assert!(by_dt.contains(&("2.0", "failed")), "{by_dt:?}");
    let errors = column(&head, &rows, "error");
    assert!(errors.iter().any(|e| !e.is_empty()), "the failure says why");
}

#[test]
fn bad_study_input_is_a_clear_error() {
    let out = tmp("bad");
    let run = |args: &[&str]| {
        let mut a = vec!["study"];
        a.extend_from_slice(args);
        imps(&a)
    };
    let case = "cases/hydrostatic_circle.toml";
    let o = out.to_str().unwrap();
    for (args, needle) in [
        (vec![case, "--sweep", "wall.model", "--out", o], "KEY=V1,V2"),
        (vec![case, "--sweep", "a:b=1:2,3", "--out", o], "value 2"),
        (
            vec![case, "--sweep", "numerics.no_such_key=1,2", "--out", o],
            "numerics.no_such_key",
        ),
        (
            vec![case, "--sweep", "wall.model=flat,curvy", "--out", o],
            "curvy",
        ),
        (vec![case, "--sweep", "wall.model=flat"], "--out"),
    ] {
        let r = run(&args);
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(!r.status.success(), "{args:?} succeeded");
        assert!(err.contains(needle), "{args:?}: {err}");
    }
    // A point outside the plan, in a study directory that exists.
    let o = tiny(
        &out,
        &["--emit-jobs", out.with_extension("jobs").to_str().unwrap()],
    );
    assert!(o.status.success());
    let r = run(&["--point", "99", "--out", out.to_str().unwrap()]);
    assert!(!r.status.success());
    assert!(String::from_utf8_lossy(&r.stderr).contains("no point 99"));
    // Another plan into the same directory is refused.
    let r = run(&[
        case,
        "--sweep",
        "wall.model=flat",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!r.status.success());
    assert!(String::from_utf8_lossy(&r.stderr).contains("another study"));
}
