//! `--vtu DIR` (docs/logs.md, "ParaView files"): the `.pvd` time index lists one `.vtu`
//! per frame of the case's output interval (and the final state), in order of time, and
//! the last file holds the final state bit for bit as `final.csv` has it; read here by a
//! small parser of the format and by `tools/check_vtu.py` (meshio, a reader this project
//! did not write) in 2D and 3D; a failed run leaves a valid time series ending with its
//! last state; a directory that cannot be made fails the run with its path; `imps serve`
//! takes the flag too.

use imps::scene::Scene;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn imps(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_imps"))
        .args(args)
        .output()
        .expect("imps runs")
}

/// A fresh directory under `target/`.
fn tmp(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("vtu-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn read_json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

/// The `(timestep, file)` entries of a `.pvd`.
fn pvd_entries(path: &Path) -> Vec<(f64, String)> {
    let text = std::fs::read_to_string(path).unwrap();
    assert!(text.starts_with("<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\""));
    assert!(text.trim_end().ends_with("</Collection>\n</VTKFile>"));
    let attr = |line: &str, key: &str| {
        let at = line.find(&format!("{key}=\"")).unwrap() + key.len() + 2;
        line[at..at + line[at..].find('"').unwrap()].to_string()
    };
    text.lines()
        .filter(|l| l.trim_start().starts_with("<DataSet "))
        .map(|l| (attr(l, "timestep").parse().unwrap(), attr(l, "file")))
        .collect()
}

/// Standard base64 (RFC 4648, padded) decoded.
fn base64_decode(s: &str) -> Vec<u8> {
    let val = |c: u8| match c {
        b'A'..=b'Z' => c - b'A',
        b'a'..=b'z' => c - b'a' + 26,
        b'0'..=b'9' => c - b'0' + 52,
        b'+' => 62,
        b'/' => 63,
        _ => panic!("not base64: {c}"),
    };
    let s = s.trim().as_bytes();
    assert_eq!(s.len() % 4, 0);
    let mut out = Vec::new();
    for q in s.chunks(4) {
        let pad = q.iter().filter(|&&c| c == b'=').count();
        let v = q[..4 - pad]
            .iter()
            .enumerate()
            .fold(0u32, |v, (k, &c)| v | u32::from(val(c)) << (18 - 6 * k));
        out.extend(&v.to_be_bytes()[1..4 - pad]);
    }
    out
}

/// A `.vtu` file read back: the attributes of each DataArray and its decoded bytes.
struct Vtu {
    text: String,
}

impl Vtu {
    fn read(path: &Path) -> Self {
        Self {
            text: std::fs::read_to_string(path).unwrap(),
        }
    }

    /// The `type` and `NumberOfComponents` of the array `name`, and its values' bytes
    /// (after checking the `UInt64` byte-count header).
    fn array(&self, name: &str) -> (String, usize, Vec<u8>) {
        let at = self
            .text
            .find(&format!("Name=\"{name}\""))
            .unwrap_or_else(|| panic!("no array {name}"));
        let open = self.text[..at].rfind("<DataArray ").unwrap();
        let end = at + self.text[at..].find('>').unwrap();
        let tag = &self.text[open..end];
        let attr = |key: &str| {
            tag.find(&format!(" {key}=\"")).map(|i| {
                let v = &tag[i + key.len() + 3..];
                v[..v.find('"').unwrap()].to_string()
            })
        };
        assert_eq!(attr("format").as_deref(), Some("binary"), "{tag}");
        let close = end + self.text[end..].find("</DataArray>").unwrap();
        let body = &self.text[end + 1..close];
        let bytes = base64_decode(body);
        let count = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
        assert_eq!(count, bytes.len() - 8, "{name}: byte count header");
        let comps = attr("NumberOfComponents").map_or(1, |c| c.parse().unwrap());
        (attr("type").unwrap(), comps, bytes[8..].to_vec())
    }

    fn f64s(&self, name: &str, comps: usize) -> Vec<f64> {
        let (ty, c, b) = self.array(name);
        assert_eq!((ty.as_str(), c), ("Float64", comps), "{name}");
        b.chunks(8)
            .map(|x| f64::from_le_bytes(x.try_into().unwrap()))
            .collect()
    }

    fn count(&self) -> usize {
        let at = self.text.find("NumberOfPoints=\"").unwrap() + 16;
        self.text[at..at + self.text[at..].find('"').unwrap()]
            .parse()
            .unwrap()
    }
}

/// `final.csv` as columns by name.
fn final_csv(path: &Path) -> std::collections::HashMap<String, Vec<f64>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let names: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    let mut cols: Vec<Vec<f64>> = vec![Vec::new(); names.len()];
    for l in lines {
        for (c, v) in l.split(',').enumerate() {
            cols[c].push(v.parse().unwrap());
        }
    }
    names.into_iter().zip(cols).collect()
}

/// The steps a run of `steps` steps from 0 has frames at: every `interval`-th (none for
/// 0), then the last one when it had none.
fn frame_steps(interval: usize, steps: usize) -> Vec<usize> {
    let mut s: Vec<usize> = (1..=steps)
        .filter(|k| interval > 0 && k % interval == 0)
        .collect();
    if s.last() != Some(&steps) {
        s.push(steps);
    }
    s
}

/// Run `case` with `--vtu` and `--out`, and check the time series against the case's
/// output interval and the last frame against `final.csv`, bit for bit; returns the
/// `.pvd` path and `final.csv`'s columns.
fn run_and_check(
    name: &str,
    case: &str,
    set: &[(&str, &str)],
    steps: usize,
) -> (PathBuf, std::collections::HashMap<String, Vec<f64>>) {
    let dir = tmp(name);
    let (vtu, out) = (dir.join("vtu"), dir.join("out"));
    let steps_arg = steps.to_string();
    let mut args = vec![
        "run",
        case,
        "--steps",
        &steps_arg,
        "-q",
        "--vtu",
        vtu.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    let sets: Vec<String> = set.iter().map(|(k, v)| format!("{k}={v}")).collect();
    for s in &sets {
        args.extend(["--set", s]);
    }
    let o = imps(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));

    let overrides: Vec<(String, String)> = set
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    let scene = Scene::load(Path::new(case), &overrides).unwrap();
    let (interval, dt, d) = (
        scene.case.output.interval,
        scene.case.numerics.dt,
        scene.case.dimension,
    );
    let pvd = vtu.join(format!("{}.pvd", scene.name));
    let entries = pvd_entries(&pvd);
    let want = frame_steps(interval, steps);
    assert!(want.len() > 1, "the case should have frames before the end");
    assert_eq!(entries.len(), want.len(), "{entries:?}");
    for ((t, file), step) in entries.iter().zip(&want) {
        assert_eq!(file, &format!("{}_{step:06}.vtu", scene.name));
        assert!((t - *step as f64 * dt).abs() < 1e-9, "{t} at step {step}");
        assert!(vtu.join(file).is_file());
    }
    assert!(entries.windows(2).all(|w| w[0].0 < w[1].0));
    // Only the listed files, nothing half-written.
    assert_eq!(std::fs::read_dir(&vtu).unwrap().count(), want.len() + 1);
    let summary = read_json(&out.join("summary.json"));
    assert_eq!(
        entries.last().unwrap().0,
        summary["simulated_time"].as_f64().unwrap()
    );

    let last = Vtu::read(&vtu.join(&entries.last().unwrap().1));
    let csv = final_csv(&out.join("final.csv"));
    let n = csv["id"].len();
    assert_eq!(last.count(), n);
    let axes = ["x", "y", "z"];
    let points = last.f64s("Points", 3);
    let velocity = last.f64s("velocity", 3);
    for k in 0..3 {
        for i in 0..n {
            let (x, v) = (points[3 * i + k], velocity[3 * i + k]);
            if k < d {
                assert_eq!(x.to_bits(), csv[axes[k]][i].to_bits(), "{} {i}", axes[k]);
                let vk = format!("v{}", axes[k]);
                assert_eq!(v.to_bits(), csv[&vk][i].to_bits(), "{vk} {i}");
            } else {
                assert_eq!((x, v), (0.0, 0.0), "2D z and vz");
            }
        }
    }
    for (array, col) in [("pressure", "p"), ("number_density", "n")] {
        let got = last.f64s(array, 1);
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&got), bits(&csv[col]), "{array}");
    }
    let (ty, _, ids) = last.array("id");
    assert_eq!(ty, "UInt32");
    let ids: Vec<f64> = ids
        .chunks(4)
        .map(|b| u32::from_le_bytes(b.try_into().unwrap()) as f64)
        .collect();
    assert_eq!(ids, csv["id"]);
    let (ty, _, surface) = last.array("free_surface");
    assert_eq!(ty, "UInt8");
    assert_eq!(surface.len(), n);
    assert!(surface.iter().all(|&s| s <= 1));
    // The free surface of a resting pool: some particles, not all.
    let on = surface.iter().filter(|&&s| s == 1).count();
    assert!(on > 0 && on < n, "{on} of {n} on the free surface");
    let (ty, _, types) = last.array("types");
    assert_eq!(ty, "UInt8");
    assert!(
        types.len() == n && types.iter().all(|&t| t == 1),
        "VTK_VERTEX cells"
    );
    (pvd, csv)
}

/// The Python interpreter of the readers: `IMPS_PYTHON` (set by `tools/test.sh` to its
/// virtual environment's), else `python3` from `PATH`.
fn python() -> std::ffi::OsString {
    std::env::var_os("IMPS_PYTHON").unwrap_or_else(|| "python3".into())
}

/// `tools/check_vtu.py` on `pvd` (meshio): its JSON summary, or `None` (skipped outside
/// CI) when the interpreter lacks meshio.
fn meshio_check(pvd: &Path, dimension: usize) -> Option<serde_json::Value> {
    let ok = Command::new(python())
        .args(["-c", "import meshio"])
        .status()
        .is_ok_and(|s| s.success());
    if !ok {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI: {:?} lacks meshio (tools/test.sh installs it)",
            python()
        );
        eprintln!("skipped: {:?} lacks meshio (run tools/test.sh)", python());
        return None;
    }
    let o = Command::new(python())
        .arg("tools/check_vtu.py")
        .arg(pvd)
        .args(["--dimension", &dimension.to_string(), "--dump-last"])
        .output()
        .unwrap();
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap_or_else(|e| {
        panic!("{e}: {}", String::from_utf8_lossy(&o.stderr));
    });
    assert!(o.status.success(), "{}", report["errors"]);
    Some(report)
}

/// What meshio read agrees with the files' contract and with `final.csv`, bit for bit.
fn check_meshio_report(
    report: &serde_json::Value,
    entries: &[(f64, String)],
    csv: &std::collections::HashMap<String, Vec<f64>>,
    dimension: usize,
) {
    assert_eq!(report["errors"].as_array().unwrap().len(), 0);
    let frames = report["frames"].as_array().unwrap();
    assert_eq!(frames.len(), entries.len());
    let n = csv["id"].len();
    for (f, (t, file)) in frames.iter().zip(entries) {
        assert_eq!(f["file"], file.as_str());
        assert_eq!(f["time"].as_f64().unwrap(), *t);
        assert_eq!(f["points"].as_u64().unwrap() as usize, n);
        assert_eq!(f["cells"]["vertex"].as_u64().unwrap() as usize, n);
        assert_eq!(
            f["point_data"]["velocity"],
            serde_json::json!(["float64", [n, 3]])
        );
        assert_eq!(
            f["point_data"]["pressure"],
            serde_json::json!(["float64", [n]])
        );
        assert_eq!(
            f["point_data"]["free_surface"],
            serde_json::json!(["uint8", [n]])
        );
        assert_eq!(f["point_data"]["id"], serde_json::json!(["uint32", [n]]));
        let step: usize = file.rsplit('_').next().unwrap()[..6].parse().unwrap();
        assert_eq!(f["step"].as_u64().unwrap() as usize, step);
    }
    let last = &report["last"];
    let axes = ["x", "y", "z"];
    for i in 0..n {
        // Floats come as their bits.
        let bits = |v: &serde_json::Value| v.as_u64().unwrap();
        let p = last["points"][i].as_array().unwrap();
        let v = last["velocity"][i].as_array().unwrap();
        for k in 0..dimension {
            assert_eq!(bits(&p[k]), csv[axes[k]][i].to_bits(), "{} {i}", axes[k]);
            let vk = format!("v{}", axes[k]);
            assert_eq!(bits(&v[k]), csv[&vk][i].to_bits(), "{vk} {i}");
        }
        for k in dimension..3 {
            assert_eq!((bits(&p[k]), bits(&v[k])), (0, 0), "z and vz in 2D");
        }
        assert_eq!(bits(&last["pressure"][i]), csv["p"][i].to_bits());
        assert_eq!(bits(&last["number_density"][i]), csv["n"][i].to_bits());
        assert_eq!(last["id"][i].as_u64().unwrap() as f64, csv["id"][i]);
        assert!(last["free_surface"][i].as_u64().unwrap() <= 1);
    }
}

/// The paper's case, 60 steps with frames every 25: frames at 25, 50 and the final 60.
#[test]
fn the_2d_time_series_holds_every_frame_and_the_final_state() {
    let (pvd, csv) = run_and_check(
        "circle",
        "cases/hydrostatic_circle.toml",
        &[("output.interval", "25")],
        60,
    );
    if let Some(report) = meshio_check(&pvd, 2) {
        check_meshio_report(&report, &pvd_entries(&pvd), &csv, 2);
    }
}

/// The sphere (flat model: no precomputation), 6 steps with frames every 3.
#[test]
fn the_3d_time_series_holds_every_frame() {
    let (pvd, csv) = run_and_check(
        "sphere",
        "cases/hydrostatic_sphere.toml",
        &[("wall.model", "flat"), ("output.interval", "3")],
        6,
    );
    if let Some(report) = meshio_check(&pvd, 3) {
        check_meshio_report(&report, &pvd_entries(&pvd), &csv, 3);
    }
}

/// A run that diverges (a step too long for the tight circle, which fails after a few
/// steps without the step guard) leaves a valid `.pvd` whose entries all exist, the last one the state the run
/// stopped in (after the failed step, between two output intervals), as in `final.csv`.
#[test]
fn a_failed_run_leaves_a_valid_time_series() {
    let dir = tmp("diverged");
    let (vtu, out) = (dir.join("vtu"), dir.join("out"));
    let o = imps(&[
        "run",
        "cases/hydrostatic_circle_tight.toml",
        "--set",
        "wall.model=flat",
        "--set",
        "numerics.dt=0.006",
        "--set",
        "start.settle_steps=0",
        "--set",
        "numerics.guard.enabled=false",
        "--set",
        "output.interval=4",
        "--steps",
        "200",
        "-q",
        "--vtu",
        vtu.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    let s = read_json(&out.join("summary.json"));
    let steps = s["steps"].as_u64().unwrap() as usize;
    assert!(s["error"].as_str().unwrap().contains("diverged") && steps < 200);
    let entries = pvd_entries(&vtu.join("hydrostatic_circle_tight.pvd"));
    assert_ne!(steps % 4, 0, "the run should stop between two frames");
    assert_eq!(entries.len(), steps / 4 + 1, "{entries:?}");
    for (_, file) in &entries {
        assert!(vtu.join(file).is_file(), "{file}");
        let text = std::fs::read_to_string(vtu.join(file)).unwrap();
        assert!(text.ends_with("</VTKFile>\n"), "{file} is whole");
    }
    assert!(entries.windows(2).all(|w| w[0].0 < w[1].0));
    // The last entry is the state the run stopped in, after the failed step (the one the
    // error names, after the `steps` completed), as `final.csv` has it.
    let failed = steps + 1;
    assert!(s["error"]
        .as_str()
        .unwrap()
        .contains(&format!("at step {failed}")));
    let last = &entries.last().unwrap().1;
    assert_eq!(last, &format!("hydrostatic_circle_tight_{failed:06}.vtu"));
    assert_eq!(std::fs::read_dir(&vtu).unwrap().count(), entries.len() + 1);
    let points = Vtu::read(&vtu.join(last)).f64s("Points", 3);
    let csv = final_csv(&out.join("final.csv"));
    let xs: Vec<u64> = points.chunks(3).map(|p| p[0].to_bits()).collect();
    assert_eq!(xs, csv["x"].iter().map(|x| x.to_bits()).collect::<Vec<_>>());
}

/// `--vtu` into a path under a regular file: the run fails at once (status 1) with the
/// directory in the message.
#[test]
fn an_unwritable_directory_fails_the_run_with_its_path() {
    let dir = tmp("unwritable");
    let file = dir.join("a_file");
    std::fs::write(&file, "").unwrap();
    let target = file.join("vtu");
    let o = imps(&[
        "run",
        "cases/hydrostatic_circle_tight.toml",
        "--set",
        "wall.model=flat",
        "--steps",
        "3",
        "-q",
        "--vtu",
        target.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("cannot create directory") && err.contains(target.to_str().unwrap()),
        "{err}"
    );
}

/// `imps serve --vtu DIR` (free-running on loopback, no client) writes the same files at
/// its `--interval`, and the final state.
#[test]
fn serve_writes_the_time_series_too() {
    let dir = tmp("serve");
    let o = imps(&[
        "serve",
        "cases/hydrostatic_circle_tight.toml",
        "--set",
        "wall.model=flat",
        "--name",
        "vtu_test",
        "--listen",
        "tcp/127.0.0.1:0",
        "--steps",
        "12",
        "--interval",
        "5",
        "--vtu",
        dir.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let entries = pvd_entries(&dir.join("hydrostatic_circle_tight.pvd"));
    let files: Vec<&str> = entries.iter().map(|(_, f)| f.as_str()).collect();
    assert_eq!(
        files,
        [5, 10, 12].map(|s| format!("hydrostatic_circle_tight_{s:06}.vtu"))
    );
    let n = Vtu::read(&dir.join(files[2])).f64s("pressure", 1).len();
    let summary: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(n as u64, summary["run"]["particles"].as_u64().unwrap());
}
