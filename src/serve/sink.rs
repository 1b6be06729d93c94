//! The Zenoh frame sink: every frame as a `foxglove.PointCloud` on `imps/<NAME>/frame`,
//! with a JSON attachment `{"step", "time", "params"}` (the wall parameters the frame was
//! computed with).

use crate::io::foxglove::{encode_point_cloud, POINT_CLOUD_SCHEMA};
use crate::io::summary::Summary;
use crate::io::{Frame, Sink};
use crate::wall_driver::WallUpdate;
use zenoh::bytes::Encoding;
use zenoh::pubsub::Publisher;
use zenoh::qos::CongestionControl;
use zenoh::{Session, Wait};

/// Publishes frames on a Zenoh key.
pub struct ZenohSink {
    publisher: Publisher<'static>,
    /// The wall parameters in effect, by name (kept current by `wall_update`).
    params: Vec<(String, f64)>,
    /// The step of the last frame published (the final frame is not sent twice).
    last_step: Option<usize>,
}

/// The Zenoh encoding of frames: `application/protobuf;foxglove.PointCloud`.
pub fn frame_encoding() -> Encoding {
    Encoding::APPLICATION_PROTOBUF.with_schema(POINT_CLOUD_SCHEMA)
}

impl ZenohSink {
    /// A sink publishing on `key`; `params` are the wall parameters at the start.
    pub fn new(session: &Session, key: String, params: Vec<(String, f64)>) -> zenoh::Result<Self> {
        let publisher = session
            .declare_publisher(key)
            .encoding(frame_encoding())
            .congestion_control(CongestionControl::Block)
            .wait()?;
        Ok(Self {
            publisher,
            params,
            last_step: None,
        })
    }

    fn attachment<const D: usize>(&self, frame: &Frame<D>) -> String {
        let params: serde_json::Map<String, serde_json::Value> = self
            .params
            .iter()
            .map(|(k, v)| (k.clone(), serde_json::json!(v)))
            .collect();
        serde_json::json!({ "step": frame.step, "time": frame.time, "params": params }).to_string()
    }
}

impl<const D: usize> Sink<D> for ZenohSink {
    fn frame(&mut self, frame: &Frame<D>) -> std::io::Result<()> {
        let bytes = encode_point_cloud(frame);
        self.publisher
            .put(bytes)
            .attachment(self.attachment(frame))
            .wait()
            .map_err(|e| std::io::Error::other(format!("zenoh put: {e}")))?;
        self.last_step = Some(frame.step);
        Ok(())
    }

    fn wall_update(&mut self, update: &WallUpdate) -> std::io::Result<()> {
        self.params = update.params.clone();
        Ok(())
    }

    fn finish(&mut self, frame: &Frame<D>, _summary: &Summary) -> std::io::Result<()> {
        if self.last_step != Some(frame.step) {
            Sink::<D>::frame(self, frame)?;
        }
        Ok(())
    }
}
