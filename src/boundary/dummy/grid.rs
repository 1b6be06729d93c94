//! A hashed background grid for fixed-radius neighbour queries (shared helper of the
//! sampling, elimination and relaxation passes; not itself a published method).
//!
//! Cells are keyed by their integer coordinates in a hash map, so memory grows with the
//! number of occupied cells only (the dummies live in a thin band around the wall, a
//! dense grid over the whole region would be mostly empty in 3D).

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

use crate::geometry::Vector;

/// Multiplicative hasher for small integer keys (FxHash-like; no extra dependency).
#[derive(Default, Clone, Copy)]
pub(crate) struct CellHasher(u64);

const K: u64 = 0x517c_c1b7_2722_0a95;

impl Hasher for CellHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0.rotate_left(5) ^ u64::from(b)).wrapping_mul(K);
        }
    }
    fn write_i64(&mut self, i: i64) {
        self.0 = (self.0.rotate_left(5) ^ i as u64).wrapping_mul(K);
    }
    fn write_usize(&mut self, i: usize) {
        self.0 = (self.0.rotate_left(5) ^ i as u64).wrapping_mul(K);
    }
}

type CellMap<const D: usize> = HashMap<[i64; D], Vec<u32>, BuildHasherDefault<CellHasher>>;

/// Points (by index into a caller-owned slice) bucketed into cubic cells of side `cell`.
pub(crate) struct PointGrid<const D: usize> {
    cell: f64,
    inv: f64,
    map: CellMap<D>,
}

impl<const D: usize> PointGrid<D> {
    pub(crate) fn new(cell: f64) -> Self {
        assert!(cell > 0.0 && cell.is_finite(), "grid cell must be positive");
        Self {
            cell,
            inv: 1.0 / cell,
            map: CellMap::<D>::default(),
        }
    }

    /// A grid holding all of `points` (indices `0..points.len()`).
    pub(crate) fn from_points(cell: f64, points: &[Vector<D>]) -> Self {
        let mut g = Self::new(cell);
        for (i, p) in points.iter().enumerate() {
            g.insert(i, p);
        }
        g
    }

    pub(crate) fn key(&self, x: &Vector<D>) -> [i64; D] {
        let mut k = [0i64; D];
        for (d, kd) in k.iter_mut().enumerate() {
            *kd = (x[d] * self.inv).floor() as i64;
        }
        k
    }

    pub(crate) fn insert(&mut self, index: usize, x: &Vector<D>) {
        let k = self.key(x);
        self.map.entry(k).or_default().push(index as u32);
    }

    /// Calls `visit(j, dist_squared)` for every stored index `j` with
    /// `|points[j] - x| < radius`. Cells that cannot hold such a point are skipped.
    pub(crate) fn for_each_within(
        &self,
        points: &[Vector<D>],
        x: &Vector<D>,
        radius: f64,
        mut visit: impl FnMut(usize, f64),
    ) {
        let r2 = radius * radius;
        let reach = (radius * self.inv).ceil() as i64;
        let base = self.key(x);
        let mut off = [-reach; D];
        loop {
            // Smallest possible distance between x's cell and the offset cell.
            let mut gap2 = 0.0;
            for &o in off.iter() {
                let g = (o.abs() - 1).max(0) as f64 * self.cell;
                gap2 += g * g;
            }
            if gap2 < r2 {
                let mut k = base;
                for d in 0..D {
                    k[d] += off[d];
                }
                if let Some(list) = self.map.get(&k) {
                    for &j in list {
                        let j = j as usize;
                        let d2 = (points[j] - x).norm_squared();
                        if d2 < r2 {
                            visit(j, d2);
                        }
                    }
                }
            }
            // Next offset (odometer over [-reach, reach]^D).
            let mut d = 0;
            loop {
                if d == D {
                    return;
                }
                off[d] += 1;
                if off[d] <= reach {
                    break;
                }
                off[d] = -reach;
                d += 1;
            }
        }
    }

    /// Whether any stored point lies strictly closer than `radius` to `x`.
    pub(crate) fn any_within(&self, points: &[Vector<D>], x: &Vector<D>, radius: f64) -> bool {
        let mut found = false;
        // The closure cannot break early; the cost is bounded by the few cells visited.
        self.for_each_within(points, x, radius, |_, _| found = true);
        found
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;

    #[test]
    fn grid_query_matches_brute_force() {
        let mut rng = SplitMix64::new(7);
        let pts: Vec<Vector<3>> = (0..500)
            .map(|_| Vector::<3>::new(rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0), rng.next_f64()))
            .collect();
        let grid = PointGrid::from_points(0.13, &pts);
        for q in pts.iter().take(50) {
            let mut got = Vec::new();
            grid.for_each_within(&pts, q, 0.3, |j, _| got.push(j));
            got.sort_unstable();
            let want: Vec<usize> = (0..pts.len()).filter(|&j| (pts[j] - q).norm() < 0.3).collect();
            assert_eq!(got, want);
        }
    }
}
