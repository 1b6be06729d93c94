//! Wall-parameter changes at step boundaries: from the case's `[[schedule]]` or from an
//! external controller (the same [`WallDriver::set_params`] call). A change builds the new
//! wall, gives the stepper the wall's normal velocity for the next step, and, for the
//! corrected model, recomputes `C_m` only where the wall moved: the grid nodes whose
//! signed distance changed by more than `wall.correction.recompute_tolerance` (and their
//! neighbourhood within the kernel's reach) get fresh dummies and fresh values
//! (Kanetsuki & Nakata, Sec. 2.2 and 3, applied to a sub-box of the grid).
//!
//! A change that would move the wall by more than `wall.max_step_displacement` (in `l`)
//! into the fluid, or more than `wall.max_step_retreat` away from it, in one step is
//! applied in parts, one per step, each within both limits ([`WallDriver::limit`]): a jump
//! of a parameter into the fluid becomes a short motion, so particles are pushed ahead of
//! the wall instead of being overtaken by it; a retreat, which overtakes nothing, may be
//! faster.
//!
//! The exact recompute runs off the stepping thread (`refresh.rs`): a changed wall is
//! stepped at once with an estimate of `C_m`, and the exact values replace it when the
//! refresh is done ([`RefreshMode`]).
//!
//! A scene whose wall never changes never builds a driver that does any work: with no
//! schedule and no controller, [`WallDriver::before_step`] returns at once.

mod refresh;

pub use refresh::{PendingRefresh, RefreshMode, RefreshState};

use crate::boundary::dummy::DummyParticles;
use crate::boundary::{CorrectionGrid, FlatCalibration, PrecomputeSettings};
use crate::geometry::{ParamError, Wall};
use crate::mps::simulation::DistanceNormal;
use crate::mps::wall_terms::wall_distance;
use crate::mps::{Simulation, WallModelKind};
use crate::schedule::Motion;
use refresh::{Done, Job, Plan, Previous};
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
    /// Seconds the stepping thread spent on `C_m`: finding the moved nodes and the
    /// estimate, merging refreshes, and in `blocking` mode the recompute itself.
    pub recompute_seconds: f64,
    /// Seconds the last refresh computed (on the refresh thread unless `blocking`).
    pub last_recompute_seconds: f64,
    /// Seconds spent building walls and wall velocities, and measuring changes against
    /// the step limit.
    pub update_seconds: f64,
    /// Which `C_m` the last step used: `exact` (the dummies' values for the wall as it is)
    /// or `estimate` (the last exact grid read where its wall was as far away, while a
    /// refresh is under way off the stepping thread).
    pub correction: CorrectionSource,
    /// Steps that used an estimate.
    pub estimated_steps: usize,
    /// The grid nodes the change had moved, as the last refresh merged found them.
    pub estimated_nodes: usize,
    /// Refreshes merged, and how far apart the estimate and the exact values were when the
    /// last one (and the farthest one) arrived: the largest `|C_est - C_exact| W(s)` over
    /// the particles within `re` in front of the wall, over the flat wall's `W(0)`.
    pub exact_arrivals: usize,
    pub last_estimate_gap: f64,
    pub max_estimate_gap: f64,
    /// Wall time from a refresh's start to its merge (the last, the largest) [s].
    pub last_refresh_latency: f64,
    pub max_refresh_latency: f64,
    /// Seconds the stepping thread waited for refreshes (`lagged` mode: a refresh not done
    /// when due) or computed them (`blocking`).
    pub refresh_wait_seconds: f64,
    /// Steps at which a change was cut to the displacement limit (the rest followed in
    /// later steps), and the largest wall displacement at the fluid of one step [m].
    pub limited_steps: usize,
    pub max_displacement: f64,
}

/// The step limit's measurement of a change (see [`WallDriver::limit`]).
struct Measured<const D: usize> {
    step: usize,
    changes: Vec<(String, f64)>,
    old: Vec<f64>,
    /// With the normals ([`Simulation::wall_distances_changed`]).
    new: Vec<DistanceNormal<D>>,
}

/// A wall displacement at the fluid [m]: the largest move into it and away from it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Shift {
    approach: f64,
    retreat: f64,
}

impl Shift {
    fn max(self, o: Self) -> Self {
        Self {
            approach: self.approach.max(o.approach),
            retreat: self.retreat.max(o.retreat),
        }
    }

    fn largest(&self) -> f64 {
        self.approach.max(self.retreat)
    }
}

/// Which `C_m` a step used (see [`WallUpdateStats::correction`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CorrectionSource {
    #[default]
    Exact,
    Estimate,
}

/// What one update did.
#[derive(Clone, Debug, Default, Serialize, serde::Deserialize)]
#[serde(default)]
pub struct WallUpdate {
    pub step: usize,
    pub time: f64,
    /// The parameters after the update, by name.
    pub params: Vec<(String, f64)>,
    /// Grid nodes recomputed before the step (0: none, the flat model, or a refresh off
    /// the stepping thread).
    pub nodes_recomputed: usize,
    pub recompute_seconds: f64,
    /// The grid nodes the last refresh merged before this change found moved (the
    /// estimate itself is read at the particles: `Simulation::set_correction_from`).
    pub nodes_estimated: usize,
}

/// The corrected model's recompute plan and the refresh under way.
struct Recompute<const D: usize> {
    plan: Plan,
    tolerance: f64,
    mode: RefreshMode,
    /// Steps from a refresh's start to its merge (`lagged`).
    lag: usize,
    /// The last exact grid (none until the wall first changes: the simulation's grid).
    exact: Option<Arc<CorrectionGrid<D>>>,
    /// The exact grid's dummies and the wall they were placed for (none when the
    /// precomputation's are not known: the next refresh places fresh ones).
    dummies: Option<Previous<D>>,
    job: Option<Job<D>>,
    pool: Option<Arc<rayon::ThreadPool>>,
}

/// How a changed wall's `C_m` is refreshed (`wall.correction.refresh`, `refresh_lag`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RefreshPolicy {
    pub mode: RefreshMode,
    pub lag: usize,
    /// The relaxation of dummies that follow a changed wall
    /// (`wall.correction.refresh_dummies = "follow"`); none: fresh dummies.
    pub follow: Option<Follow>,
}

/// The relaxation of dummies that follow a changed wall (`wall.correction.refresh_iterations`,
/// `refresh_volume_iterations`, `refresh_momentum`; `src/boundary/dummy/follow.rs`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Follow {
    /// On the wall, behind it.
    pub iterations: (usize, usize),
    /// The momentum `beta` of the relaxation (`src/boundary/dummy/relaxation.rs`).
    pub momentum: f64,
}

/// Applies wall-parameter changes to a simulation.
pub struct WallDriver<const D: usize> {
    /// `(parameter name, motion, initial value)`.
    schedule: Vec<(String, Motion, f64)>,
    recompute: Option<Recompute<D>>,
    /// The largest wall displacement at the fluid in one step [m]: into it, away from it.
    max_step: Shift,
    /// The wall is behind its schedule (a change was cut to the step limit).
    lagging: bool,
    /// What the step limit measured for the change it returned: the step boundary, the
    /// change, the particles' signed distances to the wall then and after it (reused by
    /// [`WallDriver::set_params`] for the wall's velocity).
    measured: Option<Measured<D>>,
    pub stats: WallUpdateStats,
}

impl<const D: usize> WallDriver<D> {
    /// A driver for a simulation built from a scene. `schedule` lists the scheduled
    /// parameters with their initial values; `precompute` and `calibration` are the corrected
    /// model's (absent for the flat model); `tolerance` is in metres.
    pub fn new(
        sim: &Simulation<D, Wall<D>>,
        schedule: Vec<(String, Motion, f64)>,
        precompute: Option<(PrecomputeSettings, FlatCalibration)>,
        tolerance: f64,
        policy: RefreshPolicy,
        dummies: Option<DummyParticles<D>>,
    ) -> Self {
        let s = sim.settings();
        let recompute = match (s.wall_model, precompute) {
            (WallModelKind::Corrected, Some((settings, calibration))) => Some(Recompute {
                plan: Plan {
                    table: sim.table().clone(),
                    settings,
                    calibration,
                    distance: s.distance,
                    follow: policy.follow.unwrap_or_default(),
                },
                tolerance,
                mode: policy.mode,
                lag: policy.lag,
                exact: None,
                dummies: dummies
                    .filter(|_| policy.follow.is_some())
                    .map(|d| (sim.wall().clone(), Arc::new(d))),
                job: None,
                pool: None,
            }),
            _ => None,
        };
        let grid_nodes = sim.correction().map_or(0, |g| g.len());
        Self {
            schedule,
            recompute,
            max_step: Shift {
                approach: f64::INFINITY,
                retreat: f64::INFINITY,
            },
            lagging: false,
            measured: None,
            stats: WallUpdateStats {
                grid_nodes,
                ..Default::default()
            },
        }
    }

    /// The largest wall displacement at the fluid in one step [m], into it (`approach`)
    /// and away from it (`retreat`) (default: no limit).
    pub fn with_max_step(mut self, approach: f64, retreat: f64) -> Self {
        self.max_step = Shift { approach, retreat };
        self
    }

    /// How far `changes` would move the wall at the fluid [m], from the particles' signed
    /// distances `old` to the wall now (`NaN` where certainly far from it,
    /// `Simulation::wall_distances_near`): the largest decrease (`approach`) and increase
    /// (`retreat`) of the distance over the particles within `re` of the wall now, or
    /// within `re` of (or behind) the changed wall.
    fn shift(
        sim: &Simulation<D, Wall<D>>,
        old: &[f64],
        changes: &[(String, f64)],
    ) -> Result<(Shift, Vec<DistanceNormal<D>>), ParamError> {
        use rayon::prelude::*;
        let mut wall = sim.wall().clone();
        for (name, v) in changes {
            wall.set_param(name, *v)?;
        }
        let new = sim.wall_distances_changed(&wall, old);
        let s = sim.settings();
        let (re, est, tol) = (s.re, s.distance, 1e-6 * s.spacing);
        let pos = &sim.particles().position;
        let d = new
            .par_iter()
            .zip(old)
            .zip(pos)
            .map(|((&(b, _), &a), x)| {
                // A particle far from the wall now that the change brings near it.
                let a = if a.is_nan() && b < re {
                    wall_distance(sim.wall(), x, est, tol).0
                } else {
                    a
                };
                let near = a.abs() < re || b < re;
                if near && a.is_finite() && b.is_finite() {
                    Shift {
                        approach: (a - b).max(0.0),
                        retreat: (b - a).max(0.0),
                    }
                } else {
                    Shift::default()
                }
            })
            .reduce(Shift::default, Shift::max);
        Ok((d, new))
    }

    /// The part of `changes` to apply at this step boundary: all of it when the wall moves
    /// within the step limits at the fluid (`complete` is then true), else each parameter
    /// moved from its value towards its target by the fraction that keeps the displacement
    /// within them (linear in the parameters; refined twice where the wall's distance is
    /// not linear in them). The caller keeps the targets and asks again next step.
    pub fn limit(
        &mut self,
        sim: &Simulation<D, Wall<D>>,
        changes: &[(String, f64)],
    ) -> Result<(Vec<(String, f64)>, bool), ParamError> {
        self.measured = None;
        let lim = self.max_step;
        if !(lim.approach.is_finite() || lim.retreat.is_finite()) || changes.is_empty() {
            return Ok((changes.to_vec(), true));
        }
        let t0 = Instant::now();
        // The displacement as a multiple of its limit (the larger of the two).
        let over = |d: Shift| (d.approach / lim.approach).max(d.retreat / lim.retreat);
        let old = sim.wall_distances_near();
        let (full, new) = Self::shift(sim, &old, changes)?;
        let step = sim.step_count();
        // (The slack: a last part computed as exactly the limit is not split again.)
        if over(full) <= 1.0 + 1e-3 {
            self.stats.max_displacement = self.stats.max_displacement.max(full.largest());
            self.measured = Some(Measured {
                step,
                changes: changes.to_vec(),
                old,
                new,
            });
            self.stats.update_seconds += t0.elapsed().as_secs_f64();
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
        let mut s = 1.0 / over(full);
        let mut d = full;
        for _ in 0..2 {
            let new;
            (d, new) = Self::shift(sim, &old, &part(s))?;
            let o = over(d);
            if o <= 1.05 || d.largest() == 0.0 {
                self.measured = Some(Measured {
                    step,
                    changes: part(s),
                    old,
                    new,
                });
                break;
            }
            s /= o;
        }
        self.stats.limited_steps += 1;
        self.stats.max_displacement = self.stats.max_displacement.max(d.largest());
        self.stats.update_seconds += t0.elapsed().as_secs_f64();
        Ok((part(s), false))
    }

    /// Whether a schedule drives the wall.
    pub fn is_scheduled(&self) -> bool {
        !self.schedule.is_empty()
    }

    /// Apply the schedule for the coming step: the parameters take their values at the
    /// step's end time. Returns what changed, if anything.
    pub fn before_step(
        &mut self,
        sim: &mut Simulation<D, Wall<D>>,
    ) -> Result<Option<WallUpdate>, ParamError> {
        self.poll(sim);
        self.scheduled(sim)
    }

    /// Count the step about to be taken (after [`WallDriver::before_step`]): whether it
    /// uses an estimate of `C_m`.
    pub fn count_step(&mut self) {
        if self.stats.correction == CorrectionSource::Estimate {
            self.stats.estimated_steps += 1;
        }
    }

    /// The schedule's change for the coming step.
    fn scheduled(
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
    pub fn set_params(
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
            params: refresh::params_of(&wall),
            ..Default::default()
        };
        let tc = Instant::now();
        let grid = match (&mut self.recompute, sim.take_correction()) {
            (Some(rc), Some(g)) => Some(rc.changed(sim, &wall, g, &mut self.stats, &mut update)),
            (_, g) => g,
        };
        // (`C_m`'s time is `recompute_seconds`, counted by `changed`.)
        let c_secs = tc.elapsed().as_secs_f64();
        let measured = self
            .measured
            .take()
            .filter(|m| m.step == sim.step_count() && m.changes == changes);
        let distances = measured.as_ref().map(|m| (&m.old[..], &m.new[..]));
        sim.move_wall(wall, grid, interval, distances);
        self.stats.updates += 1;
        self.stats.update_seconds += t0.elapsed().as_secs_f64() - c_secs;
        Ok(update)
    }

    /// At a step boundary: merge a refresh that is due (`lagged`) or done (`when_ready`)
    /// into the exact grid, hand the simulation the grid for its wall as it is now, and
    /// start the next refresh if the wall has moved on meanwhile.
    fn poll(&mut self, sim: &mut Simulation<D, Wall<D>>) {
        let Some(rc) = &mut self.recompute else {
            return;
        };
        rc.poll(sim, &mut self.stats);
    }

    /// The refresh part of a saved state (nothing for the flat model, or before the wall
    /// first changed).
    pub fn refresh_state(&self) -> RefreshState<D> {
        let Some(rc) = &self.recompute else {
            return RefreshState::default();
        };
        RefreshState {
            exact: rc.exact.clone(),
            job: rc.job.as_ref().map(|j| PendingRefresh {
                params: j.params.clone(),
                started: j.started,
            }),
            dummies: rc.dummies.as_ref().map(|(_, d)| d.clone()),
            dummy_params: rc
                .dummies
                .as_ref()
                .map(|(w, _)| refresh::params_of(w))
                .unwrap_or_default(),
        }
    }

    /// Continue from a saved state's refresh part: its exact grid, and its refresh under
    /// way started again for the same wall (a refresh of the state's future is dropped).
    pub fn restore_refresh(
        &mut self,
        state: RefreshState<D>,
        sim: &Simulation<D, Wall<D>>,
    ) -> Result<(), ParamError> {
        let Some(rc) = &mut self.recompute else {
            return Ok(());
        };
        let wall = sim.wall();
        rc.job = None;
        rc.exact = state.exact;
        rc.dummies = match state.dummies {
            Some(d) => {
                let mut w = wall.clone();
                for (n, v) in &state.dummy_params {
                    w.set_param(n, *v)?;
                }
                Some((w, d))
            }
            None => None,
        };
        self.stats.correction = match sim.correction_from() {
            Some(_) => CorrectionSource::Estimate,
            None => CorrectionSource::Exact,
        };
        if let (Some(job), Some(exact)) = (state.job, &rc.exact) {
            let mut w = wall.clone();
            for (n, v) in &job.params {
                w.set_param(n, *v)?;
            }
            let pool = rc.pool.get_or_insert_with(refresh::pool).clone();
            let (grid, previous) = (exact.clone(), rc.dummies.clone());
            rc.job = Some(Job::start(
                &pool,
                &rc.plan,
                &w,
                grid,
                rc.tolerance,
                job.started,
                previous,
            ));
        }
        Ok(())
    }
}

impl<const D: usize> Recompute<D> {
    /// The grid for the changed `wall`: in `blocking` mode the last exact grid with the
    /// nodes the wall moved recomputed; else the last exact grid itself, which the
    /// simulation reads as made for its wall ([`Simulation::set_correction_from`]) while a
    /// refresh runs (one is started unless one is under way).
    fn changed(
        &mut self,
        sim: &mut Simulation<D, Wall<D>>,
        wall: &Wall<D>,
        grid: Arc<CorrectionGrid<D>>,
        stats: &mut WallUpdateStats,
        update: &mut WallUpdate,
    ) -> Arc<CorrectionGrid<D>> {
        let tr = Instant::now();
        let exact = self.exact.get_or_insert_with(|| grid.clone()).clone();
        // (The simulation's share released, so a merge writes the exact grid in place
        // unless a saved state holds it.)
        drop(grid);
        let out = if self.mode == RefreshMode::Blocking {
            let moved = self.plan.moved(&exact, wall, self.tolerance);
            let out = match self.plan.region(&exact, &moved) {
                None => exact,
                Some(region) => {
                    let done = self
                        .plan
                        .compute(wall, &exact, &region, self.dummies.as_ref());
                    drop(exact);
                    let e = self.merge(&done, wall, stats);
                    stats.refresh_wait_seconds += done.seconds;
                    update.nodes_recomputed = done.values.ids.len();
                    update.recompute_seconds = done.seconds;
                    e
                }
            };
            sim.set_correction_from(None);
            stats.correction = CorrectionSource::Exact;
            out
        } else {
            // The wall the exact grid was made for: the one the simulation reads it as made
            // for, or (the first change since an exact grid) the wall before this change.
            let from = match sim.correction_from() {
                Some((w, _)) => w.clone(),
                None => sim.wall().clone(),
            };
            if self.job.is_none() {
                self.start(wall, &exact, sim.step_count());
            }
            if refresh::params_of(&from) == refresh::params_of(wall) {
                sim.set_correction_from(None);
                stats.correction = CorrectionSource::Exact;
            } else {
                sim.set_correction_from(Some((from, self.tolerance)));
                stats.correction = CorrectionSource::Estimate;
            }
            update.nodes_estimated = stats.estimated_nodes;
            exact
        };
        stats.recompute_seconds += tr.elapsed().as_secs_f64();
        out
    }

    /// Start a refresh of `exact` for `wall`.
    fn start(&mut self, wall: &Wall<D>, exact: &Arc<CorrectionGrid<D>>, step: usize) {
        let pool = self.pool.get_or_insert_with(refresh::pool).clone();
        self.job = Some(Job::start(
            &pool,
            &self.plan,
            wall,
            exact.clone(),
            self.tolerance,
            step,
            self.dummies.clone(),
        ));
    }

    /// Merge a finished refresh for `wall`: its values into the exact grid, its dummies
    /// into the exact grid's. Returns the exact grid.
    fn merge(
        &mut self,
        done: &Done<D>,
        wall: &Wall<D>,
        stats: &mut WallUpdateStats,
    ) -> Arc<CorrectionGrid<D>> {
        let exact = self
            .exact
            .as_mut()
            .expect("a refresh starts from an exact grid");
        if !done.values.ids.is_empty() {
            Arc::make_mut(exact).apply(&done.values);
            stats.recomputes += 1;
        }
        if let Some((_, old)) = &self.dummies {
            let dummies = done.merged(old);
            self.dummies = Some((wall.clone(), Arc::new(dummies)));
        }
        stats.nodes_recomputed += done.values.ids.len();
        stats.estimated_nodes = done.moved;
        stats.dummies_placed += done.placed.len();
        stats.last_recompute_seconds = done.seconds;
        exact.clone()
    }

    /// Merge the refresh under way if it is due (`lagged`) or done (`when_ready`), and
    /// hand the simulation the exact grid: as its wall's, or, if the wall has moved on
    /// beyond the tolerance while the refresh ran, as made for the refresh's wall, with the
    /// next refresh started.
    fn poll(&mut self, sim: &mut Simulation<D, Wall<D>>, stats: &mut WallUpdateStats) {
        let Some(job) = self.job.as_ref() else {
            return;
        };
        let step = sim.step_count();
        let done = match self.mode {
            RefreshMode::Lagged if step < job.started + self.lag => return,
            RefreshMode::WhenReady => match job.try_done() {
                Some(d) => d,
                None => return,
            },
            _ => {
                let tw = Instant::now();
                let d = job.wait();
                stats.refresh_wait_seconds += tw.elapsed().as_secs_f64();
                d
            }
        };
        let job = self.job.take().expect("a job");
        let tr = Instant::now();
        let before: Vec<(f64, f64)> = sim
            .wall_samples()
            .iter()
            .map(|w| (w.correction, w.distance))
            .collect();
        // (The simulation's share released, so the merge writes in place.)
        drop(sim.take_correction());
        let exact = self.merge(&done, &job.wall, stats);
        let wall = sim.wall().clone();
        // Whether the wall moved on beyond the tolerance while the refresh ran (a scan of
        // the grid's band, once per merge).
        let moved_on = refresh::params_of(&job.wall) != refresh::params_of(&wall)
            && !self.plan.moved(&exact, &wall, self.tolerance).is_empty();
        if !moved_on {
            sim.set_correction_from(None);
            stats.correction = CorrectionSource::Exact;
        } else {
            self.start(&wall, &exact, step);
            sim.set_correction_from(Some((job.wall.clone(), self.tolerance)));
            stats.correction = CorrectionSource::Estimate;
        }
        sim.set_correction(exact);
        // How far the wall's number density moved at the particles (`C` at the same
        // distance, so only the grid's change counts).
        let table = &self.plan.table;
        let (re, w0) = (table.re(), table.density(0.0));
        let gap = before
            .iter()
            .zip(sim.wall_samples())
            .filter(|((_, d), _)| *d >= 0.0 && *d < re)
            .map(|(&(c, d), w)| (w.correction - c).abs() * table.density(d) / w0)
            .fold(0.0, f64::max);
        let latency = job.since.elapsed().as_secs_f64();
        stats.exact_arrivals += 1;
        stats.last_estimate_gap = gap;
        stats.max_estimate_gap = stats.max_estimate_gap.max(gap);
        stats.last_refresh_latency = latency;
        stats.max_refresh_latency = stats.max_refresh_latency.max(latency);
        stats.recompute_seconds += tr.elapsed().as_secs_f64();
    }
}
