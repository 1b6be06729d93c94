//! The input loop of `imps serve`, over the shared stepping core ([`Runner`]).
//!
//! The loop owns the runner (its simulation and wall driver). Zenoh callbacks run on
//! Zenoh's threads and only send a [`Command`] over a channel; the loop drains the channel
//! at every step boundary, so a parameter change always takes effect between two steps
//! (all puts that arrived before the boundary are applied together, the last value of a
//! parameter winning, through [`Runner::set_params`]), and queries are answered from the
//! loop's own state. Frames and stats go out through the runner's [`ZenohSink`].
//!
//! Every input is checked before it touches the simulation; a rejected one is published
//! on `imps/<NAME>/error` as `{"key", "payload", "reason"}` (a query also gets that JSON as
//! its error reply) and the run goes on unchanged.

use super::keys::KeySpace;
use super::latency::PutLatencySummary;
use super::session::{config, SessionOptions};
use super::sink::{lock, Status, ZenohSink};
use crate::io::stats::params_with_ranges;
use crate::io::summary::Summary;
use crate::io::AnyDimSink;
use crate::runner::{RunError, Runner};
use crate::scene::Scene;
use crate::wall_driver::RefreshMode;
use crate::wall_driver::WallUpdateStats;
use serde::Serialize;
use serde_json::json;
use std::collections::VecDeque;
use std::sync::mpsc::{channel, Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Mutex};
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
    /// Stop at the next step boundary once set (a signal): the outputs are finished and
    /// the session closed.
    pub interrupt: Option<crate::runner::Interrupt>,
}

#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// The case, a step, a wall change or an output failed (the runner's error).
    #[error("{0}")]
    Run(#[from] RunError),
    #[error("{0}")]
    Name(String),
    #[error("zenoh: {0}")]
    Zenoh(String),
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
    /// From each accepted parameter put's arrival to the publication of the first frame
    /// computed with its value.
    pub put_to_frame: PutLatencySummary,
    pub wall_updates: WallUpdateStats,
    pub run: Summary,
}

/// An input from the network, handled by the loop at the next step boundary.
pub enum Command {
    /// A put on `param/<PARAM>` (`name` is what follows `param/`), `received` when its
    /// sample arrived (the start of its put-to-frame latency).
    Param {
        key: String,
        name: String,
        payload: Vec<u8>,
        delete: bool,
        received: Instant,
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

/// Serve a scene until its step limit (or forever), with further `sinks` (logs) fed by the
/// same runner; `on_ready` is called once the session is open and every key is declared,
/// before the first step.
pub fn serve(
    scene: &Scene,
    opts: &ServeOptions,
    sinks: Vec<Box<dyn AnyDimSink>>,
    on_ready: impl FnOnce(&Ready),
) -> Result<ServeSummary, ServeError> {
    crate::with_dimension!(scene.case.dimension, D => serve_dim::<D>(scene, opts, sinks, on_ready))
}

fn text(payload: &[u8]) -> String {
    String::from_utf8_lossy(payload).into_owned()
}

/// The loop's state besides the runner.
struct Server<'s> {
    keys: KeySpace,
    lockstep: bool,
    limit: Option<usize>,
    errors: Publisher<'s>,
    status: Arc<Mutex<Status>>,
    requests: VecDeque<StepRequest>,
    steps_done: usize,
}

impl Server<'_> {
    /// Publish a rejected input on the error key (and as the query's error reply).
    fn reject(&mut self, key: &str, payload: &[u8], reason: &str, query: Option<&Query>) {
        lock(&self.status).rejected += 1;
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

    fn handle<const D: usize>(&mut self, runner: &mut Runner<D>, cmd: Command) {
        match cmd {
            Command::Param {
                key,
                name,
                payload,
                delete,
                received,
            } => {
                if delete {
                    return self.reject(&key, &payload, "a delete is not a parameter value", None);
                }
                let queued = parse_number(&payload).and_then(|v| {
                    runner
                        .set_params(&[(name.clone(), v)])
                        .map_err(|e| e.to_string())
                        .map(|()| v)
                });
                match queued {
                    Ok(v) => lock(&self.status).latency.wait_for(name, v, received),
                    Err(reason) => self.reject(&key, &payload, &reason, None),
                }
            }
            Command::Params(q) => {
                let body = params_with_ranges(
                    runner.simulation().wall().params(),
                    &runner.info().scheduled,
                )
                .to_string();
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

    /// A step request: a positive whole number as text (empty: 1), only in lock-step mode
    /// and within the step limit.
    fn check_step(&self, payload: &[u8]) -> Result<usize, String> {
        if !self.lockstep {
            return Err("the process is free-running: step requests need `--lockstep`".into());
        }
        let n = parse_step_count(payload)?;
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

    /// The loop: inputs at every step boundary, then a step of the runner, until the step
    /// limit or the end of the inputs. It runs on a rayon worker thread, as
    /// `Runner::run_steps` does, so each step's parallel loops start in place instead of
    /// handing the step to the pool and waiting for it (two thread wake-ups per step;
    /// `docs/performance.md`, "Per-step hand-off").
    /// (The receiver moves to the worker and back: it is `Send`, not `Sync`.)
    fn run<const D: usize>(
        &mut self,
        runner: &mut Runner<D>,
        rx: Receiver<Command>,
    ) -> (Result<(), ServeError>, Receiver<Command>) {
        rayon::scope(move |_| (self.run_loop(runner, &rx), rx))
    }

    fn run_loop<const D: usize>(
        &mut self,
        runner: &mut Runner<D>,
        rx: &Receiver<Command>,
    ) -> Result<(), ServeError> {
        loop {
            if self.steps_left() == Some(0) {
                return Ok(());
            }
            runner.check_interrupt()?;
            // Drain what arrived before this boundary.
            while let Ok(cmd) = rx.try_recv() {
                self.handle(runner, cmd);
            }
            if self.lockstep && self.requests.is_empty() {
                match rx.recv_timeout(Duration::from_millis(200)) {
                    Ok(cmd) => self.handle(runner, cmd),
                    Err(RecvTimeoutError::Timeout) => {}
                    Err(RecvTimeoutError::Disconnected) => return Ok(()),
                }
                // Pending parameters wait for the next step, like in free-running mode.
                continue;
            }
            // Controller changes, then the case's schedule; a change the wall refuses is
            // rejected and the run goes on.
            if let Err(e) = runner.apply_pending() {
                match e {
                    RunError::Wall(e) => {
                        let key = self.keys.param("*");
                        self.reject(&key, &[], &e.to_string(), None);
                    }
                    e => return Err(e.into()),
                }
            }
            let st = match runner.step() {
                Ok(st) => st,
                Err(e) => {
                    // Not an input to reject: the run ends (the runner has finished its
                    // sinks), and says why on the error key.
                    let msg = json!({ "key": null, "payload": null, "reason": format!("the run ended: {e}") });
                    let _ = self.errors.put(msg.to_string()).wait();
                    return Err(e.into());
                }
            };
            self.steps_done += 1;
            let mut request_done = false;
            if let Some(r) = self.requests.front_mut() {
                r.remaining -= 1;
                request_done = r.remaining == 0;
            }
            if request_done {
                // The frame of the step that completes a request, also off the interval.
                runner.frame()?;
                if let Some(q) = self.requests.pop_front().and_then(|r| r.query) {
                    let stats = lock(&self.status).stats.clone();
                    let body = json!({ "step": st.step, "stats": stats }).to_string();
                    let _ = q
                        .reply(self.keys.step(), body)
                        .encoding(Encoding::APPLICATION_JSON)
                        .wait();
                }
            }
        }
    }
}

/// A step request's payload: a whole number in `[1, MAX_STEPS_PER_REQUEST]` as text
/// (empty: 1).
pub fn parse_step_count(payload: &[u8]) -> Result<usize, String> {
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
    Ok(n)
}

/// A parameter put's payload: a number as text (e.g. `0.41`).
pub fn parse_number(payload: &[u8]) -> Result<f64, String> {
    let s = std::str::from_utf8(payload)
        .map_err(|_| "payload is not UTF-8 text (expected a number as text, e.g. 0.41)")?
        .trim();
    s.parse()
        .map_err(|_| format!("payload `{s}` is not a number (expected e.g. 0.41)"))
}

/// Declare the subscribers and queryables that feed the loop's channel.
pub(crate) fn declare_inputs(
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
                received: Instant::now(),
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
    sinks: Vec<Box<dyn AnyDimSink>>,
    on_ready: impl FnOnce(&Ready),
) -> Result<ServeSummary, ServeError> {
    let keys = KeySpace::new(&opts.name).map_err(ServeError::Name)?;
    // A live run never waits for a changed wall's exact C_m: unless the case says
    // otherwise, it is merged as soon as it is done (wall.correction.refresh).
    let mut live = scene.clone();
    live.case
        .wall
        .correction
        .refresh
        .get_or_insert(RefreshMode::WhenReady);
    let mut runner = Runner::<D>::new(&live)?;
    if let Some(flag) = &opts.interrupt {
        runner.set_interrupt(flag.clone());
    }
    let interval = match opts.interval {
        Some(n) => n.max(1),
        None if runner.interval() > 0 => runner.interval(),
        None => DEFAULT_INTERVAL,
    };
    runner.set_interval(interval);
    let session = zenoh::open(config(&opts.session).map_err(ServeError::Zenoh)?)
        .wait()
        .map_err(zerr)?;
    let errors = session
        .declare_publisher(keys.error())
        .congestion_control(CongestionControl::Block)
        .encoding(Encoding::APPLICATION_JSON)
        .wait()
        .map_err(zerr)?;
    let status = Arc::new(Mutex::new(Status::default()));
    let sink = ZenohSink::new(&session, &keys, Arc::clone(&status), opts.lockstep);
    runner.add_sink(Box::new(sink.map_err(zerr)?));
    for s in sinks {
        runner.add_any_sink(s);
    }
    let (tx, rx): (Sender<Command>, Receiver<Command>) = channel();
    let inputs = declare_inputs(&session, &keys, &tx)?;
    drop(tx);
    let mut srv = Server {
        keys: keys.clone(),
        lockstep: opts.lockstep,
        limit: opts.steps,
        errors,
        status: Arc::clone(&status),
        requests: VecDeque::new(),
        steps_done: 0,
    };
    on_ready(&Ready {
        prefix: keys.prefix().to_string(),
        listen: opts.session.listen_endpoints(),
        connect: opts.session.connect.clone(),
        particles: runner.simulation().particles().len(),
        lockstep: opts.lockstep,
        interval,
    });
    runner.begin()?;
    let (looped, rx) = srv.run(&mut runner, rx);
    // Requests that can no longer be served, and queries still queued, get an answer.
    while let Ok(cmd) = rx.try_recv() {
        srv.handle(&mut runner, cmd);
    }
    for r in std::mem::take(&mut srv.requests) {
        let key = srv.keys.step();
        srv.reject(&key, &[], "the run ended (--steps limit)", r.query.as_ref());
    }
    let finished = runner.finish();
    drop(inputs);
    let _ = session.close().wait();
    looped?;
    let run = finished?.summary;
    let steps = srv.steps_done;
    let st = lock(&status);
    Ok(ServeSummary {
        steps,
        frames: st.frames,
        frame_seconds: st.frame_seconds,
        frame_seconds_per_frame: st.frame_seconds / st.frames.max(1) as f64,
        frame_seconds_per_step: st.frame_seconds / steps.max(1) as f64,
        step_seconds: runner.step_seconds(),
        params_applied: runner.params_applied(),
        rejected: st.rejected,
        put_to_frame: st.latency.summary(),
        wall_updates: runner.wall_stats().clone(),
        run,
    })
}
