//! The corrected wall weight of Kanetsuki & Nakata (Sec. 2.2), after Zhang et al. (2016):
//! on a background grid, `Z_m = sum_b w(|x_b - x_m|)` over dummy particles `b` placed on and
//! behind the real (curved) wall, and `C_m = Z_m / W(d_m)`. During the run a particle's
//! wall number density is `n_iw = C_i W(d_i)` with `C_i` interpolated bi/trilinearly.
//!
//! `C_m` is only meaningful where `W(d_m)` is: below the band `[d_lo, d_hi]` the weights are
//! dominated by the single nearest dummy, above it `W` tends to zero and the ratio to the
//! error of the distance estimate. Grid nodes outside the band (including nodes behind the
//! wall) take the value at the band edge along their normal: `x' = x_m + (d_c - d_m) n_m`
//! with `d_c` the distance clamped to the band, `C_m = Z(x') / W(d_c)`.

use super::flat_wall::FlatWallTable;
use crate::geometry::{Aabb, ImplicitField, Vector};
use crate::kernel::weight;
use crate::neighbors::PointGrid;
use rayon::prelude::*;

/// The band of distances where `C_m` is computed directly.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CorrectionBand {
    pub d_lo: f64,
    pub d_hi: f64,
}

/// The background grid of `C_m` values.
#[derive(Clone, Debug)]
pub struct CorrectionGrid<const D: usize> {
    origin: Vector<D>,
    h: f64,
    dims: [usize; D],
    values: Vec<f64>,
}

impl<const D: usize> CorrectionGrid<D> {
    /// Precompute `C_m` on a grid of spacing `h` covering `region`, from `dummies`.
    /// `distance` is the wall distance and normal the run uses, so `C_m W(d_m)` reproduces
    /// the dummy sum whatever distance estimate is chosen.
    #[allow(clippy::too_many_arguments)]
    pub fn build<F, G>(
        wall: &F,
        distance: G,
        table: &FlatWallTable,
        dummies: &[Vector<D>],
        region: &Aabb<D>,
        h: f64,
        band: CorrectionBand,
    ) -> Self
    where
        F: ImplicitField<D>,
        G: Fn(&Vector<D>) -> (f64, Vector<D>) + Sync,
    {
        let re = table.re();
        let origin = region.min;
        let mut dims = [0usize; D];
        for c in 0..D {
            dims[c] = ((region.max[c] - region.min[c]) / h).ceil() as usize + 1;
        }
        let total: usize = dims.iter().product();
        let grid = PointGrid::new(dummies, re);
        let z_at = |x: &Vector<D>| {
            let mut z = 0.0;
            grid.for_each_within(x, re, |b| z += weight((b - x).norm(), re));
            z
        };
        let values: Vec<f64> = (0..total)
            .into_par_iter()
            .map(|idx| {
                let mut rest = idx;
                let mut x = origin;
                for c in 0..D {
                    x[c] += (rest % dims[c]) as f64 * h;
                    rest /= dims[c];
                }
                let f = wall.value(&x);
                let (d, n) = distance(&x);
                if !d.is_finite() || n.norm_squared() == 0.0 {
                    return 1.0;
                }
                // Signed distance: negative behind the wall.
                let s = if f > 0.0 { d } else { -d };
                if s >= re + 2.0 * h {
                    return 1.0;
                }
                let dc = s.clamp(band.d_lo, band.d_hi);
                let xp = x + n * (dc - s);
                let w = table.density(dc);
                if w > 0.0 {
                    z_at(&xp) / w
                } else {
                    1.0
                }
            })
            .collect();
        Self {
            origin,
            h,
            dims,
            values,
        }
    }

    /// Number of grid nodes.
    pub fn len(&self) -> usize {
        self.values.len()
    }

    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    /// `C_i` at `x` by bi/trilinear interpolation (clamped to the grid).
    #[inline]
    pub fn eval(&self, x: &Vector<D>) -> f64 {
        let mut base = [0usize; D];
        let mut t = [0.0f64; D];
        for c in 0..D {
            let s = ((x[c] - self.origin[c]) / self.h).clamp(0.0, (self.dims[c] - 1) as f64);
            let k = (s as usize).min(self.dims[c].saturating_sub(2));
            base[c] = k;
            t[c] = s - k as f64;
        }
        let mut acc = 0.0;
        for corner in 0..(1usize << D) {
            let mut wgt = 1.0;
            let mut id = 0;
            for c in (0..D).rev() {
                let bit = (corner >> c) & 1;
                let k = (base[c] + bit).min(self.dims[c] - 1);
                id = id * self.dims[c] + k;
                wgt *= if bit == 1 { t[c] } else { 1.0 - t[c] };
            }
            acc += wgt * self.values[id];
        }
        acc
    }

    /// Grid nodes and values, for figures and tests.
    pub fn nodes(&self) -> impl Iterator<Item = (Vector<D>, f64)> + '_ {
        (0..self.values.len()).map(move |idx| {
            let mut rest = idx;
            let mut x = self.origin;
            for c in 0..D {
                x[c] += (rest % self.dims[c]) as f64 * self.h;
                rest /= self.dims[c];
            }
            (x, self.values[idx])
        })
    }
}
