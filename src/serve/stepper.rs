//! The stepping loop of `imps serve`.
//!
//! The loop owns the [`Simulation`] and its [`WallDriver`]. Zenoh callbacks run on
//! Zenoh's threads and only send a [`Command`] over a channel; the loop drains the channel
//! at every step boundary, so a parameter change always takes effect between two steps
//! (all puts that arrived before the boundary are applied together, the last value of a
//! parameter winning), and queries are answered from the loop's own state.
//!
//! Every input is checked before it touches the simulation; a rejected one is published
//! on `imps/<NAME>/error` as `{"key", "payload", "reason"}` (a query also gets that JSON as
//! its error reply) and the run goes on unchanged.

use super::keys::KeySpace;
use super::session::{config, SessionOptions};
use super::sink::ZenohSink;
use crate::geometry::{ParamError, Wall};
use crate::io::summary::{RunFacts, StepTally, Summary};
use crate::io::{Frame, Sink};
use crate::mps::{Simulation, StepError, StepStats};
use crate::run::{build_simulation, wall_driver};
use crate::scene::{Scene, SceneError};
use crate::wall_driver::{WallDriver, WallUpdate, WallUpdateStats};
use serde::Serialize;
use serde_json::{json, Value};
use std::collections::VecDeque;
use std::sync::mpsc::{channel, Receiver, RecvTimeoutError, Sender};
use std::time::{Duration, Instant};
use zenoh::bytes::Encoding;
use zenoh::pubsub::Publisher;
use zenoh::qos::CongestionControl;
use zenoh::query::Query;
use zenoh::sample::{Sample, SampleKind};
use zenoh::{Session, Wait};

/// Frames every this many steps when neither `--interval` nor the case's
/// `output.interval` gives one.
pub const DEFAULT_INTERVAL: usize = 10;

/// The largest step count one request may ask for.
pub const MAX_STEPS_PER_REQUEST: usize = 1_000_000;

/// Options of a serving process.
#[derive(Clone, Debug)]
pub struct ServeOptions {
    /// The process name (`imps/<NAME>/...`).
    pub name: String,
    pub session: SessionOptions,
    /// Advance only on step requests.
    pub lockstep: bool,
    /// End after this many steps (none: run until stopped).
    pub steps: Option<usize>,
    /// Steps between frames (default: the case's `output.interval`, else
    /// [`DEFAULT_INTERVAL`]).
    pub interval: Option<usize>,
}

#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    #[error("{0}")]
    Scene(#[from] SceneError),
    #[error("{0}")]
    Step(#[from] StepError),
    #[error("{0}")]
    Name(String),
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error("wall: {0}")]
    Wall(#[from] ParamError),
    #[error("output: {0}")]
    Io(#[from] std::io::Error),
}

fn zerr(e: impl std::fmt::Display) -> ServeError {
    ServeError::Zenoh(e.to_string())
}

/// What a process tells its caller once it listens and before it steps.
#[derive(Clone, Debug, Serialize)]
pub struct Ready {
    pub prefix: String,
    pub listen: Vec<String>,
    pub connect: Vec<String>,
    pub particles: usize,
    pub lockstep: bool,
    pub interval: usize,
}

/// The end-of-run figures of a serving process.
#[derive(Clone, Debug, Serialize)]
pub struct ServeSummary {
    pub steps: usize,
    pub frames: usize,
    /// Seconds spent encoding and publishing frames, in all and per step.
    pub frame_seconds: f64,
    pub frame_seconds_per_frame: f64,
    pub frame_seconds_per_step: f64,
    /// Seconds spent stepping (solver only).
    pub step_seconds: f64,
    /// Parameter changes applied and inputs rejected.
    pub params_applied: usize,
    pub rejected: usize,
    pub wall_updates: WallUpdateStats,
    pub run: Summary,
}

/// An input from the network, handled by the loop at the next step boundary.
pub enum Command {
    /// A put on `param/<PARAM>` (`name` is what follows `param/`).
    Param {
        key: String,
        name: String,
        payload: Vec<u8>,
        delete: bool,
    },
    /// A query on `params`.
    Params(Query),
    /// A query on `step`.
    StepQuery(Query),
    /// A put on `step`.
    StepPut { payload: Vec<u8> },
}

/// A lock-step request in progress.
struct StepRequest {
    remaining: usize,
    query: Option<Query>,
}

/// Serve a scene until its step limit (or forever); `on_ready` is called once the
/// session is open and every key is declared, before the first step.
pub fn serve(
    scene: &Scene,
    opts: &ServeOptions,
    on_ready: impl FnOnce(&Ready),
) -> Result<ServeSummary, ServeError> {
    match scene.case.dimension {
        2 => serve_dim::<2>(scene, opts, on_ready),
        _ => serve_dim::<3>(scene, opts, on_ready),
    }
}

fn text(payload: &[u8]) -> String {
    String::from_utf8_lossy(payload).into_owned()
}

/// The loop's state besides the simulation.
struct Server<'s> {
    keys: KeySpace,
    scheduled: Vec<String>,
    lockstep: bool,
    interval: usize,
    limit: Option<usize>,
    errors: Publisher<'s>,
    stats_pub: Publisher<'s>,
    /// Validated parameter values waiting for the next step boundary.
    pending: Vec<(String, f64)>,
    requests: VecDeque<StepRequest>,
    rejected: usize,
    params_applied: usize,
    last_update: Option<WallUpdate>,
    frames: usize,
    frame_seconds: f64,
    last_frame_seconds: f64,
    step_seconds: f64,
    last_step_seconds: f64,
    steps_done: usize,
}

impl Server<'_> {
    /// Publish a rejected input on the error key (and as the query's error reply).
    fn reject(&mut self, key: &str, payload: &[u8], reason: &str, query: Option<&Query>) {
        self.rejected += 1;
        let msg = json!({ "key": key, "payload": text(payload), "reason": reason }).to_string();
        if let Some(q) = query {
            let _ = q
                .reply_err(msg.clone())
                .encoding(Encoding::APPLICATION_JSON)
                .wait();
        }
        let _ = self.errors.put(msg).wait();
    }

    fn steps_left(&self) -> Option<usize> {
        self.limit.map(|l| l.saturating_sub(self.steps_done))
    }

    /// Steps already asked for by queued requests.
    fn steps_queued(&self) -> usize {
        self.requests.iter().map(|r| r.remaining).sum()
    }

    fn handle<const D: usize>(&mut self, sim: &Simulation<D, Wall<D>>, cmd: Command) {
        match cmd {
            Command::Param {
                key,
                name,
                payload,
                delete,
            } => {
                if delete {
                    return self.reject(&key, &payload, "a delete is not a parameter value", None);
                }
                match self.check_param(sim, &name, &payload) {
                    Ok(v) => {
                        self.pending.retain(|(n, _)| *n != name);
                        self.pending.push((name, v));
                    }
                    Err(reason) => self.reject(&key, &payload, &reason, None),
                }
            }
            Command::Params(q) => {
                let body = params_json(sim, &self.scheduled).to_string();
                let _ = q
                    .reply(self.keys.params(), body)
                    .encoding(Encoding::APPLICATION_JSON)
                    .wait();
            }
            Command::StepQuery(q) => {
                let payload = q
                    .payload()
                    .map(|p| p.to_bytes().into_owned())
                    .unwrap_or_default();
                match self.check_step(&payload) {
                    Ok(n) => self.requests.push_back(StepRequest {
                        remaining: n,
                        query: Some(q),
                    }),
                    Err(reason) => {
                        let key = self.keys.step();
                        self.reject(&key, &payload, &reason, Some(&q))
                    }
                }
            }
            Command::StepPut { payload } => match self.check_step(&payload) {
                Ok(n) => self.requests.push_back(StepRequest {
                    remaining: n,
                    query: None,
                }),
                Err(reason) => {
                    let key = self.keys.step();
                    self.reject(&key, &payload, &reason, None)
                }
            },
        }
    }

    /// A parameter value from the network: a number as text for a known, unscheduled
    /// parameter, finite and in range (the checks of `Params::set`).
    fn check_param<const D: usize>(
        &self,
        sim: &Simulation<D, Wall<D>>,
        name: &str,
        payload: &[u8],
    ) -> Result<f64, String> {
        let s = std::str::from_utf8(payload)
            .map_err(|_| "payload is not UTF-8 text (expected a number as text, e.g. 0.41)")?
            .trim();
        let v: f64 = s
            .parse()
            .map_err(|_| format!("payload `{s}` is not a number (expected e.g. 0.41)"))?;
        let mut params = sim.wall().params().clone();
        params.set(name, v).map_err(|e| e.to_string())?;
        if self.scheduled.iter().any(|p| p == name) {
            return Err(format!(
                "parameter `{name}` is driven by the case's [[schedule]]; serve the case with `--set schedule=[]` to control it"
            ));
        }
        Ok(v)
    }

    /// A step request: a positive whole number as text (empty: 1), only in lock-step mode
    /// and within the step limit.
    fn check_step(&self, payload: &[u8]) -> Result<usize, String> {
        if !self.lockstep {
            return Err("the process is free-running: step requests need `--lockstep`".into());
        }
        let s = std::str::from_utf8(payload)
            .map_err(|_| "payload is not UTF-8 text (expected a step count, e.g. 10)")?
            .trim();
        let n = if s.is_empty() {
            1
        } else {
            s.parse::<usize>()
                .map_err(|_| format!("payload `{s}` is not a positive whole number of steps"))?
        };
        if n == 0 || n > MAX_STEPS_PER_REQUEST {
            return Err(format!(
                "step count {n} is outside [1, {MAX_STEPS_PER_REQUEST}]"
            ));
        }
        if let Some(left) = self.steps_left() {
            let free = left.saturating_sub(self.steps_queued());
            if n > free {
                return Err(format!(
                    "step count {n} passes the --steps limit ({free} steps left)"
                ));
            }
        }
        Ok(n)
    }

    fn stats_json<const D: usize>(
        &self,
        sim: &Simulation<D, Wall<D>>,
        driver: &WallDriver,
        st: &StepStats,
    ) -> Value {
        json!({
            "step": st.step,
            "time": st.time,
            "dt": st.dt,
            "particles": sim.particles().len(),
            "ppe_iterations": st.ppe_iterations,
            "ppe_residual": st.ppe_residual,
            "ppe_converged": st.ppe_converged,
            "max_speed": st.max_speed,
            "params": param_values(sim),
            "wall_updates": driver.stats,
            "last_update": self.last_update,
            "step_seconds": self.last_step_seconds,
            "frame_publish_seconds": self.last_frame_seconds,
            "frames": self.frames,
            "rejected": self.rejected,
            "lockstep": self.lockstep,
        })
    }
}

/// `{name: value}` of the wall parameters.
fn param_values<const D: usize>(sim: &Simulation<D, Wall<D>>) -> Value {
    let m: serde_json::Map<String, Value> = sim
        .wall()
        .params()
        .iter()
        .map(|(d, v)| (d.name.clone(), json!(v)))
        .collect();
    Value::Object(m)
}

/// `{name: {"value", "min", "max", "scheduled"}}` (`min` / `max` only where set).
fn params_json<const D: usize>(sim: &Simulation<D, Wall<D>>, scheduled: &[String]) -> Value {
    let m: serde_json::Map<String, Value> = sim
        .wall()
        .params()
        .iter()
        .map(|(d, v)| {
            let mut o = serde_json::Map::new();
            o.insert("value".into(), json!(v));
            if let Some(lo) = d.min {
                o.insert("min".into(), json!(lo));
            }
            if let Some(hi) = d.max {
                o.insert("max".into(), json!(hi));
            }
            o.insert("scheduled".into(), json!(scheduled.contains(&d.name)));
            (d.name.clone(), Value::Object(o))
        })
        .collect();
    Value::Object(m)
}

/// Declare the subscribers and queryables that feed the loop's channel.
fn declare_inputs(
    session: &Session,
    keys: &KeySpace,
    tx: &Sender<Command>,
) -> Result<Vec<Box<dyn std::any::Any>>, ServeError> {
    let mut held: Vec<Box<dyn std::any::Any>> = Vec::new();
    let (t, k) = (tx.clone(), keys.clone());
    let sub = session
        .declare_subscriber(keys.param_wildcard())
        .callback(move |s: Sample| {
            let key = s.key_expr().as_str().to_string();
            let name = k.param_name(&key).unwrap_or_default().to_string();
            let _ = t.send(Command::Param {
                key,
                name,
                payload: s.payload().to_bytes().into_owned(),
                delete: s.kind() == SampleKind::Delete,
            });
        })
        .wait()
        .map_err(zerr)?;
    held.push(Box::new(sub));
    let t = tx.clone();
    let sub = session
        .declare_subscriber(keys.step())
        .callback(move |s: Sample| {
            let _ = t.send(Command::StepPut {
                payload: s.payload().to_bytes().into_owned(),
            });
        })
        .wait()
        .map_err(zerr)?;
    held.push(Box::new(sub));
    let t = tx.clone();
    let q = session
        .declare_queryable(keys.params())
        .callback(move |q: Query| {
            let _ = t.send(Command::Params(q));
        })
        .wait()
        .map_err(zerr)?;
    held.push(Box::new(q));
    let t = tx.clone();
    let q = session
        .declare_queryable(keys.step())
        .callback(move |q: Query| {
            let _ = t.send(Command::StepQuery(q));
        })
        .wait()
        .map_err(zerr)?;
    held.push(Box::new(q));
    Ok(held)
}

fn serve_dim<const D: usize>(
    scene: &Scene,
    opts: &ServeOptions,
    on_ready: impl FnOnce(&Ready),
) -> Result<ServeSummary, ServeError> {
    let keys = KeySpace::new(&opts.name).map_err(ServeError::Name)?;
    let (mut sim, pre) = build_simulation::<D>(scene)?;
    let mut driver = wall_driver(scene, &sim, pre.as_ref());
    let interval = match opts.interval {
        Some(n) => n.max(1),
        None if scene.case.output.interval > 0 => scene.case.output.interval,
        None => DEFAULT_INTERVAL,
    };
    let session = zenoh::open(config(&opts.session).map_err(ServeError::Zenoh)?)
        .wait()
        .map_err(zerr)?;
    let block = |key: String| {
        session
            .declare_publisher(key)
            .congestion_control(CongestionControl::Block)
    };
    let errors = block(keys.error())
        .encoding(Encoding::APPLICATION_JSON)
        .wait()
        .map_err(zerr)?;
    let stats_pub = block(keys.stats())
        .encoding(Encoding::APPLICATION_JSON)
        .wait()
        .map_err(zerr)?;
    let params0: Vec<(String, f64)> = sim
        .wall()
        .params()
        .iter()
        .map(|(d, v)| (d.name.clone(), v))
        .collect();
    let mut sinks: Vec<Box<dyn Sink<D>>> = vec![Box::new(
        ZenohSink::new(&session, keys.frame(), params0).map_err(zerr)?,
    )];
    let (tx, rx): (Sender<Command>, Receiver<Command>) = channel();
    let inputs = declare_inputs(&session, &keys, &tx)?;
    drop(tx);
    let mut srv = Server {
        keys: keys.clone(),
        scheduled: scene
            .case
            .schedule
            .iter()
            .map(|s| s.param.clone())
            .collect(),
        lockstep: opts.lockstep,
        interval,
        limit: opts.steps,
        errors,
        stats_pub,
        pending: Vec::new(),
        requests: VecDeque::new(),
        rejected: 0,
        params_applied: 0,
        last_update: None,
        frames: 0,
        frame_seconds: 0.0,
        last_frame_seconds: 0.0,
        step_seconds: 0.0,
        last_step_seconds: 0.0,
        steps_done: 0,
    };
    on_ready(&Ready {
        prefix: keys.prefix().to_string(),
        listen: opts.session.listen_endpoints(),
        connect: opts.session.connect.clone(),
        particles: sim.particles().len(),
        lockstep: opts.lockstep,
        interval,
    });
    let jump_interval = |sim: &Simulation<D, Wall<D>>| {
        if sim.settings().effects.moving_wall {
            sim.settings().dt
        } else {
            0.0
        }
    };
    let mut tally = StepTally::default();
    let t_run = Instant::now();
    loop {
        if srv.steps_left() == Some(0) {
            break;
        }
        // Drain what arrived before this boundary.
        while let Ok(cmd) = rx.try_recv() {
            srv.handle(&sim, cmd);
        }
        if srv.lockstep && srv.requests.is_empty() {
            match rx.recv_timeout(Duration::from_millis(200)) {
                Ok(cmd) => srv.handle(&sim, cmd),
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => break,
            }
            // Pending parameters wait for the next step, like in free-running mode.
            continue;
        }
        // Controller changes, then the case's schedule.
        if !srv.pending.is_empty() {
            let changes = std::mem::take(&mut srv.pending);
            let dt = jump_interval(&sim);
            match driver.set_params(&mut sim, &changes, dt) {
                Ok(update) => {
                    srv.params_applied += changes.len();
                    for s in sinks.iter_mut() {
                        s.wall_update(&update)?;
                    }
                    srv.last_update = Some(update);
                }
                Err(e) => {
                    let key = srv.keys.param("*");
                    srv.reject(&key, &[], &e.to_string(), None);
                }
            }
        }
        if let Some(update) = driver.before_step(&mut sim)? {
            for s in sinks.iter_mut() {
                s.wall_update(&update)?;
            }
            srv.last_update = Some(update);
        }
        let t0 = Instant::now();
        let st = match sim.step() {
            Ok(st) => st,
            Err(e) => {
                // Not an input to reject: the run ends, and says why on the error key.
                let msg = json!({ "key": null, "payload": null, "reason": format!("the run ended: {e}") });
                let _ = srv.errors.put(msg.to_string()).wait();
                return Err(e.into());
            }
        };
        srv.last_step_seconds = t0.elapsed().as_secs_f64();
        srv.step_seconds += srv.last_step_seconds;
        srv.steps_done += 1;
        tally.add(&st);
        let mut request_done = false;
        if let Some(r) = srv.requests.front_mut() {
            r.remaining -= 1;
            request_done = r.remaining == 0;
        }
        let on_interval = st.step % srv.interval == 0;
        if on_interval || request_done {
            let t = Instant::now();
            let frame = Frame::of(&sim);
            for s in sinks.iter_mut() {
                s.frame(&frame)?;
            }
            srv.last_frame_seconds = t.elapsed().as_secs_f64();
            srv.frame_seconds += srv.last_frame_seconds;
            srv.frames += 1;
            let stats = srv.stats_json(&sim, &driver, &st).to_string();
            let _ = srv.stats_pub.put(stats).wait();
        }
        if request_done {
            if let Some(r) = srv.requests.pop_front() {
                if let Some(q) = r.query {
                    let body = json!({
                        "step": st.step,
                        "stats": srv.stats_json(&sim, &driver, &st),
                    })
                    .to_string();
                    let _ = q
                        .reply(srv.keys.step(), body)
                        .encoding(Encoding::APPLICATION_JSON)
                        .wait();
                }
            }
        }
    }
    let wall_seconds = t_run.elapsed().as_secs_f64();
    // Requests that can no longer be served, and queries still queued, get an answer.
    while let Ok(cmd) = rx.try_recv() {
        srv.handle(&sim, cmd);
    }
    for r in std::mem::take(&mut srv.requests) {
        let key = srv.keys.step();
        srv.reject(&key, &[], "the run ended (--steps limit)", r.query.as_ref());
    }
    let steps = srv.steps_done;
    let run = Summary::of(
        &sim,
        &tally,
        RunFacts {
            case: scene.name.clone(),
            wall_seconds,
            step_seconds: srv.step_seconds,
            precompute: pre.map(|p| p.summary),
            wall_updates: Some(driver.stats.clone()),
            error: None,
        },
    );
    let frame = Frame::of(&sim);
    for sink in sinks.iter_mut() {
        sink.finish(&frame, &run)?;
    }
    drop(inputs);
    drop(sinks);
    let _ = session.close().wait();
    Ok(ServeSummary {
        steps,
        frames: srv.frames,
        frame_seconds: srv.frame_seconds,
        frame_seconds_per_frame: srv.frame_seconds / srv.frames.max(1) as f64,
        frame_seconds_per_step: srv.frame_seconds / steps.max(1) as f64,
        step_seconds: srv.step_seconds,
        params_applied: srv.params_applied,
        rejected: srv.rejected,
        wall_updates: driver.stats.clone(),
        run,
    })
}
