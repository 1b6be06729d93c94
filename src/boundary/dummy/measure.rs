//! Quadrature of the wall's area and of the dummy band's volume inside the region
//! (shared helper; gives the sample counts that reproduce a lattice of spacing `l`).
//!
//! With the first-order signed distance `s(x) = f / |grad f|` (the same distance the
//! solver uses, Kanetsuki & Nakata Eq. 4):
//! * area  `A ~= sum_cells h^D * hat(s) / eps`, a co-area integral with a hat kernel of
//!   half-width `eps = l` (the hat makes the sum insensitive to how the wall cuts the cells);
//! * volume of the band `inner <= -s <= T` behind the wall, with the band's two edges
//!   smoothed over one cell so that the sum is exact for a flat wall at any offset.
//!
//! Cells are `h = l / 4`; blocks of `8^D` cells whose centre is far from the band are
//! skipped, so the cost scales with the band, not with the region.

use rayon::prelude::*;

use crate::geometry::{Aabb, ImplicitField, Vector};

/// Area of `f = 0` and volume of `{inner <= d <= thickness, f < 0}` inside `region`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Measures {
    pub area: f64,
    pub band_volume: f64,
}

const CELLS_PER_SPACING: f64 = 4.0;
const BLOCK: usize = 8;

pub(crate) fn estimate<const D: usize, F: ImplicitField<D>>(
    wall: &F,
    region: &Aabb<D>,
    spacing: f64,
    inner: f64,
    thickness: f64,
) -> Measures {
    let ext = region.extent();
    let target_h = spacing / CELLS_PER_SPACING;
    let mut n = [1usize; D];
    let mut h = Vector::<D>::zeros();
    for d in 0..D {
        n[d] = ((ext[d] / target_h).round() as usize).max(1);
        h[d] = ext[d] / n[d] as f64;
    }
    let cell_volume: f64 = h.iter().product();
    let h_max = h.max();
    let eps = spacing;
    let mut nb = [1usize; D];
    for d in 0..D {
        nb[d] = n[d].div_ceil(BLOCK);
    }
    let blocks: usize = nb.iter().product();
    let block_half_diag = (0..D)
        .map(|d| (0.5 * BLOCK as f64 * h[d]).powi(2))
        .sum::<f64>()
        .sqrt();
    let reach = 2.0 * (thickness.max(eps) + block_half_diag) + spacing;

    let per_block: Vec<(f64, f64)> = (0..blocks)
        .into_par_iter()
        .map(|b| {
            let mut bi = [0usize; D];
            let mut rem = b;
            for d in 0..D {
                bi[d] = rem % nb[d];
                rem /= nb[d];
            }
            let mut lo = [0usize; D];
            let mut hi = [0usize; D];
            let mut centre = Vector::<D>::zeros();
            for d in 0..D {
                lo[d] = bi[d] * BLOCK;
                hi[d] = ((bi[d] + 1) * BLOCK).min(n[d]);
                centre[d] = region.min[d] + 0.5 * (lo[d] + hi[d]) as f64 * h[d];
            }
            let (dc, _) = wall.distance_normal(&centre);
            if dc.is_finite() && dc > reach {
                return (0.0, 0.0);
            }
            let mut area = 0.0;
            let mut vol = 0.0;
            let mut idx = lo;
            loop {
                let mut x = Vector::<D>::zeros();
                for d in 0..D {
                    x[d] = region.min[d] + (idx[d] as f64 + 0.5) * h[d];
                }
                let (f, g) = wall.eval(&x);
                let gn = g.norm();
                if gn > 0.0 && gn.is_finite() {
                    let s = f / gn;
                    let a = 1.0 - s.abs() / eps;
                    if a > 0.0 {
                        area += a / eps;
                    }
                    if f < 0.0 {
                        let depth = -s;
                        let w_in = ((depth - inner) / h_max + 0.5).clamp(0.0, 1.0);
                        let w_out = ((thickness - depth) / h_max + 0.5).clamp(0.0, 1.0);
                        vol += w_in * w_out;
                    }
                }
                let mut d = 0;
                loop {
                    if d == D {
                        return (area * cell_volume, vol * cell_volume);
                    }
                    idx[d] += 1;
                    if idx[d] < hi[d] {
                        break;
                    }
                    idx[d] = lo[d];
                    d += 1;
                }
            }
        })
        .collect();
    // Sequential sum in block order: bitwise reproducible whatever the thread count.
    let (area, band_volume) = per_block
        .iter()
        .fold((0.0, 0.0), |(a, v), &(da, dv)| (a + da, v + dv));
    Measures { area, band_volume }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn circle_length_and_annulus_area() {
        let r0 = 0.4;
        let wall = |x: &Vector<2>| {
            let r = x.norm();
            (r0 - r, -x / r.max(1e-300))
        };
        let l = 0.01;
        let t = 1.5 * 3.1 * l;
        let region = Aabb::new(Vector::<2>::repeat(-0.5), Vector::<2>::repeat(0.5));
        let m = estimate(&wall, &region, l, 0.5 * l, t);
        let len = 2.0 * std::f64::consts::PI * r0;
        let ann = std::f64::consts::PI * ((r0 + t).powi(2) - (r0 + 0.5 * l).powi(2));
        assert!((m.area / len - 1.0).abs() < 2e-3, "{} vs {}", m.area, len);
        assert!(
            (m.band_volume / ann - 1.0).abs() < 2e-3,
            "{} vs {}",
            m.band_volume,
            ann
        );
    }
}
