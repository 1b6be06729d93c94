//! The corrected wall weight of Kanetsuki & Nakata (Sec. 2.2), after Zhang et al. (2016):
//! `n_iw = C_i W(d_i)`, with `C_i` interpolated from the precomputed background grid
//! `C_m = Z_m / W(d_m)` ([`CorrectionGrid`], see `crate::boundary::corrected`) and `W`
//! the flat-wall table of Nakata & Sakamoto (2015). Which of the other wall moments the
//! correction reaches is the settings' [`CorrectionTerms`].

use crate::boundary::{CorrectionGrid, FlatWallTable, FlatWallValues};
use crate::geometry::{Vector, MAX_SURFACES};
use crate::mps::models::WallWeightModel;
use crate::mps::settings::CorrectionTerms;
use crate::mps::wall_terms::{wall_values, Extra, WallSample};

/// A signed wall distance `x -> s` (negative behind the wall).
pub type SignedDistance<'a, const D: usize> = &'a (dyn Fn(&Vector<D>) -> f64 + Sync);

/// `n_iw = C_i W(d_i)` with the flat table `W` and the `C_m` grid of the current wall.
#[derive(Clone, Copy)]
pub struct Corrected<'a, const D: usize> {
    table: &'a FlatWallTable,
    grid: &'a CorrectionGrid<D>,
    terms: CorrectionTerms,
    /// The grid's values are for an earlier state of the wall: its signed distance, and
    /// the tolerance (see [`Corrected::made_for`]).
    from: Option<(SignedDistance<'a, D>, f64)>,
}

impl<'a, const D: usize> Corrected<'a, D> {
    pub fn new(
        table: &'a FlatWallTable,
        grid: &'a CorrectionGrid<D>,
        terms: CorrectionTerms,
    ) -> Self {
        Self {
            table,
            grid,
            terms,
            from: None,
        }
    }

    /// The grid was made for an earlier state of the wall, whose signed distance at `x` is
    /// `distance(x)`: the estimate of `C_m` while the exact values of the wall as it is
    /// are refreshed (`crate::wall_driver`). A particle at signed distance `s` whose
    /// distance to that wall, `s_m`, differs by more than `tolerance` reads the grid at
    /// `x' = x + (s - s_m) n`, where that wall was as far away as the wall now is at `x`.
    /// `C` depends on the distance and the wall's curvature (Kanetsuki & Nakata, Sec.
    /// 2.2), and the curvature near `x'` is the earlier wall's near `x`: exact for a wall
    /// moved along its normal without bending, close for small changes of curvature
    /// (`docs/method.md`, "Refresh off the stepping thread").
    pub fn made_for(mut self, distance: SignedDistance<'a, D>, tolerance: f64) -> Self {
        self.from = Some((distance, tolerance));
        self
    }

    /// The correction ratios for a particle at `x`, at signed distance `s` with normal `n`.
    #[inline]
    fn ratios(&self, x: &Vector<D>, s: f64, n: &Vector<D>) -> FlatWallValues {
        let Some((old, tolerance)) = self.from else {
            return self.grid.eval_all(x);
        };
        let shift = s - old(x);
        if shift.abs() <= tolerance {
            self.grid.eval_all(x)
        } else if !shift.is_finite() || n.norm_squared() == 0.0 {
            // No distance to move by: the flat wall's value.
            FlatWallValues::ones()
        } else {
            self.grid.eval_all(&(x + n * shift))
        }
    }
}

impl<const D: usize> WallWeightModel<D> for Corrected<'_, D> {
    #[inline]
    fn reach(&self) -> f64 {
        self.table.re()
    }

    /// The correction ratios interpolated at `x` (bi/trilinearly), then
    /// [`wall_values`]: `n_w = C W(d)` and the moments as `terms` says.
    #[inline]
    fn sample(&self, x: &Vector<D>, distance: f64, normal: Vector<D>) -> WallSample<D> {
        if distance >= self.table.re() {
            return WallSample::far();
        }
        let ratios = self.ratios(x, distance, &normal);
        WallSample::single(
            distance,
            normal,
            ratios.density,
            wall_values(self.table, distance, &ratios, self.terms),
        )
    }

    /// Near a corner the grid holds `K = Z / sum_k W(d_k)`, the corner's density (the
    /// dummies' or the continuum's) over the flat sum of its surfaces
    /// (`CorrectionGrid`): every surface's sums are its flat ones times `K` (as `terms`
    /// says), so `n_iw = Z` while each surface's gradient and Laplacian terms act along its
    /// own normal. The sample's `correction` reports `C = Z / W(d_1)`.
    fn corner(&self, nearest: WallSample<D>, extra: &[(f64, Vector<D>)]) -> WallSample<D> {
        let w1 = self.table.eval(nearest.distance.max(0.0)).density;
        let mut flats = [FlatWallValues::default(); MAX_SURFACES - 1];
        for (f, &(d, _)) in flats.iter_mut().zip(extra) {
            *f = self.table.eval(d.max(0.0));
        }
        let total = w1 + flats.iter().map(|v| v.density).sum::<f64>();
        if !(w1 > 0.0 && total > 0.0) {
            return nearest;
        }
        // `v` times `k` where the correction reaches (`terms`).
        let times = |v: &FlatWallValues, k: f64| match self.terms {
            CorrectionTerms::Density => FlatWallValues {
                density: v.density * k,
                ..*v
            },
            CorrectionTerms::Scaled | CorrectionTerms::Measured => v.scaled(k),
        };
        let mut s = nearest;
        let k = nearest.correction;
        for ((e, &(d, n)), flat) in s.extra.iter_mut().zip(extra).zip(&flats) {
            *e = Extra {
                distance: d,
                normal: n,
                values: times(flat, k),
            };
        }
        s.correction = k * total / w1;
        s
    }
}
