//! A recorded run: an MCAP log of `imps run` / `imps serve` (`src/io/mcap.rs`,
//! `docs/logs.md`) read back into its frames, stats, wall changes and facts.

use crate::io::mcap::{CASE_ATTACHMENT, METADATA_NAME};
use std::collections::BTreeMap;
use std::path::Path;

/// One recorded frame: the `foxglove.PointCloud` bytes as published, and its Zenoh
/// attachment.
#[derive(Clone, Debug)]
pub struct RecordedFrame {
    pub step: usize,
    /// Simulation time [ns] (the message's log time).
    pub log_time: u64,
    /// Wall-clock time it was written [ns since the Unix epoch].
    pub publish_time: u64,
    pub data: Vec<u8>,
    pub attachment: String,
}

/// A JSON message of the log, as written.
#[derive(Clone, Debug)]
pub struct RecordedJson {
    pub log_time: u64,
    pub publish_time: u64,
    pub text: String,
}

/// Everything a replay needs from a log.
#[derive(Clone, Debug, Default)]
pub struct Recording {
    /// The metadata record `imps` (`docs/logs.md`).
    pub facts: BTreeMap<String, String>,
    /// `imps/<NAME>` of the recorded run.
    pub prefix: String,
    pub dimension: usize,
    /// The case file as run.
    pub case_text: String,
    pub frames: Vec<RecordedFrame>,
    /// The step stats, by step.
    pub stats: BTreeMap<usize, RecordedJson>,
    pub wall_updates: Vec<RecordedJson>,
    /// The `foxglove.SceneUpdate` messages of the wall.
    pub walls: Vec<(u64, Vec<u8>)>,
    /// The run's error message (`{"key", "payload", "reason"}`), if it failed.
    pub error: Option<String>,
    pub summary: Option<String>,
    /// The frames, step stats and wall updates in the order they were written.
    pub order: Vec<Event>,
}

/// A recorded message, by its index in [`Recording`]'s lists.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Event {
    Frame(usize),
    /// The stats of this step.
    Stats(usize),
    WallUpdate(usize),
}

#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path} is not a readable MCAP file: {source}")]
    Mcap {
        path: String,
        source: mcap::McapError,
    },
    #[error("{path} is not an imps log: {why}")]
    NotImps { path: String, why: String },
}

impl Recording {
    /// Read an MCAP log of this project.
    pub fn read(path: &Path) -> Result<Self, RecordingError> {
        let shown = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|source| RecordingError::Io {
            path: shown.clone(),
            source,
        })?;
        Self::parse(&bytes).map_err(|e| match e {
            Parse::Mcap(source) => RecordingError::Mcap {
                path: shown.clone(),
                source,
            },
            Parse::NotImps(why) => RecordingError::NotImps { path: shown, why },
        })
    }

    /// The recorded run's initial wall parameters with their ranges, as the Zenoh
    /// `params` query answers them (`{"<PARAM>": {"value", "min", "max", "scheduled"}}`).
    pub fn params(&self) -> serde_json::Value {
        self.facts
            .get("params")
            .and_then(|p| serde_json::from_str(p).ok())
            .unwrap_or_else(|| serde_json::json!({}))
    }

    fn parse(bytes: &[u8]) -> Result<Self, Parse> {
        let summary = mcap::Summary::read(bytes)?
            .ok_or_else(|| Parse::NotImps("no summary section (the log is not finished)".into()))?;
        let mut rec = Recording::default();
        for idx in &summary.metadata_indexes {
            let m = mcap::read::metadata(bytes, idx)?;
            if m.name == METADATA_NAME {
                rec.facts = m.metadata;
            }
        }
        let fact = |k: &str| {
            rec.facts
                .get(k)
                .cloned()
                .ok_or_else(|| Parse::NotImps(format!("no `{k}` in the metadata record `imps`")))
        };
        rec.prefix = fact("prefix")?;
        rec.dimension = fact("dimension")?
            .parse()
            .map_err(|_| Parse::NotImps("the dimension is not a number".into()))?;
        for idx in &summary.attachment_indexes {
            let a = mcap::read::attachment(bytes, idx)?;
            if a.name == CASE_ATTACHMENT {
                rec.case_text = String::from_utf8_lossy(&a.data).into_owned();
            }
        }
        let mut frames = Vec::new();
        let mut attachments = Vec::new();
        for m in mcap::MessageStream::new(bytes)? {
            let m = m?;
            let Some(suffix) = m
                .channel
                .topic
                .strip_prefix(rec.prefix.as_str())
                .and_then(|s| s.strip_prefix('/'))
            else {
                continue;
            };
            let json = || RecordedJson {
                log_time: m.log_time,
                publish_time: m.publish_time,
                text: String::from_utf8_lossy(&m.data).into_owned(),
            };
            match suffix {
                "frame" => {
                    rec.order.push(Event::Frame(frames.len()));
                    frames.push((m.log_time, m.publish_time, m.data.into_owned()))
                }
                "frame_attachment" => attachments.push(json().text),
                "stats" => {
                    let j = json();
                    let step = serde_json::from_str::<serde_json::Value>(&j.text)
                        .ok()
                        .and_then(|v| v["step"].as_u64())
                        .ok_or_else(|| Parse::NotImps("a stats message without a step".into()))?;
                    rec.stats.insert(step as usize, j);
                    rec.order.push(Event::Stats(step as usize));
                }
                "wall_update" => {
                    rec.order.push(Event::WallUpdate(rec.wall_updates.len()));
                    rec.wall_updates.push(json())
                }
                "wall" => rec.walls.push((m.log_time, m.data.into_owned())),
                "error" => rec.error = Some(json().text),
                "summary" => rec.summary = Some(json().text),
                _ => {}
            }
        }
        if frames.len() != attachments.len() {
            return Err(Parse::NotImps(format!(
                "{} frames but {} frame attachments",
                frames.len(),
                attachments.len()
            )));
        }
        for ((log_time, publish_time, data), attachment) in frames.into_iter().zip(attachments) {
            let step = serde_json::from_str::<serde_json::Value>(&attachment)
                .ok()
                .and_then(|v| v["step"].as_u64())
                .ok_or_else(|| Parse::NotImps("a frame attachment without a step".into()))?;
            rec.frames.push(RecordedFrame {
                step: step as usize,
                log_time,
                publish_time,
                data,
                attachment,
            });
        }
        Ok(rec)
    }
}

enum Parse {
    Mcap(mcap::McapError),
    NotImps(String),
}

impl From<mcap::McapError> for Parse {
    fn from(e: mcap::McapError) -> Self {
        Parse::Mcap(e)
    }
}
