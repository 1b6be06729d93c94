//! The time average of each particle's pressure and position over the last steps of a run
//! (`--average-last K`). MPS pressure is noisy step to step and the particles keep a slow
//! jitter, so the analyses compare the averaged pressure with the analytic pressure at the
//! averaged position (`docs/method.md`, "Measuring the near-wall error").
//!
//! The sums are kept by particle id, so a run that reorders its particles averages the
//! same particles; the results come back in the particles' order at the end.

use super::{summary::Summary, Frame, Sink, SinkResult, StepView};
use crate::geometry::Vector;

/// Averages of pressure and position over the steps after `from_step`.
#[derive(Clone, Debug)]
pub struct TimeAverage<const D: usize> {
    /// Steps with a number above this are averaged.
    from_step: usize,
    steps: usize,
    /// By particle id.
    pressure_sum: Vec<f64>,
    position_sum: Vec<Vector<D>>,
    result: Option<Averaged<D>>,
}

/// The finished averages, in the order of the particles at the end of the run.
#[derive(Clone, Debug)]
pub struct Averaged<const D: usize> {
    pub steps: usize,
    pub pressure: Vec<f64>,
    pub position: Vec<Vector<D>>,
}

impl<const D: usize> Averaged<D> {
    /// Each particle's averaged height (its last coordinate).
    pub fn height(&self) -> Vec<f64> {
        self.position.iter().map(|x| x[D - 1]).collect()
    }
}

impl<const D: usize> TimeAverage<D> {
    /// Average over the steps numbered `from_step + 1` and later.
    pub fn after(from_step: usize) -> Self {
        Self {
            from_step,
            steps: 0,
            pressure_sum: Vec::new(),
            position_sum: Vec::new(),
            result: None,
        }
    }

    /// The averages, once the run finished without error (and averaged at least a step).
    pub fn result(&self) -> Option<&Averaged<D>> {
        self.result.as_ref()
    }

    pub fn into_result(self) -> Option<Averaged<D>> {
        self.result
    }
}

impl<const D: usize> Sink<D> for TimeAverage<D> {
    fn name(&self) -> String {
        "time average".into()
    }

    fn step(&mut self, view: &StepView<D>) -> SinkResult {
        if view.stats.step <= self.from_step {
            return Ok(());
        }
        let p = view.particles;
        if self.steps == 0 {
            // Ids are stable for the run: the sums are sized once, by the largest.
            let n = p.id.iter().max().map_or(0, |&m| m as usize + 1);
            self.pressure_sum = vec![0.0; n];
            self.position_sum = vec![Vector::<D>::zeros(); n];
        }
        for (i, id) in p.id.iter().map(|&i| i as usize).enumerate() {
            self.pressure_sum[id] += p.pressure[i];
            self.position_sum[id] += p.position[i];
        }
        self.steps += 1;
        Ok(())
    }

    fn finish(&mut self, frame: &Frame<D>, summary: &Summary) -> SinkResult {
        if self.steps == 0 || summary.error.is_some() {
            return Ok(());
        }
        let k = self.steps as f64;
        let ids = &frame.particles.id;
        self.result = Some(Averaged {
            steps: self.steps,
            pressure: ids
                .iter()
                .map(|&i| self.pressure_sum[i as usize] / k)
                .collect(),
            position: ids
                .iter()
                .map(|&i| self.position_sum[i as usize] / k)
                .collect(),
        });
        Ok(())
    }
}
