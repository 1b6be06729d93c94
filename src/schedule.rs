//! Scheduled wall-parameter changes: a named wall parameter following a function of
//! simulation time (a sine, a table, a smooth ramp). The run applies them at step
//! boundaries through [`crate::wall_driver::WallDriver`], the same path an external
//! controller's parameter change takes.
//!
//! ```toml
//! [[schedule]]
//! param = "piston"
//! type = "sine"            # value = offset + amplitude sin(2 pi frequency (t - start) + phase)
//! amplitude = 0.02
//! frequency = 0.5
//!
//! [[schedule]]
//! param = "angle"
//! type = "table"           # piecewise linear (or `interpolation = "step"`) in time
//! times = [0.0, 1.0, 2.0]
//! values = [0.0, 0.1, 0.1]
//!
//! [[schedule]]
//! param = "piston"
//! type = "ramp"            # smooth (cosine) ramp from `from` to `to` over [start, end]
//! from = 0.0
//! to = 0.05
//! start = 0.5
//! end = 2.5
//! ```

use serde::{Deserialize, Serialize};

/// One parameter's motion.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ParamSchedule {
    /// Name of a wall parameter (`[wall.params]`).
    pub param: String,
    #[serde(flatten)]
    pub motion: Motion,
}

/// A function of time.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum Motion {
    /// `offset + amplitude sin(2 pi frequency (t - start) + phase)` from `start` on; the
    /// parameter keeps its initial value before. `offset` defaults to the initial value.
    Sine {
        amplitude: f64,
        /// [Hz]
        frequency: f64,
        #[serde(default)]
        phase: f64,
        #[serde(default)]
        offset: Option<f64>,
        #[serde(default)]
        start: f64,
    },
    /// Values at times, interpolated; constant before the first and after the last time.
    Table {
        times: Vec<f64>,
        values: Vec<f64>,
        #[serde(default)]
        interpolation: Interpolation,
    },
    /// A cosine ramp from `from` (default: the initial value) to `to` over `[start, end]`,
    /// with zero rate at both ends.
    Ramp {
        #[serde(default)]
        from: Option<f64>,
        to: f64,
        start: f64,
        end: f64,
    },
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Interpolation {
    #[default]
    Linear,
    /// Each value holds until the next time.
    Step,
}

impl Motion {
    /// Why the motion is ill-formed, if it is (checked by the scene loader).
    pub fn problem(&self) -> Option<String> {
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        match self {
            Motion::Sine {
                amplitude,
                frequency,
                phase,
                offset,
                start,
            } => {
                let mut v = vec![*amplitude, *frequency, *phase, *start];
                v.extend(offset);
                if !finite(&v) {
                    return Some("sine: every number must be finite".into());
                }
                if *frequency <= 0.0 {
                    return Some(format!("sine: frequency must be positive, got {frequency}"));
                }
                None
            }
            Motion::Table { times, values, .. } => {
                if times.is_empty() || times.len() != values.len() {
                    return Some(format!(
                        "table: `times` and `values` must be non-empty and of equal length (got {} and {})",
                        times.len(),
                        values.len()
                    ));
                }
                if !finite(times) || !finite(values) {
                    return Some("table: every number must be finite".into());
                }
                if times.windows(2).any(|w| w[1] <= w[0]) {
                    return Some("table: `times` must increase strictly".into());
                }
                None
            }
            Motion::Ramp {
                from,
                to,
                start,
                end,
            } => {
                let mut v = vec![*to, *start, *end];
                v.extend(from);
                if !finite(&v) {
                    return Some("ramp: every number must be finite".into());
                }
                if end <= start {
                    return Some(format!("ramp: `end` ({end}) must exceed `start` ({start})"));
                }
                None
            }
        }
    }

    /// The value at time `t`, given the parameter's initial value.
    pub fn value(&self, t: f64, initial: f64) -> f64 {
        match self {
            Motion::Sine {
                amplitude,
                frequency,
                phase,
                offset,
                start,
            } => {
                let base = offset.unwrap_or(initial);
                if t < *start {
                    // Continuous at `start` when the phase is 0.
                    base + amplitude * phase.sin()
                } else {
                    let w = 2.0 * std::f64::consts::PI * frequency;
                    base + amplitude * (w * (t - start) + phase).sin()
                }
            }
            Motion::Table {
                times,
                values,
                interpolation,
            } => {
                let k = times.partition_point(|&s| s <= t);
                if k == 0 {
                    return values[0];
                }
                if k == times.len() {
                    return values[k - 1];
                }
                match interpolation {
                    Interpolation::Step => values[k - 1],
                    Interpolation::Linear => {
                        let (t0, t1) = (times[k - 1], times[k]);
                        let a = (t - t0) / (t1 - t0);
                        values[k - 1] + a * (values[k] - values[k - 1])
                    }
                }
            }
            Motion::Ramp {
                from,
                to,
                start,
                end,
            } => {
                let a = from.unwrap_or(initial);
                let s = ((t - start) / (end - start)).clamp(0.0, 1.0);
                a + (to - a) * (0.5 - 0.5 * (std::f64::consts::PI * s).cos())
            }
        }
    }

    /// The smallest and largest value the motion takes, given the initial value.
    pub fn value_range(&self, initial: f64) -> (f64, f64) {
        let span = |v: &[f64]| {
            v.iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
                    (a.min(x), b.max(x))
                })
        };
        match self {
            Motion::Sine {
                amplitude, offset, ..
            } => {
                // Before `start` the value is `base + amplitude sin(phase)`, within the band.
                let base = offset.unwrap_or(initial);
                (base - amplitude.abs(), base + amplitude.abs())
            }
            Motion::Table { values, .. } => span(values),
            Motion::Ramp { from, to, .. } => span(&[from.unwrap_or(initial), *to]),
        }
    }

    /// Whether the value can change after time `t` (false once a table or ramp ended).
    pub fn moves_after(&self, t: f64) -> bool {
        match self {
            Motion::Sine { .. } => true,
            Motion::Table { times, .. } => times.last().is_some_and(|&e| t < e),
            Motion::Ramp { end, .. } => t < *end,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sine_starts_at_offset_and_peaks_at_quarter_period() {
        let m = Motion::Sine {
            amplitude: 0.1,
            frequency: 2.0,
            phase: 0.0,
            offset: None,
            start: 1.0,
        };
        assert_eq!(m.value(0.5, 0.3), 0.3);
        assert!((m.value(1.0, 0.3) - 0.3).abs() < 1e-15);
        assert!((m.value(1.125, 0.3) - 0.4).abs() < 1e-12);
        assert!(m.problem().is_none());
    }

    #[test]
    fn table_interpolates_and_holds_its_ends() {
        let m = Motion::Table {
            times: vec![0.0, 1.0, 3.0],
            values: vec![1.0, 2.0, 0.0],
            interpolation: Interpolation::Linear,
        };
        assert_eq!(m.value(-1.0, 9.0), 1.0);
        assert!((m.value(0.5, 9.0) - 1.5).abs() < 1e-15);
        assert!((m.value(2.0, 9.0) - 1.0).abs() < 1e-15);
        assert_eq!(m.value(5.0, 9.0), 0.0);
        assert!(m.moves_after(2.9) && !m.moves_after(3.0));
        let s = Motion::Table {
            times: vec![0.0, 1.0],
            values: vec![1.0, 2.0],
            interpolation: Interpolation::Step,
        };
        assert_eq!(s.value(0.99, 0.0), 1.0);
        assert_eq!(s.value(1.0, 0.0), 2.0);
    }

    #[test]
    fn ramp_is_smooth_and_monotone() {
        let m = Motion::Ramp {
            from: None,
            to: 0.05,
            start: 1.0,
            end: 3.0,
        };
        assert_eq!(m.value(0.0, 0.01), 0.01);
        assert!((m.value(2.0, 0.01) - 0.03).abs() < 1e-12);
        assert!((m.value(4.0, 0.01) - 0.05).abs() < 1e-15);
        let mut last = 0.0;
        for k in 0..=100 {
            let v = m.value(1.0 + 0.02 * k as f64, 0.01);
            assert!(v >= last);
            last = v;
        }
    }

    #[test]
    fn ill_formed_motions_are_named() {
        let t = Motion::Table {
            times: vec![0.0, 0.0],
            values: vec![1.0, 2.0],
            interpolation: Interpolation::Linear,
        };
        assert!(t.problem().unwrap().contains("increase"));
        let r = Motion::Ramp {
            from: None,
            to: 1.0,
            start: 2.0,
            end: 1.0,
        };
        assert!(r.problem().unwrap().contains("end"));
        let s = Motion::Sine {
            amplitude: 1.0,
            frequency: 0.0,
            phase: 0.0,
            offset: None,
            start: 0.0,
        };
        assert!(s.problem().unwrap().contains("frequency"));
    }
}
