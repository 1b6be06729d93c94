//! Particles hashed into cubic cells over a fixed box, for radius queries from wall
//! elements that return the particles' indices (the crate's
//! [`crate::neighbors::PointGrid`] returns positions only, and the simulation keeps its
//! neighbour lists to itself).

use crate::geometry::{Aabb, Vector};
use crate::neighbors::cells_within;

/// Largest number of cells; a box that would need more gets larger cells.
const MAX_CELLS: usize = 1 << 22;

/// Particle indices counting-sorted into the cells of a box; particles outside the box
/// (or with a non-finite position) are left out.
#[derive(Clone, Debug)]
pub(crate) struct ParticleGrid<const D: usize> {
    lo: Vector<D>,
    inv: f64,
    dims: [usize; D],
    /// Cell `c` holds `order[cell_start[c]..cell_start[c + 1]]`.
    cell_start: Vec<usize>,
    order: Vec<u32>,
    cell_of: Vec<usize>,
}

impl<const D: usize> ParticleGrid<D> {
    /// An empty grid over `region` with cells of size `cell` (at least; larger when the
    /// box would need more than `MAX_CELLS` cells).
    pub fn new(region: &Aabb<D>, cell: f64) -> Self {
        let ext = region.extent();
        let mut cell = cell;
        let count = |cell: f64| -> [usize; D] {
            std::array::from_fn(|k| ((ext[k].max(0.0) / cell).floor() as usize).saturating_add(1))
        };
        while count(cell)
            .iter()
            .try_fold(1usize, |a, &n| a.checked_mul(n))
            .is_none_or(|n| n > MAX_CELLS)
        {
            cell *= 2.0;
        }
        let dims = count(cell);
        Self {
            lo: region.min,
            inv: 1.0 / cell,
            dims,
            cell_start: vec![0; dims.iter().product::<usize>() + 1],
            order: Vec::new(),
            cell_of: Vec::new(),
        }
    }

    fn coord(&self, x: &Vector<D>) -> [i64; D] {
        std::array::from_fn(|k| ((x[k] - self.lo[k]) * self.inv).floor() as i64)
    }

    fn linear(&self, k: &[usize; D]) -> usize {
        (0..D).rev().fold(0, |id, c| id * self.dims[c] + k[c])
    }

    /// The cell of `x`, `None` outside the box.
    fn cell(&self, x: &Vector<D>) -> Option<usize> {
        let k = self.coord(x);
        let mut u = [0usize; D];
        for c in 0..D {
            if !(0..self.dims[c] as i64).contains(&k[c]) {
                return None;
            }
            u[c] = k[c] as usize;
        }
        Some(self.linear(&u))
    }

    /// Hash `pos` (reusing the buffers).
    pub fn fill(&mut self, pos: &[Vector<D>]) {
        const OUT: usize = usize::MAX;
        let mut cell_of = std::mem::take(&mut self.cell_of);
        cell_of.clear();
        cell_of.extend(pos.iter().map(|x| self.cell(x).unwrap_or(OUT)));
        self.cell_start.iter_mut().for_each(|s| *s = 0);
        for &c in cell_of.iter().filter(|&&c| c != OUT) {
            self.cell_start[c + 1] += 1;
        }
        for c in 1..self.cell_start.len() {
            self.cell_start[c] += self.cell_start[c - 1];
        }
        let inside = *self.cell_start.last().unwrap_or(&0);
        self.order.clear();
        self.order.resize(inside, 0);
        // Fill from the back, decrementing the ends: the starts are left in place.
        let mut end: Vec<usize> = self.cell_start[1..].to_vec();
        for (i, &c) in cell_of.iter().enumerate().rev() {
            if c != OUT {
                end[c] -= 1;
                self.order[end[c]] = i as u32;
            }
        }
        self.cell_of = cell_of;
    }

    /// Call `f(i, r)` for every hashed particle `i` at distance `r < radius` from `x`.
    pub fn for_each_within(
        &self,
        pos: &[Vector<D>],
        x: &Vector<D>,
        radius: f64,
        mut f: impl FnMut(usize, f64),
    ) {
        let reach = (radius * self.inv).ceil() as i64;
        let r2 = radius * radius;
        cells_within(&self.dims, &self.coord(x), reach, |id| {
            for &i in &self.order[self.cell_start[id]..self.cell_start[id + 1]] {
                let d2 = (pos[i as usize] - x).norm_squared();
                if d2 < r2 {
                    f(i as usize, d2.sqrt());
                }
            }
        });
    }
}
