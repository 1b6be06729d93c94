//! The flat-wall weight table `W(d)` of Nakata & Sakamoto (2015), the "previous method"
//! of Kanetsuki & Nakata (Sec. 2.1, Eq. 5): dummy particles on a regular lattice fill the
//! half space behind a flat wall, the first row lying on the wall, and a particle at
//! distance `d` above a lattice column sums their weights. It depends on `d` alone, so it
//! is tabulated once.
//!
//! Besides `W(d)` the table holds the wall moments used by the wall terms of the pressure
//! Laplacian and gradient when the wall's virtual particles carry mirrored hydrostatic
//! pressure (see `mps::wall_terms`): with `e = x_a - x_i` and the unit normal `n` pointing
//! into the fluid,
//! - `S(d) = sum_a (e . n) w`          (first moment, negative),
//! - `G(d) = sum_a (e . n) w / r^2`    (normal part of the gradient sum, negative),
//! - `T_nn(d) = sum_a (e . n)^2 w / r^2`, `T_tt(d) = sum_a (e . t)^2 w / r^2` (per
//!   tangential direction).

use crate::kernel::weight;

/// Values of the flat-wall table at one distance.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FlatWallValues {
    /// `W(d)`, the wall's number density.
    pub density: f64,
    /// `S(d) = sum (e . n) w`.
    pub first_moment: f64,
    /// `G(d) = sum (e . n) w / r^2`.
    pub gradient: f64,
    /// `T_nn(d)`.
    pub t_nn: f64,
    /// `T_tt(d)`.
    pub t_tt: f64,
}

/// Lateral offsets (fractions of `l`) used to average `W` over a particle's position
/// relative to the dummy columns: `K^(D-1)` points of a regular grid in `[0, 1)`.
const LATERAL_SAMPLES: usize = 8;

impl std::ops::Add for FlatWallValues {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        Self {
            density: self.density + o.density,
            first_moment: self.first_moment + o.first_moment,
            gradient: self.gradient + o.gradient,
            t_nn: self.t_nn + o.t_nn,
            t_tt: self.t_tt + o.t_tt,
        }
    }
}

impl FlatWallValues {
    pub fn lerp(&self, o: &Self, t: f64) -> Self {
        let m = |a: f64, b: f64| a + (b - a) * t;
        Self {
            density: m(self.density, o.density),
            first_moment: m(self.first_moment, o.first_moment),
            gradient: m(self.gradient, o.gradient),
            t_nn: m(self.t_nn, o.t_nn),
            t_tt: m(self.t_tt, o.t_tt),
        }
    }

    /// Component-wise product (the flat values times per-moment correction ratios).
    pub fn times(&self, o: &Self) -> Self {
        Self {
            density: self.density * o.density,
            first_moment: self.first_moment * o.first_moment,
            gradient: self.gradient * o.gradient,
            t_nn: self.t_nn * o.t_nn,
            t_tt: self.t_tt * o.t_tt,
        }
    }

    /// Component-wise ratio `self / o`, 1 where `o` is zero.
    pub fn ratio(&self, o: &Self) -> Self {
        let r = |a: f64, b: f64| if b != 0.0 { a / b } else { 1.0 };
        Self {
            density: r(self.density, o.density),
            first_moment: r(self.first_moment, o.first_moment),
            gradient: r(self.gradient, o.gradient),
            t_nn: r(self.t_nn, o.t_nn),
            t_tt: r(self.t_tt, o.t_tt),
        }
    }

    /// All ones (no correction).
    pub fn ones() -> Self {
        Self {
            density: 1.0,
            first_moment: 1.0,
            gradient: 1.0,
            t_nn: 1.0,
            t_tt: 1.0,
        }
    }

    /// Every value times `c` (the curved-wall correction applied to all wall sums).
    pub fn scaled(&self, c: f64) -> Self {
        Self {
            density: self.density * c,
            first_moment: self.first_moment * c,
            gradient: self.gradient * c,
            t_nn: self.t_nn * c,
            t_tt: self.t_tt * c,
        }
    }
}

/// Tabulated `W(d)` and moments for `d` in `[d_min, re]`, linear interpolation between.
#[derive(Clone, Debug)]
pub struct FlatWallTable {
    re: f64,
    d_min: f64,
    step: f64,
    values: Vec<FlatWallValues>,
    /// The values averaged over lateral positions (`Wbar(d)` and its moments).
    mean: Vec<FlatWallValues>,
}

/// Number of table intervals.
const TABLE_INTERVALS: usize = 1024;

impl FlatWallTable {
    /// Build the table for dimension `D`, spacing `l`, effective radius `re`. Distances
    /// below `d_min` are looked up at `d_min` (`W` is singular at `d = 0`, where the
    /// particle would sit on a dummy particle of the first row).
    pub fn new<const D: usize>(l: f64, re: f64, d_min: f64) -> Self {
        let step = (re - d_min) / TABLE_INTERVALS as f64;
        let values = (0..=TABLE_INTERVALS)
            .map(|k| flat_wall_sums::<D>(l, re, d_min + step * k as f64))
            .collect();
        let mean = (0..=TABLE_INTERVALS)
            .map(|k| flat_wall_mean::<D>(l, re, d_min + step * k as f64))
            .collect();
        Self {
            re,
            d_min,
            step,
            values,
            mean,
        }
    }

    /// `Wbar(d)` and its moments: the flat-wall sums averaged over the particle's lateral
    /// position relative to the dummy columns (what a wall of randomly placed dummies gives
    /// on average, and the denominator of the curved-wall correction).
    #[inline]
    pub fn mean_values(&self, d: f64) -> FlatWallValues {
        if d >= self.re {
            return FlatWallValues::default();
        }
        let s = ((d.max(self.d_min) - self.d_min) / self.step).min(TABLE_INTERVALS as f64);
        let k = (s as usize).min(TABLE_INTERVALS - 1);
        self.mean[k].lerp(&self.mean[k + 1], s - k as f64)
    }

    /// `Wbar(d)` alone.
    pub fn mean_density(&self, d: f64) -> f64 {
        self.mean_values(d).density
    }

    /// Effective radius the table was built for.
    pub fn re(&self) -> f64 {
        self.re
    }

    /// Smallest distance the table resolves.
    pub fn d_min(&self) -> f64 {
        self.d_min
    }

    /// Table values at distance `d` (zero at and beyond `re`).
    #[inline]
    pub fn eval(&self, d: f64) -> FlatWallValues {
        if d >= self.re {
            return FlatWallValues::default();
        }
        let s = ((d.max(self.d_min) - self.d_min) / self.step).min(TABLE_INTERVALS as f64);
        let k = (s as usize).min(TABLE_INTERVALS - 1);
        self.values[k].lerp(&self.values[k + 1], s - k as f64)
    }

    /// `W(d)` alone.
    #[inline]
    pub fn density(&self, d: f64) -> f64 {
        self.eval(d).density
    }
}

/// The flat-wall sums averaged over `LATERAL_SAMPLES^(D-1)` lateral offsets of the
/// particle (`T_tt` is the mean over the tangential axes).
pub fn flat_wall_mean<const D: usize>(l: f64, re: f64, d: f64) -> FlatWallValues {
    let k = LATERAL_SAMPLES;
    let total = k.pow(D as u32 - 1);
    let mut sum = FlatWallValues::default();
    for idx in 0..total {
        let mut rest = idx;
        let mut off = [0.0; 2];
        for o in off.iter_mut().take(D - 1) {
            *o = ((rest % k) as f64 + 0.5) / k as f64 * l;
            rest /= k;
        }
        let v = flat_wall_sums_at::<D>(l, re, d, off);
        sum = sum + v;
    }
    sum.scaled(1.0 / total as f64)
}

/// Direct sums over the dummy lattice behind a flat wall for a particle at distance `d`
/// above the wall, aligned with a lattice column (the rest state of a fluid lattice).
pub fn flat_wall_sums<const D: usize>(l: f64, re: f64, d: f64) -> FlatWallValues {
    flat_wall_sums_at::<D>(l, re, d, [0.0; 2])
}

/// The same for a particle offset laterally by `offset` from the column.
fn flat_wall_sums_at<const D: usize>(l: f64, re: f64, d: f64, offset: [f64; 2]) -> FlatWallValues {
    let k_lat = (re / l).ceil() as i64 + 1;
    let side = (2 * k_lat + 1) as usize;
    let lateral = side.pow(D as u32 - 1);
    let rows = (re / l).floor() as i64 + 1;
    let mut out = FlatWallValues::default();
    for row in 0..rows {
        let en = -(row as f64 * l + d);
        for idx in 0..lateral {
            let mut rest = idx;
            let mut t2 = 0.0;
            for o in offset.iter().take(D - 1) {
                let off = ((rest % side) as i64 - k_lat) as f64 * l - o;
                rest /= side;
                t2 += off * off;
            }
            let r2 = en * en + t2;
            let r = r2.sqrt();
            if r <= 0.0 || r >= re {
                continue;
            }
            let w = weight(r, re);
            out.density += w;
            out.first_moment += en * w;
            out.gradient += en * w / r2;
            out.t_nn += en * en * w / r2;
            out.t_tt += t2 / (D - 1) as f64 * w / r2;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::lattice_constants;

    /// A particle resting one spacing above the wall sees the full lattice: fluid part
    /// plus `W(l)` equals `n0` (the table is consistent with the rest state).
    #[test]
    fn fluid_plus_wall_at_rest_distance_is_n0() {
        for (d, re) in [(2usize, 3.1), (3, 2.1)] {
            let l = 1.0;
            let n0 = if d == 2 {
                lattice_constants::<2>(l, re).n0
            } else {
                lattice_constants::<3>(l, re).n0
            };
            let wall = if d == 2 {
                flat_wall_sums::<2>(l, re, l).density
            } else {
                flat_wall_sums::<3>(l, re, l).density
            };
            // Fluid part: lattice offsets with normal component > -l (rows at or above).
            let mut fluid = 0.0;
            let mut visit = |en: f64, r: f64| {
                if en > -l + 1e-9 {
                    fluid += weight(r, re);
                }
            };
            if d == 2 {
                crate::kernel::for_each_lattice_offset::<2>(l, re, |e| visit(e[1], e.norm()));
            } else {
                crate::kernel::for_each_lattice_offset::<3>(l, re, |e| visit(e[2], e.norm()));
            }
            assert!(
                (fluid + wall - n0).abs() < 1e-9,
                "D={d}: {fluid} + {wall} != {n0}"
            );
        }
    }

    #[test]
    fn table_is_zero_beyond_re_and_decreasing() {
        let t = FlatWallTable::new::<2>(0.01, 0.031, 0.002);
        assert_eq!(t.density(0.031), 0.0);
        assert_eq!(t.density(0.05), 0.0);
        let mut prev = f64::INFINITY;
        for k in 0..=300 {
            let w = t.density(0.002 + k as f64 * 0.0001);
            assert!(w <= prev + 1e-12, "W not decreasing at step {k}");
            assert!(w >= 0.0);
            prev = w;
        }
        // Interpolation reproduces the direct sum.
        let direct = flat_wall_sums::<2>(0.01, 0.031, 0.0137).density;
        assert!((t.density(0.0137) - direct).abs() < 1e-3 * direct);
    }
}
