//! What a validated case asks of a run besides the solver's settings: the corrected
//! model's precomputation (dummy particles and the `C_m` grid, Kanetsuki & Nakata Sec. 2.2
//! and 3) over the region the fluid can reach, and the outputs.

use super::schema::ArrangementName;
use super::Scene;
use crate::boundary::dummy::{Arrangement, DummySettings};
use crate::boundary::{CorrectionBand, PrecomputeSettings};
use crate::geometry::{Aabb, Vector, Wall};
use crate::mps::{Particles, Settings};
use std::path::PathBuf;

/// The corrected model's precomputation of a case.
#[derive(Clone, Debug)]
pub struct PrecomputePlan<const D: usize> {
    pub settings: PrecomputeSettings,
    /// The box where `C_m` is needed.
    pub region: Aabb<D>,
}

/// The run length and the outputs a case file asks for (`numerics.steps`, `[output]`);
/// command-line flags override them.
#[derive(Clone, Debug, Default)]
pub struct OutputPlan {
    /// Steps of a run.
    pub steps: usize,
    /// Steps between frames (0: only the final state).
    pub interval: usize,
    pub dir: Option<PathBuf>,
    pub average_last: usize,
}

impl OutputPlan {
    pub fn of(scene: &Scene) -> Self {
        let o = &scene.case.output;
        Self {
            steps: scene.case.numerics.steps,
            interval: o.interval,
            dir: o.dir.as_ref().map(PathBuf::from),
            average_last: o.average_last,
        }
    }
}

/// Precomputation settings of a scene (`[wall.correction]`, lengths in `l`).
pub fn precompute_settings<const D: usize>(
    scene: &Scene,
    settings: &Settings<D>,
) -> PrecomputeSettings {
    let c = &scene.case.wall.correction;
    let l = settings.spacing;
    let mut dummy = DummySettings::new(l, c.thickness * settings.re);
    dummy.surface_iterations = c.surface_iterations;
    dummy.volume_iterations = c.volume_iterations;
    dummy.seed = c.seed;
    PrecomputeSettings {
        arrangement: match c.arrangement {
            ArrangementName::Poisson => Arrangement::PoissonRelaxed,
            ArrangementName::PoissonRaw => Arrangement::PoissonRaw,
            ArrangementName::UniformGrid => Arrangement::UniformGrid,
        },
        grid_spacing: c.grid_spacing * l,
        band: CorrectionBand {
            d_lo: c.band[0] * l,
            d_hi: c.band[1] * l,
        },
        dummy,
        calibrate: c.calibrate,
        smoothing: c.smoothing * l,
        corners: c.corners,
    }
}

/// The box where the corrected model needs `C_m`: the wall's bounds when it is bounded,
/// else the fluid's bounding box grown by a margin.
pub fn correction_region<const D: usize>(
    scene: &Scene,
    wall: &Wall<D>,
    particles: &Particles<D>,
    re: f64,
) -> Aabb<D> {
    if let Some(b) = scene.domain_bounds(wall) {
        return b;
    }
    let mut lo = Vector::<D>::repeat(f64::INFINITY);
    let mut hi = Vector::<D>::repeat(f64::NEG_INFINITY);
    for x in &particles.position {
        for k in 0..D {
            lo[k] = lo[k].min(x[k]);
            hi[k] = hi[k].max(x[k]);
        }
    }
    Aabb::new(lo, hi).inflated(2.0 * re)
}
