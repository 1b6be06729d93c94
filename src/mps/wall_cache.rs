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

    /// Record an evaluation of every particle: signed distances `s` at `xs` (the lengths
    /// must be the cache's).
    pub fn record_all(&mut self, xs: &[Vector<D>], s: &[f64]) {
        assert!(xs.len() == self.len() && s.len() == self.len());
        let cap = self.cap;
        for ((r, d), (x, &si)) in self
            .reference
            .iter_mut()
            .zip(self.distance.iter_mut())
            .zip(xs.iter().zip(s))
        {
            (Entry {
                reference: r,
                distance: d,
                cap,
            })
            .record(x, si);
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
