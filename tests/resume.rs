//! Checkpoints and resume (issue 13): `imps run --checkpoint-every N` writes restartable
//! state atomically, and `imps resume CHECKPOINT` continues the run so that its final state
//! (`final.csv`: positions, velocities, pressures, number densities, ids) matches the
//! uninterrupted run bit for bit: the corrected model at rest, and a moving wall whose
//! schedule is under way at the checkpoint. And a run is the same on one thread and two.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn imps(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_imps"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap()
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("imps-resume-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn ok(o: &Output) {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// Run `steps` steps of `case` with `set` in one go and with a checkpoint at `every`
/// resumed from there; both `final.csv` files are equal byte for byte.
fn check(name: &str, case: &str, steps: usize, every: usize, set: &[&str]) {
    let (whole, part, resumed) = (
        tmp(&format!("{name}-whole")),
        tmp(&format!("{name}-part")),
        tmp(&format!("{name}-resumed")),
    );
    let sets: Vec<String> = set
        .iter()
        .flat_map(|s| ["--set".to_string(), s.to_string()])
        .collect();
    let sets: Vec<&str> = sets.iter().map(String::as_str).collect();
    let steps_s = steps.to_string();
    let every_s = every.to_string();
    let run = |out: &Path, extra: &[&str]| {
        let mut args = vec![
            "run",
            case,
            "--quiet",
            "--steps",
            &steps_s,
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend_from_slice(&sets);
        args.extend_from_slice(extra);
        imps(&args)
    };
    ok(&run(&whole, &[]));
    // The checkpointed run goes on to the end as well; its checkpoint (at step `every`,
    // the only multiple of it before `steps`) records the step count it was asked for,
    // which the resume runs to.
    ok(&run(&part, &["--checkpoint-every", &every_s]));
    let file = part.join("checkpoint.imps");
    assert!(file.exists(), "no checkpoint written");
    assert!(
        !part.join("checkpoint.partial").exists(),
        "a partial checkpoint was left"
    );
    ok(&imps(&[
        "resume",
        file.to_str().unwrap(),
        "--quiet",
        "--out",
        resumed.to_str().unwrap(),
    ]));
    let a = std::fs::read(whole.join("final.csv")).unwrap();
    let b = std::fs::read(resumed.join("final.csv")).unwrap();
    assert!(
        a == b,
        "{name}: the resumed run's final state differs from the whole run's"
    );
    for d in [whole, part, resumed] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn a_resumed_run_matches_the_whole_run_bit_for_bit() {
    // The paper's circle, corrected model (its C_m grid is part of the state).
    check(
        "circle",
        "cases/hydrostatic_circle.toml",
        200,
        120,
        &[
            "numerics.spacing=0.02",
            "wall.correction.surface_iterations=300",
            "wall.correction.volume_iterations=300",
        ],
    );
    // The piston's ramp begins at step 400; the checkpoint at 450 is mid-motion.
    check("piston", "cases/piston_tank.toml", 500, 450, &[]);
}

/// A file that is not a checkpoint, and a checkpoint with nothing left to run, get an error
/// naming the problem (exit status 2), not a panic.
#[test]
fn bad_checkpoints_are_refused() {
    let o = imps(&["resume", "Cargo.toml"]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("not an imps checkpoint"), "{err}");
    let o = imps(&["resume", "no/such/file.imps"]);
    assert_eq!(o.status.code(), Some(2));
    let o = imps(&[
        "run",
        "cases/hydrostatic_circle.toml",
        "--checkpoint-every",
        "5",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--checkpoint FILE or --out DIR"));
    let dir = tmp("done");
    ok(&imps(&[
        "run",
        "cases/hydrostatic_circle.toml",
        "--quiet",
        "--steps",
        "10",
        "--set",
        "numerics.spacing=0.04",
        "--set",
        "wall.model=flat",
        "--checkpoint-every",
        "10",
        "--out",
        dir.to_str().unwrap(),
    ]));
    let o = imps(&["resume", dir.join("checkpoint.imps").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("nothing left to run"));
    let _ = std::fs::remove_dir_all(dir);
}

/// The same run on one thread and on two gives the same final state byte for byte (the
/// corrected model, whose precomputation and step both run in parallel).
#[test]
fn one_and_two_threads_give_the_same_result() {
    let mut files = Vec::new();
    for threads in ["1", "2"] {
        let out = tmp(&format!("threads{threads}"));
        let o = Command::new(env!("CARGO_BIN_EXE_imps"))
            .args([
                "run",
                "cases/hydrostatic_circle.toml",
                "--quiet",
                "--steps",
                "150",
                "--set",
                "numerics.spacing=0.02",
                "--set",
                "wall.correction.surface_iterations=300",
                "--set",
                "wall.correction.volume_iterations=300",
                "--out",
                out.to_str().unwrap(),
            ])
            .env("RAYON_NUM_THREADS", threads)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .unwrap();
        ok(&o);
        files.push(std::fs::read(out.join("final.csv")).unwrap());
        let _ = std::fs::remove_dir_all(out);
    }
    assert!(files[0] == files[1], "1 and 2 threads differ");
}
