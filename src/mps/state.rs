//! A simulation's state apart from its workspace: what a checkpoint, an FMU's
//! `fmi3GetFMUState` and a replayable run save. [`SimState`] holds the particles (with
//! their stable ids), the step, time and current `dt`, the wall parameters, the `C_m`
//! grid, and the wall samples the next step's viscosity reads (the step computes them at
//! the predicted positions `x*` and uses them once more at the start of the next step).
//! Everything else (neighbour lists, pair list, PPE matrix, scratch, timers) is workspace,
//! rebuilt by [`crate::mps::Simulation::restore`]; restoring and stepping gives the same
//! bits as never having saved.
//!
//! [`SimState::to_bytes`] / [`SimState::from_bytes`] serialise a state with `postcard`
//! (every `f64` as its 8 bytes, so NaN and infinities survive too).

use super::wall_terms::{Extra, WallSample};
use super::Particles;
use crate::boundary::corrected::GridParts;
use crate::boundary::dummy::DummyParticles;
use crate::boundary::{CorrectionGrid, FlatWallValues};
use crate::geometry::{Vector, MAX_SURFACES};
use crate::linsolve::AutoChoice;
use crate::wall_driver::{PendingRefresh, RefreshState};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// The state of a simulation at a step boundary.
#[derive(Clone, Debug)]
pub struct SimState<const D: usize> {
    pub step: usize,
    pub time: f64,
    /// The next step's time step (differs from the case's under a CFL limit).
    pub dt: f64,
    pub particles: Particles<D>,
    pub wall_samples: Vec<WallSample<D>>,
    /// The wall parameters by name.
    pub params: Vec<(String, f64)>,
    /// The corrected model's `C_m` grid (shared with the simulation, not copied).
    pub correction: Option<Arc<CorrectionGrid<D>>>,
    /// The wall parameters `correction` was made for and the tolerance, while the wall has
    /// moved on from them (the grid is read as that wall's,
    /// `Simulation::set_correction_from`).
    pub correction_from: Option<(Vec<(String, f64)>, f64)>,
    /// The wall driver's refresh of `C_m` off the stepping thread: the last exact grid
    /// and the refresh under way (filled by the runner; see `src/wall_driver/refresh.rs`).
    pub refresh: RefreshState<D>,
    /// The PPE's [`crate::linsolve::Preconditioner::Auto`] choice.
    pub ppe_auto: AutoChoice,
}

#[derive(Debug, thiserror::Error)]
pub enum StateError {
    #[error("saved state: {0}")]
    Inconsistent(String),
    #[error("saved state: cannot decode: {0}")]
    Decode(String),
}

/// Format version of [`SimState::to_bytes`].
const FORMAT: u32 = 5;

/// The serialised form: every vector flattened.
#[derive(Serialize, Deserialize)]
struct Flat {
    format: u32,
    dimension: usize,
    step: usize,
    time: f64,
    dt: f64,
    position: Vec<f64>,
    velocity: Vec<f64>,
    pressure: Vec<f64>,
    number_density: Vec<f64>,
    surface: Vec<bool>,
    id: Vec<u32>,
    /// Per particle: [`stride`] numbers.
    wall_samples: Vec<f64>,
    params: Vec<(String, f64)>,
    correction: Option<GridParts>,
    correction_from: Option<(Vec<(String, f64)>, f64)>,
    /// The last exact grid when it differs from `correction`.
    exact: Option<GridParts>,
    /// The refresh under way.
    refresh_job: Option<FlatRefresh>,
    /// The exact grid's dummies (on the wall, behind it; flattened) and the wall
    /// parameters they were placed for.
    dummies: Option<(Vec<f64>, Vec<f64>)>,
    dummy_params: Vec<(String, f64)>,
    /// [`AutoChoice`]: deflate, deflated solves since the last Jacobi one.
    ppe_auto: (bool, u32),
}

/// A [`PendingRefresh`] flattened.
#[derive(Serialize, Deserialize)]
struct FlatRefresh {
    params: Vec<(String, f64)>,
    started: usize,
}

/// Numbers per wall sample: distance, normal, correction and the five sums, then each
/// further surface's distance, normal and five sums.
fn stride<const D: usize>() -> usize {
    D + 7 + (MAX_SURFACES - 1) * (D + 6)
}

/// The five wall sums from `c[0..5]`.
fn values_at(c: &[f64]) -> FlatWallValues {
    FlatWallValues {
        density: c[0],
        first_moment: c[1],
        gradient: c[2],
        t_nn: c[3],
        t_tt: c[4],
    }
}

fn flatten<const D: usize>(v: &[Vector<D>]) -> Vec<f64> {
    v.iter().flat_map(|x| x.iter().copied()).collect()
}

fn unflatten<const D: usize>(v: &[f64], what: &str) -> Result<Vec<Vector<D>>, StateError> {
    if v.len() % D != 0 {
        return Err(StateError::Inconsistent(format!(
            "{what}: {} numbers are not whole {D}-vectors",
            v.len()
        )));
    }
    Ok(v.chunks_exact(D)
        .map(|c| Vector::<D>::from_fn(|k, _| c[k]))
        .collect())
}

impl<const D: usize> SimState<D> {
    /// The identity of the state's `C_m` grid ([`CorrectionGrid::fingerprint`]).
    pub fn grid_identity(&self) -> Option<u64> {
        self.correction.as_ref().map(|g| g.fingerprint())
    }

    /// The state as bytes (`postcard`).
    pub fn to_bytes(&self) -> Vec<u8> {
        let p = &self.particles;
        let mut ws = Vec::with_capacity(stride::<D>() * self.wall_samples.len());
        let values = |ws: &mut Vec<f64>, v: &FlatWallValues| {
            ws.extend([v.density, v.first_moment, v.gradient, v.t_nn, v.t_tt])
        };
        for s in &self.wall_samples {
            ws.push(s.distance);
            ws.extend(s.normal.iter().copied());
            ws.push(s.correction);
            values(&mut ws, &s.values);
            for e in &s.extra {
                ws.push(e.distance);
                ws.extend(e.normal.iter().copied());
                values(&mut ws, &e.values);
            }
        }
        let flat = Flat {
            format: FORMAT,
            dimension: D,
            step: self.step,
            time: self.time,
            dt: self.dt,
            position: flatten(&p.position),
            velocity: flatten(&p.velocity),
            pressure: p.pressure.clone(),
            number_density: p.number_density.clone(),
            surface: p.surface.clone(),
            id: p.id.clone(),
            wall_samples: ws,
            params: self.params.clone(),
            correction: self.correction.as_ref().map(|g| g.to_parts()),
            correction_from: self.correction_from.clone(),
            exact: match (&self.refresh.exact, &self.correction) {
                (Some(e), Some(g)) if Arc::ptr_eq(e, g) => None,
                (e, _) => e.as_ref().map(|g| g.to_parts()),
            },
            dummies: self
                .refresh
                .dummies
                .as_ref()
                .map(|d| (flatten(&d.surface), flatten(&d.volume))),
            dummy_params: self.refresh.dummy_params.clone(),
            ppe_auto: (self.ppe_auto.deflate, self.ppe_auto.since_probe),
            refresh_job: self.refresh.job.as_ref().map(|j| FlatRefresh {
                params: j.params.clone(),
                started: j.started,
            }),
        };
        postcard::to_allocvec(&flat).expect("a state always serialises")
    }

    /// A state from [`SimState::to_bytes`], checked for its dimension and consistency.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, StateError> {
        let f: Flat = postcard::from_bytes(bytes).map_err(|e| StateError::Decode(e.to_string()))?;
        if f.format != FORMAT {
            return Err(StateError::Decode(format!(
                "format {} (this build reads {FORMAT})",
                f.format
            )));
        }
        if f.dimension != D {
            return Err(StateError::Inconsistent(format!(
                "a {}D state cannot restore a {D}D simulation",
                f.dimension
            )));
        }
        let stride = stride::<D>();
        if f.wall_samples.len() % stride != 0 {
            return Err(StateError::Inconsistent(
                "wall samples are not whole".into(),
            ));
        }
        let wall_samples = f
            .wall_samples
            .chunks_exact(stride)
            .map(|c| {
                let mut extra = [Extra::none(); MAX_SURFACES - 1];
                for (k, e) in extra.iter_mut().enumerate() {
                    let c = &c[D + 7 + k * (D + 6)..];
                    *e = Extra {
                        distance: c[0],
                        normal: Vector::<D>::from_fn(|k, _| c[1 + k]),
                        values: values_at(&c[D + 1..]),
                    };
                }
                WallSample {
                    distance: c[0],
                    normal: Vector::<D>::from_fn(|k, _| c[1 + k]),
                    correction: c[D + 1],
                    values: values_at(&c[D + 2..]),
                    extra,
                }
            })
            .collect();
        let grid = |g: Option<GridParts>| -> Result<_, StateError> {
            g.map(|g| CorrectionGrid::from_parts(g).map(Arc::new))
                .transpose()
                .map_err(StateError::Inconsistent)
        };
        let correction = grid(f.correction)?;
        let exact = grid(f.exact)?.or_else(|| correction.clone());
        let job = f.refresh_job.map(|j| PendingRefresh {
            params: j.params,
            started: j.started,
        });
        Ok(Self {
            step: f.step,
            time: f.time,
            dt: f.dt,
            particles: Particles {
                position: unflatten(&f.position, "positions")?,
                velocity: unflatten(&f.velocity, "velocities")?,
                pressure: f.pressure,
                number_density: f.number_density,
                surface: f.surface,
                id: f.id,
            },
            wall_samples,
            params: f.params,
            correction,
            correction_from: f.correction_from,
            refresh: RefreshState {
                exact,
                job,
                dummies: match f.dummies {
                    Some((s, v)) => Some(Arc::new(DummyParticles {
                        surface: unflatten(&s, "dummies")?,
                        volume: unflatten(&v, "dummies")?,
                    })),
                    None => None,
                },
                dummy_params: f.dummy_params,
            },
            ppe_auto: AutoChoice {
                deflate: f.ppe_auto.0,
                since_probe: f.ppe_auto.1,
            },
        })
    }
}
