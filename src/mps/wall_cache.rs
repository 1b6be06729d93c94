//! Skipping the wall evaluation of particles certainly far from the wall.
//!
//! Each particle remembers the position of its last wall evaluation and the signed
//! distance found there. A later query at `x` for a threshold `t` is answered "at least
//! `t` away" without evaluating the wall when `d_last - K |x - x_last| >= t`, i.e. while the
//! particle moved less than `(d_last - t) / K` since. With a true distance (1-Lipschitz)
//! `K = 1` would do; the first-order estimate `f / |grad f|` of a curved wall can shrink a
//! little faster than the displacement, hence the safety factor `K = 2`. Stored distances
//! are capped (`cap`), so every particle is re-evaluated after a bounded displacement, also
//! where the estimate is infinite (vanishing gradient).

use crate::geometry::Vector;

/// Lipschitz safety factor of the distance estimate.
const K: f64 = 2.0;

#[derive(Clone, Debug, Default)]
pub struct WallCache<const D: usize> {
    reference: Vec<Vector<D>>,
    distance: Vec<f64>,
    cap: f64,
}

/// One particle's entry.
pub struct Entry<'a, const D: usize> {
    reference: &'a mut Vector<D>,
    distance: &'a mut f64,
    cap: f64,
}

impl<const D: usize> WallCache<D> {
    /// Forget everything (the wall changed) and size for `n` particles; distances beyond
    /// `cap` are stored as `cap`.
    pub fn reset(&mut self, n: usize, cap: f64) {
        self.reference.clear();
        self.reference.resize(n, Vector::<D>::zeros());
        self.distance.clear();
        self.distance.resize(n, f64::NEG_INFINITY);
        self.cap = cap;
    }

    pub fn len(&self) -> usize {
        self.distance.len()
    }

    /// Whether particle `i`, now at `x`, is certainly at a signed distance of at least `t`
    /// ([`Entry::certainly_beyond`]); `false` for a particle the cache does not hold.
    #[inline]
    pub fn certainly_beyond(&self, i: usize, x: &Vector<D>, t: f64) -> bool {
        match (self.distance.get(i), self.reference.get(i)) {
            (Some(&d), Some(r)) => beyond(d, r, x, t),
            _ => false,
        }
    }

    pub fn is_empty(&self) -> bool {
        self.distance.is_empty()
    }

    /// Per-particle entries for rayon, in particle order.
    pub fn par_entries(
        &mut self,
    ) -> impl rayon::iter::IndexedParallelIterator<Item = Entry<'_, D>> {
        use rayon::prelude::*;
        let cap = self.cap;
        self.reference
            .par_iter_mut()
            .zip(self.distance.par_iter_mut())
            .map(move |(reference, distance)| Entry {
                reference,
                distance,
                cap,
            })
    }
}

impl<const D: usize> Entry<'_, D> {
    /// Whether the particle at `x` is certainly at a signed distance of at least `t`.
    #[inline]
    pub fn certainly_beyond(&self, x: &Vector<D>, t: f64) -> bool {
        beyond(*self.distance, self.reference, x, t)
    }

    /// Record an evaluation: signed distance `s` at `x`.
    #[inline]
    pub fn record(&mut self, x: &Vector<D>, s: f64) {
        *self.reference = *x;
        *self.distance = if s.is_nan() {
            f64::NEG_INFINITY
        } else {
            s.min(self.cap)
        };
    }
}

/// Whether a particle whose last evaluation at `reference` found the distance `d` is,
/// at `x`, certainly at a signed distance of at least `t`.
#[inline]
fn beyond<const D: usize>(d: f64, reference: &Vector<D>, x: &Vector<D>, t: f64) -> bool {
    d > t && d - K * (x - reference).norm() >= t
}

/// Lower bounds of the signed wall distances of the points `xs[i]` with `far(i)`, from one
/// evaluation per block: the points are binned into cubes of side `side`, and a cube whose
/// centre `c` lies at a finite signed distance `d_c` bounds each of its points `x` by
/// `d_c - K |x - c|` (the Lipschitz bound of [`WallCache`], with its safety factor).
/// Returns that bound where it is at least `t`, `NaN` for every other point (evaluate it
/// itself): a changed wall's distance is then needed only where it may lie within `t`
/// (`Simulation::wall_distances_changed`).
pub fn block_bounds<const D: usize>(
    xs: &[Vector<D>],
    far: impl Fn(usize) -> bool + Sync,
    side: f64,
    t: f64,
    distance: impl Fn(&Vector<D>) -> f64 + Sync,
) -> Vec<f64> {
    use rayon::prelude::*;
    let mut out = vec![f64::NAN; xs.len()];
    let idx: Vec<usize> = (0..xs.len()).into_par_iter().filter(|&i| far(i)).collect();
    let Some(blocks) = Blocks::of(xs, &idx, side) else {
        return out;
    };
    let filled: Vec<usize> = (0..blocks.count())
        .filter(|&b| !blocks.members(b).is_empty())
        .collect();
    let at_centres: Vec<(Vector<D>, f64)> = filled
        .par_iter()
        .map(|&b| {
            let c = blocks.centre(xs[blocks.members(b)[0]]);
            (c, distance(&c))
        })
        .collect();
    for ((c, d), &b) in at_centres.into_iter().zip(&filled) {
        for &i in blocks.members(b) {
            let bound = d - K * (xs[i] - c).norm();
            if d.is_finite() && bound >= t {
                out[i] = bound;
            }
        }
    }
    out
}

/// Points binned into cubes of a side (a counting sort over the cubes of their bounding
/// box).
struct Blocks<const D: usize> {
    lo: Vector<D>,
    side: f64,
    /// The points of cube `b` are `order[start[b]..start[b + 1]]`.
    start: Vec<usize>,
    order: Vec<usize>,
}

impl<const D: usize> Blocks<D> {
    /// The points `xs[i]` for `i` in `idx`; `None` when there are none, or when their box
    /// holds more cubes than a few per point (points strewn far apart: evaluate each).
    fn of(xs: &[Vector<D>], idx: &[usize], side: f64) -> Option<Self> {
        let first = xs[*idx.first()?];
        let (lo, hi) = idx.iter().fold((first, first), |(lo, hi), &i| {
            (lo.inf(&xs[i]), hi.sup(&xs[i]))
        });
        let dims: Vec<f64> = (0..D)
            .map(|k| ((hi[k] - lo[k]) / side).floor() + 1.0)
            .collect();
        let cubes: f64 = dims.iter().product();
        // (`NaN` for points at non-finite positions: no blocks either.)
        if cubes.is_nan() || cubes > (4 * idx.len() + 64) as f64 {
            return None;
        }
        let mut blocks = Self {
            lo,
            side,
            start: vec![0; cubes as usize + 1],
            order: vec![0; idx.len()],
        };
        let stride: Vec<usize> = (0..D)
            .map(|k| dims[k + 1..].iter().product::<f64>() as usize)
            .collect();
        let cube = |x: &Vector<D>| -> usize {
            (0..D)
                .map(|k| {
                    (((x[k] - lo[k]) / side).floor() as usize).min(dims[k] as usize - 1) * stride[k]
                })
                .sum()
        };
        let of: Vec<usize> = idx.iter().map(|&i| cube(&xs[i])).collect();
        for &b in &of {
            blocks.start[b + 1] += 1;
        }
        for b in 0..cubes as usize {
            blocks.start[b + 1] += blocks.start[b];
        }
        let mut next = blocks.start.clone();
        for (&i, &b) in idx.iter().zip(&of) {
            blocks.order[next[b]] = i;
            next[b] += 1;
        }
        Some(blocks)
    }

    fn count(&self) -> usize {
        self.start.len() - 1
    }

    fn members(&self, b: usize) -> &[usize] {
        &self.order[self.start[b]..self.start[b + 1]]
    }

    /// The centre of the cube holding `x`.
    fn centre(&self, x: Vector<D>) -> Vector<D> {
        x.map_with_location(|k, _, v| {
            let n = ((v - self.lo[k]) / self.side).floor();
            self.lo[k] + (n + 0.5) * self.side
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Random points in the disc of radius 0.4, the paper's circle's signed distance.
    fn disc() -> (Vec<Vector<2>>, impl Fn(&Vector<2>) -> f64 + Sync) {
        let mut rng = crate::rng::SplitMix64::new(7);
        let xs: Vec<Vector<2>> = (0..3000)
            .map(|_| Vector::<2>::new(rng.uniform(-0.4, 0.4), rng.uniform(-0.4, 0.4)))
            .filter(|x| x.norm() < 0.4)
            .collect();
        (xs, |x: &Vector<2>| 0.4 - x.norm())
    }

    #[test]
    fn block_bounds_are_lower_bounds_beyond_the_threshold() {
        let (xs, distance) = disc();
        let (side, t) = (0.031, 0.031);
        let far = |i: usize| distance(&xs[i]) > 0.062;
        let b = block_bounds(&xs, far, side, t, &distance);
        let mut bounded = 0;
        for (i, x) in xs.iter().enumerate() {
            if b[i].is_nan() {
                continue;
            }
            bounded += 1;
            assert!(far(i), "a point not asked for got a bound");
            assert!(
                b[i] >= t && b[i] <= distance(x),
                "{} at distance {}",
                b[i],
                distance(x)
            );
        }
        // Most of the far points (|x| < 0.338) are bounded without their own evaluation:
        // all those more than t + K side / sqrt(2) + side / sqrt(2) inside.
        let deep = xs.iter().filter(|x| distance(x) > t + 3.0 * side).count();
        assert!(bounded >= deep, "{bounded} bounded, {deep} deep inside");
    }

    #[test]
    fn block_bounds_evaluate_each_point_when_strewn_apart() {
        // Two clusters a kilometre apart: their box holds millions of cubes, so no block
        // is made (every point is evaluated itself), and a vanishing-gradient centre
        // (an infinite distance) bounds nothing.
        let xs = vec![Vector::<2>::zeros(), Vector::<2>::new(1000.0, 1000.0)];
        let b = block_bounds(&xs, |_| true, 0.03, 0.03, |_| 1.0);
        assert!(b.iter().all(|v| v.is_nan()));
        let b = block_bounds(&xs[..1], |_| true, 0.03, 0.03, |_| f64::INFINITY);
        assert!(b[0].is_nan());
    }
}
