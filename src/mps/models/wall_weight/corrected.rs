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

/// `n_iw = C_i W(d_i)` with the flat table `W` and the `C_m` grid of the current wall.
#[derive(Clone, Copy, Debug)]
pub struct Corrected<'a, const D: usize> {
    table: &'a FlatWallTable,
    grid: &'a CorrectionGrid<D>,
    terms: CorrectionTerms,
}

impl<'a, const D: usize> Corrected<'a, D> {
    pub fn new(
        table: &'a FlatWallTable,
        grid: &'a CorrectionGrid<D>,
        terms: CorrectionTerms,
    ) -> Self {
        Self { table, grid, terms }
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
        let ratios = self.grid.eval_all(x);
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
