//! Wall-clock time per phase of the step, so `summary.json` shows what each effect costs
//! and only the phases that ran.

use std::time::Instant;

/// Accumulated seconds per named phase, in first-run order.
#[derive(Clone, Debug, Default)]
pub struct PhaseTimers {
    entries: Vec<(&'static str, f64)>,
}

impl PhaseTimers {
    /// Run `f`, adding its wall time to phase `name`.
    #[inline]
    pub fn time<T>(&mut self, name: &'static str, f: impl FnOnce() -> T) -> T {
        let t0 = Instant::now();
        let out = f();
        self.add(name, t0.elapsed().as_secs_f64());
        out
    }

    pub fn add(&mut self, name: &'static str, secs: f64) {
        match self.entries.iter_mut().find(|(n, _)| *n == name) {
            Some((_, s)) => *s += secs,
            None => self.entries.push((name, secs)),
        }
    }

    /// `(phase, seconds)` of the phases that ran.
    pub fn entries(&self) -> &[(&'static str, f64)] {
        &self.entries
    }

    pub fn get(&self, name: &str) -> Option<f64> {
        self.entries.iter().find(|(n, _)| *n == name).map(|e| e.1)
    }

    pub fn total(&self) -> f64 {
        self.entries.iter().map(|e| e.1).sum()
    }
}
