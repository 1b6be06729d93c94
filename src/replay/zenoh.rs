//! `imps replay FILE.mcap`: a recorded run republished on the key space of `imps serve`
//! (`docs/zenoh.md`), so a client written for `imps serve` works against it unchanged:
//! the same frame bytes and attachments on `imps/<NAME>/frame`, the recorded step stats
//! (with the replay's own publishing counters) on `imps/<NAME>/stats`, the recorded
//! parameters on the `params` query, and at the end the recorded run's error, if it failed,
//! on `imps/<NAME>/error`.
//!
//! Pace: the recorded one (the wall-clock gaps between frames when they were written,
//! divided by `--speed`), as fast as possible, or in lock-step: a step request of `N`
//! advances the recorded step by `N` and publishes the recorded frames up to it (one frame
//! per request when `N` is the recorded frame interval), then replies `{"step", "stats"}`.
//! A recording cannot change: a parameter put is answered on the error key.

use super::recording::Recording;
use crate::serve::keys::KeySpace;
use crate::serve::session::{config, SessionOptions};
use crate::serve::sink::{add_publishing, frame_encoding};
use crate::serve::stepper::{declare_inputs, parse_step_count, Command, Ready, ServeError};
use serde::Serialize;
use serde_json::{json, Value};
use std::sync::mpsc::{channel, Receiver, RecvTimeoutError, Sender};
use std::time::{Duration, Instant};
use zenoh::bytes::Encoding;
use zenoh::pubsub::Publisher;
use zenoh::qos::CongestionControl;
use zenoh::query::Query;
use zenoh::Wait;

/// How fast a recording is replayed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Pace {
    /// The recorded wall-clock pace, times this factor (2: twice as fast).
    Recorded(f64),
    AsFastAsPossible,
    /// One request at a time on `imps/<NAME>/step`.
    Lockstep,
}

/// Options of a replay.
#[derive(Clone, Debug)]
pub struct ReplayOptions {
    /// The key space name (default: the recorded one).
    pub name: Option<String>,
    pub session: SessionOptions,
    pub pace: Pace,
    /// The log's path, for messages.
    pub source: String,
}

/// What a replay did.
#[derive(Clone, Debug, Serialize)]
pub struct ReplaySummary {
    pub frames: usize,
    pub bytes: usize,
    pub seconds: f64,
    pub frames_per_second: f64,
    pub rejected: usize,
    /// The recorded run's last step and whether it ended with an error.
    pub last_step: usize,
    pub recorded_error: bool,
}

struct Replayer<'a> {
    rec: &'a Recording,
    keys: KeySpace,
    source: String,
    lockstep: bool,
    frames: Publisher<'a>,
    stats: Publisher<'a>,
    errors: Publisher<'a>,
    /// Next frame to publish, and the recorded step reached.
    next: usize,
    step: usize,
    published: usize,
    bytes: usize,
    rejected: usize,
    last_stats: Value,
}

fn zerr(e: impl std::fmt::Display) -> ServeError {
    ServeError::Zenoh(e.to_string())
}

impl Replayer<'_> {
    fn reject(&mut self, key: &str, payload: &[u8], reason: &str, query: Option<&Query>) {
        self.rejected += 1;
        let text = String::from_utf8_lossy(payload);
        let msg = json!({ "key": key, "payload": text, "reason": reason }).to_string();
        if let Some(q) = query {
            let _ = q
                .reply_err(msg.clone())
                .encoding(Encoding::APPLICATION_JSON)
                .wait();
        }
        let _ = self.errors.put(msg).wait();
    }

    /// The parameters of the frame last published (initially the recorded start values),
    /// with the recorded ranges.
    fn params(&self) -> Value {
        let mut params = self.rec.params();
        let current = self
            .next
            .checked_sub(1)
            .and_then(|i| serde_json::from_str::<Value>(&self.rec.frames[i].attachment).ok());
        if let (Some(cur), Some(map)) = (current, params.as_object_mut()) {
            for (name, p) in map.iter_mut() {
                if let Some(v) = cur["params"].get(name) {
                    p["value"] = v.clone();
                }
            }
        }
        params
    }

    fn last_step(&self) -> usize {
        self.rec.frames.last().map_or(0, |f| f.step)
    }

    fn handle(&mut self, cmd: Command, pending: &mut Vec<(usize, Option<Query>)>) {
        match cmd {
            Command::Param { key, payload, .. } => {
                let reason = format!(
                    "this is a replay of {}: a recording's wall parameters cannot change",
                    self.source
                );
                self.reject(&key, &payload, &reason, None)
            }
            Command::Params(q) => {
                let body = self.params().to_string();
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
                match self.check_step(&payload, pending) {
                    Ok(n) => pending.push((n, Some(q))),
                    Err(reason) => {
                        let key = self.keys.step();
                        self.reject(&key, &payload, &reason, Some(&q))
                    }
                }
            }
            Command::StepPut { payload } => match self.check_step(&payload, pending) {
                Ok(n) => pending.push((n, None)),
                Err(reason) => {
                    let key = self.keys.step();
                    self.reject(&key, &payload, &reason, None)
                }
            },
        }
    }

    fn check_step(
        &self,
        payload: &[u8],
        pending: &[(usize, Option<Query>)],
    ) -> Result<usize, String> {
        if !self.lockstep {
            return Err("the replay is free-running: step requests need `--lockstep`".into());
        }
        let n = parse_step_count(payload)?;
        let queued: usize = pending.iter().map(|p| p.0).sum();
        let left = self.last_step().saturating_sub(self.step + queued);
        if n > left {
            return Err(format!(
                "step count {n} passes the end of the recording ({left} recorded steps left)"
            ));
        }
        Ok(n)
    }

    /// Publish frame `next` and its stats.
    fn publish_next(&mut self) -> Result<(), ServeError> {
        let f = &self.rec.frames[self.next];
        let t = Instant::now();
        self.frames
            .put(f.data.clone())
            .attachment(f.attachment.clone())
            .wait()
            .map_err(zerr)?;
        let publish_seconds = t.elapsed().as_secs_f64();
        self.published += 1;
        self.bytes += f.data.len();
        self.step = self.step.max(f.step);
        self.next += 1;
        let mut m = self
            .rec
            .stats
            .get(&f.step)
            .and_then(|s| serde_json::from_str::<Value>(&s.text).ok())
            .and_then(|v| v.as_object().cloned())
            .unwrap_or_default();
        add_publishing(
            &mut m,
            publish_seconds,
            self.published,
            self.rejected,
            self.lockstep,
        );
        let stats = Value::Object(m);
        self.stats.put(stats.to_string()).wait().map_err(zerr)?;
        self.last_stats = stats;
        Ok(())
    }

    /// Serve the step requests queued, in order.
    fn serve_requests(
        &mut self,
        pending: &mut Vec<(usize, Option<Query>)>,
    ) -> Result<(), ServeError> {
        for (n, q) in std::mem::take(pending) {
            let target = self.step + n;
            while self.next < self.rec.frames.len() && self.rec.frames[self.next].step <= target {
                self.publish_next()?;
            }
            self.step = target;
            if let Some(q) = q {
                let body = json!({ "step": target, "stats": self.last_stats }).to_string();
                let _ = q
                    .reply(self.keys.step(), body)
                    .encoding(Encoding::APPLICATION_JSON)
                    .wait();
            }
        }
        Ok(())
    }
}

/// Replay `rec` until its last frame (free-running) or until its last recorded step has
/// been requested (lock-step); `on_ready` is called once every key is declared.
pub fn replay(
    rec: &Recording,
    opts: &ReplayOptions,
    on_ready: impl FnOnce(&Ready),
) -> Result<ReplaySummary, ServeError> {
    let name = match &opts.name {
        Some(n) => n.clone(),
        None => rec
            .prefix
            .strip_prefix("imps/")
            .unwrap_or(&rec.prefix)
            .to_string(),
    };
    let keys = KeySpace::new(&name).map_err(ServeError::Name)?;
    let session = zenoh::open(config(&opts.session).map_err(ServeError::Zenoh)?)
        .wait()
        .map_err(zerr)?;
    let publisher = |key: String, enc: Encoding| {
        session
            .declare_publisher(key)
            .encoding(enc)
            .congestion_control(CongestionControl::Block)
            .wait()
            .map_err(zerr)
    };
    let lockstep = opts.pace == Pace::Lockstep;
    let mut r = Replayer {
        rec,
        keys: keys.clone(),
        source: opts.source.clone(),
        lockstep,
        frames: publisher(keys.frame(), frame_encoding())?,
        stats: publisher(keys.stats(), Encoding::APPLICATION_JSON)?,
        errors: publisher(keys.error(), Encoding::APPLICATION_JSON)?,
        next: 0,
        step: rec
            .facts
            .get("start_step")
            .and_then(|s| s.parse().ok())
            .unwrap_or(0),
        published: 0,
        bytes: 0,
        rejected: 0,
        last_stats: Value::Null,
    };
    let (tx, rx): (Sender<Command>, Receiver<Command>) = channel();
    let inputs = declare_inputs(&session, &keys, &tx)?;
    drop(tx);
    on_ready(&Ready {
        prefix: keys.prefix().to_string(),
        listen: opts.session.listen_endpoints(),
        connect: opts.session.connect.clone(),
        particles: rec
            .facts
            .get("particles")
            .and_then(|s| s.parse().ok())
            .unwrap_or(0),
        lockstep,
        interval: interval_of(rec),
    });
    let t0 = Instant::now();
    let mut pending = Vec::new();
    let first = rec.frames.first().map_or(0, |f| f.publish_time);
    let done = |r: &Replayer| {
        if lockstep {
            r.step >= r.last_step() && r.next >= rec.frames.len()
        } else {
            r.next >= rec.frames.len()
        }
    };
    while !done(&r) {
        // When the next frame is due (free-running), or a short poll (lock-step).
        let due = match opts.pace {
            Pace::Recorded(x) => {
                let gap = rec.frames[r.next].publish_time.saturating_sub(first) as f64 * 1e-9;
                t0 + Duration::from_secs_f64(gap / x)
            }
            Pace::AsFastAsPossible => t0,
            Pace::Lockstep => Instant::now() + Duration::from_millis(200),
        };
        loop {
            while let Ok(cmd) = rx.try_recv() {
                r.handle(cmd, &mut pending);
            }
            let now = Instant::now();
            if now >= due || (lockstep && !pending.is_empty()) {
                break;
            }
            match rx.recv_timeout(due - now) {
                Ok(cmd) => r.handle(cmd, &mut pending),
                Err(RecvTimeoutError::Timeout) => break,
                Err(RecvTimeoutError::Disconnected) => break,
            }
        }
        if lockstep {
            r.serve_requests(&mut pending)?;
        } else {
            r.publish_next()?;
        }
    }
    if let Some(e) = &rec.error {
        let _ = r.errors.put(e.clone()).wait();
    }
    let seconds = t0.elapsed().as_secs_f64();
    drop(inputs);
    let _ = session.close().wait();
    Ok(ReplaySummary {
        frames: r.published,
        bytes: r.bytes,
        seconds,
        frames_per_second: r.published as f64 / seconds.max(1e-9),
        rejected: r.rejected,
        last_step: r.last_step(),
        recorded_error: rec.error.is_some(),
    })
}

/// The recorded frame interval (the smallest step gap between frames; 0 for one frame).
fn interval_of(rec: &Recording) -> usize {
    rec.frames
        .windows(2)
        .map(|w| w[1].step.saturating_sub(w[0].step))
        .filter(|&d| d > 0)
        .min()
        .unwrap_or(0)
}
