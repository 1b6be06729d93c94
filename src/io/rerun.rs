//! A Rerun recording (`--rrd FILE`, feature `rerun`): a `.rrd` file that Rerun's viewer
//! opens as written (`rerun FILE.rrd`), with a blueprint that lays out the particles, the
//! wall and the time series. Entities, timelines and colours are described in
//! `docs/logs.md` ("Rerun recordings"):
//!
//! - `particles`: `Points2D`/`Points3D` at every frame (and the final state), radii `l/2`,
//!   coloured by pressure through [`ramp`] over `[0, p_ref]` (see [`PressureScale`]), with
//!   the fields `velocity`, `pressure`, `number_density` and `id` of archetype
//!   `imps.Particle` beside them;
//! - `wall`: the wall `f = 0` ([`crate::io::wall_shape`]) as `LineStrips2D` (2D) or
//!   `Mesh3D` (3D), at the start and at the first frame after every wall change;
//! - `stats/...`: `Scalars` on the `step` (sequence) and `sim_time` (duration) timelines:
//!   per step `ppe_iterations`, `ppe_residual`, `max_speed`, `dt`; per frame
//!   `pressure_max`, `pressure_mean`, `kinetic_energy`; per wall change
//!   `recompute_seconds` and `params/<name>`;
//! - static: `precompute/dummies_raw` and `precompute/dummies` (the corrected model's dummy
//!   particles before and after relaxation), `precompute/c_m` (the `C_m` grid's nodes within
//!   `re` of the wall, coloured by `C_m`), in 2D also `precompute/c_m_grid` (the grid as a
//!   tensor whose dimension names give its origin and spacing), `run/info` (the run's facts)
//!   and `run/case` (the case file as run);
//! - `run/log`: a `TextLog` with the error of a failed run.
//!
//! The file is written by a [`LogSink`] of this module rather than the SDK's `FileSink`, so
//! that a write error reaches the run as a [`SinkResult`] (the SDK's file writer only logs
//! it) and [`Sink::finish`] returns only once the file is complete (its footer written and
//! the file synced). Per-step statistics are buffered and sent as columns at every frame,
//! so a step costs a few pushes onto vectors.

use super::summary::Summary;
use super::wall_shape::{wall_shape, WallShape};
use super::{Frame, RunInfo, SceneView, Sink, SinkResult, StepView};
use crate::geometry::{Aabb, Vector, Wall};
use crate::scene::Scene;
use re_build_info::CrateVersion;
use re_sdk::blueprint::{
    Blueprint, BlueprintActivation, ContainerLike, Grid, Horizontal, Spatial2DView, Spatial3DView,
    Tabs, TextDocumentView, TimeSeriesView,
};
use re_sdk::external::arrow::array::{ArrayRef, UInt32Array};
use re_sdk::external::re_log_encoding::{Encoder, EncodingOptions};
use re_sdk::log::{LogMsg, TimeColumn};
use re_sdk::sink::{LogSink, SinkFlushError};
use re_sdk::{AsComponents, RecordingStream, RecordingStreamBuilder};
use re_sdk_types::{archetypes, components, datatypes, AnyValues, DynamicArchetype};
use std::any::Any;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

type Error = Box<dyn std::error::Error + Send + Sync + 'static>;

/// Per-step statistics kept until the next frame sends them as columns (at most this many).
const STATS_BUFFER: usize = 256;

/// The colour map of pressure and `C_m`: a five-stop ramp blue (0, 0, 255), cyan
/// (0, 255, 255), green (0, 255, 0), yellow (255, 255, 0), red (255, 0, 0) at
/// `t = 0, 1/4, 1/2, 3/4, 1`, linear in between, `t` clamped to `[0, 1]` (NaN: grey).
pub fn ramp(t: f64) -> [u8; 3] {
    const STOPS: [[f64; 3]; 5] = [
        [0.0, 0.0, 255.0],
        [0.0, 255.0, 255.0],
        [0.0, 255.0, 0.0],
        [255.0, 255.0, 0.0],
        [255.0, 0.0, 0.0],
    ];
    if t.is_nan() {
        return [128, 128, 128];
    }
    let s = t.clamp(0.0, 1.0) * 4.0;
    let k = (s.floor() as usize).min(3);
    let f = s - k as f64;
    let c = |i: usize| (STOPS[k][i] + f * (STOPS[k + 1][i] - STOPS[k][i])).round() as u8;
    [c(0), c(1), c(2)]
}

/// The `C_m` colours: [`ramp`] over `[C_M_RANGE.0, C_M_RANGE.1]` (1, the flat wall's
/// value, is green).
pub const C_M_RANGE: (f64, f64) = (0.5, 1.5);

/// The fixed pressure range of the particle colours, `[0, p_ref]`, the same in every frame:
/// `p_ref = rho |g| H`, the hydrostatic pressure at the bottom of the fluid, with `H` the
/// fluid's extent along gravity in the first frame logged. Without gravity (or a fluid of
/// no height) `p_ref` is the first frame's largest pressure, and 1 Pa when that is not
/// positive either.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PressureScale {
    pub p_ref: f64,
}

impl PressureScale {
    /// The scale of a fluid of density `rho` under `gravity` (empty or zero: none) from its
    /// first frame.
    pub fn of<const D: usize>(rho: f64, gravity: &[f64], frame: &Frame<D>) -> Self {
        let g = gravity.iter().map(|g| g * g).sum::<f64>().sqrt();
        let mut p_ref = 0.0;
        if g > 0.0 && gravity.len() == D && !frame.particles.position.is_empty() {
            let along = |x: &Vector<D>| (0..D).map(|k| -gravity[k] / g * x[k]).sum::<f64>();
            let (lo, hi) = frame
                .particles
                .position
                .iter()
                .map(along)
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), s| {
                    (lo.min(s), hi.max(s))
                });
            p_ref = rho * g * (hi - lo);
        }
        if !(p_ref > 0.0 && p_ref.is_finite()) {
            p_ref = frame
                .particles
                .pressure
                .iter()
                .copied()
                .filter(|p| p.is_finite())
                .fold(0.0, f64::max);
        }
        if !(p_ref > 0.0 && p_ref.is_finite()) {
            p_ref = 1.0;
        }
        Self { p_ref }
    }

    /// The colour of pressure `p`.
    pub fn color(&self, p: f64) -> [u8; 3] {
        ramp(p / self.p_ref)
    }
}

/// The `.rrd` file behind the recording stream: an encoder into a buffered file and the
/// first write error, shared between the stream's sink thread and [`RerunSink`].
struct RrdFile {
    state: Mutex<FileState>,
}

struct FileState {
    /// `None` once the file is closed.
    encoder: Option<Encoder<BufWriter<File>>>,
    error: Option<String>,
}

impl RrdFile {
    fn create(path: &Path) -> Result<Self, Error> {
        let file =
            File::create(path).map_err(|e| format!("cannot create {}: {e}", path.display()))?;
        let encoder = Encoder::new_eager(
            CrateVersion::LOCAL,
            EncodingOptions::PROTOBUF_COMPRESSED,
            BufWriter::new(file),
        )
        .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
        Ok(Self {
            state: Mutex::new(FileState {
                encoder: Some(encoder),
                error: None,
            }),
        })
    }

    fn lock(&self) -> MutexGuard<'_, FileState> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The first write error, if any.
    fn error(&self) -> Option<String> {
        self.lock().error.clone()
    }

    /// Write the footer, flush and sync the file, and close it.
    fn close(&self) -> Result<(), String> {
        let mut s = self.lock();
        if let Some(e) = &s.error {
            return Err(e.clone());
        }
        let Some(mut encoder) = s.encoder.take() else {
            return Ok(());
        };
        encoder.finish().map_err(|e| e.to_string())?;
        let file = encoder
            .into_inner()
            .map_err(|e| e.to_string())?
            .into_inner()
            .map_err(|e| e.error().to_string())?;
        file.sync_all().map_err(|e| e.to_string())
    }
}

/// The stream's sink: every message is encoded into the file as it comes.
struct FileLogSink(Arc<RrdFile>);

impl LogSink for FileLogSink {
    fn send(&self, msg: LogMsg) {
        let mut s = self.0.lock();
        if s.error.is_some() {
            return;
        }
        // Messages after the file is closed (the stream's own end) are dropped.
        if let Some(encoder) = s.encoder.as_mut() {
            if let Err(e) = encoder.append(&msg) {
                s.error = Some(e.to_string());
            }
        }
    }

    fn flush_blocking(&self, _timeout: Duration) -> Result<(), SinkFlushError> {
        let mut s = self.0.lock();
        if let Some(e) = &s.error {
            return Err(SinkFlushError::failed(e.clone()));
        }
        match s.encoder.as_mut().map(|e| e.flush_blocking()) {
            Some(Err(e)) => {
                let msg = e.to_string();
                s.error = Some(msg.clone());
                Err(SinkFlushError::failed(msg))
            }
            _ => Ok(()),
        }
    }

    fn defers_finalization_to_shutdown(&self) -> bool {
        true
    }
}

/// A per-step series: its entity and its value in a row.
type StepSeries = (&'static str, fn(&StepRow) -> f64);

/// One step's statistics, until the next frame sends them.
struct StepRow {
    step: i64,
    time: f64,
    ppe_iterations: f64,
    ppe_residual: f64,
    max_speed: f64,
    dt: f64,
}

/// The wall as drawn: a clone of the run's wall with every change applied, its box, and
/// whether it changed since it was last logged (a `Wall<D>` behind `Any`, as the sink
/// serves both dimensions).
struct WallState<const D: usize> {
    wall: Wall<D>,
    bounds: Aabb<D>,
    dirty: bool,
}

/// The Rerun recording sink (see the module documentation and `docs/logs.md`).
pub struct RerunSink {
    path: PathBuf,
    file: Arc<RrdFile>,
    /// `None` once finished.
    rec: Option<RecordingStream>,
    density: f64,
    gravity: Vec<f64>,
    spacing: f64,
    /// The effective radius `re` (from [`Sink::begin`]).
    re: f64,
    dimension: usize,
    scale: Option<PressureScale>,
    wall: Option<Box<dyn Any + Send>>,
    rows: Vec<StepRow>,
    /// The step and time the run starts from (from [`Sink::begin`]).
    start: (usize, f64),
    last_frame: Option<usize>,
}

impl RerunSink {
    /// A recording of `scene` into `path` (created now, so a path that cannot be written
    /// fails before the run starts). Application id `imps`, recording named after the case.
    pub fn new(path: impl Into<PathBuf>, scene: &Scene) -> Result<Self, Error> {
        let path = path.into();
        let file = Arc::new(RrdFile::create(&path)?);
        let (_, store_info, properties, batcher_config, hooks, _) =
            RecordingStreamBuilder::new("imps")
                .recording_name(scene.name.clone())
                .enabled(true)
                .into_args();
        let rec = RecordingStream::new(
            store_info,
            properties,
            batcher_config,
            hooks,
            Box::new(FileLogSink(Arc::clone(&file))),
        )
        .map_err(|e| format!("{}: {e}", path.display()))?;
        // No wall-clock `log_time` timeline: the data depend on the run only.
        rec.set_log_time_enabled(false);
        Ok(Self {
            path,
            file,
            rec: Some(rec),
            density: scene.case.physics.density,
            gravity: if scene.effects().gravity {
                scene.case.physics.gravity.clone()
            } else {
                Vec::new()
            },
            spacing: scene.case.numerics.spacing,
            re: scene.case.numerics.re * scene.case.numerics.spacing,
            dimension: scene.case.dimension,
            scale: None,
            wall: None,
            rows: Vec::new(),
            start: (0, 0.0),
            last_frame: None,
        })
    }

    /// The file written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn rec(&self) -> Result<&RecordingStream, Error> {
        self.rec
            .as_ref()
            .ok_or_else(|| "the recording is already finished".into())
    }

    /// The file's write error, if one happened.
    fn check(&self) -> SinkResult {
        match self.file.error() {
            Some(e) => Err(format!("{}: {e}", self.path.display()).into()),
            None => Ok(()),
        }
    }

    /// Set both timelines for what this thread logs next.
    fn at(&self, step: usize, time: f64) -> Result<&RecordingStream, Error> {
        let rec = self.rec()?;
        rec.set_time_sequence("step", step as i64);
        rec.set_duration_secs("sim_time", time);
        Ok(rec)
    }

    /// Send the buffered step statistics as columns.
    fn flush_rows(&mut self) -> SinkResult {
        if self.rows.is_empty() {
            return Ok(());
        }
        let rows = std::mem::take(&mut self.rows);
        let rec = self.rec()?;
        let index = || {
            [
                TimeColumn::new_sequence("step", rows.iter().map(|r| r.step)),
                TimeColumn::new_duration_secs("sim_time", rows.iter().map(|r| r.time)),
            ]
        };
        let series: [StepSeries; 4] = [
            ("stats/ppe_iterations", |r| r.ppe_iterations),
            ("stats/ppe_residual", |r| r.ppe_residual),
            ("stats/max_speed", |r| r.max_speed),
            ("stats/dt", |r| r.dt),
        ];
        for (entity, value) in series {
            let columns =
                archetypes::Scalars::new(rows.iter().map(value)).columns_of_unit_batches()?;
            rec.send_columns(entity, index(), columns)?;
        }
        Ok(())
    }

    /// The blueprint: the particles (with the wall) and the precomputation in tabs on the
    /// left, the time series in a grid on the right.
    fn blueprint(&self) -> Blueprint {
        let spatial = |name: &str, contents: &[&str]| -> ContainerLike {
            let contents: Vec<String> = contents.iter().map(|c| c.to_string()).collect();
            if self.dimension == 2 {
                Spatial2DView::new(name).with_contents(contents).into()
            } else {
                Spatial3DView::new(name).with_contents(contents).into()
            }
        };
        let series = |name: &str, contents: &[&str]| -> ContainerLike {
            let contents: Vec<String> = contents.iter().map(|c| c.to_string()).collect();
            TimeSeriesView::new(name).with_contents(contents).into()
        };
        let left = Tabs::new([
            spatial("particles", &["+ /particles", "+ /wall"]),
            spatial("precomputation", &["+ /precompute/**", "+ /wall"]),
            TextDocumentView::new("run")
                .with_contents(["+ /run/**".to_string()])
                .into(),
        ]);
        let right = Grid::new([
            series(
                "pressure [Pa]",
                &["+ /stats/pressure_max", "+ /stats/pressure_mean"],
            ),
            series("kinetic energy [J]", &["+ /stats/kinetic_energy"]),
            series("max speed [m/s]", &["+ /stats/max_speed"]),
            series("PPE iterations", &["+ /stats/ppe_iterations"]),
            series("PPE residual", &["+ /stats/ppe_residual"]),
            series(
                "wall: recompute [s], parameters",
                &["+ /stats/recompute_seconds", "+ /stats/params/**"],
            ),
        ])
        .with_grid_columns(2);
        Blueprint::new(Horizontal::new([left.into(), right.into()]).with_column_shares([3.0, 2.0]))
    }

    /// Log the wall (when it changed since last logged) at `step`/`time`.
    fn log_wall<const D: usize>(&mut self, step: usize, time: f64) -> SinkResult {
        let h = if D == 2 { 0.5 } else { 1.0 } * self.spacing;
        let Some(state) = self
            .wall
            .as_mut()
            .and_then(|w| w.downcast_mut::<WallState<D>>())
        else {
            return Ok(());
        };
        if !state.dirty {
            return Ok(());
        }
        state.dirty = false;
        let shape = wall_shape(&state.wall, &state.bounds, h);
        let rec = self.at(step, time)?;
        match shape {
            WallShape::Lines(lines) => {
                let strips: Vec<Vec<[f32; 2]>> = lines
                    .iter()
                    .map(|l| l.iter().map(|p| [p[0] as f32, p[1] as f32]).collect())
                    .collect();
                rec.log(
                    "wall",
                    &archetypes::LineStrips2D::new(strips)
                        .with_colors([components::Color::from_rgb(40, 40, 40)])
                        .with_radii([(0.15 * self.spacing) as f32]),
                )?;
            }
            WallShape::Mesh {
                vertices,
                normals,
                triangles,
            } => {
                rec.log(
                    "wall",
                    &archetypes::Mesh3D::new(vertices)
                        .with_vertex_normals(normals)
                        .with_triangle_indices(triangles)
                        .with_albedo_factor(components::AlbedoFactor::from([160u8, 160, 170, 110])),
                )?;
            }
        }
        Ok(())
    }

    fn log_frame<const D: usize>(&mut self, frame: &Frame<D>) -> SinkResult {
        if self.last_frame == Some(frame.step) {
            return Ok(());
        }
        self.last_frame = Some(frame.step);
        self.flush_rows()?;
        self.log_wall::<D>(frame.step, frame.time)?;
        let scale = *self
            .scale
            .get_or_insert_with(|| PressureScale::of(self.density, &self.gravity, frame));
        let p = frame.particles;
        let rec = self.at(frame.step, frame.time)?;
        let colors: Vec<components::Color> = p
            .pressure
            .iter()
            .map(|&v| {
                let [r, g, b] = scale.color(v);
                components::Color::from_rgb(r, g, b)
            })
            .collect();
        let radius = [(0.5 * self.spacing) as f32];
        let ids: ArrayRef = Arc::new(UInt32Array::from(p.id.clone()));
        let fields = DynamicArchetype::new("imps.Particle")
            .with_component::<components::Scalar>("pressure", p.pressure.iter().copied())
            .with_component::<components::Scalar>(
                "number_density",
                p.number_density.iter().copied(),
            )
            .with_component_from_data("id", ids);
        if D == 2 {
            let xy = |v: &Vector<D>| [v[0] as f32, v[1] as f32];
            let points = archetypes::Points2D::new(p.position.iter().map(xy))
                .with_radii(radius)
                .with_colors(colors);
            let fields = fields
                .with_component::<components::Vector2D>("velocity", p.velocity.iter().map(xy));
            rec.log("particles", &[&points as &dyn AsComponents, &fields])?;
        } else {
            let xyz = |v: &Vector<D>| [v[0] as f32, v[1] as f32, v[2] as f32];
            let points = archetypes::Points3D::new(p.position.iter().map(xyz))
                .with_radii(radius)
                .with_colors(colors);
            let fields = fields
                .with_component::<components::Vector3D>("velocity", p.velocity.iter().map(xyz));
            rec.log("particles", &[&points as &dyn AsComponents, &fields])?;
        }
        let n = p.pressure.len().max(1) as f64;
        let p_max = p.pressure.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let p_mean = p.pressure.iter().sum::<f64>() / n;
        let mass = self.density * self.spacing.powi(D as i32);
        let ke = 0.5 * mass * p.velocity.iter().map(|v| v.norm_squared()).sum::<f64>();
        if !p.pressure.is_empty() {
            rec.log("stats/pressure_max", &archetypes::Scalars::new([p_max]))?;
            rec.log("stats/pressure_mean", &archetypes::Scalars::new([p_mean]))?;
        }
        rec.log("stats/kinetic_energy", &archetypes::Scalars::new([ke]))?;
        self.check()
    }

    /// The run's facts as a Markdown table.
    fn info_text(&self, info: &RunInfo) -> String {
        let mut t = format!(
            "# imps: {}\n\n| fact | value |\n|---|---|\n| dimension | {} |\n| spacing `l` | {} m |\n\
             | effective radius `re` | {} m |\n| `n0` | {} |\n| `lambda` | {} |\n| `dt` | {} s |\n\
             | wall model | {} |\n| effects | {} |\n| particles | {} |\n| start | step {}, t = {} s |\n",
            info.case,
            info.dimension,
            info.spacing,
            info.re,
            info.n0,
            info.lambda,
            info.dt,
            info.wall_model,
            info.effects.join(", "),
            info.particles,
            info.start_step,
            info.start_time,
        );
        let bound = |b: Option<f64>| b.map_or("none".to_string(), |b| b.to_string());
        for (def, value) in info.params.iter() {
            t.push_str(&format!(
                "| parameter `{}` | {value} (min {}, max {}) |\n",
                def.name,
                bound(def.min),
                bound(def.max)
            ));
        }
        t.push_str(
            "\nParticles are coloured by pressure through a ramp blue, cyan, green, yellow, red \
             over `[0, p_ref]`, `p_ref = rho |g| H` (H: the fluid's height in the first frame; \
             see `stats/pressure_max`); `C_m` through the same ramp over `[0.5, 1.5]`. \
             See docs/logs.md.\n",
        );
        t
    }
}

impl<const D: usize> Sink<D> for RerunSink {
    fn name(&self) -> String {
        self.path.display().to_string()
    }

    fn begin(&mut self, info: &RunInfo) -> SinkResult {
        let text = self.info_text(info);
        let rec = self.rec()?;
        self.blueprint().send(
            rec,
            BlueprintActivation {
                make_active: true,
                make_default: true,
            },
        )?;
        let facts = AnyValues::default()
            .with_component::<components::Text>("case", [info.case.as_str()])
            .with_component::<components::Scalar>("dimension", [info.dimension as f64])
            .with_component::<components::Scalar>("spacing", [info.spacing])
            .with_component::<components::Scalar>("re", [info.re])
            .with_component::<components::Scalar>("dt", [info.dt])
            .with_component::<components::Text>("wall_model", [info.wall_model.as_str()])
            .with_component::<components::Text>("effects", [info.effects.join(",")]);
        rec.send_property("imps", &facts)?;
        rec.log_static(
            "run/info",
            &archetypes::TextDocument::new(text).with_media_type(components::MediaType::markdown()),
        )?;
        rec.log_static(
            "run/case",
            &archetypes::TextDocument::new(info.case_text.as_str())
                .with_media_type(components::MediaType::plain_text()),
        )?;
        // The cases' gravity points along -z in 3D.
        if D == 3 {
            rec.log_static("/", &archetypes::ViewCoordinates::RIGHT_HAND_Z_UP())?;
        }
        self.last_frame = None;
        self.re = info.re;
        self.start = (info.start_step, info.start_time);
        Ok(())
    }

    fn scene(&mut self, scene: &SceneView<D>) -> SinkResult {
        let l = self.spacing as f32;
        let rec = self.rec()?;
        let dummy_sets = [
            (
                "precompute/dummies_raw",
                scene.dummies_raw,
                [150u8, 150, 150],
            ),
            ("precompute/dummies", scene.dummies, [230u8, 120, 20]),
        ];
        for (entity, points, [r, g, b]) in dummy_sets {
            if points.is_empty() {
                continue;
            }
            let color = [components::Color::from_rgb(r, g, b)];
            if D == 2 {
                let xs = points.iter().map(|v| [v[0] as f32, v[1] as f32]);
                rec.log_static(
                    entity,
                    &archetypes::Points2D::new(xs)
                        .with_radii([0.25 * l])
                        .with_colors(color),
                )?;
            } else {
                let xs = points
                    .iter()
                    .map(|v| [v[0] as f32, v[1] as f32, v[2] as f32]);
                rec.log_static(
                    entity,
                    &archetypes::Points3D::new(xs)
                        .with_radii([0.25 * l])
                        .with_colors(color),
                )?;
            }
        }
        if let Some(grid) = scene.correction {
            let parts = grid.to_parts();
            log_correction(rec, &parts, self.dimension, self.spacing, self.re)?;
        }
        self.wall = Some(Box::new(WallState::<D> {
            wall: scene.wall.clone(),
            bounds: scene.bounds,
            dirty: true,
        }));
        let (step, time) = self.start;
        self.log_wall::<D>(step, time)
    }

    fn step(&mut self, view: &StepView<D>) -> SinkResult {
        let st = view.stats;
        self.rows.push(StepRow {
            step: st.step as i64,
            time: st.time,
            ppe_iterations: st.ppe_iterations as f64,
            ppe_residual: st.ppe_residual,
            max_speed: st.max_speed,
            dt: st.dt,
        });
        if self.rows.len() >= STATS_BUFFER {
            self.flush_rows()?;
            self.check()?;
        }
        Ok(())
    }

    fn frame(&mut self, frame: &Frame<D>) -> SinkResult {
        self.log_frame(frame)
    }

    fn wall_update(&mut self, update: &crate::wall_driver::WallUpdate) -> SinkResult {
        if let Some(state) = self
            .wall
            .as_mut()
            .and_then(|w| w.downcast_mut::<WallState<D>>())
        {
            for (name, value) in &update.params {
                state.wall.set_param(name, *value)?;
            }
            state.dirty = true;
        }
        let rec = self.at(update.step, update.time)?;
        for (name, value) in &update.params {
            rec.log(
                format!("stats/params/{name}"),
                &archetypes::Scalars::new([*value]),
            )?;
        }
        if update.nodes_recomputed > 0 {
            rec.log(
                "stats/recompute_seconds",
                &archetypes::Scalars::new([update.recompute_seconds]),
            )?;
        }
        Ok(())
    }

    fn finish(&mut self, frame: &Frame<D>, summary: &Summary) -> SinkResult {
        let logged = self.log_frame(frame);
        let noted = match &summary.error {
            Some(e) => self.at(frame.step, frame.time).and_then(|rec| {
                rec.log(
                    "run/log",
                    &archetypes::TextLog::new(format!("the run failed: {e}"))
                        .with_level(components::TextLogLevel::ERROR),
                )
                .map_err(Error::from)
            }),
            None => Ok(()),
        };
        let flushed = self
            .rec()
            .and_then(|rec| rec.flush_blocking().map_err(Error::from));
        let closed = self
            .file
            .close()
            .map_err(|e| Error::from(format!("{}: {e}", self.path.display())));
        self.rec = None;
        logged.and(noted).and(flushed).and(closed)
    }
}

/// The `C_m` grid: the nodes within `re` of the wall (signed distance `|d| < re`) as points coloured by `C_m` (through
/// [`ramp`] over [`C_M_RANGE`]) with `C_m` as their `c_m` field; in 2D also the whole grid
/// as a tensor, row 0 the highest `y`, its dimension names giving the first node's
/// coordinate and the spacing.
fn log_correction(
    rec: &RecordingStream,
    parts: &crate::boundary::corrected::GridParts,
    dimension: usize,
    spacing: f64,
    re: f64,
) -> SinkResult {
    let nodes: usize = parts.dims.iter().product();
    let density = |i: usize| parts.values[5 * i];
    let node = |i: usize| {
        let mut rest = i;
        let mut x = [0.0f32; 3];
        for (c, x) in x.iter_mut().enumerate().take(dimension) {
            *x = (parts.origin[c] + (rest % parts.dims[c]) as f64 * parts.h) as f32;
            rest /= parts.dims[c];
        }
        x
    };
    let near: Vec<usize> = (0..nodes)
        .filter(|&i| parts.node_distance[i].abs() < re)
        .collect();
    let colors: Vec<components::Color> = near
        .iter()
        .map(|&i| {
            let [r, g, b] = ramp((density(i) - C_M_RANGE.0) / (C_M_RANGE.1 - C_M_RANGE.0));
            components::Color::from_rgb(r, g, b)
        })
        .collect();
    let values = DynamicArchetype::new("imps.CorrectionNode")
        .with_component::<components::Scalar>("c_m", near.iter().map(|&i| density(i)));
    let radius = [(0.5 * parts.h.min(spacing)) as f32];
    if dimension == 2 {
        let points = archetypes::Points2D::new(near.iter().map(|&i| {
            let x = node(i);
            [x[0], x[1]]
        }))
        .with_radii(radius)
        .with_colors(colors);
        rec.log_static("precompute/c_m", &[&points as &dyn AsComponents, &values])?;
        let (nx, ny) = (parts.dims[0], parts.dims[1]);
        let mut image = Vec::with_capacity(nx * ny);
        for row in (0..ny).rev() {
            image.extend((0..nx).map(|col| density(col + nx * row) as f32));
        }
        let y_top = parts.origin[1] + (ny - 1) as f64 * parts.h;
        let data = datatypes::TensorData::new(
            vec![ny as u64, nx as u64],
            datatypes::TensorBuffer::F32(image.into()),
        )
        .with_dim_names([
            format!("y: row 0 at {y_top:.6} m, step -{:.6} m", parts.h),
            format!(
                "x: column 0 at {:.6} m, step {:.6} m",
                parts.origin[0], parts.h
            ),
        ]);
        rec.log_static(
            "precompute/c_m_grid",
            &archetypes::Tensor::new(data).with_value_range([C_M_RANGE.0, C_M_RANGE.1]),
        )?;
    } else {
        let points = archetypes::Points3D::new(near.iter().map(|&i| node(i)))
            .with_radii(radius)
            .with_colors(colors);
        rec.log_static("precompute/c_m", &[&points as &dyn AsComponents, &values])?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ramp_hits_its_stops_and_clamps() {
        assert_eq!(ramp(0.0), [0, 0, 255]);
        assert_eq!(ramp(0.25), [0, 255, 255]);
        assert_eq!(ramp(0.5), [0, 255, 0]);
        assert_eq!(ramp(0.75), [255, 255, 0]);
        assert_eq!(ramp(1.0), [255, 0, 0]);
        assert_eq!(ramp(-3.0), [0, 0, 255]);
        assert_eq!(ramp(7.0), [255, 0, 0]);
        assert_eq!(ramp(0.125), [0, 128, 255]);
        assert_eq!(ramp(f64::NAN), [128, 128, 128]);
    }

    #[test]
    fn the_pressure_scale_is_rho_g_h_of_the_first_frame() {
        let xs = vec![Vector::<2>::new(0.0, -0.4), Vector::<2>::new(0.1, -0.1)];
        let p = crate::mps::Particles::at_rest(xs);
        let frame = Frame {
            step: 0,
            time: 0.0,
            particles: &p,
        };
        let s = PressureScale::of(1000.0, &[0.0, -9.81], &frame);
        assert!((s.p_ref - 1000.0 * 9.81 * 0.3).abs() < 1e-9);
        // No gravity and no pressure: 1 Pa.
        assert_eq!(PressureScale::of(1000.0, &[], &frame).p_ref, 1.0);
    }
}
