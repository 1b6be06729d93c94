//! Output sinks. Every output (CSV, summary, and later Zenoh, MCAP, Rerun, VTU) implements
//! [`Sink`] and receives the same [`Frame`]s; a run without sinks does no output work.

pub mod csv;
pub mod foxglove;
pub mod summary;

use crate::mps::Particles;

/// One snapshot of the particle field.
pub struct Frame<'a, const D: usize> {
    pub step: usize,
    pub time: f64,
    pub particles: &'a Particles<D>,
    /// Pressure averaged over the run's last steps, when requested.
    pub pressure_average: Option<&'a [f64]>,
}

impl<'a, const D: usize> Frame<'a, D> {
    /// The simulation's current state (no averaged pressure).
    pub fn of<F: crate::geometry::ImplicitField<D>>(sim: &'a crate::mps::Simulation<D, F>) -> Self {
        Frame {
            step: sim.step_count(),
            time: sim.time(),
            particles: sim.particles(),
            pressure_average: None,
        }
    }
}

/// A receiver of frames.
pub trait Sink<const D: usize> {
    /// A frame every output interval.
    fn frame(&mut self, _frame: &Frame<D>) -> std::io::Result<()> {
        Ok(())
    }
    /// A wall-parameter change (scheduled or from a controller), before the step it acts on.
    fn wall_update(&mut self, _update: &crate::wall_driver::WallUpdate) -> std::io::Result<()> {
        Ok(())
    }
    /// The final state and the run summary.
    fn finish(&mut self, frame: &Frame<D>, summary: &summary::Summary) -> std::io::Result<()>;
}
