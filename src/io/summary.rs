//! `summary.json`: what ran, how long each phase took, and the run's health figures.

use super::{Frame, Sink};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::PathBuf;

/// The run summary (`summary.json`).
#[derive(Clone, Debug, Default, Serialize)]
pub struct Summary {
    pub case: String,
    pub dimension: usize,
    pub steps: usize,
    pub particles: usize,
    pub simulated_time: f64,
    /// Wall-clock seconds of the stepping loop.
    pub wall_seconds: f64,
    /// Wall-clock seconds per phase; only phases that ran appear.
    pub seconds_per_phase: BTreeMap<String, f64>,
    /// Microseconds per fluid particle and step (stepping loop only).
    pub us_per_particle_step: f64,
    pub ppe_iterations_mean: f64,
    pub ppe_iterations_max: usize,
    pub ppe_residual_mean: f64,
    pub ppe_residual_max: f64,
    /// Steps whose PPE solve stopped at `max_iterations` above tolerance.
    pub ppe_unconverged_steps: usize,
    pub max_speed: f64,
    pub median_speed: f64,
    /// Particles outside the wall (`f < 0`).
    pub escaped: usize,
    /// Particles with a NaN/Inf field.
    pub non_finite: usize,
    pub effects: Vec<String>,
    pub wall_model: String,
    pub n0: f64,
    pub lambda: f64,
    pub sound_speed: f64,
    pub dt: f64,
    /// Free-surface detection method.
    pub free_surface: String,
    pub precompute: Option<PrecomputeSummary>,
    /// Wall-parameter updates and `C_m` recomputes (scenes with moving walls).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub wall_updates: Option<crate::wall_driver::WallUpdateStats>,
    /// Why the run stopped early (a diverged step, a bad wall update); `steps` then counts
    /// the steps completed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

#[derive(Clone, Debug, Default, Serialize)]
pub struct PrecomputeSummary {
    pub dummy_particles: usize,
    pub grid_nodes: usize,
    pub dummy_seconds: f64,
    pub grid_seconds: f64,
}

pub struct SummaryJson {
    pub path: PathBuf,
}

impl<const D: usize> Sink<D> for SummaryJson {
    fn finish(&mut self, _frame: &Frame<D>, summary: &Summary) -> std::io::Result<()> {
        let text = serde_json::to_string_pretty(summary).map_err(std::io::Error::other)?;
        std::fs::write(&self.path, text + "\n")
    }
}
