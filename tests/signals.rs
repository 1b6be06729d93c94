//! SIGINT or SIGTERM stops `imps run` and `imps serve` at a step boundary: every output
//! is finished and readable (the MCAP log by this crate's reader, to its summary; the
//! Rerun recording by Rerun's own `rerun rrd verify`; `summary.json` says which signal),
//! and the exit status is the shell's for that signal (130, 143).

use imps::replay::Recording;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn tempdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("imps-signals-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A coarse paper's case with the flat model: many steps per second.
const FAST: [&str; 4] = ["--set", "numerics.spacing=0.02", "--set", "wall.model=flat"];

fn case() -> String {
    concat!(env!("CARGO_MANIFEST_DIR"), "/cases/hydrostatic_circle.toml").into()
}

/// Wait until `path` holds more than `bytes` (the run is well under way).
fn wait_for_growth(child: &mut Child, path: &Path, bytes: u64) {
    let t0 = Instant::now();
    while std::fs::metadata(path).map_or(0, |m| m.len()) <= bytes {
        assert!(child.try_wait().unwrap().is_none(), "the run ended early");
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "{path:?} does not grow"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Send `signal` (`INT`, `TERM`) and wait for the exit status.
fn signal_and_wait(child: &mut Child, signal: &str) -> i32 {
    let ok = Command::new("kill")
        .arg(format!("-{signal}"))
        .arg(child.id().to_string())
        .status()
        .unwrap();
    assert!(ok.success());
    let t0 = Instant::now();
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return s.code().expect("an exit status, not death by the signal");
        }
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "no exit after SIG{signal}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The MCAP log reads back to its end: frames, and a summary naming the signal.
fn check_log(mcap: &Path, signal: &str) -> Recording {
    let rec = Recording::read(mcap).expect("the log reads back whole");
    assert!(!rec.frames.is_empty());
    let summary = rec
        .summary
        .as_deref()
        .expect("the log ends with its summary");
    let summary: serde_json::Value = serde_json::from_str(summary).unwrap();
    assert_eq!(summary["interrupted"], signal, "{summary}");
    rec
}

/// `rerun rrd verify` (Rerun's own reader) beside the test interpreter, when there.
fn verify_rrd(rrd: &Path) {
    let python = std::env::var_os("IMPS_PYTHON").map(PathBuf::from);
    let rerun = python.and_then(|p| Some(p.parent()?.join("rerun")));
    let Some(rerun) = rerun.filter(|r| r.is_file()) else {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI: no rerun beside IMPS_PYTHON (tools/test.sh installs it)"
        );
        return;
    };
    let o = Command::new(rerun)
        .args(["rrd", "verify"])
        .arg(rrd)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "rerun rrd verify: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn sigint_finishes_a_run_and_its_logs() {
    let dir = tempdir("run");
    let (mcap, rrd, out) = (dir.join("a.mcap"), dir.join("a.rrd"), dir.join("out"));
    let mut child = Command::new(env!("CARGO_BIN_EXE_imps"))
        .args(["run", &case(), "--steps", "1000000", "--quiet"])
        .args(FAST)
        .arg("--mcap")
        .arg(&mcap)
        .arg("--rrd")
        .arg(&rrd)
        .arg("--out")
        .arg(&out)
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    wait_for_growth(&mut child, &mcap, 1_000_000);
    assert_eq!(signal_and_wait(&mut child, "INT"), 130);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["interrupted"], "SIGINT");
    let steps = summary["steps"].as_u64().unwrap() as usize;
    assert!(steps > 0 && steps < 1_000_000);
    let rec = check_log(&mcap, "SIGINT");
    // Every frame up to the last step is in the log (frames every 10 steps).
    let last = rec.frames.last().unwrap().step;
    assert!(steps - last < 10, "last frame at {last}, {steps} steps");
    verify_rrd(&rrd);
    let rows = std::fs::read_to_string(out.join("final.csv")).unwrap();
    assert!(rows.lines().count() > 500);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn sigterm_finishes_serve_and_its_log() {
    let dir = tempdir("serve");
    let mcap = dir.join("s.mcap");
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let mut child = Command::new(env!("CARGO_BIN_EXE_imps"))
        .args(["serve", &case(), "--name", "signals"])
        .args(["--listen", &format!("tcp/127.0.0.1:{port}")])
        .args(FAST)
        .arg("--mcap")
        .arg(&mcap)
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    wait_for_growth(&mut child, &mcap, 1_000_000);
    assert_eq!(signal_and_wait(&mut child, "TERM"), 143);
    check_log(&mcap, "SIGTERM");
    let _ = std::fs::remove_dir_all(&dir);
}
