//! The step guard (issue 13, `numerics.guard` in a case file, docs/method.md "The step
//! guard"): a step whose PPE does not converge, whose solver fails, or whose fastest
//! particle moves more than `max_displacement` (or more than `re`, the hard limit of
//! [`super::StepError::Diverged`]) is rolled back to the state it started from and tried
//! again with half the time step. After a step that passes, the time step grows back by
//! `growth` per step up to the case's `dt` (and the Courant limit, when one is set). Only
//! when a retry would go below `min_dt` does the step fail, with
//! [`super::StepError::Guard`] naming the step, the fastest particle, its position and
//! the cause; the simulation is then left at the state before the step, so no output
//! receives a non-finite value. While the time step is below the case's it also stays
//! below `courant l / max |v|`, so it does not grow back while the disturbance that made
//! the step fail (a fast particle) is still there.
//!
//! A retried step keeps the wall update made at its boundary: a moving wall's normal
//! velocity `u_w . n` stays the one of the motion's full interval.

use super::wall_terms::WallSample;
use super::Particles;
use crate::geometry::Vector;

/// The guard's settings (all in SI units).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Guard {
    /// The largest displacement of a particle in one step before the step is retried [m].
    pub max_displacement: f64,
    /// The smallest time step the guard goes down to [s].
    pub min_dt: f64,
    /// Factor by which the time step grows back per step that passes (> 1).
    pub growth: f64,
    /// While it grows back, the time step stays below `courant l / max |v|`.
    pub courant: f64,
}

/// Why an attempt of a step was rejected.
#[derive(Clone, Debug, PartialEq)]
pub enum Cause {
    /// The PPE stopped at its iteration limit above tolerance.
    Unconverged { iterations: usize, residual: f64 },
    /// The linear solver failed outright (e.g. a singular matrix).
    Solver(String),
    /// A particle moved farther than the guard allows (or a value is not finite).
    Displacement { distance: f64, limit: f64 },
}

impl std::fmt::Display for Cause {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Cause::Unconverged {
                iterations,
                residual,
            } => write!(
                f,
                "the PPE did not converge (relative residual {residual:.3e} after {iterations} iterations)"
            ),
            Cause::Solver(e) => write!(f, "the PPE solver failed: {e}"),
            Cause::Displacement { distance, limit } => write!(
                f,
                "a particle moved {distance:.4e} m in one step (the guard allows {limit:.4e} m)"
            ),
        }
    }
}

/// The particle a rejected attempt names: the fastest one (a non-finite one first).
#[derive(Clone, Debug, PartialEq)]
pub struct Culprit {
    /// Its stable id.
    pub id: u32,
    /// Its position at the start of the step [m].
    pub position: Vec<f64>,
    /// Its speed at the end of the rejected attempt [m/s].
    pub speed: f64,
}

impl std::fmt::Display for Culprit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let at: Vec<String> = self.position.iter().map(|x| format!("{x:.5}")).collect();
        write!(
            f,
            "particle {} at ({}) m, speed {:.4e} m/s",
            self.id,
            at.join(", "),
            self.speed
        )
    }
}

/// The index of the fastest particle (a non-finite speed counts as the fastest).
pub fn fastest<const D: usize>(velocity: &[Vector<D>]) -> Option<usize> {
    let speed = |v: &Vector<D>| {
        let s = v.norm();
        if s.is_finite() {
            s
        } else {
            f64::INFINITY
        }
    };
    (0..velocity.len()).max_by(|&a, &b| speed(&velocity[a]).total_cmp(&speed(&velocity[b])))
}

/// What a rolled-back step starts from again: the fields a step changes, in buffers kept
/// from step to step (`clone_from` reuses their allocations).
///
/// The wall samples are not copied: a step overwrites every one of them once it has
/// moved the particles, so the step-start samples are swapped into `wall_samples` just
/// before that ([`Backup::keep_samples`]) and swapped back on a retry
/// ([`Backup::restore_samples`]).
#[derive(Clone, Debug, Default)]
pub struct Backup<const D: usize> {
    pub particles: Particles<D>,
    pub wall_samples: Vec<WallSample<D>>,
    pub wall_speed: Vec<f64>,
    /// The step-start samples are still the live ones (not yet swapped in here).
    samples_live: bool,
}

impl<const D: usize> Backup<D> {
    /// Save the step's start: a copy of `particles` and `wall_speed`; the wall samples are
    /// kept by [`Backup::keep_samples`] when the step first replaces them.
    pub fn save(&mut self, particles: &Particles<D>, wall_speed: &[f64]) {
        self.particles.clone_from(particles);
        self.wall_speed.clear();
        self.wall_speed.extend_from_slice(wall_speed);
        self.samples_live = true;
    }

    /// Before the live samples `live` are overwritten (each entry, at its full length):
    /// the first time after [`Backup::save`], they become the backup's and `live` gets the
    /// backup's old buffer to write into.
    pub fn keep_samples(&mut self, live: &mut Vec<WallSample<D>>) {
        if std::mem::take(&mut self.samples_live) {
            std::mem::swap(live, &mut self.wall_samples);
        }
    }

    /// The step-start samples into `live` again (a retry), and saved as by
    /// [`Backup::save`]; a no-op when the step did not replace them.
    pub fn restore_samples(&mut self, live: &mut Vec<WallSample<D>>) {
        if !self.samples_live {
            std::mem::swap(live, &mut self.wall_samples);
            self.samples_live = true;
        }
    }
}

/// The time step after an attempt of `dt` passed with particles up to `max_speed` fast:
/// `dt_max` if `dt` was it, else `growth dt`, at most `dt_max` and, while below it, at most
/// `courant l / max_speed` (`l` the spacing).
pub fn grown(guard: &Guard, dt: f64, dt_max: f64, spacing: f64, max_speed: f64) -> f64 {
    if dt >= dt_max {
        return dt_max;
    }
    let courant = courant_limit(guard.courant, spacing, max_speed);
    (dt * guard.growth).min(dt_max).min(courant.max(dt))
}

/// The time step of Courant number `courant`: `courant l / max |v|` (infinite at rest).
pub fn courant_limit(courant: f64, spacing: f64, max_speed: f64) -> f64 {
    if max_speed > 0.0 {
        courant * spacing / max_speed
    } else {
        f64::INFINITY
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fastest_particle_is_a_non_finite_one_first() {
        let v = vec![
            Vector::<2>::new(1.0, 0.0),
            Vector::<2>::new(f64::NAN, 0.0),
            Vector::<2>::new(5.0, 0.0),
        ];
        assert_eq!(fastest(&v), Some(1));
        assert_eq!(fastest(&v[..1]), Some(0));
        assert_eq!(fastest::<2>(&[]), None);
        let w = [Vector::<2>::new(1.0, 0.0), Vector::<2>::new(0.0, -3.0)];
        assert_eq!(fastest(&w), Some(1));
    }

    #[test]
    fn the_step_grows_back_to_the_case_dt_and_no_further() {
        let g = Guard {
            max_displacement: 0.01,
            min_dt: 1e-5,
            growth: 1.25,
            courant: 0.2,
        };
        let l = 0.01;
        assert_eq!(grown(&g, 0.5e-3, 1e-3, l, 0.0), 0.625e-3);
        assert_eq!(grown(&g, 0.9e-3, 1e-3, l, 0.0), 1e-3);
        assert_eq!(grown(&g, 1e-3, 1e-3, l, 0.0), 1e-3);
        // At the case's dt no Courant limit; below it, dt grows no faster than it allows
        // (0.2 l / 10 m/s = 0.2 ms) and never shrinks.
        assert_eq!(grown(&g, 1e-3, 1e-3, l, 10.0), 1e-3);
        assert_eq!(grown(&g, 0.1e-3, 1e-3, l, 10.0), 0.125e-3);
        assert_eq!(grown(&g, 0.19e-3, 1e-3, l, 10.0), 0.2e-3);
        assert_eq!(grown(&g, 0.3e-3, 1e-3, l, 10.0), 0.3e-3);
    }
}
