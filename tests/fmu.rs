//! `imps fmu`: the FMUs of both FMI versions, checked by FMPy (a master this project did
//! not write) through `tools/check_fmu.py`: validation, a hydrostatic run whose wall force
//! balances the fluid's weight, an input that moves the wall, two instances in one
//! process, rollback, refused calls and memory over many instances. The shared library
//! comes from `cargo build --release -p imps-fmu` (`tools/test.sh` builds it).

use std::path::{Path, PathBuf};
use std::process::Command;

fn imps() -> Command {
    Command::new(env!("CARGO_BIN_EXE_imps"))
}

/// The Python interpreter with FMPy: `IMPS_PYTHON` (set by `tools/test.sh`), else
/// `python3`.
fn python() -> std::ffi::OsString {
    std::env::var_os("IMPS_PYTHON").unwrap_or_else(|| "python3".into())
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Whether FMPy is there (outside CI a machine without it skips the FMPy checks).
fn have_fmpy() -> bool {
    let ok = Command::new(python())
        .args(["-c", "import fmpy"])
        .status()
        .is_ok_and(|s| s.success());
    assert!(
        ok || std::env::var_os("CI").is_none(),
        "CI: {:?} lacks fmpy (tools/test.sh installs it)",
        python()
    );
    ok
}

/// The paper's case with a short relaxation (300 iterations, not 3000), so an instance is
/// made in about a second.
const QUICK: &[&str] = &[
    "wall.correction.surface_iterations=300",
    "wall.correction.volume_iterations=300",
];

/// The coarse case most checks use: l = 0.02 (580 particles).
const COARSE: &[&str] = &["numerics.spacing=0.02"];

/// `imps fmu cases/hydrostatic_circle.toml` with `QUICK` and `set`, of FMI `version`.
fn make_fmu(dir: &Path, version: u8, set: &[&str]) -> PathBuf {
    let out = dir.join(format!("circle{version}-{}.fmu", set.len()));
    let mut cmd = imps();
    cmd.arg("fmu")
        .arg(root().join("cases/hydrostatic_circle.toml"))
        .arg("-o")
        .arg(&out)
        .args(["--fmi-version", &version.to_string()]);
    for s in QUICK.iter().chain(set) {
        cmd.args(["--set", s]);
    }
    let o = cmd.output().expect("runs imps");
    assert!(
        o.status.success(),
        "imps fmu failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).expect("a JSON report");
    assert_eq!(
        report["fmi_version"],
        if version == 3 { "3.0" } else { "2.0" }
    );
    out
}

/// `tools/check_fmu.py ARGS`: its JSON figures.
fn check(args: &[&str]) -> serde_json::Value {
    let o = Command::new(python())
        .arg(root().join("tools/check_fmu.py"))
        .args(args)
        .output()
        .expect("runs python");
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        o.status.success(),
        "check_fmu.py {args:?} failed:\n{stdout}\n{stderr}"
    );
    eprintln!("check_fmu.py {}: {}", args[0], stdout.trim());
    serde_json::from_str(stdout.lines().last().expect("a line")).expect("JSON figures")
}

fn tempdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("imps-fmu-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// One entry of a zip archive.
fn entry(archive: &mut zip::ZipArchive<std::fs::File>, name: &str) -> Vec<u8> {
    use std::io::Read;
    let mut f = archive
        .by_name(name)
        .unwrap_or_else(|e| panic!("{name}: {e}"));
    let mut bytes = Vec::new();
    f.read_to_end(&mut bytes).unwrap();
    bytes
}

/// The archive holds what FMI's "FMU distribution" asks for (binaries under the version's
/// platform name), the library is the lean one, and `--set` reaches the packaged case.
#[test]
fn archive_layout_and_lean_library() {
    let dir = tempdir("layout");
    for (version, platform) in [(3, "x86_64-linux"), (2, "linux64")] {
        let fmu = make_fmu(&dir, version, &["numerics.spacing=0.02", "wall.model=flat"]);
        let mut archive = zip::ZipArchive::new(std::fs::File::open(&fmu).unwrap()).unwrap();
        let library = format!("binaries/{platform}/hydrostatic_circle.so");
        let names: Vec<String> = archive
            .file_names()
            .map(|n| n.expect("a UTF-8 name").into_owned())
            .collect();
        for e in [
            "modelDescription.xml",
            library.as_str(),
            "resources/case.toml",
            "documentation/index.html",
        ] {
            assert!(names.iter().any(|n| n == e), "{e} missing from {names:?}");
        }
        let case = String::from_utf8(entry(&mut archive, "resources/case.toml")).unwrap();
        assert!(
            case.contains("spacing = 0.02"),
            "--set not applied:\n{case}"
        );
        assert!(case.contains("model = \"flat\""));
        // No front end but FMI's went into the library.
        let lib = entry(&mut archive, &library);
        let text = String::from_utf8_lossy(&lib);
        for absent in ["zenoh", "re_sdk", "plotters", "clap"] {
            assert!(
                !text.contains(absent),
                "the FMU library contains `{absent}`"
            );
        }
        assert!(text.contains("fmi3DoStep") && text.contains("fmi2DoStep"));
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A bad case or option is an error naming it, and writes nothing.
#[test]
fn bad_input_is_refused() {
    let dir = tempdir("bad");
    let out = dir.join("x.fmu");
    let o = imps()
        .arg("fmu")
        .arg(root().join("cases/hydrostatic_circle.toml"))
        .arg("-o")
        .arg(&out)
        .args(["--fmi-version", "4"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--fmi-version"));
    let o = imps()
        .arg("fmu")
        .arg(root().join("cases/hydrostatic_circle.toml"))
        .arg("-o")
        .arg(&out)
        .args(["--set", "numerics.dt=-1"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("dt"));
    assert!(!out.exists());
    let _ = std::fs::remove_dir_all(&dir);
}

/// Both versions: FMPy validates them, and a hydrostatic run of the paper's case
/// (l = 0.01) balances the fluid's weight on the wall within 3% at rest (measured: 1.4%;
/// at l = 0.02 the corrected model's pressure is 3% high).
#[test]
fn validated_and_hydrostatic_with_fmpy() {
    if !have_fmpy() {
        return;
    }
    let dir = tempdir("hydro");
    for version in [3, 2] {
        let fmu = make_fmu(&dir, version, &[]);
        let fmu = fmu.to_str().unwrap();
        let v = check(&["validate", fmu]);
        assert!(v["inputs"]
            .as_array()
            .unwrap()
            .iter()
            .any(|i| i == "input.radius"));
        let h = check(&["hydrostatic", fmu, "3.0", "0.03"]);
        assert!(h["relative_error"].as_f64().unwrap() < 0.03);
    }
    // A 3D case: three force components and centroid coordinates, `probe.z`.
    let sphere = dir.join("sphere.fmu");
    let o = imps()
        .arg("fmu")
        .arg(root().join("cases/hydrostatic_sphere.toml"))
        .arg("-o")
        .arg(&sphere)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v = check(&["validate", sphere.to_str().unwrap()]);
    let outputs = v["outputs"].as_array().unwrap();
    assert!(["force.z", "centroid.z"]
        .iter()
        .all(|n| outputs.iter().any(|o| o == n)));
    let _ = std::fs::remove_dir_all(&dir);
}

/// An input signal that widens the circle: the fluid falls and the wall force changes;
/// every output stays finite.
#[test]
fn input_moves_the_wall_with_fmpy() {
    if !have_fmpy() {
        return;
    }
    let dir = tempdir("moving");
    for version in [3, 2] {
        let fmu = make_fmu(&dir, version, COARSE);
        let fmu = fmu.to_str().unwrap();
        check(&["moving", fmu, "radius", "0.4", "0.43", "1.5", "1.65", "2.1"]);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Two instances in one process, stepped in turn, equal each run alone bit for bit; a
/// rolled-back step repeats bit for bit (also through serialisation); bad calls are
/// refused; a diverging step is a Discard the master recovers from by rolling back.
#[test]
fn instances_and_rollback_with_fmpy() {
    if !have_fmpy() {
        return;
    }
    let dir = tempdir("instances");
    for version in [3, 2] {
        let fmu = make_fmu(&dir, version, COARSE);
        let fmu = fmu.to_str().unwrap();
        check(&["interleaved", fmu, "12"]);
        check(&["threads", fmu, "20"]);
        check(&["rollback", fmu, "5"]);
        check(&["errors", fmu]);
    }
    // A step that diverges: with the wall's step limit lifted and without the step guard,
    // a jump of half a spacing into the fluid diverges within the step (with the limit it
    // runs on, tests/wall_jumps.rs): Discard, then a rollback goes on.
    for version in [3, 2] {
        let fmu = make_fmu(
            &dir,
            version,
            &[
                "numerics.spacing=0.02",
                "wall.max_step_displacement=1000",
                "numerics.guard.enabled=false",
            ],
        );
        check(&["discard", fmu.to_str().unwrap(), "40", "0.01"]);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Instantiating and freeing many instances does not grow the process.
#[test]
fn memory_over_many_instances_with_fmpy() {
    if !have_fmpy() {
        return;
    }
    let dir = tempdir("memory");
    let fmu = make_fmu(&dir, 3, COARSE);
    let m = check(&["memory", fmu.to_str().unwrap(), "12"]);
    assert!(m["growth_mb"].as_f64().unwrap() < 30.0);
    let _ = std::fs::remove_dir_all(&dir);
}
