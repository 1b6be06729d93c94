//! Output sinks. Every output (CSV, summary, the time average, the Zenoh frames, the
//! ParaView files of [`vtu`], and later MCAP, Rerun) implements [`Sink`] and is fed by the one stepping core,
//! [`crate::runner::Runner`]: [`Sink::begin`] once with the run's facts, [`Sink::step`]
//! after every step with its statistics (each sink picks its own cadence),
//! [`Sink::frame`] every output interval, [`Sink::wall_update`] at every wall change, and
//! [`Sink::finish`] once at the end, also when a step failed. A run without sinks does no
//! output work. See `docs/architecture.md`.

pub mod average;
pub mod background;
pub mod csv;
#[cfg(feature = "foxglove")]
pub mod foxglove;
#[cfg(feature = "mcap")]
pub mod mcap;
#[cfg(feature = "rerun")]
pub mod rerun;
pub mod stats;
pub mod summary;
pub mod vtu;
#[cfg(feature = "wall-shape")]
pub mod wall_shape;

use crate::boundary::CorrectionGrid;
use crate::geometry::{Aabb, Params, Vector, Wall};
use crate::mps::{Particles, StepStats};
use crate::wall_driver::WallUpdate;
use serde::Serialize;

/// What a sink's method returns: an error with its cause, which the runner reports with the
/// sink's [`Sink::name`].
pub type SinkResult = Result<(), Box<dyn std::error::Error + Send + Sync + 'static>>;

/// The facts of a run, given to every sink once before the first step.
#[derive(Clone, Debug, Serialize)]
pub struct RunInfo {
    pub case: String,
    pub dimension: usize,
    /// Particle spacing `l` [m] and effective radius `re` [m].
    pub spacing: f64,
    pub re: f64,
    /// Reference number density `n0` and Laplacian factor `lambda` of the full lattice.
    pub n0: f64,
    pub lambda: f64,
    pub dt: f64,
    pub wall_model: String,
    pub effects: Vec<String>,
    /// The wall parameters at the start, with their ranges.
    pub params: Params,
    /// Parameters driven by the case's `[[schedule]]`.
    pub scheduled: Vec<String>,
    /// The per-particle fields of a frame, in order (see [`field_names`]).
    pub fields: Vec<String>,
    /// The case file as run (after `--set`).
    pub case_text: String,
    /// The step and time the run starts from (0 unless restored from a saved state).
    pub start_step: usize,
    pub start_time: f64,
    pub particles: usize,
}

/// The per-particle fields of a frame in dimension `dimension`:
/// `x,y[,z],vx,vy[,vz],p,n,id`.
pub fn field_names(dimension: usize) -> Vec<String> {
    let axes = ["x", "y", "z"];
    let mut cols: Vec<String> = axes[..dimension].iter().map(|a| a.to_string()).collect();
    cols.extend(axes[..dimension].iter().map(|a| format!("v{a}")));
    cols.extend(["p", "n", "id"].map(String::from));
    cols
}

/// The geometry of a run, given to every sink once, right after [`Sink::begin`]: what a
/// log draws the wall from and shows of the corrected model's precomputation.
pub struct SceneView<'a, const D: usize> {
    /// The wall at the start (a sink that draws it keeps a clone and applies each
    /// [`WallUpdate`]'s parameters to it).
    pub wall: &'a Wall<D>,
    /// A box holding the fluid and the wall near it (the region to draw the wall in).
    pub bounds: Aabb<D>,
    /// The corrected model's dummy particles before relaxation (Kanetsuki & Nakata, Sec. 3;
    /// empty for the flat model, for arrangements without relaxation and for a restored
    /// run) and as used for `C_m` (surface first).
    pub dummies_raw: &'a [Vector<D>],
    pub dummies: &'a [Vector<D>],
    /// The `C_m` grid (corrected model).
    pub correction: Option<&'a CorrectionGrid<D>>,
}

/// What a sink sees after every step.
pub struct StepView<'a, const D: usize> {
    pub stats: &'a StepStats,
    /// The particles after the step (empty for a sink behind a
    /// [`background::Background`] writer: it gets the particles in frames only).
    pub particles: &'a Particles<D>,
    /// The number of fluid particles.
    pub particle_count: usize,
    /// The wall parameters the step was computed with.
    pub params: &'a Params,
    /// Seconds the step took (wall driver and solver, without the sinks).
    pub step_seconds: f64,
    /// The wall driver's counters so far.
    pub wall_updates: &'a crate::wall_driver::WallUpdateStats,
}

/// One snapshot of the particle field.
pub struct Frame<'a, const D: usize> {
    pub step: usize,
    pub time: f64,
    pub particles: &'a Particles<D>,
}

impl<'a, const D: usize> Frame<'a, D> {
    /// The simulation's current state.
    pub fn of<F: crate::geometry::ImplicitField<D>>(sim: &'a crate::mps::Simulation<D, F>) -> Self {
        Frame {
            step: sim.step_count(),
            time: sim.time(),
            particles: sim.particles(),
        }
    }
}

/// A receiver of a run's output. Every method but [`Sink::finish`] has a default that
/// does nothing, so a sink implements only what it uses.
///
/// Sinks are `Send` (a runner can move to another thread) and `'static` with `Any` as a
/// supertrait, so a front end gets its sinks back at the end and reads their results
/// ([`crate::runner::Finished::take_sink`]).
pub trait Sink<const D: usize>: Send + std::any::Any {
    /// A short name for error messages (`final.csv`, `zenoh frames`).
    fn name(&self) -> String;
    /// Once, before the first step.
    fn begin(&mut self, _info: &RunInfo) -> SinkResult {
        Ok(())
    }
    /// Once, right after [`Sink::begin`]: the run's geometry.
    fn scene(&mut self, _scene: &SceneView<D>) -> SinkResult {
        Ok(())
    }
    /// After every step.
    fn step(&mut self, _view: &StepView<D>) -> SinkResult {
        Ok(())
    }
    /// A frame every output interval (and when a front end asks for one).
    fn frame(&mut self, _frame: &Frame<D>) -> SinkResult {
        Ok(())
    }
    /// A wall-parameter change (scheduled or from a controller), before the step it acts on.
    fn wall_update(&mut self, _update: &WallUpdate) -> SinkResult {
        Ok(())
    }
    /// The final state and the run summary (with `summary.error` when a step failed).
    fn finish(&mut self, frame: &Frame<D>, summary: &summary::Summary) -> SinkResult;
}

/// A sink that works in either dimension (a progress bar, a counter): front ends that do
/// not know the case's dimension hand these to [`crate::run::RunOptions::sinks`].
pub trait AnyDimSink: Sink<2> + Sink<3> {}
impl<T: Sink<2> + Sink<3>> AnyDimSink for T {}
