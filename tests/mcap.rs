//! The MCAP log (`--mcap FILE`, `docs/logs.md`): read back with the `mcap` crate (every
//! channel's schema and message count, the attachment and the metadata) and with clients
//! this project did not write (`tools/check_mcap.py`: the Python `mcap` package with CRC
//! checks, `foxglove-schemas-protobuf`, `jsonschema`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn imps(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_imps"))
        .args(args)
        .output()
        .expect("imps runs")
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("imps-mcap-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn ok(o: &Output) {
    assert!(
        o.status.success(),
        "imps failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// The Python interpreter with the clients (`IMPS_PYTHON`, set by `tools/test.sh`).
fn python() -> std::ffi::OsString {
    std::env::var_os("IMPS_PYTHON").unwrap_or_else(|| "python3".into())
}

/// `tools/check_mcap.py FILE`: what Python's readers found, as JSON.
fn check_with_python(path: &Path) -> serde_json::Value {
    let o = Command::new(python())
        .arg("tools/check_mcap.py")
        .arg(path)
        .output()
        .expect("python runs");
    assert!(
        o.status.success(),
        "check_mcap.py failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).expect("JSON")
}

/// Per topic: schema name, schema encoding, message encoding and message count, read
/// with the `mcap` crate.
type Topics = BTreeMap<String, (String, String, String, usize)>;

fn topics(bytes: &[u8]) -> Topics {
    let mut t = Topics::new();
    for m in mcap::MessageStream::new(bytes).unwrap() {
        let m = m.unwrap();
        let s = m
            .channel
            .schema
            .as_ref()
            .expect("every channel has a schema");
        let e = t.entry(m.channel.topic.clone()).or_insert((
            s.name.clone(),
            s.encoding.clone(),
            m.channel.message_encoding.clone(),
            0,
        ));
        e.3 += 1;
    }
    t
}

/// Attachments by name: media type and bytes.
type Attachments = BTreeMap<String, (String, Vec<u8>)>;

/// The metadata record `imps` and the attachments, read with the `mcap` crate.
fn metadata_and_attachments(bytes: &[u8]) -> (BTreeMap<String, String>, Attachments) {
    let summary = mcap::Summary::read(bytes)
        .unwrap()
        .expect("a summary section");
    let mut meta = BTreeMap::new();
    for idx in &summary.metadata_indexes {
        let m = mcap::read::metadata(bytes, idx).unwrap();
        if m.name == "imps" {
            meta = m.metadata;
        }
    }
    let mut atts = BTreeMap::new();
    for idx in &summary.attachment_indexes {
        let a = mcap::read::attachment(bytes, idx).unwrap();
        atts.insert(a.name.clone(), (a.media_type.clone(), a.data.into_owned()));
    }
    (meta, atts)
}

fn csv_columns(path: &Path) -> BTreeMap<String, Vec<f64>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let names: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    let mut cols: BTreeMap<String, Vec<f64>> = names.iter().map(|n| (n.clone(), vec![])).collect();
    for l in lines {
        for (n, v) in names.iter().zip(l.split(',')) {
            cols.get_mut(n).unwrap().push(v.parse().unwrap());
        }
    }
    cols
}

/// The command: every channel, its schema and its count; the attachment is the
/// case as run, the metadata the run's facts; the last frame is the final state of
/// `final.csv`, bit for bit; and Python's readers agree.
#[test]
fn a_run_log_holds_every_channel_the_case_and_its_facts() {
    let dir = tmp("run");
    let log = dir.join("r.mcap");
    let out = dir.join("out");
    let o = imps(&[
        "run",
        "cases/hydrostatic_circle.toml",
        "--steps",
        "60",
        "--mcap",
        log.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--set",
        "wall.model=flat",
        "-q",
    ]);
    ok(&o);
    let bytes = std::fs::read(&log).unwrap();
    let t = topics(&bytes);
    let p = "imps/hydrostatic_circle";
    let want = |name: &str, enc: &str, menc: &str, n: usize| {
        (name.to_string(), enc.to_string(), menc.to_string(), n)
    };
    // 60 steps, a frame every 10 (the default interval of a logged run).
    assert_eq!(
        t[&format!("{p}/frame")],
        want("foxglove.PointCloud", "protobuf", "protobuf", 6)
    );
    assert_eq!(
        t[&format!("{p}/frame_attachment")],
        want("imps.FrameAttachment", "jsonschema", "json", 6)
    );
    assert_eq!(
        t[&format!("{p}/stats")],
        want("imps.StepStats", "jsonschema", "json", 60)
    );
    assert_eq!(
        t[&format!("{p}/wall")],
        want("foxglove.SceneUpdate", "protobuf", "protobuf", 1)
    );
    assert_eq!(
        t[&format!("{p}/summary")],
        want("imps.Summary", "jsonschema", "json", 1)
    );
    assert_eq!(
        t.len(),
        5,
        "no wall updates and no error in this run: {t:?}"
    );

    let (meta, atts) = metadata_and_attachments(&bytes);
    assert_eq!(meta["dimension"], "2");
    assert_eq!(meta["spacing"], "0.01");
    assert_eq!(meta["wall_model"], "flat");
    assert_eq!(meta["prefix"], p);
    assert_eq!(meta["imps_version"], env!("CARGO_PKG_VERSION"));
    let effects: Vec<String> = serde_json::from_str(&meta["effects"]).unwrap();
    assert!(effects.contains(&"gravity".to_string()));
    let params: serde_json::Value = serde_json::from_str(&meta["params"]).unwrap();
    assert_eq!(params["radius"]["value"], 0.4);
    let (media, case) = &atts["case.toml"];
    assert_eq!(media, "application/toml");
    assert_eq!(case, &std::fs::read(out.join("case.toml")).unwrap());

    let py = check_with_python(&log);
    assert_eq!(py["compression"], serde_json::json!(["zstd"]));
    assert!(py["chunks"].as_u64().unwrap() >= 1);
    let steps: Vec<u64> = py["frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["step"].as_u64().unwrap())
        .collect();
    assert_eq!(steps, [10, 20, 30, 40, 50, 60]);
    let stats: Vec<u64> = serde_json::from_value(py["stats_steps"].clone()).unwrap();
    assert_eq!(stats, (1..=60).collect::<Vec<u64>>());
    assert_eq!(py["walls"][0]["lines"], 1, "the circle is one closed line");
    assert!(py["walls"][0]["line_points"].as_u64().unwrap() > 100);
    assert_eq!(py["summary"]["steps"], 60);
    // The last frame is the final state: the same values as final.csv.
    let csv = csv_columns(&out.join("final.csv"));
    let last = &py["last_frame"];
    let col = |name: &str| -> Vec<f64> { serde_json::from_value(last[name].clone()).unwrap() };
    assert_eq!(col("x"), csv["x"]);
    assert_eq!(col("y"), csv["y"]);
    assert_eq!(col("pressure"), csv["p"]);
    assert_eq!(col("id"), csv["id"]);
    assert!(col("z").iter().all(|&z| z == 0.0));
}

/// A moving wall: every change is logged with its recompute, and the wall is drawn again
/// where it moved.
#[test]
fn a_moving_wall_is_logged_where_it_moves() {
    let dir = tmp("piston");
    let log = dir.join("p.mcap");
    // The piston's ramp from the first step on.
    let case = std::fs::read_to_string("cases/piston_tank.toml").unwrap();
    let ramp = "to = 0.08\nstart = 0.6\nend = 2.6";
    assert!(case.contains(ramp), "test setup: the case's ramp");
    let case_path = dir.join("piston_tank.toml");
    std::fs::write(
        &case_path,
        case.replace(ramp, "to = 0.01\nstart = 0.0\nend = 0.06"),
    )
    .unwrap();
    ok(&imps(&[
        "run",
        case_path.to_str().unwrap(),
        "--steps",
        "30",
        "--interval",
        "10",
        "--set",
        "start.settle_steps=0",
        "--set",
        "wall.model=flat",
        "--mcap",
        log.to_str().unwrap(),
        "-q",
    ]));
    let bytes = std::fs::read(&log).unwrap();
    let t = topics(&bytes);
    let p = "imps/piston_tank";
    let updates = t[&format!("{p}/wall_update")].3;
    assert!(
        updates >= 29,
        "the ramp changes the wall every step: {updates}"
    );
    // The start, and the first frame after changes (steps 10, 20, 30).
    assert_eq!(t[&format!("{p}/wall")].3, 4);
    let py = check_with_python(&log);
    let walls = py["walls"].as_array().unwrap();
    assert!(walls
        .windows(2)
        .all(|w| w[0]["log_time"].as_u64() < w[1]["log_time"].as_u64()));
}

/// A diverged run's log is complete and ends with its error.
#[test]
fn a_diverged_run_log_ends_with_its_error() {
    let dir = tmp("diverged");
    let log = dir.join("d.mcap");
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
        "--mcap",
        log.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    let py = check_with_python(&log);
    let errors = py["errors"].as_array().unwrap();
    assert_eq!(errors.len(), 1);
    let reason = errors[0]["reason"].as_str().unwrap();
    assert!(
        reason.starts_with("the run ended: ") && reason.contains("diverged"),
        "{reason}"
    );
    assert!(py["summary"]["error"]
        .as_str()
        .unwrap()
        .contains("diverged"));
    // The last frame is the state the run stopped in: after the steps completed, in the
    // failed one.
    let steps = py["summary"]["steps"].as_u64().unwrap();
    let last = py["frames"].as_array().unwrap().last().unwrap()["step"]
        .as_u64()
        .unwrap();
    assert!(
        last == steps || last == steps + 1,
        "{last} after {steps} steps"
    );
}

/// A 3D run draws its wall as a triangle mesh.
#[test]
fn a_3d_log_draws_the_wall_as_a_mesh() {
    let dir = tmp("sphere");
    let log = dir.join("s.mcap");
    ok(&imps(&[
        "run",
        "cases/hydrostatic_sphere.toml",
        "--steps",
        "3",
        "--set",
        "wall.model=flat",
        "--set",
        "start.settle_steps=0",
        "--mcap",
        log.to_str().unwrap(),
        "-q",
    ]));
    let py = check_with_python(&log);
    assert!(py["walls"][0]["triangles"].as_u64().unwrap() > 500);
    assert_eq!(py["walls"][0]["lines"], 0);
    assert_eq!(py["metadata"]["imps"]["dimension"], "3");
}

/// A log that cannot be created is a clear error before the run.
#[test]
fn an_unwritable_log_is_a_clear_error() {
    let o = imps(&[
        "run",
        "cases/hydrostatic_circle.toml",
        "--steps",
        "1",
        "--mcap",
        "/nonexistent-dir/x.mcap",
        "-q",
    ]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("/nonexistent-dir/x.mcap"), "{err}");
}

/// A log fed back through the MCAP sink (`imps::replay::feed`, what `imps replay --rrd`
/// converts with) gives the same frames, attachments, stats and wall updates.
#[test]
fn a_log_fed_to_a_sink_gives_the_same_messages() {
    use imps::replay::{feed::feed, Recording};
    let dir = tmp("feed");
    let case = std::fs::read_to_string("cases/piston_tank.toml").unwrap();
    let ramp = "to = 0.08\nstart = 0.6\nend = 2.6";
    let case_path = dir.join("piston_tank.toml");
    std::fs::write(
        &case_path,
        case.replace(ramp, "to = 0.003\nstart = 0.0\nend = 0.0375"),
    )
    .unwrap();
    let a = dir.join("a.mcap");
    ok(&imps(&[
        "run",
        case_path.to_str().unwrap(),
        "--steps",
        "25",
        "--interval",
        "10",
        "--set",
        "start.settle_steps=0",
        "--set",
        "wall.model=flat",
        "--mcap",
        a.to_str().unwrap(),
        "-q",
    ]));
    let rec = Recording::read(&a).unwrap();
    let b = dir.join("b.mcap");
    let mut sink = imps::io::mcap::McapSink::create(&b, None).unwrap();
    feed::<2>(&rec, &mut sink).unwrap();
    let again = Recording::read(&b).unwrap();
    assert_eq!(rec.frames.len(), 3, "steps 10, 20 and the final 25");
    assert_eq!(again.frames.len(), rec.frames.len());
    for (x, y) in rec.frames.iter().zip(&again.frames) {
        assert!(x.data == y.data, "frame {}: bytes differ", x.step);
        assert_eq!(x.attachment, y.attachment);
        assert_eq!(x.log_time, y.log_time);
    }
    assert_eq!(again.stats.len(), 25);
    for (step, s) in &rec.stats {
        let (u, v): (serde_json::Value, serde_json::Value) = (
            serde_json::from_str(&s.text).unwrap(),
            serde_json::from_str(&again.stats[step].text).unwrap(),
        );
        for key in [
            "time",
            "ppe_iterations",
            "max_speed",
            "params",
            "wall_updates",
        ] {
            assert_eq!(u[key], v[key], "step {step}: `{key}`");
        }
    }
    let texts = |r: &Recording| {
        r.wall_updates
            .iter()
            .map(|w| w.text.clone())
            .collect::<Vec<_>>()
    };
    assert_eq!(texts(&rec), texts(&again));
    assert_eq!(again.walls.len(), rec.walls.len());
    assert_eq!(again.case_text, rec.case_text);
}

/// The case file's `[output] mcap` asks for the log as `--mcap` does.
#[test]
fn the_case_file_can_ask_for_the_log() {
    let dir = tmp("case-key");
    let log = dir.join("c.mcap");
    ok(&imps(&[
        "run",
        "cases/hydrostatic_circle.toml",
        "--steps",
        "3",
        "--set",
        "wall.model=flat",
        "--set",
        &format!("output.mcap={:?}", log.to_str().unwrap()),
        "-q",
    ]));
    let t = topics(&std::fs::read(&log).unwrap());
    assert_eq!(t["imps/hydrostatic_circle/stats"].3, 3);
}
