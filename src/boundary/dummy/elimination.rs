//! Greedy sample elimination to an exact sample count.
//!
//! C. Yuksel, "Sample Elimination for Generating Poisson Disk Sample Sets", Computer
//! Graphics Forum 34(2) (Eurographics 2015). Every sample gets the weight
//! `w_i = sum_j (1 - d_ij / (2 r_max))^alpha` over neighbours closer than `2 r_max`
//! (`alpha = 8`); the sample of largest weight (the one in the most crowded spot) is
//! removed and its neighbours' weights are updated, until `target` samples remain.
//!
//! Here it turns an over-dense Poisson disk set (sampled at a radius below the lattice
//! spacing) into a set with exactly the sample count of a lattice of spacing `l` over the
//! same area or volume; `2 r_max` is the nearest-neighbour distance of the densest packing
//! at that density (`l` on a curve, `l (2/sqrt 3)^(1/2)` hexagonal in 2D,
//! `2^(1/6) l` fcc in 3D). Fixed points (the surface samples, when thinning the volume)
//! add to the weights but are never removed.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use super::grid::PointGrid;
use crate::geometry::Vector;

const ALPHA: i32 = 8;

/// Nearest-neighbour distance of the densest packing of number density `1 / l^m` on an
/// `m`-dimensional manifold (`2 r_max` in Yuksel's notation).
pub fn packing_distance(spacing: f64, manifold_dim: usize) -> f64 {
    match manifold_dim {
        0 | 1 => spacing,
        2 => spacing * (2.0 / 3f64.sqrt()).sqrt(),
        3 => spacing * 2f64.powf(1.0 / 6.0),
        m => spacing * (m as f64).sqrt() / 2f64.sqrt(), // not used; a loose stand-in
    }
}

#[derive(PartialEq)]
struct Entry {
    w: f64,
    i: usize,
    version: u32,
}
impl Eq for Entry {}
impl PartialOrd for Entry {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Entry {
    fn cmp(&self, other: &Self) -> Ordering {
        self.w
            .total_cmp(&other.w)
            .then_with(|| other.i.cmp(&self.i))
            .then_with(|| self.version.cmp(&other.version))
    }
}

/// Removes samples from `points` (never from `fixed`) until `target` remain; returns the
/// survivors in their original order. `d_max = 2 r_max` is the weight support.
pub fn eliminate<const D: usize>(
    points: &[Vector<D>],
    fixed: &[Vector<D>],
    target: usize,
    d_max: f64,
) -> Vec<Vector<D>> {
    if points.len() <= target {
        return points.to_vec();
    }
    let weight = |d2: f64| {
        let x = 1.0 - d2.sqrt() / d_max;
        if x > 0.0 {
            x.powi(ALPHA)
        } else {
            0.0
        }
    };
    let grid = PointGrid::from_points(d_max, points);
    let fixed_grid = PointGrid::from_points(d_max, fixed);
    let mut neighbours: Vec<Vec<(u32, f64)>> = Vec::with_capacity(points.len());
    let mut w = vec![0.0; points.len()];
    for (i, p) in points.iter().enumerate() {
        let mut list = Vec::new();
        grid.for_each_within(points, p, d_max, |j, d2| {
            if j != i {
                let wij = weight(d2);
                list.push((j as u32, wij));
                w[i] += wij;
            }
        });
        fixed_grid.for_each_within(fixed, p, d_max, |_, d2| w[i] += weight(d2));
        neighbours.push(list);
    }
    let mut version = vec![0u32; points.len()];
    let mut removed = vec![false; points.len()];
    let mut heap: BinaryHeap<Entry> = w
        .iter()
        .enumerate()
        .map(|(i, &w)| Entry { w, i, version: 0 })
        .collect();
    let mut left = points.len();
    while left > target {
        let Some(e) = heap.pop() else { break };
        if removed[e.i] || e.version != version[e.i] {
            continue;
        }
        removed[e.i] = true;
        left -= 1;
        for &(j, wij) in &neighbours[e.i] {
            let j = j as usize;
            if !removed[j] {
                w[j] -= wij;
                version[j] += 1;
                heap.push(Entry {
                    w: w[j],
                    i: j,
                    version: version[j],
                });
            }
        }
    }
    points
        .iter()
        .zip(&removed)
        .filter(|(_, &r)| !r)
        .map(|(p, _)| *p)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;

    #[test]
    fn eliminates_to_exact_count_and_spreads() {
        let mut rng = SplitMix64::new(11);
        let pts: Vec<Vector<2>> = (0..4000)
            .map(|_| Vector::<2>::new(rng.next_f64(), rng.next_f64()))
            .collect();
        let out = eliminate(&pts, &[], 1000, packing_distance(1.0 / 1000f64.sqrt(), 2));
        assert_eq!(out.len(), 1000);
        let mut dmin = f64::INFINITY;
        for i in 0..out.len() {
            for j in i + 1..out.len() {
                dmin = dmin.min((out[i] - out[j]).norm());
            }
        }
        // Random points have dmin ~ 1e-4; elimination gives a Poisson-disk-like set.
        assert!(dmin > 0.3 / 1000f64.sqrt(), "{dmin}");
    }
}
