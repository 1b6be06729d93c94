//! The MCAP log of a run (`--mcap FILE`, `[output] mcap`; `docs/logs.md`): one file,
//! zstd-compressed chunks, every channel with a schema, readable as written by Foxglove
//! and by any MCAP reader, and what `imps replay` republishes over Zenoh.
//!
//! Topics mirror the Zenoh key space of `imps serve` (`docs/zenoh.md`) under
//! `imps/<NAME>/`; log times are simulation time [ns], publish times wall-clock time
//! [ns since the Unix epoch] when the message was written (the pace `imps replay` keeps):
//!
//! | topic | schema (encoding) | when |
//! |---|---|---|
//! | `frame` | `foxglove.PointCloud` (protobuf), the bytes of the Zenoh frames | every output interval, and the final state |
//! | `frame_attachment` | `imps.FrameAttachment` (JSON): the Zenoh frame's attachment `{"step", "time", "params"}` | with every frame |
//! | `stats` | `imps.StepStats` (JSON, [`super::stats`]) | every step |
//! | `wall` | `foxglove.SceneUpdate` (protobuf): entity `wall`, 2D line strips or a 3D triangle list | at the start, and with the first frame after a wall change |
//! | `wall_update` | `imps.WallUpdate` (JSON): the new parameters and the `C_m` recompute | every wall change |
//! | `error` | `imps.Error` (JSON, as on the Zenoh error key) | once, when a step failed |
//! | `summary` | `imps.Summary` (JSON): the run summary (`summary.json`) | at the end |
//!
//! The case file (after `--set`) is the attachment `case.toml`; the run's facts (version,
//! dimension, `l`, `re`, `n0`, `lambda`, `dt`, wall model, effects, parameters, ...) are
//! the metadata record `imps`. The file is finished (summary section, footer) at the end
//! of the run, also when a step failed, so it is complete and readable either way.

use super::foxglove::{
    encode_point_cloud, nanos, schema, wall_scene_update, POINT_CLOUD_SCHEMA, SCENE_UPDATE_SCHEMA,
};
use super::stats::{frame_attachment, params_with_ranges, step_stats, STEP_STATS_SCHEMA};
use super::summary::Summary;
use super::wall_shape::WallDrawer;
use super::{Frame, RunInfo, SceneView, Sink, SinkResult, StepView};
use crate::wall_driver::WallUpdate;
use foxglove::schemas::{PointCloud, SceneUpdate};
use mcap::records::{MessageHeader, Metadata};
use mcap::{Attachment, Compression, WriteOptions, Writer};
use prost::Message;
use serde_json::json;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::SystemTime;

/// The channel suffixes under `imps/<NAME>/`, in the order they are declared.
pub const TOPICS: [&str; 7] = [
    "frame",
    "frame_attachment",
    "stats",
    "wall",
    "wall_update",
    "error",
    "summary",
];

/// The name of the metadata record with the run's facts.
pub const METADATA_NAME: &str = "imps";
/// The name of the attachment with the case file.
pub const CASE_ATTACHMENT: &str = "case.toml";

/// Chunk size before compression [bytes]: a few frames of a paper-sized case.
const CHUNK_SIZE: u64 = 4 << 20;

const FRAME_ATTACHMENT_SCHEMA: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "imps.FrameAttachment",
  "description": "The attachment of a Zenoh frame: the step, the simulation time and the wall parameters the frame was computed with (docs/zenoh.md).",
  "type": "object",
  "required": ["step", "time", "params"],
  "properties": {
    "step": {"type": "integer", "minimum": 0},
    "time": {"type": "number"},
    "params": {"type": "object", "additionalProperties": {"type": "number"}}
  }
}"#;

const WALL_UPDATE_SCHEMA: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "imps.WallUpdate",
  "description": "A wall-parameter change (scheduled or from a controller) and the C_m recompute it caused.",
  "type": "object",
  "required": ["step", "time", "params", "nodes_recomputed", "recompute_seconds"],
  "properties": {
    "step": {"type": "integer", "description": "the step the change acts on is step + 1"},
    "time": {"type": "number"},
    "params": {"type": "array", "items": {"type": "array", "prefixItems": [{"type": "string"}, {"type": "number"}]},
               "description": "every parameter after the change, as [name, value]"},
    "nodes_recomputed": {"type": "integer", "description": "C_m grid nodes recomputed (0: none, or the flat model)"},
    "recompute_seconds": {"type": "number"},
    "nodes_estimated": {"type": "integer", "description": "C_m grid nodes the last refresh merged before this change found moved (the estimate itself is read at the particles while the exact values are refreshed off the stepping thread)"}
  }
}"#;

const ERROR_SCHEMA: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "imps.Error",
  "description": "Why the run ended early, as published on the Zenoh error key (key and payload null).",
  "type": "object",
  "required": ["key", "payload", "reason"],
  "properties": {
    "key": {"type": ["string", "null"]},
    "payload": {"type": ["string", "null"]},
    "reason": {"type": "string"}
  }
}"#;

const SUMMARY_SCHEMA: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "imps.Summary",
  "description": "The run summary, as in summary.json (docs/case-files.md).",
  "type": "object",
  "required": ["case", "steps", "particles"]
}"#;

/// The channel ids, by [`TOPICS`] order.
struct Channels([u16; 7]);

/// Writes a run's MCAP log.
pub struct McapSink {
    path: PathBuf,
    /// The Zenoh-style name (`imps/<NAME>/...`; default: the case name).
    name: Option<String>,
    writer: Option<Writer<BufWriter<File>>>,
    channels: Option<Channels>,
    sequence: [u32; 7],
    /// The wall parameters in effect, by name.
    params: Vec<(String, f64)>,
    last_update: Option<WallUpdate>,
    drawer: Option<WallDrawer>,
    /// A wall change not drawn yet.
    wall_changed: bool,
    last_frame_step: Option<usize>,
    frames: usize,
    spacing: f64,
    start_time: f64,
}

fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

impl McapSink {
    /// A log written to `path` (created now, so a path that cannot be written fails before
    /// the run), its topics under `imps/<name>/` (default: the case name).
    pub fn create(path: &Path, name: Option<String>) -> Result<Self, String> {
        let file = File::create(path)
            .map_err(|e| format!("cannot create the MCAP log {}: {e}", path.display()))?;
        let writer = WriteOptions::new()
            .compression(Some(Compression::Zstd))
            .chunk_size(Some(CHUNK_SIZE))
            .library(format!("imps {}", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(file))
            .map_err(|e| format!("cannot start the MCAP log {}: {e}", path.display()))?;
        Ok(Self {
            path: path.to_path_buf(),
            name,
            writer: Some(writer),
            channels: None,
            sequence: [0; 7],
            params: Vec::new(),
            last_update: None,
            drawer: None,
            wall_changed: false,
            last_frame_step: None,
            frames: 0,
            spacing: 0.0,
            start_time: 0.0,
        })
    }

    /// Frames written so far.
    pub fn frames(&self) -> usize {
        self.frames
    }

    fn err(&self, e: impl std::fmt::Display) -> String {
        format!("MCAP log {}: {e}", self.path.display())
    }

    fn writer(&mut self) -> Result<&mut Writer<BufWriter<File>>, String> {
        let path = self.path.display().to_string();
        self.writer
            .as_mut()
            .ok_or_else(|| format!("MCAP log {path}: already finished"))
    }

    /// Write one message on channel `k` (of [`TOPICS`]) at simulation time `t`.
    fn write(&mut self, k: usize, t: f64, data: &[u8]) -> SinkResult {
        let channel_id = self
            .channels
            .as_ref()
            .ok_or_else(|| self.err("a message before the run began"))?
            .0[k];
        self.sequence[k] += 1;
        let header = MessageHeader {
            channel_id,
            sequence: self.sequence[k],
            log_time: nanos(t),
            publish_time: now_ns(),
        };
        let w = self.writer()?;
        w.write_to_known_channel(&header, data)
            .map_err(|e| self.err(e).into())
    }

    fn write_wall(&mut self, t: f64) -> SinkResult {
        let Some(drawer) = self.drawer.as_mut() else {
            return Ok(());
        };
        let shape = drawer.draw(&self.params).map_err(|e| self.err(e))?;
        self.wall_changed = false;
        self.write(3, t, &wall_scene_update(&shape, t).encode_to_vec())
    }

    fn write_frame<const D: usize>(&mut self, frame: &Frame<D>) -> SinkResult {
        if self.wall_changed {
            self.write_wall(frame.time)?;
        }
        self.write(0, frame.time, &encode_point_cloud(frame))?;
        let att = frame_attachment(frame.step, frame.time, &self.params);
        self.write(1, frame.time, att.as_bytes())?;
        self.last_frame_step = Some(frame.step);
        self.frames += 1;
        Ok(())
    }

    /// Schemas, channels, the metadata record and the case attachment.
    fn start(&mut self, info: &RunInfo) -> Result<Channels, String> {
        let prefix = format!("imps/{}", self.name.as_deref().unwrap_or(&info.case));
        let pc = schema::<PointCloud>();
        let su = schema::<SceneUpdate>();
        let json_schemas = [
            ("imps.FrameAttachment", FRAME_ATTACHMENT_SCHEMA),
            ("imps.StepStats", STEP_STATS_SCHEMA),
            ("imps.WallUpdate", WALL_UPDATE_SCHEMA),
            ("imps.Error", ERROR_SCHEMA),
            ("imps.Summary", SUMMARY_SCHEMA),
        ];
        let path = self.path.display().to_string();
        let e = |e: mcap::McapError| format!("MCAP log {path}: {e}");
        let w = self.writer()?;
        debug_assert_eq!(pc.name, POINT_CLOUD_SCHEMA);
        debug_assert_eq!(su.name, SCENE_UPDATE_SCHEMA);
        let pc_id = w.add_schema(&pc.name, &pc.encoding, &pc.data).map_err(e)?;
        let su_id = w.add_schema(&su.name, &su.encoding, &su.data).map_err(e)?;
        let mut js = Vec::new();
        for (name, text) in json_schemas {
            js.push(
                w.add_schema(name, "jsonschema", text.as_bytes())
                    .map_err(e)?,
            );
        }
        let none = BTreeMap::new();
        let mut ids = [0u16; 7];
        let plan = [
            (pc_id, "protobuf"),
            (js[0], "json"),
            (js[1], "json"),
            (su_id, "protobuf"),
            (js[2], "json"),
            (js[3], "json"),
            (js[4], "json"),
        ];
        for (k, (schema_id, encoding)) in plan.into_iter().enumerate() {
            let topic = format!("{prefix}/{}", TOPICS[k]);
            ids[k] = w
                .add_channel(schema_id, &topic, encoding, &none)
                .map_err(e)?;
        }
        let facts = run_metadata(info, &prefix);
        w.write_metadata(&Metadata {
            name: METADATA_NAME.to_string(),
            metadata: facts,
        })
        .map_err(e)?;
        let t = nanos(info.start_time);
        w.attach(&Attachment {
            log_time: t,
            create_time: now_ns(),
            name: CASE_ATTACHMENT.to_string(),
            media_type: "application/toml".to_string(),
            data: info.case_text.as_bytes().into(),
        })
        .map_err(e)?;
        Ok(Channels(ids))
    }
}

/// The metadata record: every value a string (JSON for lists and objects).
fn run_metadata(info: &RunInfo, prefix: &str) -> BTreeMap<String, String> {
    let params = params_with_ranges(&info.params, &info.scheduled);
    let s = |v: serde_json::Value| v.to_string();
    BTreeMap::from([
        ("imps_version".into(), env!("CARGO_PKG_VERSION").into()),
        ("case".into(), info.case.clone()),
        ("prefix".into(), prefix.to_string()),
        ("dimension".into(), info.dimension.to_string()),
        ("spacing".into(), s(json!(info.spacing))),
        ("re".into(), s(json!(info.re))),
        ("n0".into(), s(json!(info.n0))),
        ("lambda".into(), s(json!(info.lambda))),
        ("dt".into(), s(json!(info.dt))),
        ("wall_model".into(), info.wall_model.clone()),
        ("effects".into(), s(json!(info.effects))),
        ("params".into(), s(params)),
        ("fields".into(), s(json!(info.fields))),
        ("particles".into(), info.particles.to_string()),
        ("start_step".into(), info.start_step.to_string()),
        ("start_time".into(), s(json!(info.start_time))),
    ])
}

impl<const D: usize> Sink<D> for McapSink {
    fn name(&self) -> String {
        format!("MCAP log {}", self.path.display())
    }

    fn begin(&mut self, info: &RunInfo) -> SinkResult {
        self.params = info
            .params
            .iter()
            .map(|(d, v)| (d.name.clone(), v))
            .collect();
        (self.spacing, self.start_time) = (info.spacing, info.start_time);
        let channels = self.start(info)?;
        self.channels = Some(channels);
        Ok(())
    }

    fn scene(&mut self, scene: &SceneView<D>) -> SinkResult {
        // The wall sampled at l/2 in 2D, l in 3D (`docs/logs.md`).
        let h = if D == 2 { 0.5 } else { 1.0 } * self.spacing;
        self.drawer = Some(WallDrawer::new(scene.wall, scene.bounds, h));
        self.write_wall(self.start_time)
    }

    fn step(&mut self, view: &StepView<D>) -> SinkResult {
        let m = step_stats(
            view.stats,
            view.particle_count,
            &self.params,
            view.wall_updates,
            self.last_update.as_ref(),
            view.step_seconds,
        );
        let text = serde_json::Value::Object(m).to_string();
        self.write(2, view.stats.time, text.as_bytes())
    }

    fn frame(&mut self, frame: &Frame<D>) -> SinkResult {
        self.write_frame(frame)
    }

    fn wall_update(&mut self, update: &WallUpdate) -> SinkResult {
        self.params = update.params.clone();
        self.last_update = Some(update.clone());
        self.wall_changed = true;
        let text = serde_json::to_string(update).map_err(|e| self.err(e))?;
        self.write(4, update.time, text.as_bytes())
    }

    fn finish(&mut self, frame: &Frame<D>, summary: &Summary) -> SinkResult {
        if self.last_frame_step != Some(frame.step) {
            self.write_frame(frame)?;
        } else if self.wall_changed {
            self.write_wall(frame.time)?;
        }
        if let Some(error) = &summary.error {
            let msg = json!({ "key": null, "payload": null, "reason": format!("the run ended: {error}") });
            self.write(5, frame.time, msg.to_string().as_bytes())?;
        }
        let text = serde_json::to_string(summary).map_err(|e| self.err(e))?;
        self.write(6, frame.time, text.as_bytes())?;
        let mut w = self
            .writer
            .take()
            .ok_or_else(|| self.err("already finished"))?;
        w.finish().map_err(|e| self.err(e))?;
        Ok(())
    }
}
