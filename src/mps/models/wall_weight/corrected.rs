//! The corrected wall weight of Kanetsuki & Nakata (Sec. 2.2), after Zhang et al. (2016):
//! `n_iw = C_i W(d_i)`, with `C_i` interpolated from the precomputed background grid
//! `C_m = Z_m / W(d_m)` ([`CorrectionGrid`], see `crate::boundary::corrected`) and `W`
//! the flat-wall table of Nakata & Sakamoto (2015). Which of the other wall moments the
//! correction reaches is the settings' [`CorrectionTerms`].

use crate::boundary::{CorrectionGrid, FlatWallTable};
use crate::geometry::Vector;
use crate::mps::models::WallWeightModel;
use crate::mps::settings::CorrectionTerms;
use crate::mps::wall_terms::{wall_values, WallSample};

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
        WallSample {
            distance,
            normal,
            correction: ratios.density,
            values: wall_values(self.table, distance, &ratios, self.terms),
        }
    }
}
