//! `--rrd FILE` (docs/logs.md, "Rerun recordings"): `imps run` writes a complete Rerun
//! recording, read back by the Python `rerun-sdk` of the crate's version
//! (`tools/check_rrd.py`: `rerun rrd verify`, then the particles, the time series, the
//! wall and the static data), its last frame equal to the run's `final.csv`.

use std::path::{Path, PathBuf};
use std::process::Command;

/// A fresh directory under the target directory.
fn tmp(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("rerun-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `imps run CASE ARGS --rrd DIR/r.rrd --out DIR --quiet` in a fresh directory `DIR`
/// (named `name`), which must succeed and leave a complete recording; the directory and
/// the recording.
fn record(name: &str, case: &str, args: &[&str]) -> (PathBuf, PathBuf) {
    let dir = tmp(name);
    let rrd = dir.join("r.rrd");
    let o = Command::new(env!("CARGO_BIN_EXE_imps"))
        .args(["run", case])
        .args(args)
        .arg("--rrd")
        .arg(&rrd)
        .arg("--out")
        .arg(&dir)
        .arg("--quiet")
        .output()
        .expect("imps runs");
    assert!(
        o.status.success(),
        "imps run {case} {args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert_complete(&rrd);
    (dir, rrd)
}

/// The interpreter of `tools/check_rrd.py`: `IMPS_PYTHON` (set by `tools/test.sh`), else
/// `python3`; `None` (the test is skipped, outside CI) when it lacks `rerun-sdk`.
fn python() -> Option<std::ffi::OsString> {
    let py = std::env::var_os("IMPS_PYTHON").unwrap_or_else(|| "python3".into());
    let ok = Command::new(&py)
        .args(["-c", "import rerun.experimental"])
        .status()
        .is_ok_and(|s| s.success());
    if !ok {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI: {py:?} lacks rerun-sdk (tools/test.sh installs tools/requirements.txt)"
        );
        eprintln!("skipped the rerun-sdk reader: {py:?} lacks rerun-sdk (run tools/test.sh)");
        return None;
    }
    Some(py)
}

/// The number of data rows of a CSV file.
fn csv_rows(p: &Path) -> usize {
    std::fs::read_to_string(p).unwrap().lines().count() - 1
}

/// A complete `.rrd` file: the stream header `RRF2` first, and the stream footer written at
/// the end (the file is larger than its header).
fn assert_complete(rrd: &Path) {
    let bytes = std::fs::read(rrd).unwrap();
    assert!(bytes.len() > 1000, "{} bytes", bytes.len());
    assert_eq!(&bytes[..4], b"RRF2", "not an .rrd stream");
}

/// What a recording must hold (the arguments of `tools/check_rrd.py`).
struct Expect<'a> {
    dimension: usize,
    frames: u64,
    steps: u64,
    /// Also the dummies and the `C_m` nodes (corrected model).
    precompute: bool,
    /// Text of the run's error log.
    error: Option<&'a str>,
}

/// `tools/check_rrd.py` on the recording `rrd` of a run with `--out dir` (its last frame
/// compared with `dir/final.csv`, which also gives the particle count), with the
/// interpreter `python()` finds; its JSON summary, or `None` when skipped. Asserts that
/// every row of `final.csv` was compared.
fn check_rrd(rrd: &Path, dir: &Path, e: Expect) -> Option<serde_json::Value> {
    let csv = dir.join("final.csv");
    let particles = csv_rows(&csv);
    let r = check_rrd_of(rrd, particles, Some(&csv), e)?;
    assert_eq!(r["final_csv_rows_compared"], particles);
    Some(r)
}

/// `tools/check_rrd.py` on `rrd` with `particles` per frame, against `csv` when given.
fn check_rrd_of(
    rrd: &Path,
    particles: usize,
    csv: Option<&Path>,
    e: Expect,
) -> Option<serde_json::Value> {
    let py = python()?;
    let mut cmd = Command::new(py);
    cmd.arg(concat!(env!("CARGO_MANIFEST_DIR"), "/tools/check_rrd.py"))
        .arg(rrd)
        .args(["--dimension", &e.dimension.to_string()])
        .args(["--frames", &e.frames.to_string()])
        .args(["--steps", &e.steps.to_string()])
        .args(["--particles", &particles.to_string()]);
    if let Some(csv) = csv {
        cmd.arg("--final-csv").arg(csv);
    }
    if e.precompute {
        cmd.arg("--precompute");
    }
    if let Some(text) = e.error {
        cmd.args(["--error", text]);
    }
    let o = cmd.output().expect("python runs");
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "check_rrd.py failed: {out}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    Some(serde_json::from_str(out.trim()).expect("check_rrd.py prints JSON"))
}

/// The frame steps of a summary.
fn frames(r: &serde_json::Value) -> Vec<u64> {
    r["frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f.as_u64().unwrap())
        .collect()
}

/// The command: 60 steps of the paper's case, frames every 10 steps (the default
/// of a log when the case has no `output.interval`).
#[test]
fn a_2d_run_writes_a_recording_rerun_reads() {
    let (dir, rrd) = record(
        "circle",
        "cases/hydrostatic_circle.toml",
        &["--steps", "60"],
    );
    assert_eq!(csv_rows(&dir.join("final.csv")), 2420);
    let expect = Expect {
        dimension: 2,
        frames: 6,
        steps: 60,
        precompute: true,
        error: None,
    };
    if let Some(r) = check_rrd(&rrd, &dir, expect) {
        assert_eq!(frames(&r), [10, 20, 30, 40, 50, 60]);
    }
}

/// The sphere, coarser (`l = 0.04`) and short: `Points3D` and the wall as a `Mesh3D`; the
/// case's own `output.interval` (here 4) sets the frames, and the final state (step 10,
/// off the interval) is a frame of its own.
#[test]
fn a_3d_run_writes_points_and_a_mesh() {
    let (dir, rrd) = record(
        "sphere",
        "cases/hydrostatic_sphere.toml",
        &[
            "--steps",
            "10",
            "--set",
            "numerics.spacing=0.04",
            "--set",
            "output.interval=4",
        ],
    );
    let expect = Expect {
        dimension: 3,
        frames: 3,
        steps: 10,
        precompute: true,
        error: None,
    };
    if let Some(r) = check_rrd(&rrd, &dir, expect) {
        assert_eq!(frames(&r), [4, 8, 10]);
    }
}

/// A run that diverges still leaves a complete recording: the frames up to the failure,
/// the state it stopped in (the one `final.csv` holds), every completed step's statistics,
/// and the error as a `TextLog`.
#[test]
fn a_diverged_run_ends_its_recording_with_the_error() {
    let dir = tmp("diverged");
    let rrd = dir.join("d.rrd");
    // The tight circle with a far too large step diverges within a few steps (without
    // the step guard, which would retry the steps with a smaller dt).
    let o = Command::new(env!("CARGO_BIN_EXE_imps"))
        .args(["run", "cases/hydrostatic_circle_tight.toml", "-q"])
        .args(["--steps", "200", "--set", "wall.model=flat"])
        .args(["--set", "numerics.guard.enabled=false"])
        .args([
            "--set",
            "numerics.dt=0.006",
            "--set",
            "start.settle_steps=0",
        ])
        .args(["--set", "output.interval=2", "--out"])
        .arg(&dir)
        .arg("--rrd")
        .arg(&rrd)
        .output()
        .expect("imps runs");
    assert_eq!(o.status.code(), Some(1));
    assert_complete(&rrd);
    let summary = std::fs::read_to_string(dir.join("summary.json")).unwrap();
    let summary: serde_json::Value = serde_json::from_str(&summary).unwrap();
    let steps = summary["steps"].as_u64().unwrap();
    assert!((2..200).contains(&steps), "{steps} steps");
    // Frames every 2 steps, then the state the run stopped in.
    let interval_frames = steps / 2;
    let expect = Expect {
        dimension: 2,
        frames: interval_frames + 1,
        steps,
        precompute: false,
        error: Some("diverged"),
    };
    if let Some(r) = check_rrd(&rrd, &dir, expect) {
        let got = frames(&r);
        let want: Vec<u64> = (1..=interval_frames).map(|k| 2 * k).collect();
        assert_eq!(got[..want.len()], want[..]);
        assert!(got[want.len()] > 2 * interval_frames);
    }
}

/// A moving wall (the piston tank, flat model for speed): the piston's ramp starts at
/// t = 0.6 s (step 400), so the wall is logged at the start and again at each frame after
/// a change, and every change's parameter is a time series.
#[test]
fn a_moving_wall_is_logged_again_after_it_moves() {
    let (dir, rrd) = record(
        "piston",
        "cases/piston_tank.toml",
        &["--steps", "430", "--set", "wall.model=flat"],
    );
    let expect = Expect {
        dimension: 2,
        frames: 43,
        steps: 430,
        precompute: false,
        error: None,
    };
    if let Some(r) = check_rrd(&rrd, &dir, expect) {
        assert_eq!(r["wall_steps"], serde_json::json!([0, 410, 420, 430]));
        let changes = r["param_rows"]["stats/params/piston"].as_u64().unwrap();
        assert!((29..=31).contains(&changes), "{changes} piston changes");
        // The flat model recomputes nothing.
        assert_eq!(r["recomputes"], 0);
    }
}

/// `imps serve --rrd`: the same recording from the co-simulation unit (free-running, 20
/// steps, frames every 10 by default), complete when the process ends.
#[test]
fn serve_writes_a_recording_too() {
    let dir = tmp("serve");
    let rrd = dir.join("v.rrd");
    // A free port on the loopback interface.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .unwrap()
        .port();
    let o = Command::new(env!("CARGO_BIN_EXE_imps"))
        .args(["serve", "cases/hydrostatic_circle.toml", "--steps", "20"])
        .arg("--listen")
        .arg(format!("tcp/127.0.0.1:{port}"))
        .arg("--rrd")
        .arg(&rrd)
        .output()
        .expect("imps serve runs");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_complete(&rrd);
    let summary: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(summary["steps"], 20);
    let particles = summary["run"]["particles"].as_u64().unwrap() as usize;
    assert_eq!(particles, 2420);
    let expect = Expect {
        dimension: 2,
        frames: 2,
        steps: 20,
        precompute: true,
        error: None,
    };
    if let Some(r) = check_rrd_of(&rrd, particles, None, expect) {
        assert_eq!(frames(&r), [10, 20]);
    }
}

/// A file that cannot be created fails the run before it starts (status 2, as the other
/// logs), with the path named.
#[test]
fn an_unwritable_path_fails_at_once() {
    let dir = tmp("bad");
    let rrd = dir.join("no/such/dir/r.rrd");
    let o = Command::new(env!("CARGO_BIN_EXE_imps"))
        .args(["run", "cases/hydrostatic_circle.toml", "--quiet"])
        .args(["--steps", "5", "--rrd"])
        .arg(&rrd)
        .output()
        .expect("imps runs");
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("cannot create") && err.contains("r.rrd"),
        "{err}"
    );
}

/// `imps replay LOG --rrd OUT`: an MCAP log converted to a recording Rerun reads, with the
/// frames and step series of the run (its last frame equal to the run's `final.csv`);
/// the dummies and the `C_m` grid are not in a log, so not in the converted recording.
#[test]
fn a_log_converts_to_a_recording_rerun_reads() {
    let dir = tmp("replay-rrd");
    let log = dir.join("r.mcap");
    let o = Command::new(env!("CARGO_BIN_EXE_imps"))
        .args([
            "run",
            "cases/hydrostatic_circle.toml",
            "--steps",
            "30",
            "--quiet",
        ])
        .arg("--mcap")
        .arg(&log)
        .arg("--out")
        .arg(&dir)
        .output()
        .expect("imps runs");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rrd = dir.join("converted.rrd");
    let o = Command::new(env!("CARGO_BIN_EXE_imps"))
        .arg("replay")
        .arg(&log)
        .arg("--rrd")
        .arg(&rrd)
        .output()
        .expect("imps replay runs");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(summary["frames"], 3);
    assert_eq!(summary["steps"], 30);
    assert_complete(&rrd);
    let expect = Expect {
        dimension: 2,
        frames: 3,
        steps: 30,
        precompute: false,
        error: None,
    };
    if let Some(r) = check_rrd(&rrd, &dir, expect) {
        assert_eq!(frames(&r), [10, 20, 30]);
    }
}
