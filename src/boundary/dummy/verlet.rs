//! Verlet neighbour lists (L. Verlet, "Computer 'experiments' on classical fluids",
//! Phys. Rev. 159, 98 (1967)) for the relaxation's iterations (shared helper, not itself a
//! published method): per point, the candidates within `radius + skin` at the last
//! rebuild, valid while no point has moved more than `skin / 2` since. The relaxation
//! moves each sample by at most `0.2 l` per iteration and far less once it has settled, so
//! the lists are rebuilt a few times instead of a grid per iteration.

use rayon::prelude::*;

use super::grid::PointGrid;
use crate::geometry::Vector;

/// Candidate lists of points against a set of targets (the points themselves, or a fixed
/// set).
pub(crate) struct VerletList<const D: usize> {
    radius: f64,
    skin: f64,
    /// The points' positions at the last rebuild.
    anchor: Vec<Vector<D>>,
    start: Vec<usize>,
    index: Vec<u32>,
    rebuilds: usize,
}

impl<const D: usize> VerletList<D> {
    /// Lists for queries within `radius`, with a margin of `skin`.
    pub(crate) fn new(radius: f64, skin: f64) -> Self {
        Self {
            radius,
            skin,
            anchor: Vec::new(),
            start: vec![0],
            index: Vec::new(),
            rebuilds: 0,
        }
    }

    /// Make the lists valid for `points` against `targets` (`None`: the points themselves,
    /// each without itself): rebuilt when the point count changed or a point moved more
    /// than half the skin since the last rebuild. Fixed targets must be the same set at
    /// every call.
    pub(crate) fn update(&mut self, points: &[Vector<D>], targets: Option<&[Vector<D>]>) {
        let stale = self.anchor.len() != points.len()
            || points
                .par_iter()
                .zip(&self.anchor)
                .any(|(p, a)| (p - a).norm_squared() > 0.25 * self.skin * self.skin);
        if !stale {
            return;
        }
        let reach = self.radius + self.skin;
        let others = targets.unwrap_or(points);
        let grid = PointGrid::from_points(reach, others);
        let self_list = targets.is_none();
        let rows: Vec<Vec<u32>> = points
            .par_iter()
            .enumerate()
            .map(|(i, x)| {
                let mut row = Vec::new();
                grid.for_each_within(others, x, reach, |j, _| {
                    if !(self_list && j == i) {
                        row.push(j as u32);
                    }
                });
                row
            })
            .collect();
        self.start.clear();
        self.start.push(0);
        self.index.clear();
        for row in &rows {
            self.index.extend_from_slice(row);
            self.start.push(self.index.len());
        }
        self.anchor.clear();
        self.anchor.extend_from_slice(points);
        self.rebuilds += 1;
    }

    /// The candidates of point `i` (a superset of the targets within `radius`).
    pub(crate) fn of(&self, i: usize) -> &[u32] {
        &self.index[self.start[i]..self.start[i + 1]]
    }

    /// How many times the lists were built.
    #[cfg(test)]
    pub(crate) fn rebuilds(&self) -> usize {
        self.rebuilds
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;

    /// The lists hold every pair within the radius while the points move less than half
    /// the skin, and are rebuilt once they move further.
    #[test]
    fn lists_cover_the_radius_until_rebuilt() {
        let mut rng = SplitMix64::new(3);
        let mut pts: Vec<Vector<2>> = (0..400)
            .map(|_| Vector::<2>::new(rng.uniform(0.0, 1.0), rng.uniform(0.0, 1.0)))
            .collect();
        let fixed: Vec<Vector<2>> = (0..100)
            .map(|_| Vector::<2>::new(rng.uniform(0.0, 1.0), rng.uniform(0.0, 1.0)))
            .collect();
        let (r, skin) = (0.08, 0.04);
        let mut own = VerletList::new(r, skin);
        let mut against = VerletList::new(r, skin);
        for step in 0..40 {
            own.update(&pts, None);
            against.update(&pts, Some(&fixed));
            for (i, x) in pts.iter().enumerate() {
                for (list, set, skip) in [(&own, &pts, Some(i)), (&against, &fixed, None)] {
                    let want: Vec<u32> = (0..set.len())
                        .filter(|&j| Some(j) != skip && (set[j] - x).norm() < r)
                        .map(|j| j as u32)
                        .collect();
                    let got = list.of(i);
                    assert!(
                        want.iter().all(|j| got.contains(j)),
                        "step {step}, point {i}"
                    );
                    assert!(skip.is_none_or(|s| !got.contains(&(s as u32))));
                }
            }
            // Each step moves every point by 0.005: a rebuild every few steps.
            for p in pts.iter_mut() {
                let a = rng.uniform(0.0, std::f64::consts::TAU);
                *p += Vector::<2>::new(a.cos(), a.sin()) * 0.005;
            }
        }
        // At least 5 steps between rebuilds (5 x 0.005 > skin / 2), fewer in practice.
        assert!(
            (2..=9).contains(&own.rebuilds()),
            "{} rebuilds",
            own.rebuilds()
        );
    }
}
