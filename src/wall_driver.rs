//! Wall-parameter changes at step boundaries: from the case's `[[schedule]]` or from an
//! external controller (the same [`WallDriver::set_params`] call). A change builds the new
//! wall, gives the stepper the wall's normal velocity for the next step, and, for the
//! corrected model, recomputes `C_m` only where the wall moved: the grid nodes whose
//! signed distance changed by more than `wall.correction.recompute_tolerance` (and their
//! neighbourhood within the kernel's reach) get fresh dummies and fresh values
//! (Kanetsuki & Nakata, Sec. 2.2 and 3, applied to a sub-box of the grid).
//!
//! A change that would move the wall by more than `wall.max_step_displacement` (in `l`)
//! at the fluid in one step is applied in parts, one per step, each moving it at most that
//! far ([`WallDriver::limit`]): a jump of a parameter into the fluid becomes a short
//! motion, so particles are pushed ahead of the wall instead of being overtaken by it.
//!
//! A scene whose wall never changes never builds a driver that does any work: with no
//! schedule and no controller, [`WallDriver::before_step`] returns at once.

use crate::boundary::dummy::place_dummies;
use crate::boundary::{FlatCalibration, FlatWallTable, PrecomputeSettings};
use crate::geometry::{Aabb, ParamError, Vector, Wall};
use crate::mps::wall_terms::wall_distance;
use crate::mps::{DistanceEstimate, Simulation, WallModelKind};
use crate::schedule::Motion;
use serde::Serialize;
use std::sync::Arc;
use std::time::Instant;

/// Counters of wall updates (reported in `summary.json` and, later, the Zenoh stats).
#[derive(Clone, Debug, Default, Serialize, serde::Deserialize)]
#[serde(default)]
pub struct WallUpdateStats {
    /// Steps at which at least one parameter changed.
    pub updates: usize,
    /// Partial `C_m` recomputes (corrected model).
    pub recomputes: usize,
    /// Grid nodes recomputed in all, and the grid's size.
    pub nodes_recomputed: usize,
    pub grid_nodes: usize,
    /// Dummies placed by the recomputes.
    pub dummies_placed: usize,
    /// Seconds spent finding changed nodes, placing dummies and recomputing.
    pub recompute_seconds: f64,
    pub last_recompute_seconds: f64,
    /// Seconds spent building walls and wall velocities.
    pub update_seconds: f64,
    /// Steps at which a change was cut to the displacement limit (the rest followed in
    /// later steps), and the largest wall displacement at the fluid of one step [m].
    pub limited_steps: usize,
    pub max_displacement: f64,
}

/// What one update did.
#[derive(Clone, Debug, Default, Serialize, serde::Deserialize)]
#[serde(default)]
pub struct WallUpdate {
    pub step: usize,
    pub time: f64,
    /// The parameters after the update, by name.
    pub params: Vec<(String, f64)>,
    /// Grid nodes recomputed (0: none, or the flat model).
    pub nodes_recomputed: usize,
    pub recompute_seconds: f64,
}

/// The corrected model's recompute plan.
struct Recompute {
    table: FlatWallTable,
    settings: PrecomputeSettings,
    calibration: FlatCalibration,
    distance: DistanceEstimate,
    tolerance: f64,
}

/// Applies wall-parameter changes to a simulation.
pub struct WallDriver {
    /// `(parameter name, motion, initial value)`.
    schedule: Vec<(String, Motion, f64)>,
    recompute: Option<Recompute>,
    /// The largest wall displacement at the fluid in one step [m].
    max_step: f64,
    /// The wall is behind its schedule (a change was cut to the step limit).
    lagging: bool,
    pub stats: WallUpdateStats,
}

impl WallDriver {
    /// A driver for a simulation built from a scene. `schedule` lists the scheduled
    /// parameters with their initial values; `precompute` and `calibration` are the corrected
    /// model's (absent for the flat model); `tolerance` is in metres.
    pub fn new<const D: usize>(
        sim: &Simulation<D, Wall<D>>,
        schedule: Vec<(String, Motion, f64)>,
        precompute: Option<(PrecomputeSettings, FlatCalibration)>,
        tolerance: f64,
    ) -> Self {
        let s = sim.settings();
        let recompute = match (s.wall_model, precompute) {
            (WallModelKind::Corrected, Some((settings, calibration))) => Some(Recompute {
                table: sim.table().clone(),
                settings,
                calibration,
                distance: s.distance,
                tolerance,
            }),
            _ => None,
        };
        let grid_nodes = sim.correction().map_or(0, |g| g.len());
        Self {
            schedule,
            recompute,
            max_step: f64::INFINITY,
            lagging: false,
            stats: WallUpdateStats {
                grid_nodes,
                ..Default::default()
            },
        }
    }

    /// The largest wall displacement at the fluid in one step [m] (default: no limit).
    pub fn with_max_step(mut self, metres: f64) -> Self {
        self.max_step = metres;
        self
    }

    /// How far `changes` would move the wall at the fluid [m]: the largest change of the
    /// signed wall distance over the particles within `re` of the wall now, or within
    /// `re` of (or behind) the changed wall.
    fn displacement<const D: usize>(
        sim: &Simulation<D, Wall<D>>,
        changes: &[(String, f64)],
    ) -> Result<f64, ParamError> {
        use rayon::prelude::*;
        let mut wall = sim.wall().clone();
        for (name, v) in changes {
            wall.set_param(name, *v)?;
        }
        let s = sim.settings();
        let (est, tol, re) = (s.distance, 1e-6 * s.spacing, s.re);
        let old = sim.wall();
        let d = sim
            .particles()
            .position
            .par_iter()
            .map(|x| {
                let (a, _) = wall_distance(old, x, est, tol);
                let (b, _) = wall_distance(&wall, x, est, tol);
                let near = a.abs() < re || b < re;
                if near && a.is_finite() && b.is_finite() {
                    (b - a).abs()
                } else {
                    0.0
                }
            })
            .reduce(|| 0.0, f64::max);
        Ok(d)
    }

    /// The part of `changes` to apply at this step boundary: all of it when the wall moves
    /// at most the step limit at the fluid (`complete` is then true), else each parameter
    /// moved from its value towards its target by the fraction that keeps the displacement
    /// within the limit (linear in the parameters; refined twice where the wall's distance
    /// is not linear in them). The caller keeps the targets and asks again next step.
    pub fn limit<const D: usize>(
        &mut self,
        sim: &Simulation<D, Wall<D>>,
        changes: &[(String, f64)],
    ) -> Result<(Vec<(String, f64)>, bool), ParamError> {
        if !self.max_step.is_finite() || changes.is_empty() {
            return Ok((changes.to_vec(), true));
        }
        let full = Self::displacement(sim, changes)?;
        // (The slack: a last part computed as exactly the limit is not split again.)
        if full <= self.max_step * (1.0 + 1e-3) {
            self.stats.max_displacement = self.stats.max_displacement.max(full);
            return Ok((changes.to_vec(), true));
        }
        let params = sim.wall().params();
        let part = |s: f64| -> Vec<(String, f64)> {
            changes
                .iter()
                .map(|(n, v)| {
                    let from = params.get(n).unwrap_or(*v);
                    (n.clone(), from + s * (v - from))
                })
                .collect()
        };
        let (mut s, mut d) = (self.max_step / full, self.max_step);
        for _ in 0..2 {
            d = Self::displacement(sim, &part(s))?;
            if d <= 1.05 * self.max_step || d == 0.0 {
                break;
            }
            s *= self.max_step / d;
        }
        self.stats.limited_steps += 1;
        self.stats.max_displacement = self.stats.max_displacement.max(d);
        Ok((part(s), false))
    }

    /// Whether a schedule drives the wall.
    pub fn is_scheduled(&self) -> bool {
        !self.schedule.is_empty()
    }

    /// Apply the schedule for the coming step: the parameters take their values at the
    /// step's end time. Returns what changed, if anything.
    pub fn before_step<const D: usize>(
        &mut self,
        sim: &mut Simulation<D, Wall<D>>,
    ) -> Result<Option<WallUpdate>, ParamError> {
        if self.schedule.is_empty() {
            return Ok(None);
        }
        let (t0, dt, lagging) = (sim.time(), sim.settings().dt, self.lagging);
        let t1 = t0 + dt;
        let changes: Vec<(String, f64)> = self
            .schedule
            .iter()
            .filter(|(_, m, _)| lagging || m.moves_after(t0))
            .map(|(name, m, init)| (name.clone(), m.value(t1, *init)))
            .filter(|(name, v)| sim.wall().params().get(name) != Some(*v))
            .collect();
        if changes.is_empty() {
            self.lagging = false;
            return Ok(None);
        }
        // A schedule's jump is followed at the displacement limit: the schedule's value is
        // asked for again at the next step boundary, so the wall catches up.
        let (changes, complete) = self.limit(sim, &changes)?;
        self.lagging = !complete;
        self.set_params(sim, &changes, dt).map(Some)
    }

    /// Set parameters (all or none: every value is checked first) and update the wall, its
    /// velocity over `interval` seconds (0: a jump, no wall velocity) and `C_m`.
    pub fn set_params<const D: usize>(
        &mut self,
        sim: &mut Simulation<D, Wall<D>>,
        changes: &[(String, f64)],
        interval: f64,
    ) -> Result<WallUpdate, ParamError> {
        let t0 = Instant::now();
        let mut wall = sim.wall().clone();
        for (name, v) in changes {
            wall.set_param(name, *v)?;
        }
        let mut update = WallUpdate {
            step: sim.step_count(),
            time: sim.time(),
            params: wall
                .params()
                .iter()
                .map(|(d, v)| (d.name.clone(), v))
                .collect(),
            ..Default::default()
        };
        let mut grid = sim.take_correction();
        if let (Some(rc), Some(g)) = (&self.recompute, grid.as_mut()) {
            // A saved state may share the grid: it is copied before the refresh writes.
            let tr = Instant::now();
            let l = rc.settings.dummy.spacing;
            let (est, tol) = (rc.distance, 1e-6 * l);
            let dist = |x: &Vector<D>| {
                let (d, n) = wall_distance(&wall, x, est, tol);
                (d.abs(), n)
            };
            let re = rc.table.re();
            let thickness = rc.settings.dummy.thickness;
            let changed = g.changed_nodes(&wall, &dist, re + thickness, rc.tolerance);
            if let Some(b) = g.nodes_box(&changed) {
                // Nodes within the kernel's reach of a moved part see other dummies.
                let smoothing = rc.settings.smoothing;
                let region = clip(
                    &b.inflated(re + smoothing + rc.settings.grid_spacing),
                    &g.extent(),
                );
                let dummy_box = region.inflated(thickness + re + smoothing);
                let dummies = place_dummies(
                    &wall,
                    &dummy_box,
                    &rc.settings.dummy,
                    rc.settings.arrangement,
                );
                let all: Vec<Vector<D>> = dummies.all().copied().collect();
                let done = Arc::make_mut(g).refresh(
                    &wall,
                    dist,
                    &rc.table,
                    &all,
                    &region,
                    rc.settings.band,
                    &rc.calibration,
                    smoothing,
                    l,
                );
                let secs = tr.elapsed().as_secs_f64();
                self.stats.recomputes += 1;
                self.stats.nodes_recomputed += done;
                self.stats.dummies_placed += all.len();
                self.stats.last_recompute_seconds = secs;
                update.nodes_recomputed = done;
                update.recompute_seconds = secs;
            }
            self.stats.recompute_seconds += tr.elapsed().as_secs_f64();
        }
        sim.move_wall(wall, grid, interval);
        self.stats.updates += 1;
        self.stats.update_seconds += t0.elapsed().as_secs_f64() - update.recompute_seconds;
        Ok(update)
    }
}

/// `a` clipped to `b`.
fn clip<const D: usize>(a: &Aabb<D>, b: &Aabb<D>) -> Aabb<D> {
    let lo = Vector::<D>::from_fn(|k, _| a.min[k].max(b.min[k]));
    let hi = Vector::<D>::from_fn(|k, _| a.max[k].min(b.max[k]));
    Aabb::new(lo, hi)
}
