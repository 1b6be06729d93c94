//! Per-particle wall quantities: distance and normal (paper Eq. 4, or a projected
//! distance), and the wall sums of the chosen weight model (flat table, optionally times
//! the curved-wall correction `C_i`).

use super::models::wall_weight::{Corrected, Flat};
use super::models::WallWeightModel;
use super::settings::{CorrectionTerms, DistanceEstimate};
use crate::boundary::{CorrectionGrid, FlatWallTable, FlatWallValues};
use crate::geometry::{ImplicitField, Surfaces, Vector, MAX_SURFACES};

/// Wall data of one particle at the current positions.
#[derive(Clone, Copy, Debug)]
pub struct WallSample<const D: usize> {
    /// Signed distance to the wall: positive in the fluid domain, negative behind the wall.
    pub distance: f64,
    /// Unit normal pointing into the fluid.
    pub normal: Vector<D>,
    /// The curved-wall correction `C_i` (1 for the flat model or far from the wall).
    pub correction: f64,
    /// Wall sums: `density` is `n_iw`; the moments are scaled by `C_i` only when the
    /// correction applies to every wall term.
    pub values: FlatWallValues,
    /// The other surfaces of a corner within `re` (docs/method.md "Corners"), each with
    /// its own distance, normal and wall sums; unused entries have zero density.
    pub extra: [Extra<D>; MAX_SURFACES - 1],
}

/// A further wall surface of a particle in a corner.
#[derive(Clone, Copy, Debug)]
pub struct Extra<const D: usize> {
    pub distance: f64,
    pub normal: Vector<D>,
    pub values: FlatWallValues,
}

impl<const D: usize> Extra<D> {
    pub fn none() -> Self {
        Self {
            distance: f64::INFINITY,
            normal: Vector::<D>::zeros(),
            values: FlatWallValues::default(),
        }
    }
}

impl<const D: usize> WallSample<D> {
    /// A particle beyond the wall's reach.
    pub fn far() -> Self {
        Self {
            distance: f64::INFINITY,
            normal: Vector::<D>::zeros(),
            correction: 1.0,
            values: FlatWallValues::default(),
            extra: [Extra::none(); MAX_SURFACES - 1],
        }
    }

    /// A sample of one surface.
    pub fn single(
        distance: f64,
        normal: Vector<D>,
        correction: f64,
        values: FlatWallValues,
    ) -> Self {
        Self {
            distance,
            normal,
            correction,
            values,
            extra: [Extra::none(); MAX_SURFACES - 1],
        }
    }

    /// The wall's number density `n_iw`: every surface's share.
    #[inline]
    pub fn density(&self) -> f64 {
        let mut n = self.values.density;
        for e in &self.extra {
            n += e.values.density;
        }
        n
    }

    /// Every surface that acts on the particle, `(distance, normal, wall sums)`, the
    /// nearest first.
    #[inline]
    pub fn surfaces(&self) -> impl Iterator<Item = (f64, &Vector<D>, &FlatWallValues)> {
        std::iter::once((self.distance, &self.normal, &self.values)).chain(
            self.extra
                .iter()
                .filter(|e| e.values.density > 0.0)
                .map(|e| (e.distance, &e.normal, &e.values)),
        )
    }

    /// Whether any wall term acts on the particle.
    #[inline]
    pub fn near(&self) -> bool {
        self.values.density > 0.0
    }
}

/// Signed distance and inward normal of `x` with the chosen estimate.
#[inline]
pub fn wall_distance<const D: usize, F: ImplicitField<D>>(
    wall: &F,
    x: &Vector<D>,
    estimate: DistanceEstimate,
    tol: f64,
) -> (f64, Vector<D>) {
    let (f, g) = wall.eval(x);
    let norm = g.norm();
    if norm == 0.0 || !norm.is_finite() || !f.is_finite() {
        return (f64::INFINITY, Vector::<D>::zeros());
    }
    let n = g / norm;
    let first = f / norm;
    match estimate {
        DistanceEstimate::FirstOrder => (first, n),
        DistanceEstimate::Projected => match wall.project_from(x, (f, g), tol, 30) {
            Some(p) => ((x - p).norm().copysign(f), n),
            None => (first, n),
        },
    }
}

/// Wall sums for a particle at signed distance `s` with the correction ratios of the
/// curved wall: `n_w = C W(d)` always; the moments of the pressure terms as `terms` says.
#[inline]
pub fn wall_values(
    table: &FlatWallTable,
    s: f64,
    ratios: &FlatWallValues,
    terms: CorrectionTerms,
) -> FlatWallValues {
    let flat = table.eval(s.max(0.0));
    match terms {
        CorrectionTerms::Density => FlatWallValues {
            density: flat.density * ratios.density,
            ..flat
        },
        CorrectionTerms::Scaled => flat.scaled(ratios.density),
        CorrectionTerms::Measured => flat.times(ratios),
    }
}

/// The full wall sample of a particle.
#[inline]
#[allow(clippy::too_many_arguments)]
pub fn sample<const D: usize, F: ImplicitField<D>>(
    wall: &F,
    x: &Vector<D>,
    estimate: DistanceEstimate,
    tol: f64,
    table: &FlatWallTable,
    correction: Option<&CorrectionGrid<D>>,
    terms: CorrectionTerms,
) -> WallSample<D> {
    let (s, normal) = wall_distance(wall, x, estimate, tol);
    sample_at(x, s, normal, table, correction, terms)
}

/// The full wall sample of a particle at `x` whose signed distance and normal are
/// `(s, normal)` (from [`wall_distance`]): the [`Corrected`] model with a grid, the
/// [`Flat`] one without.
#[inline]
pub fn sample_at<const D: usize>(
    x: &Vector<D>,
    s: f64,
    normal: Vector<D>,
    table: &FlatWallTable,
    correction: Option<&CorrectionGrid<D>>,
    terms: CorrectionTerms,
) -> WallSample<D> {
    match correction {
        Some(grid) => Corrected::new(table, grid, terms).sample(x, s, normal),
        None => Flat::new(table).sample(x, s, normal),
    }
}

/// The further surfaces of a corner within `reach` of `x` (`geometry::surfaces`): those of
/// the wall's corner surfaces whose normal differs from the nearest surface's `normal`,
/// nearest first; `None` when there are none (one surface, or a wall without corners).
#[inline]
pub fn corner_extras<const D: usize, F: ImplicitField<D>>(
    wall: &F,
    x: &Vector<D>,
    reach: f64,
    normal: &Vector<D>,
) -> Option<Surfaces<D>> {
    let mut all = Surfaces::new();
    if !wall.corner_surfaces(x, reach, &mut all) || all.len() < 2 {
        return None;
    }
    let mut extra = Surfaces::new();
    for (d, n) in all.others(normal) {
        extra.push((d, n), reach);
    }
    (!extra.is_empty()).then_some(extra)
}
