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

use crate::boundary::corrected::NodeValues;
use crate::boundary::dummy::DummyParticles;
use crate::boundary::{CorrectionGrid, FlatCalibration, PrecomputeSettings};
use crate::geometry::{ParamError, Wall};
use crate::mps::wall_terms::wall_distance;
use crate::mps::{Simulation, WallModelKind};
use crate::schedule::Motion;
use refresh::{Done, Job, Plan, Previous};
use serde::Serialize;
use std::sync::{Arc, Weak};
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
    /// or `estimate` (the last exact grid shifted to the changed wall, while a refresh is
    /// under way off the stepping thread).
    pub correction: CorrectionSource,
    /// Steps that used an estimate.
    pub estimated_steps: usize,
    /// Nodes the last estimate moved.
    pub estimated_nodes: usize,
    /// Refreshes merged, and how far apart the estimate and the exact values were when the
    /// last one (and the farthest one) arrived: the largest `|C_est - C_exact| W(s)` over
    /// the grid's nodes in front of the wall, over the flat wall's `W(0)`
    /// ([`CorrectionGrid::max_gap`]).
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
struct Measured {
    step: usize,
    changes: Vec<(String, f64)>,
    old: Vec<f64>,
    new: Vec<f64>,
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
    /// the stepping thread: then `nodes_estimated` moved at once).
    pub nodes_recomputed: usize,
    pub recompute_seconds: f64,
    /// Grid nodes given the estimate for the changed wall.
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
    /// The grid the last estimate made from the exact grid and the nodes it wrote: the
    /// next estimate rewrites only those in it (when the simulation hands that grid
    /// back) instead of copying the whole exact grid again.
    last_estimate: Option<(Weak<CorrectionGrid<D>>, Vec<usize>)>,
    /// The exact grid's nodes by distance (`CorrectionGrid::distance_order`), made at its
    /// first estimate and dropped when the exact grid changes.
    order: Option<Vec<u32>>,
}

/// How a changed wall's `C_m` is refreshed (`wall.correction.refresh`, `refresh_lag`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RefreshPolicy {
    pub mode: RefreshMode,
    pub lag: usize,
    /// The relaxation iterations of dummies that follow a changed wall
    /// (`wall.correction.refresh_dummies = "follow"`, `refresh_iterations`); none: fresh
    /// dummies.
    pub follow: Option<usize>,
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
    measured: Option<Measured>,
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
                    follow_iterations: policy.follow.unwrap_or(0),
                },
                tolerance,
                mode: policy.mode,
                lag: policy.lag,
                exact: None,
                order: None,
                dummies: dummies
                    .filter(|_| policy.follow.is_some())
                    .map(|d| (sim.wall().clone(), Arc::new(d))),
                job: None,
                pool: None,
                last_estimate: None,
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

    /// The signed wall distance of every particle [m] (positive in front of the wall).
    fn distances(sim: &Simulation<D, Wall<D>>, wall: &Wall<D>) -> Vec<f64> {
        use rayon::prelude::*;
        let s = sim.settings();
        let (est, tol) = (s.distance, 1e-6 * s.spacing);
        sim.particles()
            .position
            .par_iter()
            .map(|x| wall_distance(wall, x, est, tol).0)
            .collect()
    }

    /// How far `changes` would move the wall at the fluid [m], from the particles' signed
    /// distances `old` to the wall now: the largest decrease (`approach`) and increase
    /// (`retreat`) of the distance over the particles within `re` of the wall now, or
    /// within `re` of (or behind) the changed wall.
    fn shift(
        sim: &Simulation<D, Wall<D>>,
        old: &[f64],
        changes: &[(String, f64)],
    ) -> Result<(Shift, Vec<f64>), ParamError> {
        use rayon::prelude::*;
        let mut wall = sim.wall().clone();
        for (name, v) in changes {
            wall.set_param(name, *v)?;
        }
        let new = Self::distances(sim, &wall);
        let re = sim.settings().re;
        let d = new
            .par_iter()
            .zip(old)
            .map(|(&b, &a)| {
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
        let old = Self::distances(sim, sim.wall());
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
            (Some(rc), Some(g)) => {
                let step = sim.step_count();
                Some(rc.changed(&wall, g, step, &mut self.stats, &mut update))
            }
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
        let (wall, step) = (sim.wall(), sim.step_count());
        if let Some(g) = rc.poll(wall, sim.correction(), step, &mut self.stats) {
            sim.set_correction(g);
        }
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
                region: j.region,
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
        wall: &Wall<D>,
        grid: Option<&Arc<CorrectionGrid<D>>>,
    ) -> Result<(), ParamError> {
        let Some(rc) = &mut self.recompute else {
            return Ok(());
        };
        rc.job = None;
        rc.last_estimate = None;
        rc.exact = state.exact;
        rc.order = None;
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
        self.stats.correction = match (&rc.exact, grid) {
            (Some(e), Some(g)) if !Arc::ptr_eq(e, g) && e.fingerprint() != g.fingerprint() => {
                CorrectionSource::Estimate
            }
            _ => CorrectionSource::Exact,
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
                job.region,
                job.started,
                previous,
            ));
        }
        Ok(())
    }
}

impl<const D: usize> Recompute<D> {
    /// The grid for the changed `wall`: the last exact grid with the estimate at the nodes
    /// that moved, and a refresh of them started (or, `blocking`, done at once).
    fn changed(
        &mut self,
        wall: &Wall<D>,
        grid: Arc<CorrectionGrid<D>>,
        step: usize,
        stats: &mut WallUpdateStats,
        update: &mut WallUpdate,
    ) -> Arc<CorrectionGrid<D>> {
        let tr = Instant::now();
        let exact = self.exact.get_or_insert_with(|| grid.clone()).clone();
        // The grid of the last estimate, to be rewritten in place.
        let previous = match self.last_estimate.take() {
            Some((w, ids)) if Weak::as_ptr(&w) == Arc::as_ptr(&grid) => Some((grid, ids)),
            _ => {
                drop(grid);
                None
            }
        };
        let est = self.estimate(&exact, wall);
        let out = if est.ids.is_empty() && exact.flipped(wall, self.plan.estimate_band()).is_empty()
        {
            stats.correction = CorrectionSource::Exact;
            exact
        } else if self.mode == RefreshMode::Blocking {
            let moved = with_flipped(&self.plan, &exact, wall, &est.ids);
            let region = self.plan.region(&exact, &moved).expect("moved nodes");
            let done = self
                .plan
                .compute(wall, &exact, &region, self.dummies.as_ref());
            // (The local share released, so the grid is written in place unless a saved
            // state holds it.)
            drop((exact, previous));
            let e = self.merge(&done, wall, stats);
            stats.refresh_wait_seconds += done.seconds;
            update.nodes_recomputed = done.values.ids.len();
            update.recompute_seconds = done.seconds;
            stats.correction = CorrectionSource::Exact;
            e
        } else {
            if self.job.is_none() {
                self.start(wall, &exact, &est.ids, step);
            }
            update.nodes_estimated = est.ids.len();
            self.estimated(previous, &exact, est, stats)
        };
        stats.recompute_seconds += tr.elapsed().as_secs_f64();
        out
    }

    /// `exact` with the estimate `est` written in: the grid the steps use while a refresh
    /// runs. `previous` (the last estimate's grid, handed back by the simulation, and the
    /// nodes that estimate wrote) is rewritten in place instead of copying `exact`; the
    /// grid made is remembered for the next estimate.
    fn estimated(
        &mut self,
        previous: Option<(Arc<CorrectionGrid<D>>, Vec<usize>)>,
        exact: &CorrectionGrid<D>,
        est: NodeValues,
        stats: &mut WallUpdateStats,
    ) -> Arc<CorrectionGrid<D>> {
        stats.correction = CorrectionSource::Estimate;
        stats.estimated_nodes = est.ids.len();
        let g = match previous {
            Some((mut g, ids)) => {
                let m = Arc::make_mut(&mut g);
                m.copy_nodes(exact, &ids);
                m.apply(&est);
                g
            }
            None => {
                let mut g = exact.clone();
                g.apply(&est);
                Arc::new(g)
            }
        };
        self.last_estimate = Some((Arc::downgrade(&g), est.ids));
        g
    }

    /// The estimate of `exact` for `wall` (the nodes that moved beyond the tolerance).
    fn estimate(&mut self, exact: &CorrectionGrid<D>, wall: &Wall<D>) -> NodeValues {
        let signed = self.plan.signed_distance(wall);
        let order = self.order.get_or_insert_with(|| exact.distance_order());
        exact.estimate(&signed, self.plan.estimate_band(), self.tolerance, order)
    }

    /// Start a refresh of the nodes around `moved` for `wall`.
    fn start(
        &mut self,
        wall: &Wall<D>,
        exact: &Arc<CorrectionGrid<D>>,
        moved: &[usize],
        step: usize,
    ) {
        let moved = with_flipped(&self.plan, exact, wall, moved);
        let Some(region) = self.plan.region(exact, &moved) else {
            return;
        };
        let pool = self.pool.get_or_insert_with(refresh::pool).clone();
        self.job = Some(Job::start(
            &pool,
            &self.plan,
            wall,
            exact.clone(),
            region,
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
        // (An estimate made from the exact grid before the merge is not one of it now.)
        self.last_estimate = None;
        let exact = self
            .exact
            .as_mut()
            .expect("a refresh starts from an exact grid");
        Arc::make_mut(exact).apply(&done.values);
        self.order = None;
        if let Some((_, old)) = &self.dummies {
            let dummies = done.merged(old);
            self.dummies = Some((wall.clone(), Arc::new(dummies)));
        }
        stats.recomputes += 1;
        stats.nodes_recomputed += done.values.ids.len();
        stats.dummies_placed += done.placed.len();
        stats.last_recompute_seconds = done.seconds;
        exact.clone()
    }

    /// The new grid for `wall` if a refresh was merged.
    fn poll(
        &mut self,
        wall: &Wall<D>,
        current: Option<&CorrectionGrid<D>>,
        step: usize,
        stats: &mut WallUpdateStats,
    ) -> Option<Arc<CorrectionGrid<D>>> {
        let job = self.job.as_ref()?;
        let done = match self.mode {
            RefreshMode::Lagged if step < job.started + self.lag => return None,
            RefreshMode::WhenReady => job.try_done()?,
            _ => {
                let tw = Instant::now();
                let d = job.wait();
                stats.refresh_wait_seconds += tw.elapsed().as_secs_f64();
                d
            }
        };
        let job = self.job.take().expect("a job");
        let tr = Instant::now();
        let exact = self.merge(&done, &job.wall, stats);
        let est = self.estimate(&exact, wall);
        let grid = if est.ids.is_empty() {
            stats.correction = CorrectionSource::Exact;
            exact.clone()
        } else {
            // The wall moved on while the refresh ran: the estimate from the new exact grid,
            // and the next refresh.
            self.start(wall, &exact, &est.ids, step);
            self.estimated(None, &exact, est, stats)
        };
        let gap = current.map_or(0.0, |c| c.max_gap(&grid, &self.plan.table));
        let latency = job.since.elapsed().as_secs_f64();
        stats.exact_arrivals += 1;
        stats.last_estimate_gap = gap;
        stats.max_estimate_gap = stats.max_estimate_gap.max(gap);
        stats.last_refresh_latency = latency;
        stats.max_refresh_latency = stats.max_refresh_latency.max(latency);
        stats.recompute_seconds += tr.elapsed().as_secs_f64();
        Some(grid)
    }
}

/// The nodes `moved` and those the changed `wall` put on the other side of it
/// (`CorrectionGrid::flipped`): what a refresh recomputes around.
fn with_flipped<const D: usize>(
    plan: &Plan,
    exact: &CorrectionGrid<D>,
    wall: &Wall<D>,
    moved: &[usize],
) -> Vec<usize> {
    let mut ids = moved.to_vec();
    ids.extend(exact.flipped(wall, plan.estimate_band()));
    ids
}
