//! `summary.json`: what ran, how long each phase took, and the run's health figures.

use super::{Frame, Sink, SinkResult};
use crate::geometry::ImplicitField;
use crate::mps::{Simulation, StepStats};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::PathBuf;

/// The run summary (`summary.json`).
#[derive(Clone, Debug, Default, Serialize, serde::Deserialize)]
#[serde(default)]
pub struct Summary {
    pub case: String,
    pub dimension: usize,
    pub steps: usize,
    pub particles: usize,
    pub simulated_time: f64,
    /// Wall-clock seconds of the stepping loop (from the first step to the end, sinks
    /// included).
    pub wall_seconds: f64,
    /// Wall-clock seconds per phase; only phases that ran appear.
    pub seconds_per_phase: BTreeMap<String, f64>,
    /// Microseconds per fluid particle and step: the steps themselves (wall driver and
    /// solver), without the sinks and, in `imps serve`, without waiting for requests.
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
    /// The step guard's work (`numerics.guard`): attempts rejected and retried with half
    /// the time step, the steps that needed a retry, and the smallest time step taken.
    pub guard_retries: usize,
    pub guard_retried_steps: usize,
    pub min_dt: f64,
    /// Particles found behind the wall and moved back in front of it, summed over steps.
    pub reinserted: usize,
    /// Wall-parameter updates and `C_m` recomputes (scenes with moving walls).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub wall_updates: Option<crate::wall_driver::WallUpdateStats>,
    /// The process's peak resident memory [bytes] when the summary was written (Linux), and
    /// the worker threads the steps ran on.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub peak_memory_bytes: Option<u64>,
    pub threads: usize,
    /// Why the run stopped early (a diverged step, a bad wall update); `steps` then counts
    /// the steps completed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// The signal that stopped the run (`SIGINT`, `SIGTERM`): it finished its step and
    /// every output.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub interrupted: Option<String>,
}

#[derive(Clone, Debug, Default, Serialize, serde::Deserialize)]
#[serde(default)]
pub struct PrecomputeSummary {
    pub dummy_particles: usize,
    pub grid_nodes: usize,
    pub dummy_seconds: f64,
    pub grid_seconds: f64,
}

/// The PPE figures of a run, accumulated step by step.
#[derive(Clone, Debug, Default)]
pub struct StepTally {
    pub steps: usize,
    iterations_sum: usize,
    iterations_max: usize,
    residual_sum: f64,
    residual_max: f64,
    unconverged: usize,
    retries: usize,
    retried_steps: usize,
    min_dt: Option<f64>,
    reinserted: usize,
}

impl StepTally {
    pub fn add(&mut self, st: &StepStats) {
        self.steps += 1;
        self.iterations_sum += st.ppe_iterations;
        self.iterations_max = self.iterations_max.max(st.ppe_iterations);
        self.residual_sum += st.ppe_residual;
        self.residual_max = self.residual_max.max(st.ppe_residual);
        self.unconverged += usize::from(!st.ppe_converged);
        self.retries += st.retries;
        self.retried_steps += usize::from(st.retries > 0);
        self.reinserted += st.reinserted;
        self.min_dt = Some(self.min_dt.map_or(st.dt, |m| m.min(st.dt)));
    }
}

/// What a run's summary takes besides the simulation and its tally.
pub struct RunFacts {
    pub case: String,
    /// Seconds of the whole loop, and of the stepping alone (for `us_per_particle_step`).
    pub wall_seconds: f64,
    pub step_seconds: f64,
    pub precompute: Option<PrecomputeSummary>,
    pub wall_updates: Option<crate::wall_driver::WallUpdateStats>,
    pub error: Option<String>,
    pub interrupted: Option<String>,
}

impl Summary {
    /// The summary of a run of `sim` (one front end's loop: `imps run`, `imps serve`).
    pub fn of<const D: usize, F: ImplicitField<D>>(
        sim: &Simulation<D, F>,
        tally: &StepTally,
        facts: RunFacts,
    ) -> Self {
        let n = sim.particles().len();
        let steps = tally.steps;
        let mut speeds: Vec<f64> = sim.particles().velocity.iter().map(|v| v.norm()).collect();
        speeds.sort_by(|a, b| a.total_cmp(b));
        let c = sim.constants();
        let s = sim.settings();
        let per_step = |v: f64| v / steps.max(1) as f64;
        Summary {
            case: facts.case,
            dimension: D,
            steps,
            particles: n,
            simulated_time: sim.time(),
            wall_seconds: facts.wall_seconds,
            seconds_per_phase: sim
                .timers()
                .entries()
                .iter()
                .map(|(k, v)| (k.to_string(), *v))
                .collect(),
            us_per_particle_step: facts.step_seconds * 1e6 / (n.max(1) * steps.max(1)) as f64,
            ppe_iterations_mean: per_step(tally.iterations_sum as f64),
            ppe_iterations_max: tally.iterations_max,
            ppe_residual_mean: per_step(tally.residual_sum),
            ppe_residual_max: tally.residual_max,
            ppe_unconverged_steps: tally.unconverged,
            max_speed: speeds.last().copied().unwrap_or(0.0),
            median_speed: speeds.get(speeds.len() / 2).copied().unwrap_or(0.0),
            escaped: sim.escaped(),
            non_finite: sim.non_finite(),
            effects: s.effects.names().iter().map(|e| e.to_string()).collect(),
            wall_model: s.wall_model.name().to_string(),
            n0: c.n0,
            lambda: c.lambda,
            sound_speed: s.sound_speed,
            dt: s.dt,
            free_surface: s.free_surface.name().to_string(),
            precompute: facts.precompute,
            guard_retries: tally.retries,
            guard_retried_steps: tally.retried_steps,
            min_dt: tally.min_dt.unwrap_or(s.dt),
            reinserted: tally.reinserted,
            wall_updates: facts.wall_updates,
            peak_memory_bytes: crate::study::machine::peak_memory_bytes(),
            threads: rayon::current_num_threads(),
            error: facts.error,
            interrupted: facts.interrupted,
        }
    }
}

pub struct SummaryJson {
    pub path: PathBuf,
}

impl<const D: usize> Sink<D> for SummaryJson {
    fn name(&self) -> String {
        self.path.display().to_string()
    }

    fn finish(&mut self, _frame: &Frame<D>, summary: &Summary) -> SinkResult {
        let text = serde_json::to_string_pretty(summary)?;
        std::fs::write(&self.path, text + "\n")?;
        Ok(())
    }
}
