//! The Zenoh sink: every frame as a `foxglove.PointCloud` on `imps/<NAME>/frame`, with a
//! JSON attachment `{"step", "time", "params"}` (the wall parameters the frame was
//! computed with), followed by the run's stats as JSON on `imps/<NAME>/stats`. The stats
//! of the last frame and the publishing counters are shared with the serving loop through
//! [`Status`] (the loop answers step queries with them and counts rejected inputs there).

use super::keys::KeySpace;
use super::latency::PutLatency;
use crate::io::foxglove::{encode_point_cloud, POINT_CLOUD_SCHEMA};
use crate::io::stats::{frame_attachment, step_stats};
use crate::io::summary::Summary;
use crate::io::{Frame, Sink, SinkResult, StepView};
use crate::mps::StepStats;
use crate::wall_driver::{WallUpdate, WallUpdateStats};
use serde_json::{json, Map, Value};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Instant;
use zenoh::bytes::Encoding;
use zenoh::pubsub::Publisher;
use zenoh::qos::CongestionControl;
use zenoh::{Session, Wait};

/// What the sink and the serving loop share.
#[derive(Debug, Default)]
pub struct Status {
    pub frames: usize,
    pub frame_seconds: f64,
    /// Inputs rejected by the loop.
    pub rejected: usize,
    /// The stats published with the last frame.
    pub stats: Value,
    /// The parameter puts waiting to show in a frame, and their latencies.
    pub latency: PutLatency,
}

/// The status, also after a thread panicked holding it.
pub fn lock(s: &Mutex<Status>) -> MutexGuard<'_, Status> {
    s.lock().unwrap_or_else(|e| e.into_inner())
}

/// Publishes frames and stats on a Zenoh session.
pub struct ZenohSink {
    frames: Publisher<'static>,
    stats: Publisher<'static>,
    status: Arc<Mutex<Status>>,
    lockstep: bool,
    /// The wall parameters in effect, by name (kept current by `wall_update`).
    params: Vec<(String, f64)>,
    last_update: Option<WallUpdate>,
    /// The last step's figures.
    last: Option<(StepStats, usize, f64, WallUpdateStats)>,
    last_frame_seconds: f64,
    /// The step of the last frame published (the final frame is not sent twice).
    last_step: Option<usize>,
}

/// The publishing counters a serving (or replaying) process adds to a step's stats.
pub fn add_publishing(
    m: &mut Map<String, Value>,
    frame_publish_seconds: f64,
    frames: usize,
    rejected: usize,
    lockstep: bool,
) {
    m.insert("frame_publish_seconds".into(), json!(frame_publish_seconds));
    m.insert("frames".into(), json!(frames));
    m.insert("rejected".into(), json!(rejected));
    m.insert("lockstep".into(), json!(lockstep));
}

/// The Zenoh encoding of frames: `application/protobuf;foxglove.PointCloud`.
pub fn frame_encoding() -> Encoding {
    Encoding::APPLICATION_PROTOBUF.with_schema(POINT_CLOUD_SCHEMA)
}

impl ZenohSink {
    /// A sink publishing under `keys`; `status` is shared with the serving loop.
    pub fn new(
        session: &Session,
        keys: &KeySpace,
        status: Arc<Mutex<Status>>,
        lockstep: bool,
    ) -> zenoh::Result<Self> {
        let frames = session
            .declare_publisher(keys.frame())
            .encoding(frame_encoding())
            .congestion_control(CongestionControl::Block)
            .wait()?;
        let stats = session
            .declare_publisher(keys.stats())
            .encoding(Encoding::APPLICATION_JSON)
            .congestion_control(CongestionControl::Block)
            .wait()?;
        Ok(Self {
            frames,
            stats,
            status,
            lockstep,
            params: Vec::new(),
            last_update: None,
            last: None,
            last_frame_seconds: 0.0,
            last_step: None,
        })
    }

    fn attachment<const D: usize>(&self, frame: &Frame<D>) -> String {
        frame_attachment(frame.step, frame.time, &self.params)
    }

    fn publish<const D: usize>(&mut self, frame: &Frame<D>) -> SinkResult {
        let bytes = encode_point_cloud(frame);
        self.frames
            .put(bytes)
            .attachment(self.attachment(frame))
            .wait()
            .map_err(|e| format!("zenoh put: {e}"))?;
        self.last_step = Some(frame.step);
        Ok(())
    }

    /// The stats of the last step (`docs/zenoh.md`): the step's record and the publishing
    /// counters.
    fn stats_json(&self, rejected: usize, frames: usize, latency: &PutLatency) -> Value {
        let Some((st, particles, step_seconds, wall)) = &self.last else {
            return Value::Null;
        };
        let mut m = step_stats(
            st,
            *particles,
            &self.params,
            wall,
            self.last_update.as_ref(),
            *step_seconds,
        );
        add_publishing(
            &mut m,
            self.last_frame_seconds,
            frames,
            rejected,
            self.lockstep,
        );
        m.insert("put_to_frame".into(), json!(latency.summary()));
        Value::Object(m)
    }
}

impl<const D: usize> Sink<D> for ZenohSink {
    fn name(&self) -> String {
        format!("zenoh {}", self.frames.key_expr())
    }

    fn begin(&mut self, info: &crate::io::RunInfo) -> SinkResult {
        self.params = info
            .params
            .iter()
            .map(|(d, v)| (d.name.clone(), v))
            .collect();
        Ok(())
    }

    fn step(&mut self, view: &StepView<D>) -> SinkResult {
        self.last = Some((
            *view.stats,
            view.particle_count,
            view.step_seconds,
            view.wall_updates.clone(),
        ));
        Ok(())
    }

    fn frame(&mut self, frame: &Frame<D>) -> SinkResult {
        let t = Instant::now();
        self.publish(frame)?;
        let published = Instant::now();
        self.last_frame_seconds = published.duration_since(t).as_secs_f64();
        let stats = {
            let mut st = lock(&self.status);
            st.frames += 1;
            st.frame_seconds += self.last_frame_seconds;
            st.latency.frame_published(&self.params, published);
            self.stats_json(st.rejected, st.frames, &st.latency)
        };
        self.stats
            .put(stats.to_string())
            .wait()
            .map_err(|e| format!("zenoh put: {e}"))?;
        lock(&self.status).stats = stats;
        Ok(())
    }

    fn wall_update(&mut self, update: &WallUpdate) -> SinkResult {
        self.params = update.params.clone();
        self.last_update = Some(update.clone());
        Ok(())
    }

    fn finish(&mut self, frame: &Frame<D>, _summary: &Summary) -> SinkResult {
        if self.last_step != Some(frame.step) {
            self.publish(frame)?;
        }
        Ok(())
    }
}
