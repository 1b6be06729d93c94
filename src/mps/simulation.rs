//! The semi-implicit MPS step with implicitly defined walls (Kanetsuki & Nakata, Sec. 2.1;
//! restated in the project's SPEC):
//! 1. explicit part: `v* = v + dt (<nu lap v>_i + g)`, `x* = x + dt v*`, collision model;
//! 2. number density `n*_i = sum_j w(r*_ij) + n*_iw` with the wall model;
//! 3. free surface `n*_i < beta n0` means `p_i = 0`;
//! 4. PPE `<lap p>_if + <lap p>_iw = -(rho/dt^2)(n* - n0)/n0 + p/(dt c_s)^2`;
//! 5. pressure gradient with the minimum pressure `phat_i` plus the wall part;
//! 6. correction `v += dt a`, `x += dt^2 a`.

use super::guard::{self, Cause, Culprit, Guard};
use super::models::collision::Pairwise;
use super::models::free_surface::{Distribution, NumberDensity};
use super::models::viscosity::Laplacian;
use super::models::wall_weight::{Corrected, Flat};
use super::models::{CollisionModel, FreeSurfaceModel, ViscosityModel, WallWeightModel};
use super::pairs::{split_rows, NearPairs};
use super::settings::{
    DistanceEstimate, FreeSurface, Settings, WallGradient, WallLaplacian, WallModelKind,
};
use super::state::{SimState, StateError};
use super::timers::PhaseTimers;
use super::wall_cache::WallCache;
use super::wall_terms::{self, WallSample};
use crate::boundary::{CorrectionGrid, FlatWallTable};
use crate::geometry::{ImplicitField, Vector};
use crate::kernel::{lattice_constants, LatticeConstants};
use crate::linsolve::{CsrMatrix, PpeSolver, SolveError};
use crate::neighbors::NeighborList;
use rayon::prelude::*;
use std::sync::Arc;

/// Statistics of one step.
#[derive(Clone, Copy, Debug, Default)]
pub struct StepStats {
    pub step: usize,
    pub time: f64,
    pub ppe_iterations: usize,
    pub ppe_residual: f64,
    pub ppe_converged: bool,
    pub ppe_unknowns: usize,
    pub max_speed: f64,
    pub surface_particles: usize,
    /// The step's time step [s] (varies under a CFL limit and after a guard's retry).
    pub dt: f64,
    /// Attempts of this step that the guard rejected and retried with half the `dt`.
    pub retries: usize,
    /// Particles found behind the wall and moved back in front of it.
    pub reinserted: usize,
}

/// A failed step (the state is left as it was before the failing phase).
#[derive(Debug, thiserror::Error)]
pub enum StepError {
    #[error("pressure solve failed at step {step}: {source}")]
    Pressure { step: usize, source: SolveError },
    #[error(
        "the simulation diverged at step {step}: a particle speed is {speed} m/s (the limit is re/dt = {limit} m/s)"
    )]
    Diverged { step: usize, speed: f64, limit: f64 },
    #[error(
        "the simulation diverged at step {step}: {cause}; {culprit}; the guard retried {retries} times down to its smallest dt = {dt:.4e} s (the state is the one before the step)"
    )]
    Guard {
        step: usize,
        cause: super::guard::Cause,
        culprit: super::guard::Culprit,
        retries: usize,
        dt: f64,
    },
}

/// Particle state, structure of arrays.
#[derive(Clone, Debug, Default)]
pub struct Particles<const D: usize> {
    pub position: Vec<Vector<D>>,
    pub velocity: Vec<Vector<D>>,
    pub pressure: Vec<f64>,
    /// Particle number density `n*` of the last step.
    pub number_density: Vec<f64>,
    /// Free-surface flag of the last step.
    pub surface: Vec<bool>,
    /// Stable identity of each particle (its index at the start), carried by frames and
    /// `final.csv`, so particles may be reordered without losing track of them.
    pub id: Vec<u32>,
}

impl<const D: usize> Particles<D> {
    /// Particles at rest at `positions`.
    pub fn at_rest(positions: Vec<Vector<D>>) -> Self {
        let n = positions.len();
        Self {
            position: positions,
            velocity: vec![Vector::<D>::zeros(); n],
            pressure: vec![0.0; n],
            number_density: vec![0.0; n],
            surface: vec![false; n],
            id: (0..n as u32).collect(),
        }
    }

    pub fn len(&self) -> usize {
        self.position.len()
    }

    pub fn is_empty(&self) -> bool {
        self.position.is_empty()
    }
}

/// A running simulation: settings, wall, wall-weight model and particle state.
pub struct Simulation<const D: usize, F: ImplicitField<D>> {
    settings: Settings<D>,
    wall: F,
    constants: LatticeConstants,
    table: FlatWallTable,
    /// Shared with saved states ([`SimState`]); copied on write when a wall change
    /// refreshes it while a saved state still holds it.
    correction: Option<Arc<CorrectionGrid<D>>>,
    /// The wall `correction` was made for and the tolerance, while the wall has moved on
    /// from it ([`Simulation::set_correction_from`]).
    correction_from: Option<(F, f64)>,
    particles: Particles<D>,
    wall_samples: Vec<WallSample<D>>,
    /// Last wall evaluation per particle, to skip particles certainly far from the wall.
    wall_cache: WallCache<D>,
    neighbors: NeighborList,
    neighbor_reference: Vec<Vector<D>>,
    /// Pairs within `re` at `x*` with their weights (collision, density, PPE, gradient).
    pairs: NearPairs,
    /// Rows of `pairs` to recompute after the collision moved particles, and a flag per
    /// particle (all `false` between uses).
    pair_rows: Vec<u32>,
    pair_row_marked: Vec<bool>,
    skin: f64,
    matrix: CsrMatrix,
    rhs: Vec<f64>,
    unknowns: Vec<f64>,
    row_of: Vec<usize>,
    /// Particle of each PPE row.
    particle_of_row: Vec<u32>,
    solver: PpeSolver,
    scratch: Vec<Vector<D>>,
    /// Per particle: the wall's normal velocity `u_w . n` during the next step (empty while
    /// the wall is at rest), from [`Simulation::move_wall`].
    wall_speed: Vec<f64>,
    /// The largest time step (`settings.dt` is the current one when a CFL limit is set).
    dt_max: f64,
    /// The state a step guarded by `settings.guard` starts from.
    backup: super::guard::Backup<D>,
    step: usize,
    time: f64,
    timers: PhaseTimers,
    last: StepStats,
}

const NO_ROW: usize = usize::MAX;

/// Where a particle found behind the wall is put back: this many `l` in front of it (the
/// wall collision distance's default).
pub const REINSERT_DISTANCE: f64 = 0.5;

impl<const D: usize, F: ImplicitField<D>> Simulation<D, F> {
    /// A simulation of `particles` in `wall`. `correction` is the precomputed `C_m` grid
    /// (required by the corrected model, ignored by the flat one).
    pub fn new(
        settings: Settings<D>,
        wall: F,
        correction: Option<CorrectionGrid<D>>,
        particles: Particles<D>,
    ) -> Self {
        let mut sim = Self::with_workspace(settings, wall, correction.map(Arc::new), particles);
        sim.ensure_neighbors();
        sim.update_wall_samples();
        sim.update_pairs();
        sim.update_number_density();
        sim
    }

    /// The simulation's state with a fresh workspace (neighbour lists, matrix, scratch),
    /// at step 0 and with the wall samples still to compute.
    fn with_workspace(
        settings: Settings<D>,
        wall: F,
        correction: Option<Arc<CorrectionGrid<D>>>,
        particles: Particles<D>,
    ) -> Self {
        let l = settings.spacing;
        let constants = lattice_constants::<D>(l, settings.re);
        let table = FlatWallTable::new::<D>(l, settings.re, settings.table_min_distance * l);
        let correction = match settings.wall_model {
            WallModelKind::Flat => None,
            WallModelKind::Corrected => correction,
        };
        let n = particles.len();
        let dt_max = settings.dt;
        Self {
            wall_speed: Vec::new(),
            dt_max,
            backup: Default::default(),
            // The neighbour list's skin: wider means fewer rebuilds but longer lists for
            // the pair pass of every step. 0.6 l against 0.4 l, one thread: the sphere
            // 2.64-2.81 -> 2.57-2.58 us per particle-step, the 5,000-particle dam break
            // 0.94-1.01 -> 0.92-0.93, the paper case 1.51-1.61 -> 1.50; 0.8 l gains no
            // more (docs/performance.md, "The PPE's input check in one parallel pass").
            skin: 0.6 * l,
            settings,
            wall,
            constants,
            table,
            correction,
            correction_from: None,
            particles,
            wall_samples: vec![WallSample::far(); n],
            wall_cache: WallCache::default(),
            neighbors: NeighborList::new(),
            neighbor_reference: Vec::new(),
            pairs: NearPairs::default(),
            pair_rows: Vec::new(),
            pair_row_marked: Vec::new(),
            matrix: CsrMatrix::new(0),
            rhs: Vec::new(),
            unknowns: Vec::new(),
            row_of: vec![NO_ROW; n],
            particle_of_row: Vec::new(),
            solver: PpeSolver::new(),
            scratch: vec![Vector::<D>::zeros(); n],
            step: 0,
            time: 0.0,
            timers: PhaseTimers::default(),
            last: StepStats::default(),
        }
    }

    pub fn settings(&self) -> &Settings<D> {
        &self.settings
    }
    pub fn constants(&self) -> LatticeConstants {
        self.constants
    }
    pub fn table(&self) -> &FlatWallTable {
        &self.table
    }
    pub fn correction(&self) -> Option<&CorrectionGrid<D>> {
        self.correction.as_deref()
    }
    /// The settings the simulation was built with: the case's `dt`, not the step's (which
    /// the CFL limit or the step guard may have made smaller).
    pub fn case_settings(&self) -> Settings<D> {
        let mut s = self.settings.clone();
        s.dt = self.dt_max;
        s
    }
    /// The `C_m` grid as shared (a saved state holds the same one).
    pub fn correction_arc(&self) -> Option<&Arc<CorrectionGrid<D>>> {
        self.correction.as_ref()
    }
    pub fn particles(&self) -> &Particles<D> {
        &self.particles
    }
    /// The particle state, to set initial conditions (velocities, a restart). Positions
    /// moved here are picked up by the next step's neighbour check.
    pub fn particles_mut(&mut self) -> &mut Particles<D> {
        &mut self.particles
    }
    pub fn wall(&self) -> &F {
        &self.wall
    }
    pub fn wall_samples(&self) -> &[WallSample<D>] {
        &self.wall_samples
    }
    pub fn step_count(&self) -> usize {
        self.step
    }
    pub fn time(&self) -> f64 {
        self.time
    }
    pub fn timers(&self) -> &PhaseTimers {
        &self.timers
    }
    pub fn timers_mut(&mut self) -> &mut PhaseTimers {
        &mut self.timers
    }
    pub fn last_stats(&self) -> StepStats {
        self.last
    }
    /// The PPE matrix of the last step (empty before the first): one row per unknown, the
    /// particles not flagged as free surface in particle order, assembled at `x*`.
    pub fn ppe_matrix(&self) -> &crate::linsolve::CsrMatrix {
        &self.matrix
    }
    /// The pressure-gradient acceleration `-<grad p>_i / rho` plus its wall part that the
    /// step's correction would apply for the per-particle `pressure`, with the pairs and
    /// wall samples of the last density update (the constructor's, or the last step's at
    /// `x*`) and the current step's gravity (of the mirror wall term). Read-only; for tests.
    pub fn pressure_acceleration(&self, pressure: &[f64]) -> Vec<Vector<D>> {
        assert_eq!(pressure.len(), self.particles.len());
        let gradient = Gradient::new(
            &self.settings,
            self.constants.n0,
            self.gravity(),
            &self.particles.position,
            pressure,
            &self.pairs,
            &self.wall_samples,
        );
        (0..pressure.len())
            .into_par_iter()
            .map(|i| gradient.at(i))
            .collect()
    }

    /// The `C_m` grid is read as made for the wall `from` (an earlier state of this
    /// wall), particles whose distance to it differs from their distance to the wall by
    /// more than `tolerance` where that wall was as far away
    /// ([`crate::mps::models::wall_weight::Corrected::made_for`]); `None`: the grid is
    /// this wall's. Takes effect with the next wall samples (those of
    /// [`Simulation::move_wall`], [`Simulation::set_correction`], or the next step).
    pub fn set_correction_from(&mut self, from: Option<(F, f64)>) {
        self.correction_from = from;
    }

    /// The wall the `C_m` grid is read as made for, when it is not the wall itself.
    pub fn correction_from(&self) -> Option<&(F, f64)> {
        self.correction_from.as_ref()
    }

    /// The correction `C` a particle at `x` reads (the corrected model with its grid;
    /// `None` otherwise): the grid's value at `x`, or, while the grid is read as made for
    /// an earlier wall ([`Simulation::set_correction_from`]), at the point where that wall
    /// was as far away. 1 beyond the kernel's reach.
    pub fn correction_at(&self, x: &Vector<D>) -> Option<f64> {
        let grid = self.correction.as_deref()?;
        let s = &self.settings;
        let (est, tol, terms) = (s.distance, 1e-6 * s.spacing, s.correction_terms);
        let (d, normal) = wall_terms::wall_distance(&self.wall, x, est, tol);
        let model = Corrected::new(&self.table, grid, terms);
        let sample = match &self.correction_from {
            Some((old, tolerance)) => {
                let distance = |y: &Vector<D>| wall_terms::wall_distance(old, y, est, tol).0;
                model.made_for(&distance, *tolerance).sample(x, d, normal)
            }
            None => model.sample(x, d, normal),
        };
        Some(sample.correction)
    }

    /// Replace the wall (a parameter changed) together with its recomputed `C_m` grid;
    /// the next step uses both.
    pub fn replace_wall(&mut self, wall: F, correction: Option<Arc<CorrectionGrid<D>>>) {
        self.replace_wall_seeded(wall, correction, None);
    }

    /// [`Simulation::replace_wall`]; `seed`, when given, is every particle's signed
    /// distance and normal to `wall` at its position ([`Simulation::wall_distances_changed`]),
    /// which the new wall samples take instead of evaluating the wall again.
    fn replace_wall_seeded(
        &mut self,
        wall: F,
        correction: Option<Arc<CorrectionGrid<D>>>,
        seed: Option<&[DistanceNormal<D>]>,
    ) {
        self.wall = wall;
        if self.settings.wall_model == WallModelKind::Corrected {
            self.correction = correction;
        }
        self.reset_wall_cache();
        self.update_wall_samples_from(seed);
    }

    /// Replace the `C_m` grid of the unchanged wall (the exact values of a refresh that ran
    /// off the stepping thread); the next step uses it.
    pub fn set_correction(&mut self, correction: Arc<CorrectionGrid<D>>) {
        if self.settings.wall_model == WallModelKind::Corrected {
            self.correction = Some(correction);
            self.reset_wall_cache();
            self.update_wall_samples();
        }
    }

    /// Move the wall: `wall` is its state at the end of the next step, `interval` the time
    /// since the current one. The wall's normal velocity at each particle near it,
    /// `u_n = (s_old - s_new) / interval` (signed distances `s`), enters the next step's
    /// wall collision and viscosity terms. `correction` is the grid of the moved wall.
    /// `measured`: every particle's signed distance to the wall now (`NaN` where farther
    /// than twice the reach, [`Simulation::wall_distances_near`]) and to `wall` (a lower
    /// bound beyond the reach, [`Simulation::wall_distances_changed`]), when the caller has
    /// them (the wall driver's step limit measures them), else computed; the new wall
    /// samples take the distances and normals to `wall` instead of evaluating it again.
    pub fn move_wall(
        &mut self,
        wall: F,
        correction: Option<Arc<CorrectionGrid<D>>>,
        interval: f64,
        measured: Option<(&[f64], &[DistanceNormal<D>])>,
    ) {
        let s = &self.settings;
        let (est, tol) = (s.distance, 1e-6 * s.spacing);
        let reach = self.wall_reach();
        let (old, pos) = (&self.wall, &self.particles.position);
        let ws = &self.wall_samples;
        let measured = measured.filter(|(a, b)| a.len() == pos.len() && b.len() == pos.len());
        let speed: Vec<f64> = pos
            .par_iter()
            .zip(ws)
            .enumerate()
            .map(|(i, (x, w))| {
                // The sample is from the last step; a wall moving less than `reach` per
                // step cannot reach a particle farther than `2 reach`.
                if interval <= 0.0 || w.distance > 2.0 * reach {
                    return 0.0;
                }
                let (s0, s1) = match measured {
                    // Certainly beyond the moved wall's terms (the distance may be a lower
                    // bound there: `Simulation::wall_distances_changed`).
                    Some((_, b)) if b[i].0 > 2.0 * reach => return 0.0,
                    // (Not measured far from the wall, where the sample already returned.)
                    Some((a, b)) if a[i].is_nan() => {
                        (wall_terms::wall_distance(old, x, est, tol).0, b[i].0)
                    }
                    Some((a, b)) => (a[i], b[i].0),
                    None => (
                        wall_terms::wall_distance(old, x, est, tol).0,
                        wall_terms::wall_distance(&wall, x, est, tol).0,
                    ),
                };
                let u = (s0 - s1) / interval;
                if u.is_finite() {
                    u
                } else {
                    0.0
                }
            })
            .collect();
        self.wall_speed = speed;
        self.replace_wall_seeded(wall, correction, measured.map(|(_, new)| new));
    }

    /// Every particle's signed distance to the wall now, `NaN` for the particles the last
    /// wall evaluations show certainly farther than twice the wall terms' reach (the
    /// particles whose wall velocity [`Simulation::move_wall`] sets to zero): what the wall
    /// driver's step limit measures a change from, without evaluating the wall far from it.
    pub fn wall_distances_near(&self) -> Vec<f64> {
        let s = &self.settings;
        let (est, tol) = (s.distance, 1e-6 * s.spacing);
        let reach = self.wall_reach();
        let (wall, cache) = (&self.wall, &self.wall_cache);
        self.particles
            .position
            .par_iter()
            .enumerate()
            .map(|(i, x)| {
                if cache.certainly_beyond(i, x, 2.0 * reach) {
                    f64::NAN
                } else {
                    wall_terms::wall_distance(wall, x, est, tol).0
                }
            })
            .collect()
    }

    /// Every particle's signed distance and normal to `wall`, a changed state of this
    /// simulation's wall, given `near` ([`Simulation::wall_distances_near`]): exact where
    /// `near` is finite; where it is `NaN` (the particle certainly farther than twice the
    /// reach from the wall now) a lower bound of at least the reach, with a zero normal,
    /// from one evaluation per block of particles ([`super::wall_cache::block_bounds`],
    /// blocks of side `re`), exact where no such bound holds. Beyond the reach only that
    /// bound matters: what the wall driver's step limit measures a change with, without
    /// evaluating the changed wall at every particle far from both; [`Simulation::move_wall`]
    /// takes them for the new wall samples.
    pub fn wall_distances_changed(&self, wall: &F, near: &[f64]) -> Vec<DistanceNormal<D>> {
        let s = &self.settings;
        let (est, tol) = (s.distance, 1e-6 * s.spacing);
        let pos = &self.particles.position;
        let distance = |x: &Vector<D>| wall_terms::wall_distance(wall, x, est, tol);
        let far = |i: usize| near.get(i).is_some_and(|d| d.is_nan());
        let (re, reach) = (self.table.re(), self.wall_reach());
        let bounds = super::wall_cache::block_bounds(pos, far, re, reach, |x| distance(x).0);
        pos.par_iter()
            .zip(bounds)
            .map(|(x, b)| {
                if b.is_nan() {
                    distance(x)
                } else {
                    (b, Vector::<D>::zeros())
                }
            })
            .collect()
    }

    /// Take the correction grid out (to update it for a changed wall and hand it back
    /// through [`Simulation::move_wall`] or [`Simulation::replace_wall`]).
    pub fn take_correction(&mut self) -> Option<Arc<CorrectionGrid<D>>> {
        self.correction.take()
    }

    /// Gravity at the current step: ramped smoothly from zero over the settling steps.
    fn gravity(&self) -> Vector<D> {
        if !self.settings.effects.gravity {
            return Vector::<D>::zeros();
        }
        let g = Vector::<D>::from_column_slice(&self.settings.gravity);
        let ns = self.settings.settle_steps;
        if self.step >= ns {
            g
        } else {
            let t = (self.step + 1) as f64 / ns as f64;
            g * (0.5 - 0.5 * (std::f64::consts::PI * t).cos())
        }
    }

    /// Rebuild the neighbour list when any particle moved more than half the skin; returns
    /// whether it did.
    fn ensure_neighbors(&mut self) -> bool {
        let half = 0.5 * self.skin;
        let stale = self.neighbor_reference.len() != self.particles.len()
            || self
                .particles
                .position
                .par_iter()
                .zip(&self.neighbor_reference)
                .any(|(x, r)| (x - r).norm_squared() > half * half);
        if stale {
            let radius = self.settings.re + self.skin;
            let pos = &self.particles.position;
            let nl = &mut self.neighbors;
            self.timers.time("neighbors", || nl.build(pos, radius));
            self.neighbor_reference.clone_from(&self.particles.position);
        }
        stale
    }

    /// How far from the wall its terms reach [m]: the kernel's `re`, or the wall collision
    /// distance when it is larger.
    pub fn wall_reach(&self) -> f64 {
        let s = &self.settings;
        self.table.re().max(s.wall_collision_distance * s.spacing)
    }

    /// Forget the last wall evaluations (the wall or the particle count changed).
    fn reset_wall_cache(&mut self) {
        let reach = self.wall_reach();
        self.wall_cache
            .reset(self.particles.len(), reach + 2.0 * self.table.re());
    }

    fn update_wall_samples(&mut self) {
        self.update_wall_samples_from(None);
    }

    /// [`Simulation::update_wall_samples`]; `known`, when given, is every particle's signed
    /// distance and normal to the wall at its position ([`fill_wall_samples`]).
    fn update_wall_samples_from(&mut self, known: Option<&[DistanceNormal<D>]>) {
        let known = known.filter(|k| k.len() == self.particles.len());
        // (Every sample is written below: the step-start ones are kept for a retry.)
        self.backup.keep_samples(&mut self.wall_samples);
        if self.wall_cache.len() != self.particles.len() {
            self.reset_wall_cache();
        }
        let s = &self.settings;
        let tol = 1e-6 * s.spacing;
        let (wall, table, corr) = (&self.wall, &self.table, self.correction.as_deref());
        let pos = &self.particles.position;
        let out = &mut self.wall_samples;
        out.resize(pos.len(), WallSample::far());
        let (est, all) = (s.distance, s.correction_terms);
        let cache = &mut self.wall_cache;
        // The wall-weight model (the corrected one falls back to the flat table while it
        // has no grid).
        let kind = s.wall_model;
        let from = self.correction_from.as_ref();
        self.timers.time("wall", || match (kind, corr) {
            (WallModelKind::Corrected, Some(grid)) => {
                let model = Corrected::new(table, grid, all);
                match from {
                    Some((old, tolerance)) => {
                        let distance =
                            |x: &Vector<D>| wall_terms::wall_distance(old, x, est, tol).0;
                        let model = model.made_for(&distance, *tolerance);
                        fill_wall_samples(&model, wall, (est, tol), pos, known, cache, out)
                    }
                    None => fill_wall_samples(&model, wall, (est, tol), pos, known, cache, out),
                }
            }
            (WallModelKind::Flat | WallModelKind::Corrected, _) => {
                fill_wall_samples(&Flat::new(table), wall, (est, tol), pos, known, cache, out)
            }
        });
    }

    /// The pairs within `re` at the current positions (timed with the number density, their
    /// first user before the collision used them).
    fn update_pairs(&mut self) {
        let (nl, pos, re) = (&self.neighbors, &self.particles.position, self.settings.re);
        let pairs = &mut self.pairs;
        self.timers.time("density", || pairs.update(nl, pos, re));
    }

    /// After the collision moved the particles `pair_rows`: the pairs of their rows and of
    /// their candidates' rows (the neighbour list is symmetric) at the new positions; every
    /// other row kept its particle and its candidates in place. All rows when many moved.
    fn update_moved_pairs(&mut self) {
        let n = self.particles.len();
        if self.pair_rows.is_empty() {
            return;
        }
        if 8 * self.pair_rows.len() > n {
            self.update_pairs();
            return;
        }
        let nl = &self.neighbors;
        let marked = &mut self.pair_row_marked;
        marked.resize(n, false);
        let moved = self.pair_rows.len();
        for k in 0..moved {
            let j = self.pair_rows[k] as usize;
            for &i in std::iter::once(&(j as u32)).chain(nl.of(j)) {
                if !std::mem::replace(&mut marked[i as usize], true) {
                    self.pair_rows.push(i);
                }
            }
        }
        let rows = &mut self.pair_rows;
        rows.drain(..moved);
        for &i in rows.iter() {
            marked[i as usize] = false;
        }
        let (pos, re) = (&self.particles.position, self.settings.re);
        let pairs = &mut self.pairs;
        self.timers
            .time("density", || pairs.update_rows(nl, pos, re, rows));
        rows.clear();
    }

    /// Number density `n*_i` with the wall part, and the free-surface flags of the chosen
    /// detection (see [`FreeSurface`]).
    fn update_number_density(&mut self) {
        let l = self.settings.spacing;
        let ws = &self.wall_samples;
        let n0 = self.constants.n0;
        let beta_n0 = self.settings.surface_threshold * n0;
        let method = self.settings.free_surface;
        let p = &mut self.particles;
        let pos = &p.position;
        let pairs = &self.pairs;
        let (nd, surf) = (&mut p.number_density, &mut p.surface);
        self.timers.time("density", || match method {
            FreeSurface::NumberDensity => {
                let model = NumberDensity::new(beta_n0);
                fill_number_density(&model, pairs, pos, ws, nd, surf)
            }
            FreeSurface::Distribution { alpha } => {
                let model = Distribution::new(beta_n0, n0, alpha, l);
                fill_number_density(&model, pairs, pos, ws, nd, surf)
            }
        });
    }

    /// Advance one time step.
    ///
    /// The step runs on a rayon worker thread (in place when called from one), so its
    /// dozen or so parallel loops start on the pool directly: called from another thread,
    /// each loop would hand its work to the pool and block until done, two context
    /// switches per loop.
    pub fn step(&mut self) -> Result<StepStats, StepError>
    where
        F: Send,
    {
        rayon::scope(|_| match self.settings.guard {
            Some(guard) => self.advance_guarded(guard),
            None => self.advance(),
        })
    }

    /// [`Simulation::advance`] under the step guard (`super::guard`): an attempt that
    /// fails is rolled back and retried with half the `dt`, down to `guard.min_dt`.
    fn advance_guarded(&mut self, guard: Guard) -> Result<StepStats, StepError> {
        self.backup.save(&self.particles, &self.wall_speed);
        let (step, time) = (self.step, self.time);
        let mut retries = 0;
        loop {
            let dt = self.settings.dt;
            let limit = guard.max_displacement.min(self.settings.re);
            let cause = match self.advance() {
                Ok(st) if !st.ppe_converged => Cause::Unconverged {
                    iterations: st.ppe_iterations,
                    residual: st.ppe_residual,
                },
                Ok(st) if st.max_speed * dt > limit => Cause::Displacement {
                    distance: st.max_speed * dt,
                    limit,
                },
                Ok(mut st) => {
                    st.retries = retries;
                    self.last.retries = retries;
                    return Ok(st);
                }
                Err(StepError::Diverged { speed, .. }) => Cause::Displacement {
                    distance: speed * dt,
                    limit,
                },
                Err(StepError::Pressure { source, .. }) => Cause::Solver(source.to_string()),
                Err(e) => return Err(e),
            };
            let k = guard::fastest(&self.particles.velocity).unwrap_or(0);
            let speed = self.particles.velocity.get(k).map_or(0.0, |v| v.norm());
            // Back to the step's start (the neighbour list and the wall cache check their
            // own validity against the positions).
            self.backup.restore_samples(&mut self.wall_samples);
            let b = &self.backup;
            self.particles.clone_from(&b.particles);
            self.wall_speed.clone_from(&b.wall_speed);
            (self.step, self.time) = (step, time);
            let half = 0.5 * dt;
            if half < guard.min_dt {
                self.settings.dt = dt;
                return Err(StepError::Guard {
                    step: step + 1,
                    cause,
                    culprit: Culprit {
                        id: self.particles.id.get(k).copied().unwrap_or(0),
                        position: self
                            .particles
                            .position
                            .get(k)
                            .map_or(Vec::new(), |x| x.iter().copied().collect()),
                        speed,
                    },
                    retries,
                    dt,
                });
            }
            self.settings.dt = half;
            retries += 1;
        }
    }

    /// [`Simulation::step`] on the current thread.
    fn advance(&mut self) -> Result<StepStats, StepError> {
        let dt = self.settings.dt;
        let g = self.gravity();
        self.ensure_neighbors();
        self.predict(g);
        self.ensure_neighbors();
        self.update_pairs();
        if self.settings.effects.collision {
            self.collide();
            if self.ensure_neighbors() {
                self.update_pairs();
            } else {
                self.update_moved_pairs();
            }
        }
        self.update_wall_samples();
        let reinserted = self.reinsert();
        if reinserted > 0 {
            self.ensure_neighbors();
            self.update_wall_samples();
            self.update_pairs();
        }
        self.update_number_density();
        let info = self.solve_pressure(g)?;
        self.correct(g);
        self.wall_speed.clear();
        self.step += 1;
        self.time += dt;
        let max_speed = self.particles.velocity.par_iter().map(|v| v.norm()).reduce(
            || 0.0,
            |a, b| {
                if a.is_nan() || b.is_nan() {
                    f64::NAN
                } else {
                    a.max(b)
                }
            },
        );
        // A particle that crosses more than `re` in one step has left every neighbourhood
        // the step assumed: the state is no longer a solution, whatever its numbers.
        if !max_speed.is_finite() || max_speed * dt > self.settings.re {
            return Err(StepError::Diverged {
                step: self.step,
                speed: max_speed,
                limit: self.settings.re / dt,
            });
        }
        // The next step's time step, known at the boundary (wall schedules use it): the
        // case's, or less under a Courant limit, and growing back after a guard's retry.
        if let Some(cfl) = self.settings.cfl {
            let limit = guard::courant_limit(cfl, self.settings.spacing, max_speed);
            self.settings.dt = self.dt_max.min(limit);
        }
        if let Some(g) = &self.settings.guard {
            let grown = guard::grown(g, dt, self.dt_max, self.settings.spacing, max_speed);
            self.settings.dt = match self.settings.cfl {
                Some(_) => self.settings.dt.min(grown),
                None => grown,
            };
        }
        self.last = StepStats {
            step: self.step,
            time: self.time,
            ppe_iterations: info.0,
            ppe_residual: info.1,
            ppe_converged: info.2,
            ppe_unknowns: self.rhs.len(),
            dt,
            max_speed,
            surface_particles: self.particles.surface.iter().filter(|&&s| s).count(),
            retries: 0,
            reinserted,
        };
        Ok(self.last)
    }

    /// Particles behind the wall at the predicted positions (seeded there, or overtaken
    /// by the wall) are moved back along the wall's normal to [`REINSERT_DISTANCE`] `l` in
    /// front of it, and lose their velocity into the wall (relative to a moving wall):
    /// behind the wall a particle would take the flat table's value on the wall and a
    /// pressure that throws it and its neighbours about (docs/method.md "Particles behind
    /// the wall"). No particle is lost. Returns how many were moved.
    fn reinsert(&mut self) -> usize {
        let target = REINSERT_DISTANCE * self.settings.spacing;
        let (ws, speed) = (&self.wall_samples, &self.wall_speed);
        let p = &mut self.particles;
        p.position
            .par_iter_mut()
            .zip(p.velocity.par_iter_mut())
            .enumerate()
            .map(|(i, (x, v))| {
                let mut moved = 0;
                // Out of every surface of a corner the particle is behind.
                for (k, (d, &n, _)) in ws[i].surfaces().enumerate() {
                    if !(d < 0.0 && d.is_finite()) {
                        continue;
                    }
                    *x += n * (target - d);
                    let u = if k == 0 { wall_speed_of(speed, i) } else { 0.0 };
                    let into = v.dot(&n) - u;
                    if into < 0.0 {
                        *v -= n * into;
                    }
                    moved = 1;
                }
                moved
            })
            .sum()
    }

    /// Explicit part: viscosity (at `x^k`) and gravity, then `x* = x + dt v*`.
    fn predict(&mut self, g: Vector<D>) {
        let s = &self.settings;
        let dt = s.dt;
        if s.effects.viscosity {
            let model = Laplacian::new(s, self.constants);
            let (pos, vel) = (&self.particles.position, &self.particles.velocity);
            let (nl, ws) = (&self.neighbors, &self.wall_samples);
            let speed = &self.wall_speed;
            let acc = &mut self.scratch;
            self.timers.time("viscosity", || {
                fill_viscosity(&model, nl, pos, vel, ws, speed, acc)
            });
            let acc = &self.scratch;
            self.particles
                .velocity
                .par_iter_mut()
                .zip(acc)
                .for_each(|(v, a)| *v += a * dt);
        }
        let p = &mut self.particles;
        self.timers.time("advect", || {
            p.velocity
                .par_iter_mut()
                .zip(p.position.par_iter_mut())
                .for_each(|(v, x)| {
                    *v += g * dt;
                    *x += *v * dt;
                });
        });
    }

    /// Collision model (after Zhang et al. 2017 / MPS-Basic, see [`Pairwise`]):
    /// approaching particle pairs closer than `collision_distance l` exchange normal
    /// momentum with restitution `e`; particles closer than `wall_collision_distance l` to
    /// the wall and moving into it have their normal velocity reflected with restitution
    /// `e`.
    fn collide(&mut self) {
        let s = &self.settings;
        let (dt, l) = (s.dt, s.spacing);
        let model = Pairwise::new(s);
        let wcd = CollisionModel::<D>::wall_reach(&model);
        let (wall, est) = (&self.wall, s.distance);
        let tol = 1e-6 * l;
        let (pos, vel) = (&self.particles.position, &self.particles.velocity);
        let pairs = &self.pairs;
        let speed = &self.wall_speed;
        let dv = &mut self.scratch;
        if self.wall_cache.len() != pos.len() {
            let reach = self.table.re().max(wcd);
            self.wall_cache
                .reset(pos.len(), reach + 2.0 * self.table.re());
        }
        let cache = &mut self.wall_cache;
        self.timers.time("collision", || {
            fill_collision(&model, wall, est, tol, pairs, pos, vel, speed, cache, dv)
        });
        let dv = &self.scratch;
        // The particles it moves (`dv = 0` leaves `x` as it is).
        self.pair_rows.clear();
        self.pair_rows
            .extend((0..dv.len() as u32).filter(|&i| dv[i as usize] != Vector::<D>::zeros()));
        let p = &mut self.particles;
        p.velocity
            .par_iter_mut()
            .zip(p.position.par_iter_mut())
            .zip(dv)
            .for_each(|((v, x), d)| {
                *v += d;
                *x += d * dt;
            });
    }

    /// Assemble and solve the pressure Poisson equation; returns (iterations, residual,
    /// converged).
    fn solve_pressure(&mut self, g: Vector<D>) -> Result<(usize, f64, bool), StepError> {
        let s = &self.settings;
        let (rho, dt, l) = (s.density, s.dt, s.spacing);
        let LatticeConstants { n0, lambda } = self.constants;
        let a = 2.0 * D as f64 / (lambda * n0);
        let relax = s.source_relaxation;
        let comp = if s.effects.compressibility {
            1.0 / (dt * s.sound_speed).powi(2)
        } else {
            0.0
        };
        let n = self.particles.len();
        // Row numbering of the unknowns (particles that are not free surface).
        let mut rows = 0;
        self.particle_of_row.clear();
        for i in 0..n {
            if self.particles.surface[i] {
                self.row_of[i] = NO_ROW;
            } else {
                self.row_of[i] = rows;
                self.particle_of_row.push(i as u32);
                rows += 1;
            }
        }
        let nd = &self.particles.number_density;
        let (pairs, ws, row_of) = (&self.pairs, &self.wall_samples, &self.row_of);
        let particle_of_row = &self.particle_of_row;
        let wall_lap = s.wall_laplacian;
        let (matrix, rhs, unknowns) = (&mut self.matrix, &mut self.rhs, &mut self.unknowns);
        let pressure = &self.particles.pressure;
        self.timers.time("ppe_assemble", || {
            assemble_matrix(matrix, pairs, row_of, particle_of_row, a, comp);
            rhs.clear();
            unknowns.clear();
            for i in 0..n {
                let ri = row_of[i];
                if ri == NO_ROW {
                    continue;
                }
                let wsi = &ws[i];
                let lap_w = match wall_lap {
                    WallLaplacian::None => 0.0,
                    WallLaplacian::Paper => wsi
                        .surfaces()
                        .filter(|&(d, _, _)| d < l)
                        .map(|(d, _, _)| 2.0 * rho * (l - d) * d / (lambda * dt * dt))
                        .sum(),
                    WallLaplacian::Mirror => {
                        if wsi.near() {
                            wsi.surfaces()
                                .map(|(_, n, v)| a * rho * g.dot(n) * v.first_moment)
                                .sum()
                        } else {
                            0.0
                        }
                    }
                };
                rhs.push(relax * rho / (dt * dt) * (nd[i] - n0) / n0 + lap_w);
                unknowns.push(pressure[i]);
            }
        });
        let params = self.settings.ppe;
        let (matrix, rhs, unknowns, solver) = (
            &self.matrix,
            &self.rhs,
            &mut self.unknowns,
            &mut self.solver,
        );
        let result = self
            .timers
            .time("ppe_solve", || solver.solve(matrix, rhs, unknowns, &params));
        let info = match result {
            Ok(info) => (info.iterations, info.residual, info.converged),
            Err(SolveError::NotConverged {
                iterations,
                residual,
            }) => (iterations, residual, false),
            Err(e) => {
                return Err(StepError::Pressure {
                    step: self.step,
                    source: e,
                })
            }
        };
        let clamp = self.settings.clamp_negative_pressure;
        let (row_of, unknowns) = (&self.row_of, &self.unknowns);
        self.particles
            .pressure
            .par_iter_mut()
            .enumerate()
            .for_each(|(i, p)| {
                let r = row_of[i];
                *p = if r == NO_ROW {
                    0.0
                } else if clamp {
                    unknowns[r].max(0.0)
                } else {
                    unknowns[r]
                };
            });
        Ok(info)
    }

    /// Pressure gradient with the minimum pressure `phat_i` and the wall part, then the
    /// correction `v += dt a`, `x += dt^2 a`.
    fn correct(&mut self, g: Vector<D>) {
        let s = &self.settings;
        let dt = s.dt;
        let gradient = Gradient::new(
            s,
            self.constants.n0,
            g,
            &self.particles.position,
            &self.particles.pressure,
            &self.pairs,
            &self.wall_samples,
        );
        let acc = &mut self.scratch;
        self.timers.time("gradient", || {
            acc.par_iter_mut()
                .enumerate()
                .for_each(|(i, out)| *out = gradient.at(i));
        });
        let acc = &self.scratch;
        let damp = if self.step < s.settle_steps {
            1.0 - s.settle_damping
        } else {
            1.0
        };
        let p = &mut self.particles;
        self.timers.time("advect", || {
            p.velocity
                .par_iter_mut()
                .zip(p.position.par_iter_mut())
                .zip(acc)
                .for_each(|((v, x), a)| {
                    *v += a * dt;
                    *x += a * (dt * dt);
                    *v *= damp;
                });
        });
    }

    /// Particles outside the wall (`f < 0`).
    pub fn escaped(&self) -> usize {
        self.particles
            .position
            .par_iter()
            .filter(|x| self.wall.value(x) < 0.0)
            .count()
    }

    /// Particles with a non-finite position, velocity or pressure.
    pub fn non_finite(&self) -> usize {
        let p = &self.particles;
        (0..p.len())
            .into_par_iter()
            .filter(|&i| {
                !(p.position[i].iter().all(|v| v.is_finite())
                    && p.velocity[i].iter().all(|v| v.is_finite())
                    && p.pressure[i].is_finite()
                    && p.number_density[i].is_finite())
            })
            .count()
    }
}

/// The pressure-gradient acceleration of one particle (the correction's, see
/// [`Simulation::pressure_acceleration`]): the fluid part with the minimum pressure
/// `phat_i`, the mirror wall part and the wall push.
struct Gradient<'a, const D: usize> {
    rho: f64,
    dt: f64,
    l: f64,
    re: f64,
    coef: f64,
    mirror: bool,
    /// No NaN and no `-0` among the pressures (see [`min_within`]).
    plain: bool,
    g: Vector<D>,
    pos: &'a [Vector<D>],
    pres: &'a [f64],
    pairs: &'a NearPairs,
    ws: &'a [WallSample<D>],
}

impl<'a, const D: usize> Gradient<'a, D> {
    fn new(
        s: &Settings<D>,
        n0: f64,
        g: Vector<D>,
        pos: &'a [Vector<D>],
        pres: &'a [f64],
        pairs: &'a NearPairs,
        ws: &'a [WallSample<D>],
    ) -> Self {
        // Without NaN and `-0` the minimum is the same whatever the order (see
        // `min_within`); with them `f64::min` in the neighbours' order, as always.
        let plain = pres.chunks(256).all(|c| {
            c.iter().fold(true, |ok, p| {
                ok & !(p.is_nan() || (*p == 0.0 && p.is_sign_negative()))
            })
        });
        Self {
            rho: s.density,
            dt: s.dt,
            l: s.spacing,
            re: s.re,
            coef: D as f64 / (s.density * n0),
            mirror: s.wall_gradient == WallGradient::Mirror,
            plain,
            g,
            pos,
            pres,
            pairs,
            ws,
        }
    }

    /// One pass per particle: its minimum pressure `phat_i` over the neighbours within
    /// `re`, then its gradient (the squared distances are the pair list's, computed at the
    /// same positions).
    #[inline]
    fn at(&self, i: usize) -> Vector<D> {
        let (pos, pres, re) = (self.pos, self.pres, self.re);
        let (rho, dt, l, coef, g) = (self.rho, self.dt, self.l, self.coef, self.g);
        let xi = pos[i];
        let (near, weights, dist2) = self.pairs.with_dist2(i);
        let ph = if self.plain {
            min_within(pres[i], near, dist2, re * re, pres)
        } else {
            let mut ph = pres[i];
            for (&j, &r2) in near.iter().zip(dist2) {
                if r2 < re * re {
                    ph = ph.min(pres[j as usize]);
                }
            }
            ph
        };
        let mut sum = Vector::<D>::zeros();
        for ((&j, &w), &r2) in near.iter().zip(weights).zip(dist2) {
            if r2 < re * re {
                let j = j as usize;
                sum += (pos[j] - xi) * ((pres[j] - ph) * w / r2);
            }
        }
        let mut a = -sum * coef;
        let wsi = &self.ws[i];
        if wsi.near() {
            // Every surface of a corner along its own normal (docs/method.md "Corners").
            for (d, &nrm, v) in wsi.surfaces() {
                if self.mirror {
                    let gn = g.dot(&nrm);
                    let tg = nrm * (v.t_nn * gn) + (g - nrm * gn) * v.t_tt;
                    a -= (nrm * ((pres[i] - ph) * v.gradient) + tg * rho) * coef;
                }
                if d < l {
                    a += nrm * ((l - d) / (dt * dt));
                }
            }
        }
        a
    }
}

/// The wall's normal velocity at particle `i` during this step.
#[inline]
fn wall_speed_of(speed: &[f64], i: usize) -> f64 {
    speed.get(i).copied().unwrap_or(0.0)
}

/// A signed wall distance and the unit normal there (zero: none, or the distance is a
/// lower bound, [`Simulation::wall_distances_changed`]).
pub type DistanceNormal<const D: usize> = (f64, Vector<D>);

/// The wall samples of the particles at `pos` with the wall-weight model `model`;
/// `known[i]`, when given, is particle `i`'s signed distance and normal to `wall` (a zero
/// normal: a lower bound of the distance, or no normal there), taken instead of
/// evaluating the wall: the same samples.
fn fill_wall_samples<const D: usize, F: ImplicitField<D>, M: WallWeightModel<D>>(
    model: &M,
    wall: &F,
    (est, tol): (DistanceEstimate, f64),
    pos: &[Vector<D>],
    known: Option<&[DistanceNormal<D>]>,
    cache: &mut WallCache<D>,
    out: &mut [WallSample<D>],
) {
    let reach = model.reach();
    out.par_iter_mut()
        .zip(pos)
        .zip(cache.par_entries())
        .enumerate()
        .for_each(|(i, ((o, x), mut c))| {
            // Certainly at least `re` away: `sample` would return `far` too.
            if c.certainly_beyond(x, reach) {
                *o = WallSample::far();
                return;
            }
            let (sd, normal) = match known.map(|k| k[i]) {
                // Beyond the reach (or a bound beyond it): `far`, as `certainly_beyond` finds
                // once the distance is recorded.
                Some((d, _)) if d > reach => {
                    c.record(x, d);
                    *o = WallSample::far();
                    return;
                }
                Some((d, n)) if n != Vector::<D>::zeros() => (d, n),
                _ => wall_terms::wall_distance(wall, x, est, tol),
            };
            c.record(x, sd);
            *o = model.sample(x, sd, normal);
            if o.near() {
                if let Some(extra) = wall_terms::corner_extras(wall, x, reach, &normal) {
                    *o = model.corner(*o, extra.as_slice());
                }
            }
        })
}

/// Number densities `n*_i` (the pair weights plus the wall part) and the free-surface
/// flags of the detection `model`.
fn fill_number_density<const D: usize, S: FreeSurfaceModel<D>>(
    model: &S,
    pairs: &NearPairs,
    pos: &[Vector<D>],
    ws: &[WallSample<D>],
    nd: &mut [f64],
    surf: &mut [bool],
) {
    nd.par_iter_mut()
        .zip(surf.par_iter_mut())
        .enumerate()
        .for_each(|(i, (n, s))| {
            let mut sum = ws[i].density();
            let (js, wj) = pairs.of(i);
            // Terms beyond `re` are +0 and the order is the candidates' order, so
            // this is the sum over all candidates.
            for &w in wj {
                sum += w;
            }
            *n = sum;
            *s = model.is_surface(i, sum, pos, js, wj, &ws[i]);
        });
}

/// The viscous accelerations of the viscosity `model` into `acc`.
fn fill_viscosity<const D: usize, V: ViscosityModel<D>>(
    model: &V,
    nl: &NeighborList,
    pos: &[Vector<D>],
    vel: &[Vector<D>],
    ws: &[WallSample<D>],
    speed: &[f64],
    acc: &mut [Vector<D>],
) {
    acc.par_iter_mut().enumerate().for_each(|(i, a)| {
        *a = model.acceleration(i, pos, vel, nl.of(i), &ws[i], wall_speed_of(speed, i));
    });
}

/// The velocity changes of the collision `model` into `dv`; the wall distance is
/// evaluated (and recorded in `cache`) only for particles that may be within its reach.
#[allow(clippy::too_many_arguments)]
fn fill_collision<const D: usize, F: ImplicitField<D>, C: CollisionModel<D>>(
    model: &C,
    wall: &F,
    est: DistanceEstimate,
    tol: f64,
    pairs: &NearPairs,
    pos: &[Vector<D>],
    vel: &[Vector<D>],
    speed: &[f64],
    cache: &mut WallCache<D>,
    dv: &mut [Vector<D>],
) {
    let wcd = model.wall_reach();
    dv.par_iter_mut()
        .zip(cache.par_entries())
        .enumerate()
        .for_each(|(i, (out, mut c))| {
            let (xi, vi) = (pos[i], vel[i]);
            let (near, _, dist2) = pairs.with_dist2(i);
            let mut d = model.particle_part(i, pos, vel, near, dist2);
            let vn = vi + d;
            // Certainly at least `wcd` away: no wall collision.
            if !c.certainly_beyond(&xi, wcd) {
                let (sd, n) = wall_terms::wall_distance(wall, &xi, est, tol);
                c.record(&xi, sd);
                d = model.wall_part(d, vn, sd, n, wall_speed_of(speed, i));
                // The other surfaces of a corner (docs/method.md "Corners"), at rest.
                if sd < wcd {
                    if let Some(extra) = wall_terms::corner_extras(wall, &xi, wcd, &n) {
                        for &(de, ne) in extra.as_slice() {
                            d = model.wall_part(d, vi + d, de, ne, 0.0);
                        }
                    }
                }
            }
            *out = d;
        });
}

/// `min(p0, p_j)` over the neighbours `j` with `r2_j < re2`, for pressures `p` without
/// NaN and `-0`: then any two values are ordered or equal bit for bit, so the minimum
/// does not depend on the order of the comparisons, and four independent running minima
/// (instead of one dependent chain of `f64::min`) give the same bits.
#[inline]
fn min_within(p0: f64, near: &[u32], dist2: &[f64], re2: f64, p: &[f64]) -> f64 {
    #[inline(always)]
    fn lower(a: f64, b: f64) -> f64 {
        if b < a {
            b
        } else {
            a
        }
    }
    // Pairs beyond `re` contribute `+inf`, which never lowers a minimum.
    let value = |j: u32, r2: f64| {
        if r2 < re2 {
            p[j as usize]
        } else {
            f64::INFINITY
        }
    };
    let mut m = [p0, f64::INFINITY, f64::INFINITY, f64::INFINITY];
    let mut nc = near.chunks_exact(4);
    let mut dc = dist2.chunks_exact(4);
    for (j, r2) in (&mut nc).zip(&mut dc) {
        for k in 0..4 {
            m[k] = lower(m[k], value(j[k], r2[k]));
        }
    }
    for (&j, &r2) in nc.remainder().iter().zip(dc.remainder()) {
        m[0] = lower(m[0], value(j, r2));
    }
    lower(lower(m[0], m[1]), lower(m[2], m[3]))
}

/// The PPE matrix rows in parallel: row `r` (particle `i`) holds `-a w_ij` for the
/// neighbours `j` within `re` that are unknowns and the diagonal `comp + sum_j a w_ij` over
/// all neighbours within `re`, in ascending column order (the neighbour rows are sorted and
/// the row numbering is monotone, so the diagonal is inserted in place without a sort).
fn assemble_matrix(
    matrix: &mut CsrMatrix,
    pairs: &NearPairs,
    row_of: &[usize],
    particle_of_row: &[u32],
    a: f64,
    comp: f64,
) {
    let rows = particle_of_row.len();
    matrix.n = rows;
    matrix.row_ptr.clear();
    matrix.row_ptr.resize(rows + 1, 0);
    matrix.row_ptr[1..]
        .par_iter_mut()
        .zip(particle_of_row)
        .for_each(|(c, &i)| {
            let (near, weights) = pairs.of(i as usize);
            let mut k = 1;
            for (&j, &w) in near.iter().zip(weights) {
                if w > 0.0 && row_of[j as usize] != NO_ROW {
                    k += 1;
                }
            }
            *c = k;
        });
    for r in 0..rows {
        matrix.row_ptr[r + 1] += matrix.row_ptr[r];
    }
    let nnz = matrix.row_ptr[rows];
    matrix.col.resize(nnz, 0);
    matrix.val.resize(nnz, 0.0);
    let col_rows = split_rows(&mut matrix.col, &matrix.row_ptr);
    let val_rows = split_rows(&mut matrix.val, &matrix.row_ptr);
    col_rows
        .into_par_iter()
        .zip(val_rows)
        .zip(particle_of_row)
        .for_each(|((cols, vals), &i)| {
            let i = i as usize;
            let ri = row_of[i];
            let (near, weights) = pairs.of(i);
            let mut diag = comp;
            let mut k = 0;
            let mut dpos = usize::MAX;
            for (&j, &w) in near.iter().zip(weights) {
                if w > 0.0 {
                    diag += a * w;
                    let rj = row_of[j as usize];
                    if rj != NO_ROW {
                        if dpos == usize::MAX && rj > ri {
                            dpos = k;
                            k += 1;
                        }
                        cols[k] = rj;
                        vals[k] = -a * w;
                        k += 1;
                    }
                }
            }
            if dpos == usize::MAX {
                dpos = k;
            }
            cols[dpos] = ri;
            vals[dpos] = diag;
        });
}

impl<const D: usize> Simulation<D, crate::geometry::Wall<D>> {
    /// The state at this step boundary: what [`Simulation::restore`] continues from bit for
    /// bit. Cheap: the `C_m` grid is shared, not copied.
    pub fn state(&self) -> SimState<D> {
        SimState {
            step: self.step,
            time: self.time,
            dt: self.settings.dt,
            particles: self.particles.clone(),
            wall_samples: self.wall_samples.clone(),
            params: self
                .wall
                .params()
                .iter()
                .map(|(d, v)| (d.name.clone(), v))
                .collect(),
            correction: self.correction.clone(),
            correction_from: self.correction_from.as_ref().map(|(w, tol)| {
                let params = w
                    .params()
                    .iter()
                    .map(|(d, v)| (d.name.clone(), v))
                    .collect();
                (params, *tol)
            }),
            refresh: Default::default(),
            ppe_auto: self.solver.auto_choice(),
        }
    }

    /// Continue from a saved `state` with `settings` and `wall` of the same case: the wall
    /// takes the state's parameters, the workspace (neighbour lists, pair list, PPE matrix,
    /// scratch) is rebuilt, and the state's wall samples are kept (the next step's
    /// viscosity uses those of the last step's predicted positions). The steps that follow
    /// give the same bits as the run the state was saved from.
    pub fn restore(
        settings: Settings<D>,
        mut wall: crate::geometry::Wall<D>,
        state: SimState<D>,
    ) -> Result<Self, StateError> {
        let n = state.particles.len();
        let p = &state.particles;
        let lens = [
            p.velocity.len(),
            p.pressure.len(),
            p.number_density.len(),
            p.surface.len(),
            p.id.len(),
            state.wall_samples.len(),
        ];
        if lens.iter().any(|&k| k != n) {
            return Err(StateError::Inconsistent(format!(
                "{n} particles but field lengths {lens:?}"
            )));
        }
        for (name, v) in &state.params {
            wall.set_param(name, *v)
                .map_err(|e| StateError::Inconsistent(format!("wall parameter: {e}")))?;
        }
        if settings.wall_model == WallModelKind::Corrected && state.correction.is_none() {
            return Err(StateError::Inconsistent(
                "the corrected wall model needs the state's C_m grid".into(),
            ));
        }
        if !(state.dt.is_finite() && state.dt > 0.0) {
            return Err(StateError::Inconsistent(format!("dt = {}", state.dt)));
        }
        let from = match state.correction_from {
            Some((params, tol)) => {
                let mut w = wall.clone();
                for (name, v) in &params {
                    w.set_param(name, *v).map_err(|e| {
                        StateError::Inconsistent(format!("the C_m grid's wall parameter: {e}"))
                    })?;
                }
                Some((w, tol))
            }
            None => None,
        };
        let mut sim = Self::with_workspace(settings, wall, state.correction, state.particles);
        sim.correction_from = from;
        sim.solver.set_auto_choice(state.ppe_auto);
        sim.wall_samples = state.wall_samples;
        sim.step = state.step;
        sim.time = state.time;
        sim.settings.dt = state.dt;
        sim.last = StepStats {
            step: state.step,
            time: state.time,
            dt: state.dt,
            ..Default::default()
        };
        sim.ensure_neighbors();
        Ok(sim)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Scene;

    /// The pairs after the collision moved a few particles (only the rows near them
    /// recomputed) are those of a full recomputation at the new positions, bit for bit.
    #[test]
    fn pairs_after_a_collision_are_those_of_the_new_positions() {
        let text = r#"
dimension = 2
effects = ["collision"]
[physics]
density = 1000.0
viscosity = 1e-6
[fluid]
regions = [{ type = "box", center = [0.0, 0.0], half_extents = [0.2, 0.2] }]
[numerics]
spacing = 0.01
re = 3.1
dt = 0.001
steps = 1
[wall]
model = "flat"
[wall.shape]
type = "sphere"
center = [0.0, 0.0]
radius = 100.0
"#;
        let setup = Scene::parse(text, "pairs", "pairs", &[])
            .unwrap()
            .build::<2>()
            .unwrap();
        let mut sim = Simulation::new(setup.settings, setup.wall, None, setup.particles);
        let n = sim.particles.len();
        // Three pairs of particles far apart, each pair closer than the collision distance
        // and approaching.
        for (k, &i) in [n / 5, n / 2, 4 * n / 5].iter().enumerate() {
            let xi = sim.particles.position[i];
            let j = (0..n)
                .filter(|&j| j != i)
                .min_by(|&a, &b| {
                    let da = (sim.particles.position[a] - xi).norm();
                    let db = (sim.particles.position[b] - xi).norm();
                    da.total_cmp(&db)
                })
                .unwrap();
            let xj = sim.particles.position[j];
            sim.particles.position[j] = xi + (xj - xi) * 0.3;
            sim.particles.velocity[i] = (xj - xi) * (10.0 + k as f64);
        }
        sim.ensure_neighbors();
        sim.update_pairs();
        sim.collide();
        let moved = sim.pair_rows.len();
        assert!(
            moved >= 6 && 8 * moved <= n,
            "{moved} of {n} particles moved"
        );
        assert!(!sim.ensure_neighbors(), "the list was rebuilt");
        sim.update_moved_pairs();
        let partial = sim.pairs.clone();
        sim.update_pairs();
        for i in 0..n {
            let (a, b) = (partial.with_dist2(i), sim.pairs.with_dist2(i));
            assert_eq!(a.0, b.0, "row {i}");
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(a.1), bits(b.1), "weights of row {i}");
            assert_eq!(bits(a.2), bits(b.2), "distances of row {i}");
        }
        assert!(sim.pair_row_marked.iter().all(|&m| !m));
    }
}
