//! Dummy particles on a regular lattice, as in the polygon-wall models.
//!
//! T. Zhang, S. Koshizuka, K. Murotani, K. Shibata, E. Ishii, M. Ishikawa, "Improvement of
//! boundary conditions for non-planar boundaries represented by polygons with an initial
//! particle arrangement technique", Int. J. Comput. Fluid Dyn. 30(2) (2016): the wall-weight
//! precomputation places virtual wall particles on the fluid particles' lattice behind the
//! wall. Here: every node `origin + l * i` with `f <= 0` and `d = |f| / |grad f| <= T`
//! inside the region. This is exact for walls aligned with the lattice and staircases a
//! curved or oblique wall, which is what the Poisson disk arrangement avoids.

use rayon::prelude::*;

use crate::geometry::{Aabb, ImplicitField, Vector};

/// Lattice nodes of spacing `spacing` aligned to `origin` with `f <= 0`, `d <= thickness`,
/// inside `region`, in lexicographic order (last axis slowest).
pub fn lattice_dummies<const D: usize, F: ImplicitField<D>>(
    wall: &F,
    region: &Aabb<D>,
    spacing: f64,
    thickness: f64,
    origin: &Vector<D>,
) -> Vec<Vector<D>> {
    let eps = 1e-9 * spacing;
    let mut lo = [0i64; D];
    let mut n = [0usize; D];
    for d in 0..D {
        lo[d] = ((region.min[d] - origin[d]) / spacing - 1e-9).ceil() as i64;
        let hi = ((region.max[d] - origin[d]) / spacing + 1e-9).floor() as i64;
        n[d] = (hi - lo[d] + 1).max(0) as usize;
    }
    let total: usize = n.iter().product();
    (0..total)
        .into_par_iter()
        .filter_map(|mut i| {
            let mut x = *origin;
            for d in 0..D {
                x[d] += (lo[d] + (i % n[d]) as i64) as f64 * spacing;
                i /= n[d];
            }
            if !region.contains(&x) {
                // Only the 1e-9 slack above can put a node here; snap it.
                for d in 0..D {
                    x[d] = x[d].clamp(region.min[d], region.max[d]);
                }
            }
            let (f, g) = wall.eval(&x);
            if f > 0.0 {
                return None;
            }
            let gn = g.norm();
            (gn > 0.0 && gn.is_finite() && -f / gn <= thickness + eps).then_some(x)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flat_floor_gives_whole_layers() {
        let l = 0.01;
        let t = 1.5 * 3.1 * l;
        let wall = |x: &Vector<2>| (x.y, Vector::<2>::new(0.0, 1.0));
        let region = Aabb::new(Vector::<2>::new(0.0, -0.1), Vector::<2>::new(0.995, 0.2));
        let pts = lattice_dummies(&wall, &region, l, t, &Vector::<2>::zeros());
        // Columns x = 0, 0.01, ..., 0.99 (100) times layers y = 0, -l, ..., -4l (5).
        assert_eq!(pts.len(), 100 * 5);
        assert!(pts.iter().all(|p| p.y <= 0.0 && p.y >= -t));
    }
}
