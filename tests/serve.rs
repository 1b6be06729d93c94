//! `imps serve` over Zenoh, on loopback only: each test starts the binary listening on an
//! explicit `tcp/127.0.0.1:<port>` endpoint (multicast scouting off) and talks to it from a
//! separate Zenoh session, through the documented key space (docs/zenoh.md).

use imps::io::foxglove::{columns, decode_point_cloud};
use imps::serve::session::{config, SessionOptions};
use serde_json::{json, Value};
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};
use zenoh::pubsub::Subscriber;
use zenoh::sample::Sample;
use zenoh::{Session, Wait};

const CASE: &str = "cases/hydrostatic_circle_tight.toml";
/// A shorter precomputation than the case's (3000 iterations): the tests check the
/// plumbing, not the model.
const FAST: [&str; 4] = [
    "--set",
    "wall.correction.surface_iterations=200",
    "--set",
    "wall.correction.volume_iterations=200",
];

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A running `imps serve`, killed when dropped.
struct Server {
    child: Child,
    endpoint: String,
    particles: usize,
    stderr: mpsc::Receiver<String>,
}

impl Server {
    fn start(name: &str, extra: &[&str]) -> Server {
        Server::start_case(CASE, name, extra)
    }

    fn start_case(case: &str, name: &str, extra: &[&str]) -> Server {
        let mut args = vec!["serve", case, "--name", name];
        args.extend_from_slice(&FAST);
        args.extend_from_slice(extra);
        Server::spawn(&args, name)
    }

    /// `imps replay LOG --name NAME EXTRA...`.
    fn replay(log: &std::path::Path, name: &str, extra: &[&str]) -> Server {
        let mut args = vec!["replay", log.to_str().unwrap(), "--name", name];
        args.extend_from_slice(extra);
        Server::spawn(&args, name)
    }

    /// Run `imps ARGS --listen <a free port>` until its ready line.
    fn spawn(args: &[&str], name: &str) -> Server {
        let endpoint = format!("tcp/127.0.0.1:{}", free_port());
        let mut args = args.to_vec();
        args.extend(["--listen", endpoint.as_str()]);
        let mut child = Command::new(env!("CARGO_BIN_EXE_imps"))
            .args(&args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("imps serve starts");
        let (tx, rx) = mpsc::channel();
        let err = child.stderr.take().unwrap();
        std::thread::spawn(move || {
            for line in BufReader::new(err).lines().map_while(Result::ok) {
                eprintln!("[server] {line}");
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        // Owned at once, so that a failing test kills it (Drop).
        let mut srv = Server {
            child,
            endpoint,
            particles: 0,
            stderr: rx,
        };
        let t0 = Instant::now();
        loop {
            let line = srv
                .stderr
                .recv_timeout(Duration::from_secs(300).saturating_sub(t0.elapsed()))
                .expect("the server gets ready");
            if let Some(rest) = line.split_once("ready: ").map(|(_, r)| r) {
                assert!(
                    rest.starts_with(&format!("imps/{name} on {}", srv.endpoint)),
                    "{line}"
                );
                srv.particles = rest
                    .split_once('(')
                    .and_then(|(_, r)| r.split_whitespace().next())
                    .and_then(|n| n.parse().ok())
                    .expect("particle count in the ready line");
                return srv;
            }
        }
    }

    fn client(&self) -> Session {
        let opts = SessionOptions {
            listen: vec![],
            connect: vec![self.endpoint.clone()],
        };
        zenoh::open(config(&opts).unwrap()).wait().unwrap()
    }

    /// Wait for the process to end by itself; its stdout (the summary JSON).
    fn wait(mut self) -> Value {
        let status = self.child.wait().unwrap();
        let mut out = String::new();
        std::io::Read::read_to_string(self.child.stdout.as_mut().unwrap(), &mut out).unwrap();
        assert!(status.success(), "server failed: {out}");
        while self.stderr.try_recv().is_ok() {}
        serde_json::from_str(&out).unwrap()
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A subscription (undeclared when dropped) feeding a channel.
type Sub = (Subscriber<()>, mpsc::Receiver<Sample>);

fn subscribe(s: &Session, key: String) -> Sub {
    let (tx, rx) = mpsc::channel();
    let sub = s
        .declare_subscriber(key)
        .callback(move |x| {
            let _ = tx.send(x);
        })
        .wait()
        .unwrap();
    (sub, rx)
}

fn json_of(s: &Sample) -> Value {
    serde_json::from_slice(&s.payload().to_bytes()).unwrap()
}

/// A query's one reply: `Ok(json)` or `Err(json)` for an error reply.
fn query(s: &Session, key: String, payload: &str) -> Result<Value, Value> {
    let replies = s
        .get(key)
        .payload(payload.to_string())
        .timeout(Duration::from_secs(60))
        .wait()
        .unwrap();
    let reply = replies
        .recv_timeout(Duration::from_secs(60))
        .unwrap()
        .expect("a reply");
    match reply.result() {
        Ok(sample) => Ok(json_of(sample)),
        Err(e) => Err(serde_json::from_slice(&e.payload().to_bytes()).unwrap()),
    }
}

fn put(s: &Session, key: String, payload: &str) {
    s.put(key, payload.to_string()).wait().unwrap();
}

fn recv(rx: &mpsc::Receiver<Sample>) -> Sample {
    rx.recv_timeout(Duration::from_secs(60)).expect("a sample")
}

/// The frame's attachment `{"step", "time", "params"}`.
fn meta(s: &Sample) -> Value {
    serde_json::from_slice(&s.attachment().expect("an attachment").to_bytes()).unwrap()
}

fn error_reason(rx: &mpsc::Receiver<Sample>) -> String {
    let e = json_of(&recv(rx));
    e["reason"].as_str().unwrap().to_string()
}

/// Free-running: frames decode as `foxglove.PointCloud` with the right particle count and
/// a hydrostatic pressure field; a parameter put shows in the next frames and in the stats
/// with the `C_m` recompute counted; a step request is rejected.
#[test]
fn free_running_frames_and_parameter_change() {
    let srv = Server::start("free", &["--steps", "200000", "--interval", "5"]);
    let s = srv.client();
    let (_frames, frames) = subscribe(&s, "imps/free/frame".into());
    let (_stats, stats) = subscribe(&s, "imps/free/stats".into());
    let (_errors, errors) = subscribe(&s, "imps/free/error".into());

    // Let the fluid settle under gravity (the case ramps it in over 300 steps).
    let mut f = recv(&frames);
    while meta(&f)["step"].as_u64().unwrap() < 400 {
        f = recv(&frames);
    }
    assert_eq!(
        f.encoding().to_string(),
        "application/protobuf;foxglove.PointCloud"
    );
    let pc = decode_point_cloud(&f.payload().to_bytes()).unwrap();
    let cols = columns(&pc).unwrap();
    let col = |name: &str| &cols.iter().find(|(n, _)| n == name).unwrap().1;
    let (y, p, n) = (col("y"), col("pressure"), col("number_density"));
    assert_eq!(p.len(), srv.particles);
    assert!(p.iter().chain(n).all(|v| v.is_finite()));
    // Hydrostatic: the deep particles carry rho g h, the shallow ones little.
    let mean = |sel: &dyn Fn(f64) -> bool| {
        let v: Vec<f64> = y
            .iter()
            .zip(p)
            .filter(|(y, _)| sel(**y))
            .map(|(_, p)| *p)
            .collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    let (deep, shallow) = (mean(&|y| y < -0.11), mean(&|y| y > -0.03));
    assert!(deep > 800.0 && deep < 1500.0, "deep mean pressure {deep}");
    assert!(shallow < 400.0, "shallow mean pressure {shallow}");
    assert_eq!(meta(&f)["params"]["radius"], 0.15);

    // A step request while free-running is rejected, and the run goes on.
    let e = query(&s, "imps/free/step".into(), "3").unwrap_err();
    assert!(e["reason"].as_str().unwrap().contains("--lockstep"), "{e}");
    assert!(error_reason(&errors).contains("--lockstep"));

    let t_put = Instant::now();
    put(&s, "imps/free/param/radius".into(), "0.148");
    let (mut latency, mut seen) = (None, 0);
    while seen < 3 {
        let f = recv(&frames);
        if meta(&f)["params"]["radius"] == 0.148 {
            latency.get_or_insert(t_put.elapsed());
            seen += 1;
            let pc = decode_point_cloud(&f.payload().to_bytes()).unwrap();
            assert_eq!(columns(&pc).unwrap()[6].1.len(), srv.particles);
        }
    }
    eprintln!(
        "put-to-frame latency: {:.2} ms",
        latency.unwrap().as_secs_f64() * 1e3
    );
    let st = loop {
        let st = json_of(&recv(&stats));
        if st["params"]["radius"] == 0.148 {
            break st;
        }
    };
    // The server's own put-to-frame latency (from the put's arrival to the publication of
    // the frame) ended with that frame, and lies within the one seen here.
    let server = &st["put_to_frame"];
    assert_eq!(
        (&server["count"], &server["waiting"]),
        (&json!(1), &json!(0)),
        "{st}"
    );
    let server_latency = server["last_seconds"].as_f64().unwrap();
    assert!(
        server_latency > 0.0 && server_latency <= latency.unwrap().as_secs_f64(),
        "server {server_latency} s, client {latency:?}: {st}"
    );
    // 0.002 m into the fluid is 0.2 l: four parts of the 0.05 l step limit, the last one
    // completes it.
    let w = &st["wall_updates"];
    assert_eq!(w["updates"], 4, "{st}");
    assert_eq!(w["limited_steps"], 3, "{st}");
    // The change was stepped at once on the estimate of C_m; the exact values follow from
    // the refresh thread, and no step waits for them (`when_ready` under serve).
    assert!(
        st["wall_updates"]["estimated_steps"].as_u64().unwrap() > 0,
        "{st}"
    );
    let t_exact = Instant::now();
    let st = loop {
        let st = json_of(&recv(&stats));
        if st["wall_updates"]["exact_arrivals"].as_u64().unwrap() >= 1
            && st["wall_updates"]["correction"] == "exact"
        {
            break st;
        }
        assert!(
            t_exact.elapsed() < Duration::from_secs(60),
            "no exact C_m: {st}"
        );
    };
    let w = &st["wall_updates"];
    assert!(w["recomputes"].as_u64().unwrap() >= 1, "{st}");
    assert!(w["nodes_recomputed"].as_u64().unwrap() > 0, "{st}");
    assert_eq!(
        w["refresh_wait_seconds"], 0.0,
        "a step waited for the refresh: {st}"
    );
    eprintln!(
        "exact C_m after {:.3} s (refresh latency {} s, largest |C_est - C_exact| {})",
        t_exact.elapsed().as_secs_f64(),
        w["last_refresh_latency"],
        w["last_estimate_gap"]
    );
    for key in [
        "step",
        "time",
        "ppe_iterations",
        "ppe_residual",
        "max_speed",
        "frame_publish_seconds",
    ] {
        assert!(st.get(key).is_some(), "stats lack `{key}`: {st}");
    }
    eprintln!(
        "recompute: {} nodes in {:.4} s; frame publication {:.3} ms per frame",
        w["nodes_recomputed"],
        w["last_recompute_seconds"],
        1e3 * st["frame_publish_seconds"].as_f64().unwrap()
    );
    // The params query answers the new value and the range.
    let q = query(&s, "imps/free/params".into(), "").unwrap();
    assert_eq!(q["radius"]["value"], 0.148);
    assert_eq!(q["radius"]["min"], 0.05);
    assert_eq!(q["radius"]["max"], 2.0);
    s.close().wait().unwrap();
}

/// Lock-step: the process stands still until asked, then advances exactly N steps per
/// request and replies with the step reached and the stats; a frame follows each request.
#[test]
fn lockstep_advances_exactly_n_steps() {
    let srv = Server::start(
        "lock",
        &["--lockstep", "--interval", "1000", "--steps", "40"],
    );
    let s = srv.client();
    let (_frames, frames) = subscribe(&s, "imps/lock/frame".into());
    std::thread::sleep(Duration::from_millis(500));
    assert!(
        frames.try_recv().is_err(),
        "a lock-step process stepped by itself"
    );
    let r = query(&s, "imps/lock/step".into(), "5").unwrap();
    assert_eq!(r["step"], 5, "{r}");
    assert_eq!(r["stats"]["step"], 5);
    assert_eq!(meta(&recv(&frames))["step"], 5);
    let r = query(&s, "imps/lock/step".into(), "").unwrap();
    assert_eq!(r["step"], 6, "{r}");
    std::thread::sleep(Duration::from_millis(300));
    let r = query(&s, "imps/lock/step".into(), "10").unwrap();
    assert_eq!(r["step"], 16, "{r}");
    // A put advances too (no reply), and a parameter put waits for the next step.
    put(&s, "imps/lock/param/radius".into(), "0.148");
    put(&s, "imps/lock/step".into(), "4");
    let r = query(&s, "imps/lock/step".into(), "1").unwrap();
    assert_eq!(r["step"], 21, "{r}");
    assert_eq!(r["stats"]["params"]["radius"], 0.148);
    // In four steps of the 0.05 l step limit (0.2 l into the fluid).
    assert_eq!(r["stats"]["wall_updates"]["updates"], 4);
    let steps: Vec<u64> = frames
        .try_iter()
        .map(|f| meta(&f)["step"].as_u64().unwrap())
        .collect();
    assert_eq!(steps, [6, 16, 20, 21]);
    // The step limit: 19 steps are left.
    let e = query(&s, "imps/lock/step".into(), "20").unwrap_err();
    assert!(e["reason"].as_str().unwrap().contains("limit"), "{e}");
    let r = query(&s, "imps/lock/step".into(), "19").unwrap();
    assert_eq!(r["step"], 40);
    s.close().wait().unwrap();
    let summary = srv.wait();
    assert_eq!(summary["steps"], 40);
    assert_eq!(summary["params_applied"], 1);
    assert_eq!(summary["rejected"], 1);
}

/// Every kind of bad input gets an error (on the error key, and as the reply of a query)
/// and changes nothing: the run goes on with its parameters as they were.
#[test]
fn bad_input_is_rejected_and_the_run_continues() {
    let srv = Server::start("bad", &["--lockstep", "--interval", "1000"]);
    let s = srv.client();
    let (_errors, errors) = subscribe(&s, "imps/bad/error".into());
    let r = query(&s, "imps/bad/step".into(), "2").unwrap();
    assert_eq!(r["step"], 2);
    let cases = [
        ("imps/bad/param/radus", "0.14", "unknown parameter `radus`"),
        ("imps/bad/param/radius", "NaN", "not finite"),
        ("imps/bad/param/radius", "inf", "not finite"),
        ("imps/bad/param/radius", "5.0", "out of range [0.05, 2]"),
        ("imps/bad/param/radius", "0.01", "out of range"),
        ("imps/bad/param/radius", "0.14 m", "not a number"),
        ("imps/bad/param/radius", "", "not a number"),
        (
            "imps/bad/param/radius/x",
            "0.14",
            "unknown parameter `radius/x`",
        ),
        ("imps/bad/step", "many", "not a positive whole number"),
        ("imps/bad/step", "-3", "not a positive whole number"),
        ("imps/bad/step", "0", "outside"),
    ];
    for (key, payload, needle) in cases {
        put(&s, key.into(), payload);
        let e = json_of(&recv(&errors));
        assert_eq!(e["key"], key, "{e}");
        assert_eq!(e["payload"], payload, "{e}");
        let reason = e["reason"].as_str().unwrap();
        assert!(
            reason.contains(needle),
            "{key} `{payload}`: `{reason}` lacks `{needle}`"
        );
    }
    // Invalid UTF-8.
    s.put("imps/bad/param/radius", vec![0xffu8, 0xfe])
        .wait()
        .unwrap();
    assert!(error_reason(&errors).contains("not UTF-8"));
    // A delete is no value.
    s.delete("imps/bad/param/radius").wait().unwrap();
    assert!(error_reason(&errors).contains("delete"));
    // A malformed step query gets an error reply as well.
    let e = query(&s, "imps/bad/step".into(), "1.5").unwrap_err();
    assert!(
        e["reason"].as_str().unwrap().contains("whole number"),
        "{e}"
    );
    assert!(error_reason(&errors).contains("whole number"));
    // Nothing changed, and the run continues: good input after bad.
    let q = query(&s, "imps/bad/params".into(), "").unwrap();
    assert_eq!(q["radius"]["value"], 0.15);
    put(&s, "imps/bad/param/radius".into(), "0.153");
    // 0.3 l: six steps of the 0.05 l step limit.
    let r = query(&s, "imps/bad/step".into(), "6").unwrap();
    assert_eq!(r["step"], 8);
    assert_eq!(r["stats"]["params"]["radius"], 0.153);
    assert_eq!(r["stats"]["rejected"], 14);
    assert!(errors.try_recv().is_err());
    s.close().wait().unwrap();
}

/// Whether the Python clients are installed (CI: they must be; elsewhere the test is
/// skipped with a note).
fn python_has_clients() -> bool {
    let ok = Command::new(python())
        .args(["-c", "import zenoh, foxglove_schemas_protobuf"])
        .status()
        .is_ok_and(|s| s.success());
    if !ok {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI: {:?} lacks eclipse-zenoh / foxglove-schemas-protobuf (tools/test.sh installs them)",
            python()
        );
        eprintln!(
            "skipped: {:?} lacks eclipse-zenoh / foxglove-schemas-protobuf (run tools/test.sh)",
            python()
        );
    }
    ok
}

/// The Python interpreter of the example controller: `IMPS_PYTHON` (set by `tools/test.sh`
/// to its virtual environment's), else `python3` from `PATH`.
fn python() -> std::ffi::OsString {
    std::env::var_os("IMPS_PYTHON").unwrap_or_else(|| "python3".into())
}

/// The example controller (Python, `eclipse-zenoh` and Foxglove's published schemas)
/// against the server: the wire format read by code this project did not write.
#[test]
fn python_controller_drives_the_server() {
    if !python_has_clients() {
        return;
    }
    // The piston tank without its schedule: the controller moves the piston (a wall
    // velocity enters the step, the case has the `moving_wall` effect).
    let srv = Server::start_case(
        "cases/piston_tank.toml",
        "py",
        &[
            "--steps",
            "200000",
            "--interval",
            "5",
            "--set",
            "schedule=[]",
        ],
    );
    let o = Command::new(python())
        .args([
            "tools/zenoh_controller.py",
            "--connect",
            &srv.endpoint,
            "--name",
            "py",
            "--param",
            "piston",
            "--amplitude",
            "0.002",
            "--period",
            "12",
            "--frames",
            "24",
            "--check-errors",
        ])
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    eprintln!("{out}{}", String::from_utf8_lossy(&o.stderr));
    assert!(o.status.success(), "controller failed");
    let frames: Vec<&str> = out.lines().filter(|l| l.starts_with("frame ")).collect();
    assert_eq!(frames.len(), 24);
    let count = format!("particles={}", srv.particles);
    assert!(frames
        .iter()
        .all(|l| l.contains(&count) && l.contains("foxglove.PointCloud")));
    assert!(out.contains("rejected as expected: payload `not-a-number` is not a number"));
    let summary: Value = serde_json::from_str(
        out.lines()
            .find_map(|l| l.strip_prefix("summary: "))
            .unwrap(),
    )
    .unwrap();
    // Every put shows within a frame or two: about one put per two frames.
    assert!(summary["reflected"].as_u64().unwrap() >= 8, "{summary}");
    assert!(summary["latency_ms_max"].as_f64().unwrap() > 0.0);
    // The server's figure, from the stats the controller read last.
    let server = &summary["server_put_to_frame"];
    assert!(server["count"].as_u64().unwrap() >= 1, "{summary}");
    assert!(
        server["median_seconds"].as_f64().unwrap() > 0.0,
        "{summary}"
    );
}

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("imps-serve-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `n` lock-step requests of `steps` steps; the frames that followed, as (bytes,
/// attachment), and the step replies.
fn step_through(
    s: &Session,
    name: &str,
    n: usize,
    steps: usize,
) -> (Vec<(Vec<u8>, String)>, Vec<Value>) {
    let (_frames, frames) = subscribe(s, format!("imps/{name}/frame"));
    let mut replies = Vec::new();
    for _ in 0..n {
        replies.push(query(s, format!("imps/{name}/step"), &steps.to_string()).unwrap());
    }
    let got = (0..n)
        .map(|_| {
            let f = recv(&frames);
            let att = String::from_utf8(f.attachment().unwrap().to_bytes().into_owned()).unwrap();
            (f.payload().to_bytes().into_owned(), att)
        })
        .collect();
    (got, replies)
}

/// A log of `imps serve --mcap` replayed in lock-step publishes every frame with the same
/// bytes and attachment as the live run did, the same stats, and answers a parameter put on
/// the error key (a recording cannot change).
#[test]
fn replay_republishes_every_frame_as_recorded() {
    let dir = tmp("replay");
    let log = dir.join("live.mcap");
    let srv = Server::start(
        "live",
        &[
            "--lockstep",
            "--interval",
            "10",
            "--steps",
            "40",
            "--mcap",
            log.to_str().unwrap(),
        ],
    );
    let s = srv.client();
    let (live, live_replies) = step_through(&s, "live", 4, 10);
    s.close().wait().unwrap();
    srv.wait();

    let rep = Server::replay(&log, "again", &["--lockstep"]);
    let s = rep.client();
    let (_errors, errors) = subscribe(&s, "imps/again/error".into());
    let q = query(&s, "imps/again/params".into(), "").unwrap();
    assert_eq!(q["radius"]["value"], 0.15);
    assert_eq!(q["radius"]["min"], 0.05);
    put(&s, "imps/again/param/radius".into(), "0.152");
    assert!(error_reason(&errors).contains("cannot change"));
    let (mut again, mut replies) = step_through(&s, "again", 3, 10);
    // The recording ends at step 40: 10 steps are left.
    let e = query(&s, "imps/again/step".into(), "11").unwrap_err();
    assert!(
        e["reason"]
            .as_str()
            .unwrap()
            .contains("end of the recording"),
        "{e}"
    );
    let (last, last_reply) = step_through(&s, "again", 1, 10);
    again.extend(last);
    replies.extend(last_reply);
    assert_eq!(again.len(), live.len());
    for (k, (a, b)) in live.iter().zip(&again).enumerate() {
        assert!(
            a.0 == b.0,
            "frame {k}: the replayed bytes differ from the live ones"
        );
        assert_eq!(a.1, b.1, "frame {k}: attachment");
    }
    for (a, b) in live_replies.iter().zip(&replies) {
        assert_eq!(a["step"], b["step"]);
        for key in [
            "time",
            "ppe_iterations",
            "ppe_residual",
            "max_speed",
            "params",
        ] {
            assert_eq!(a["stats"][key], b["stats"][key], "stats `{key}`");
        }
    }
    s.close().wait().unwrap();
    let summary = rep.wait();
    assert_eq!(summary["frames"], 4);
    assert_eq!(summary["last_step"], 40);
}

/// Free-running replays: as fast as possible every frame goes out; at the recorded pace
/// scaled by `--speed` the replay takes at least the recorded time over the factor.
#[test]
fn replay_keeps_the_recorded_pace() {
    let dir = tmp("pace");
    let log = dir.join("run.mcap");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_imps"))
        .args([
            "run",
            CASE,
            "--steps",
            "60",
            "--interval",
            "5",
            "-q",
            "--mcap",
        ])
        .arg(&log)
        .args(FAST)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rec = imps::replay::Recording::read(&log).unwrap();
    assert_eq!(rec.frames.len(), 12);
    let span = (rec.frames[11].publish_time - rec.frames[0].publish_time) as f64 * 1e-9;
    let fast = Server::replay(&log, "fast", &["--as-fast-as-possible"]).wait();
    assert_eq!(fast["frames"], 12);
    eprintln!(
        "as fast as possible: {:.0} frames/s",
        fast["frames_per_second"]
    );
    let slow = Server::replay(&log, "slow", &["--speed", "0.5"]).wait();
    assert_eq!(slow["frames"], 12);
    let took = slow["seconds"].as_f64().unwrap();
    assert!(
        took >= 2.0 * span * 0.99,
        "{took} s for a recording of {span} s at half speed"
    );
}

/// The example controller, written for `imps serve`, works against `imps replay`
/// unchanged: it reads the parameters and decodes the frames, and its puts are answered on
/// the error key (so none is reflected: exit status 1).
#[test]
fn python_controller_reads_a_replay() {
    if !python_has_clients() {
        return;
    }
    let dir = tmp("pyreplay");
    let log = dir.join("piston.mcap");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_imps"))
        .args([
            "run",
            "cases/piston_tank.toml",
            "--steps",
            "300",
            "--interval",
            "5",
            "-q",
        ])
        .args([
            "--set",
            "wall.model=flat",
            "--set",
            "start.settle_steps=0",
            "--mcap",
        ])
        .arg(&log)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let particles = &imps::replay::Recording::read(&log).unwrap().facts["particles"];
    let rep = Server::replay(&log, "pyr", &["--speed", "0.05"]);
    let o = Command::new(python())
        .args([
            "tools/zenoh_controller.py",
            "--connect",
            &rep.endpoint,
            "--name",
            "pyr",
        ])
        .args(["--param", "piston", "--frames", "8", "--timeout", "30"])
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    eprintln!("{out}{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(
        o.status.code(),
        Some(1),
        "no put can be reflected by a replay"
    );
    let frames: Vec<&str> = out.lines().filter(|l| l.starts_with("frame ")).collect();
    assert_eq!(frames.len(), 8);
    let count = format!("particles={particles}");
    assert!(frames
        .iter()
        .all(|l| l.contains(&count) && l.contains("foxglove.PointCloud")));
    assert!(out
        .lines()
        .any(|l| l.starts_with("error key: ") && l.contains("cannot change")));
    let summary: Value = serde_json::from_str(
        out.lines()
            .find_map(|l| l.strip_prefix("summary: "))
            .unwrap(),
    )
    .unwrap();
    assert_eq!(summary["reflected"], 0);
}
