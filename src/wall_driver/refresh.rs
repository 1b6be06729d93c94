//! The exact `C_m` of a changed wall, computed off the stepping thread.
//!
//! A wall change is stepped at once with an estimate: the steps read the last exact grid
//! as made for its wall, each particle where that wall was as far away as the wall now is
//! (`mps::models::wall_weight::Corrected::made_for`), while a refresh job finds the nodes
//! the wall moved ([`CorrectionGrid::moved`], [`CorrectionGrid::flipped`]), places fresh
//! dummies near them and recomputes them (Kanetsuki & Nakata, Sec. 2.2 and 3) on a thread
//! of its own. Its values are merged into the exact grid at a step boundary, and the steps
//! read that grid as the wall's again (or, if the wall has moved on meanwhile, as made for
//! the refresh's wall, with the next job started). The stepping thread evaluates no grid
//! node for a change. [`RefreshMode`] says when the merge happens: `lagged` at a
//! fixed number of steps after the job started (the run's results do not depend on the
//! machine's speed: the step waits for a job that is late), `when_ready` at the first step
//! boundary after the job is done (live front ends: the run never waits), `blocking` on
//! the stepping thread before the step, as without this module.

use super::Follow;
use crate::boundary::corrected::NodeValues;
use crate::boundary::dummy::{follow_dummies, place_dummies, Arrangement, DummyParticles};
use crate::boundary::{CorrectionGrid, FlatCalibration, FlatWallTable, PrecomputeSettings};
use crate::geometry::{Aabb, Vector, Wall};
use crate::mps::wall_terms::wall_distance;
use crate::mps::DistanceEstimate;
use serde::{Deserialize, Serialize};
use std::sync::mpsc::{self, Receiver, TryRecvError};
use std::sync::Arc;
use std::time::Instant;

/// When the exact `C_m` of a changed wall replaces the estimate (`wall.correction.refresh`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RefreshMode {
    /// `wall.correction.refresh_lag` steps after the refresh started; the step waits for a
    /// refresh that is not done by then. Reproducible: `imps run`, `imps resume`, the FMU.
    #[default]
    Lagged,
    /// At the first step boundary after the refresh is done; no step ever waits, but when
    /// it arrives depends on the machine: `imps serve`.
    WhenReady,
    /// Before the step, on the stepping thread: the changed wall's first step already has
    /// the exact values.
    Blocking,
}

impl RefreshMode {
    pub fn name(self) -> &'static str {
        match self {
            RefreshMode::Lagged => "lagged",
            RefreshMode::WhenReady => "when_ready",
            RefreshMode::Blocking => "blocking",
        }
    }
}

/// What a refresh needs besides the wall and the grid (the corrected model's plan).
#[derive(Clone)]
pub(super) struct Plan {
    pub table: FlatWallTable,
    pub settings: PrecomputeSettings,
    pub calibration: FlatCalibration,
    pub distance: DistanceEstimate,
    /// Relaxation iterations and momentum of dummies that follow a changed wall.
    pub follow: Follow,
}

/// The dummies a refresh starts from: the wall they were placed for and the dummies.
pub(super) type Previous<const D: usize> = (Wall<D>, Arc<DummyParticles<D>>);

impl Plan {
    /// The run's signed wall distance (negative behind the wall) and normal at `x`.
    pub fn signed_distance<'a, const D: usize>(
        &self,
        wall: &'a Wall<D>,
    ) -> impl Fn(&Vector<D>) -> (f64, Vector<D>) + Sync + 'a {
        let (est, tol) = (self.distance, 1e-6 * self.settings.dummy.spacing);
        move |x: &Vector<D>| wall_distance(wall, x, est, tol)
    }

    /// The run's wall distance and normal at `x` (unsigned).
    pub fn distance<'a, const D: usize>(
        &self,
        wall: &'a Wall<D>,
    ) -> impl Fn(&Vector<D>) -> (f64, Vector<D>) + Sync + 'a {
        let signed = self.signed_distance(wall);
        move |x: &Vector<D>| {
            let (d, n) = signed(x);
            (d.abs(), n)
        }
    }

    /// Where a node's value matters, `(back, front)`: the signed distances `-back < s <
    /// front` (`s` negative behind the wall). Particles are in front, within the kernel's
    /// reach `re` plus the interpolation's two grid spacings; `re` behind the wall covers
    /// the particles the wall has overtaken.
    pub fn estimate_band(&self) -> (f64, f64) {
        let re = self.table.re();
        (re, re + 2.0 * self.settings.grid_spacing)
    }

    /// The nodes of `grid` that the changed `wall` moved by more than `tolerance` or put on
    /// the other side of it: what a refresh recomputes around.
    pub fn moved<const D: usize>(
        &self,
        grid: &CorrectionGrid<D>,
        wall: &Wall<D>,
        tolerance: f64,
    ) -> Vec<usize> {
        let band = self.estimate_band();
        let order = grid.distance_order();
        let mut ids = grid.moved(&self.signed_distance(wall), band, tolerance, &order);
        ids.extend(grid.flipped(wall, band));
        ids
    }

    /// The box of nodes a refresh recomputes around the moved nodes `ids`: every node
    /// within the kernel's reach of them sees other dummies.
    pub fn region<const D: usize>(
        &self,
        grid: &CorrectionGrid<D>,
        ids: &[usize],
    ) -> Option<Aabb<D>> {
        let b = grid.nodes_box(ids)?;
        let s = &self.settings;
        Some(clip(
            &b.inflated(self.table.re() + s.smoothing + s.grid_spacing),
            &grid.extent(),
        ))
    }

    /// Dummies for `wall` around `region`, and the exact values of the nodes in it. The
    /// relaxed arrangement follows the changed wall from `previous` (the dummies of the
    /// last exact grid, `follow_dummies`); the other arrangements are placed afresh.
    pub fn compute<const D: usize>(
        &self,
        wall: &Wall<D>,
        grid: &CorrectionGrid<D>,
        region: &Aabb<D>,
        previous: Option<&Previous<D>>,
    ) -> Done<D> {
        let t0 = Instant::now();
        let s = &self.settings;
        let dummy_box = region.inflated(s.dummy.thickness + self.table.re() + s.smoothing);
        let placed = match (s.arrangement, previous) {
            (Arrangement::PoissonRelaxed, Some((old_wall, old))) => follow_dummies(
                old_wall,
                wall,
                old,
                &dummy_box,
                &s.dummy,
                self.follow.iterations,
                self.follow.momentum,
            ),
            _ => place_dummies(wall, &dummy_box, &s.dummy, s.arrangement),
        };
        let all: Vec<Vector<D>> = placed.all().copied().collect();
        let values = grid.region_values(
            wall,
            self.distance(wall),
            &self.table,
            &all,
            region,
            s.band,
            &self.calibration,
            s.smoothing,
            s.dummy.spacing,
            s.corners,
        );
        Done {
            values,
            placed,
            dummy_box,
            moved: 0,
            seconds: t0.elapsed().as_secs_f64(),
        }
    }

    /// The refresh of `grid` for the changed `wall`: the nodes it moved beyond `tolerance`
    /// ([`Plan::moved`]) and their region recomputed, or nothing when none moved.
    pub fn refresh<const D: usize>(
        &self,
        wall: &Wall<D>,
        grid: &CorrectionGrid<D>,
        tolerance: f64,
        previous: Option<&Previous<D>>,
    ) -> Done<D> {
        let t0 = Instant::now();
        let moved = self.moved(grid, wall, tolerance);
        let mut done = match self.region(grid, &moved) {
            Some(region) => self.compute(wall, grid, &region, previous),
            None => Done {
                values: NodeValues::default(),
                placed: DummyParticles::default(),
                dummy_box: Aabb::new(
                    Vector::<D>::repeat(f64::INFINITY),
                    Vector::<D>::repeat(f64::NEG_INFINITY),
                ),
                moved: 0,
                seconds: 0.0,
            },
        };
        done.moved = moved.len();
        done.seconds = t0.elapsed().as_secs_f64();
        done
    }
}

/// A finished refresh.
pub(super) struct Done<const D: usize> {
    pub values: NodeValues,
    /// The dummies it placed, inside `dummy_box`.
    pub placed: DummyParticles<D>,
    pub dummy_box: Aabb<D>,
    /// The grid nodes the change had moved (the estimate's, until the merge).
    pub moved: usize,
    /// Seconds the refresh computed for.
    pub seconds: f64,
}

impl<const D: usize> Done<D> {
    /// `old` with the dummies inside the refreshed box replaced by this refresh's.
    pub fn merged(&self, old: &DummyParticles<D>) -> DummyParticles<D> {
        let merge = |old: &[Vector<D>], new: &[Vector<D>]| -> Vec<Vector<D>> {
            let kept = old.iter().filter(|x| !self.dummy_box.contains(x));
            kept.chain(new).copied().collect()
        };
        DummyParticles {
            surface: merge(&old.surface, &self.placed.surface),
            volume: merge(&old.volume, &self.placed.volume),
        }
    }
}

/// A refresh under way on the refresh thread.
pub(super) struct Job<const D: usize> {
    /// The wall parameters it computes the values for.
    pub params: Vec<(String, f64)>,
    /// The step boundary it started at.
    pub started: usize,
    pub since: Instant,
    /// The wall it computes the values for.
    pub wall: Wall<D>,
    done: Receiver<Done<D>>,
}

impl<const D: usize> Job<D> {
    /// Start the refresh of `grid` for `wall` ([`Plan::refresh`]) on `pool`.
    pub fn start(
        pool: &rayon::ThreadPool,
        plan: &Plan,
        wall: &Wall<D>,
        grid: Arc<CorrectionGrid<D>>,
        tolerance: f64,
        started: usize,
        previous: Option<Previous<D>>,
    ) -> Self {
        let (tx, rx) = mpsc::channel();
        let (plan, job_wall) = (plan.clone(), wall.clone());
        pool.spawn(move || {
            let done = plan.refresh(&job_wall, &grid, tolerance, previous.as_ref());
            // The receiver is gone when the run rolled back or ended: nothing to tell.
            let _ = tx.send(done);
        });
        Self {
            params: params_of(wall),
            started,
            since: Instant::now(),
            wall: wall.clone(),
            done: rx,
        }
    }

    /// The result if the job is done.
    pub fn try_done(&self) -> Option<Done<D>> {
        match self.done.try_recv() {
            Ok(d) => Some(d),
            Err(TryRecvError::Empty) => None,
            Err(TryRecvError::Disconnected) => panic!("the C_m refresh thread panicked"),
        }
    }

    /// The result, waiting for it.
    pub fn wait(&self) -> Done<D> {
        self.done.recv().expect("the C_m refresh thread panicked")
    }
}

/// The wall's parameters by name.
pub(super) fn params_of<const D: usize>(wall: &Wall<D>) -> Vec<(String, f64)> {
    wall.params()
        .iter()
        .map(|(d, v)| (d.name.clone(), v))
        .collect()
}

/// The refresh thread: one worker besides the run's threads, so a refresh never takes a
/// stepping thread and the run's thread count does not change its results.
pub(super) fn pool() -> Arc<rayon::ThreadPool> {
    Arc::new(
        rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .thread_name(|_| "imps-cm-refresh".into())
            .start_handler(|_| in_background())
            .build()
            .expect("a thread for the C_m refresh"),
    )
}

/// The niceness of the refresh thread: it yields the cores to the stepping threads (and
/// to the processes a live run serves) when they want them, and runs at full speed on a
/// core they leave idle (`docs/method.md`, "Refresh off the stepping thread").
const REFRESH_NICENESS: i32 = 10;

/// Lower the calling thread's scheduling priority to [`REFRESH_NICENESS`] (Linux keeps a
/// niceness per thread). Elsewhere, or when refused, the thread keeps its priority.
fn in_background() {
    #[cfg(target_os = "linux")]
    // SAFETY: `gettid` and `setpriority` only read their arguments; a refusal is an
    // error return, not undefined behaviour.
    unsafe {
        let tid = libc::gettid();
        libc::setpriority(libc::PRIO_PROCESS, tid as libc::id_t, REFRESH_NICENESS);
    }
}

/// The refresh part of a saved state: the last exact grid and the refresh under way
/// (started again, with the same inputs, when the state is restored).
#[derive(Clone, Debug, Default)]
pub struct RefreshState<const D: usize> {
    pub exact: Option<Arc<CorrectionGrid<D>>>,
    pub job: Option<PendingRefresh>,
    /// The dummies of the exact grid (what the next refresh starts from) and the wall
    /// parameters they were placed for.
    pub dummies: Option<Arc<DummyParticles<D>>>,
    pub dummy_params: Vec<(String, f64)>,
}

/// A refresh under way, as a saved state keeps it.
#[derive(Clone, Debug)]
pub struct PendingRefresh {
    /// The wall parameters it computes the values for.
    pub params: Vec<(String, f64)>,
    /// The step boundary it started at.
    pub started: usize,
}

/// `a` clipped to `b`.
fn clip<const D: usize>(a: &Aabb<D>, b: &Aabb<D>) -> Aabb<D> {
    let lo = Vector::<D>::from_fn(|k, _| a.min[k].max(b.min[k]));
    let hi = Vector::<D>::from_fn(|k, _| a.max[k].min(b.max[k]));
    Aabb::new(lo, hi)
}
