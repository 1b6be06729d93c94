//! Cell-linked neighbour search: particles are counting-sorted into cells of the search
//! radius, each particle scans the `3^D` surrounding cells, and the result is a list of
//! neighbour candidates per particle in compressed rows (CSR). Built in parallel with rayon.
//!
//! The list is built with a radius `re + skin` at one set of positions and reused at
//! positions that moved less than `skin / 2`; users recompute distances themselves.

use crate::geometry::Vector;
use rayon::prelude::*;

/// Neighbour candidates of every particle, as compressed rows.
#[derive(Clone, Debug, Default)]
pub struct NeighborList {
    /// Row `i` is `index[start[i]..start[i + 1]]`.
    pub start: Vec<usize>,
    /// Neighbour indices (never `i` itself), sorted ascending within a row.
    pub index: Vec<u32>,
    cell_of: Vec<usize>,
    cell_start: Vec<usize>,
    sorted: Vec<u32>,
    counts: Vec<usize>,
    parts: Vec<Vec<u32>>,
    /// Rank of each cell among the occupied ones (`u32::MAX` if empty).
    cell_rank: Vec<u32>,
    /// The occupied cells, ascending.
    occupied: Vec<usize>,
    /// Per occupied cell, the particles of its block of `3^D` cells, ascending.
    cell_blocks: Vec<Vec<u32>>,
}

impl NeighborList {
    pub fn new() -> Self {
        Self::default()
    }

    /// Neighbours of particle `i`.
    #[inline]
    pub fn of(&self, i: usize) -> &[u32] {
        &self.index[self.start[i]..self.start[i + 1]]
    }

    /// Total number of stored pairs (each pair twice).
    pub fn pairs(&self) -> usize {
        self.index.len()
    }

    /// Rebuild for `pos` with search radius `radius`.
    pub fn build<const D: usize>(&mut self, pos: &[Vector<D>], radius: f64) {
        let n = pos.len();
        self.start.clear();
        self.index.clear();
        if n == 0 {
            self.start.push(0);
            return;
        }
        let mut lo = pos[0];
        let mut hi = pos[0];
        for x in pos {
            for c in 0..D {
                lo[c] = lo[c].min(x[c]);
                hi[c] = hi[c].max(x[c]);
            }
        }
        let inv = 1.0 / radius;
        let dims = capped_dims(&lo, &hi, inv, n);
        let cell_coord = |x: &Vector<D>| -> [usize; D] {
            let mut k = [0usize; D];
            for c in 0..D {
                k[c] = (((x[c] - lo[c]) * inv) as usize).min(dims[c] - 1);
            }
            k
        };
        let linear = |k: &[usize; D]| -> usize {
            let mut id = 0;
            for c in (0..D).rev() {
                id = id * dims[c] + k[c];
            }
            id
        };
        let ncells: usize = dims.iter().product();
        self.cell_of.clear();
        self.cell_of
            .extend(pos.iter().map(|x| linear(&cell_coord(x))));
        self.cell_start.clear();
        self.cell_start.resize(ncells + 1, 0);
        for &c in &self.cell_of {
            self.cell_start[c + 1] += 1;
        }
        for c in 0..ncells {
            self.cell_start[c + 1] += self.cell_start[c];
        }
        self.sorted.clear();
        self.sorted.resize(n, 0);
        {
            let mut fill = self.cell_start.clone();
            for (i, &c) in self.cell_of.iter().enumerate() {
                self.sorted[fill[c]] = i as u32;
                fill[c] += 1;
            }
        }
        // Per occupied cell, the particles of its `3^D` block of cells, sorted ascending:
        // one sort per cell instead of one per particle, and the rows filtered from it
        // come out sorted.
        self.cell_rank.clear();
        self.cell_rank.resize(ncells, u32::MAX);
        self.occupied.clear();
        for c in 0..ncells {
            if self.cell_start[c + 1] > self.cell_start[c] {
                self.cell_rank[c] = self.occupied.len() as u32;
                self.occupied.push(c);
            }
        }
        let cell_start = &self.cell_start;
        let sorted = &self.sorted;
        let mut cell_blocks = std::mem::take(&mut self.cell_blocks);
        cell_blocks.resize_with(self.occupied.len(), Vec::new);
        cell_blocks
            .par_iter_mut()
            .zip(&self.occupied)
            .for_each(|(list, &cell)| {
                let mut k = [0usize; D];
                let mut rest = cell;
                for c in 0..D {
                    k[c] = rest % dims[c];
                    rest /= dims[c];
                }
                let mut lo_k = [0usize; D];
                let mut span = [0usize; D];
                for c in 0..D {
                    lo_k[c] = k[c].saturating_sub(1);
                    span[c] = (k[c] + 1).min(dims[c] - 1) - lo_k[c] + 1;
                }
                list.clear();
                let total: usize = span.iter().product();
                for t in 0..total {
                    let mut rest = t;
                    let mut kk = [0usize; D];
                    for c in 0..D {
                        kk[c] = lo_k[c] + rest % span[c];
                        rest /= span[c];
                    }
                    let id = linear(&kk);
                    list.extend_from_slice(&sorted[cell_start[id]..cell_start[id + 1]]);
                }
                list.sort_unstable();
            });
        let r2 = radius * radius;
        let (cell_of, cell_rank) = (&self.cell_of, &self.cell_rank);
        let cell_blocks_ref = &cell_blocks;
        // Append the neighbours of `i` to `buf`, ascending: its cell's block filtered by
        // distance, with a branch-free compaction (every member is written at `k`, which
        // only advances for the neighbours).
        let visit = |i: usize, buf: &mut Vec<u32>| {
            let xi = &pos[i];
            let list = &cell_blocks_ref[cell_rank[cell_of[i]] as usize];
            let mut k = buf.len();
            buf.resize(k + list.len(), 0);
            for &j in list {
                buf[k] = j;
                let near = j as usize != i && (pos[j as usize] - xi).norm_squared() < r2;
                k += usize::from(near);
            }
            buf.truncate(k);
        };
        // One pass: fixed blocks of particles collect their rows into their own buffers
        // (in parallel), which are then concatenated in block order.
        const BLOCK: usize = 256;
        let blocks = n.div_ceil(BLOCK);
        let mut parts = std::mem::take(&mut self.parts);
        parts.resize_with(blocks, Vec::new);
        self.counts.clear();
        self.counts.resize(n, 0);
        parts
            .par_iter_mut()
            .zip(self.counts.par_chunks_mut(BLOCK))
            .enumerate()
            .for_each(|(b, (buf, counts))| {
                buf.clear();
                for (k, cnt) in counts.iter_mut().enumerate() {
                    let i = b * BLOCK + k;
                    let s = buf.len();
                    visit(i, buf);
                    *cnt = buf.len() - s;
                }
            });
        self.start.resize(n + 1, 0);
        self.start[0] = 0;
        for i in 0..n {
            self.start[i + 1] = self.start[i] + self.counts[i];
        }
        self.index.reserve(self.start[n]);
        for buf in &parts {
            self.index.extend_from_slice(buf);
        }
        self.parts = parts;
        self.cell_blocks = cell_blocks;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;

    #[test]
    fn matches_brute_force() {
        let mut rng = SplitMix64::new(7);
        let pos: Vec<Vector<3>> = (0..500)
            .map(|_| Vector::<3>::new(rng.next_f64(), rng.next_f64(), rng.next_f64() * 0.3))
            .collect();
        let mut nl = NeighborList::new();
        nl.build(&pos, 0.15);
        for i in 0..pos.len() {
            let brute: Vec<u32> = (0..pos.len())
                .filter(|&j| j != i && (pos[j] - pos[i]).norm() < 0.15)
                .map(|j| j as u32)
                .collect();
            assert_eq!(nl.of(i), &brute[..], "particle {i}");
        }
    }

    /// Points far apart (a runaway particle at 1e300, a pair at 1e12): both grids cap
    /// their cells, neither panics, and the searches stay exact.
    #[test]
    fn far_away_points_keep_the_search_exact() {
        let pos: Vec<Vector<2>> = [
            (0.0, 0.0),
            (0.05, 0.0),
            (1e12, 0.0),
            (1e12 + 0.05, 0.0),
            (1e300, 1.0),
        ]
        .iter()
        .map(|&(x, y)| Vector::<2>::new(x, y))
        .collect();
        let mut nl = NeighborList::new();
        nl.build(&pos, 0.1);
        assert_eq!(nl.of(0), &[1]);
        assert_eq!(nl.of(2), &[3]);
        assert!(nl.of(4).is_empty());
        let grid = PointGrid::new(&pos, 0.1);
        let mut found = Vec::new();
        grid.for_each_within(&Vector::<2>::new(1e12 + 0.01, 0.0), 0.1, |p| {
            found.push(p.x)
        });
        found.sort_by(f64::total_cmp);
        assert_eq!(found, vec![1e12, 1e12 + 0.05]);
        let mut near0 = 0;
        grid.for_each_within(&Vector::<2>::new(-0.05, 0.0), 0.1, |_| near0 += 1);
        assert_eq!(near0, 1);
    }
}

/// A static point set hashed into cubic cells, for radius queries from arbitrary points
/// (dummy particles queried from grid nodes in the `C_m` precomputation).
#[derive(Clone, Debug)]
pub struct PointGrid<const D: usize> {
    lo: Vector<D>,
    inv: f64,
    dims: [usize; D],
    cell_start: Vec<usize>,
    points: Vec<Vector<D>>,
}

impl<const D: usize> PointGrid<D> {
    /// Hash `points` into cells of size `cell`.
    pub fn new(points: &[Vector<D>], cell: f64) -> Self {
        let mut lo = Vector::<D>::repeat(0.0);
        let mut hi = Vector::<D>::repeat(0.0);
        if let Some(first) = points.first() {
            lo = *first;
            hi = *first;
        }
        for x in points {
            for c in 0..D {
                lo[c] = lo[c].min(x[c]);
                hi[c] = hi[c].max(x[c]);
            }
        }
        let inv = 1.0 / cell;
        // Coordinates are clamped to the capped grid, points and queries alike.
        let dims = capped_dims(&lo, &hi, inv, points.len());
        let mut grid = Self {
            lo,
            inv,
            dims,
            cell_start: Vec::new(),
            points: Vec::new(),
        };
        let ncells: usize = dims.iter().product();
        let ids: Vec<usize> = points.iter().map(|x| grid.cell_id(x)).collect();
        let mut start = vec![0usize; ncells + 1];
        for &c in &ids {
            start[c + 1] += 1;
        }
        for c in 0..ncells {
            start[c + 1] += start[c];
        }
        let mut fill = start.clone();
        let mut sorted = vec![Vector::<D>::zeros(); points.len()];
        for (x, &c) in points.iter().zip(&ids) {
            sorted[fill[c]] = *x;
            fill[c] += 1;
        }
        grid.cell_start = start;
        grid.points = sorted;
        grid
    }

    fn coord(&self, x: &Vector<D>) -> [i64; D] {
        let mut k = [0i64; D];
        for c in 0..D {
            let v = ((x[c] - self.lo[c]) * self.inv).floor();
            k[c] = (v.max(0.0) as i64).min(self.dims[c] as i64 - 1);
        }
        k
    }

    fn cell_id(&self, x: &Vector<D>) -> usize {
        let k = self.coord(x);
        let mut id = 0;
        for c in (0..D).rev() {
            id = id * self.dims[c] + (k[c].clamp(0, self.dims[c] as i64 - 1) as usize);
        }
        id
    }

    /// Call `f` with every stored point within `radius` of `x`.
    pub fn for_each_within(&self, x: &Vector<D>, radius: f64, mut f: impl FnMut(&Vector<D>)) {
        if self.points.is_empty() {
            return;
        }
        let reach = (radius * self.inv).ceil() as i64;
        let r2 = radius * radius;
        cells_within(&self.dims, &self.coord(x), reach, |id| {
            for p in &self.points[self.cell_start[id]..self.cell_start[id + 1]] {
                if (p - x).norm_squared() < r2 {
                    f(p);
                }
            }
        });
    }
}

/// The cells per axis of a grid of cell size `1 / inv` over `[lo, hi]` for `n` points,
/// capped so a runaway point cannot blow up memory. Coordinates are then clamped to the
/// grid, which keeps points within one cell size in adjacent cells (clamping is a monotone
/// contraction): searches stay exact, only slower. The span is compared as a float: a
/// far-away point's span saturates `as usize`, and the `+ 1` would wrap to an empty grid.
fn capped_dims<const D: usize>(lo: &Vector<D>, hi: &Vector<D>, inv: f64, n: usize) -> [usize; D] {
    let cap = ((8 * n).max(1 << 20) as f64).powf(1.0 / D as f64) as usize;
    std::array::from_fn(|c| {
        let span = ((hi[c] - lo[c]) * inv).floor();
        if span.is_finite() && span < cap as f64 {
            span as usize + 1
        } else {
            cap
        }
    })
}

/// Call `f` with the linear id (last axis slowest) of every cell of a `dims` grid within
/// `reach` cells of the cell `k` along each axis (`k` may lie outside the grid).
pub(crate) fn cells_within<const D: usize>(
    dims: &[usize; D],
    k: &[i64; D],
    reach: i64,
    mut f: impl FnMut(usize),
) {
    let mut lo_k = [0usize; D];
    let mut span = [0usize; D];
    for c in 0..D {
        let a = (k[c] - reach).max(0);
        let b = (k[c] + reach).min(dims[c] as i64 - 1);
        if b < a {
            return;
        }
        lo_k[c] = a as usize;
        span[c] = (b - a + 1) as usize;
    }
    let total: usize = span.iter().product();
    for t in 0..total {
        let mut rest = t;
        let mut kk = [0usize; D];
        for c in 0..D {
            kk[c] = lo_k[c] + rest % span[c];
            rest /= span[c];
        }
        let id = (0..D).rev().fold(0, |id, c| id * dims[c] + kk[c]);
        f(id);
    }
}
