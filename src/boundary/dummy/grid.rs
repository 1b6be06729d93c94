//! A hashed background grid for fixed-radius neighbour queries (shared helper of the
//! sampling, elimination and relaxation passes; not itself a published method).
//!
//! Up to `DENSE_LIMIT` cells the grid is a dense linked cell list over the points' box
//! (fast); beyond that cells are keyed by their integer coordinates in a hash map, so
//! memory grows with the number of occupied cells only (the dummies live in a thin band
//! around the wall; a dense grid over a large 3D region would be mostly empty).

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

/// Dense grids up to this many cells (16 MiB of heads); beyond that cells are hashed.
const DENSE_LIMIT: usize = 1 << 22;
const NONE: u32 = u32::MAX;

enum Storage<const D: usize> {
    /// Linked cell list over a box of cells: `head[cell]` is the last point inserted in the
    /// cell, `next[point]` the one before it. Points outside the box go to `outside`.
    Dense {
        lo: [i64; D],
        n: [usize; D],
        head: Vec<u32>,
        next: Vec<u32>,
        outside: Vec<u32>,
    },
    Hash(CellMap<D>),
}

/// `v.floor() as i64` without the call to `floor` (the same value for every `v`, NaN and
/// the saturated ends included: the cast truncates towards zero and saturates).
#[inline]
fn floor_i64(v: f64) -> i64 {
    let t = v as i64;
    if (t as f64) > v {
        t.saturating_sub(1)
    } else {
        t
    }
}

/// Points (by index into a caller-owned slice) bucketed into cubic cells of side `cell`.
pub(crate) struct PointGrid<const D: usize> {
    cell: f64,
    inv: f64,
    storage: Storage<D>,
}

impl<const D: usize> PointGrid<D> {
    /// An empty grid for points expected inside `[min, max]` (others are still handled).
    pub(crate) fn new(cell: f64, min: &Vector<D>, max: &Vector<D>) -> Self {
        assert!(cell > 0.0 && cell.is_finite(), "grid cell must be positive");
        let inv = 1.0 / cell;
        let mut lo = [0i64; D];
        let mut n = [0usize; D];
        let mut total: usize = 1;
        for d in 0..D {
            lo[d] = (min[d] * inv).floor() as i64;
            let hi = (max[d] * inv).floor() as i64;
            n[d] = (hi - lo[d] + 1).max(1) as usize;
            total = total.saturating_mul(n[d]);
        }
        let storage = if total <= DENSE_LIMIT {
            Storage::Dense {
                lo,
                n,
                head: vec![NONE; total],
                next: Vec::new(),
                outside: Vec::new(),
            }
        } else {
            Storage::Hash(CellMap::<D>::default())
        };
        Self { cell, inv, storage }
    }

    /// A grid holding all of `points` (indices `0..points.len()`).
    pub(crate) fn from_points(cell: f64, points: &[Vector<D>]) -> Self {
        let mut min = Vector::<D>::zeros();
        let mut max = Vector::<D>::zeros();
        if let Some(p0) = points.first() {
            min = *p0;
            max = *p0;
            for p in points {
                min = min.inf(p);
                max = max.sup(p);
            }
        }
        let mut g = Self::new(cell, &min, &max);
        for (i, p) in points.iter().enumerate() {
            g.insert(i, p);
        }
        g
    }

    pub(crate) fn key(&self, x: &Vector<D>) -> [i64; D] {
        let mut k = [0i64; D];
        for (d, kd) in k.iter_mut().enumerate() {
            *kd = floor_i64(x[d] * self.inv);
        }
        k
    }

    fn dense_index(lo: &[i64; D], n: &[usize; D], k: &[i64; D]) -> Option<usize> {
        let mut idx = 0usize;
        for d in (0..D).rev() {
            let o = k[d] - lo[d];
            if o < 0 || o as usize >= n[d] {
                return None;
            }
            idx = idx * n[d] + o as usize;
        }
        Some(idx)
    }

    pub(crate) fn insert(&mut self, index: usize, x: &Vector<D>) {
        let k = self.key(x);
        match &mut self.storage {
            Storage::Dense {
                lo,
                n,
                head,
                next,
                outside,
            } => {
                if next.len() <= index {
                    next.resize(index + 1, NONE);
                }
                match Self::dense_index(lo, n, &k) {
                    Some(c) => {
                        next[index] = head[c];
                        head[c] = index as u32;
                    }
                    None => outside.push(index as u32),
                }
            }
            Storage::Hash(map) => map.entry(k).or_default().push(index as u32),
        }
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
        self.scan(points, x, radius, |j, d2| {
            visit(j, d2);
            true
        });
    }

    /// Whether any stored point lies strictly closer than `radius` to `x` (stops at the
    /// first one found).
    pub(crate) fn any_within(&self, points: &[Vector<D>], x: &Vector<D>, radius: f64) -> bool {
        !self.scan(points, x, radius, |_, _| false)
    }

    /// Visits points within `radius` while `visit` returns true; returns false if stopped.
    fn scan(
        &self,
        points: &[Vector<D>],
        x: &Vector<D>,
        radius: f64,
        mut visit: impl FnMut(usize, f64) -> bool,
    ) -> bool {
        if (radius * self.inv).ceil() as i64 == 1 && matches!(self.storage, Storage::Dense { .. }) {
            return self.scan_dense_near(points, x, radius * radius, &mut visit);
        }
        self.scan_cells(points, x, radius, visit)
    }

    /// [`PointGrid::scan`] over the cells within `radius`, for any storage and radius.
    fn scan_cells(
        &self,
        points: &[Vector<D>],
        x: &Vector<D>,
        radius: f64,
        mut visit: impl FnMut(usize, f64) -> bool,
    ) -> bool {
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
                match &self.storage {
                    Storage::Dense {
                        lo, n, head, next, ..
                    } => {
                        if let Some(c) = Self::dense_index(lo, n, &k) {
                            if !visit_chain(head[c], next, points, x, r2, &mut visit) {
                                return false;
                            }
                        }
                    }
                    Storage::Hash(map) => {
                        if let Some(list) = map.get(&k) {
                            if !visit_ids(list, points, x, r2, &mut visit) {
                                return false;
                            }
                        }
                    }
                }
            }
            // Next offset (odometer over [-reach, reach]^D).
            let mut d = 0;
            loop {
                if d == D {
                    return match &self.storage {
                        Storage::Dense { outside, .. } => {
                            visit_ids(outside, points, x, r2, &mut visit)
                        }
                        Storage::Hash(_) => true,
                    };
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

    /// [`PointGrid::scan`] of a dense grid when the radius is at most one cell: the
    /// `3^D` cells around `base`, in the general scan's order (the odometer, axis 0
    /// fastest, then the points outside the box), with the cell indices stepped by strides
    /// instead of recomputed per cell (the gap test always passes within one cell).
    fn scan_dense_near(
        &self,
        points: &[Vector<D>],
        x: &Vector<D>,
        r2: f64,
        visit: &mut impl FnMut(usize, f64) -> bool,
    ) -> bool {
        let Storage::Dense {
            lo,
            n,
            head,
            next,
            outside,
        } = &self.storage
        else {
            unreachable!("a dense grid")
        };
        let base = self.key(x);
        // Per axis: the cell offset from `base` of -1, 0, 1 when inside the box.
        let mut stride = [0usize; D];
        let mut s = 1usize;
        for d in 0..D {
            stride[d] = s;
            s *= n[d];
        }
        let inside = |d: usize, o: i64| -> Option<usize> {
            let c = base[d] + o - lo[d];
            (c >= 0 && (c as usize) < n[d]).then_some(c as usize * stride[d])
        };
        let mut off = [-1i64; D];
        'cells: loop {
            let mut idx = 0usize;
            let mut ok = true;
            for (d, &o) in off.iter().enumerate() {
                match inside(d, o) {
                    Some(c) => idx += c,
                    None => {
                        ok = false;
                        break;
                    }
                }
            }
            if ok && !visit_chain(head[idx], next, points, x, r2, visit) {
                return false;
            }
            for o in off.iter_mut() {
                *o += 1;
                if *o <= 1 {
                    continue 'cells;
                }
                *o = -1;
            }
            break;
        }
        visit_ids(outside, points, x, r2, visit)
    }
}

/// `visit(j, d2)` for the points of a cell's linked list from `j` closer than `sqrt(r2)`
/// to `x`, while it returns true; false if stopped.
#[inline]
fn visit_chain<const D: usize>(
    mut j: u32,
    next: &[u32],
    points: &[Vector<D>],
    x: &Vector<D>,
    r2: f64,
    visit: &mut impl FnMut(usize, f64) -> bool,
) -> bool {
    while j != NONE {
        let ju = j as usize;
        let d2 = (points[ju] - x).norm_squared();
        if d2 < r2 && !visit(ju, d2) {
            return false;
        }
        j = next[ju];
    }
    true
}

/// [`visit_chain`] for the points `ids`, in order.
#[inline]
fn visit_ids<const D: usize>(
    ids: &[u32],
    points: &[Vector<D>],
    x: &Vector<D>,
    r2: f64,
    visit: &mut impl FnMut(usize, f64) -> bool,
) -> bool {
    for &j in ids {
        let j = j as usize;
        let d2 = (points[j] - x).norm_squared();
        if d2 < r2 && !visit(j, d2) {
            return false;
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;

    #[test]
    fn floor_without_the_call_is_floor() {
        for v in [
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.0,
            -1.0,
            2.999,
            -2.999,
            1e18,
            -1e18,
            1e300,
            -1e300,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            -4503599627370495.5,
        ] {
            assert_eq!(floor_i64(v), v.floor() as i64, "{v}");
        }
    }

    #[test]
    fn grid_query_matches_brute_force() {
        let mut rng = SplitMix64::new(7);
        let pts: Vec<Vector<3>> = (0..500)
            .map(|_| {
                Vector::<3>::new(
                    rng.uniform(-1.0, 1.0),
                    rng.uniform(-1.0, 1.0),
                    rng.next_f64(),
                )
            })
            .collect();
        let dense = PointGrid::from_points(0.13, &pts);
        // Tiny cells: too many for the dense layout, so hashed.
        let hashed = PointGrid::from_points(0.008, &pts);
        assert!(matches!(hashed.storage, Storage::Hash(_)));
        assert!(matches!(dense.storage, Storage::Dense { .. }));
        // A dense grid over a smaller box: some points land outside it.
        let mut partial =
            PointGrid::new(0.1, &Vector::<3>::repeat(-0.5), &Vector::<3>::repeat(0.5));
        for (i, p) in pts.iter().enumerate() {
            partial.insert(i, p);
        }
        for q in pts.iter().take(50) {
            for (grid, r) in [
                (&dense, 0.3),
                (&dense, 0.13),
                (&dense, 0.07),
                (&hashed, 0.05),
                (&partial, 0.3),
                (&partial, 0.1),
            ] {
                let want: Vec<usize> = (0..pts.len())
                    .filter(|&j| (pts[j] - q).norm() < r)
                    .collect();
                let mut got = Vec::new();
                grid.for_each_within(&pts, q, r, |j, _| got.push(j));
                // (Within one cell the dense grid takes its own path: in the same order.)
                let mut general = Vec::new();
                grid.scan_cells(&pts, q, r, |j, _| {
                    general.push(j);
                    true
                });
                assert_eq!(got, general);
                got.sort_unstable();
                assert_eq!(got, want);
                assert!(grid.any_within(&pts, q, r)); // q itself
            }
        }
    }
}
