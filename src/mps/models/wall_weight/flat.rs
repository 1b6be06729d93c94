//! The flat-wall model of Nakata & Sakamoto (2015), the "previous method" of Kanetsuki &
//! Nakata (Sec. 2.1, Eq. 5): the wall's number density and moments are those of a flat
//! wall at the particle's distance, `n_iw = W(d_i)`, read from the
//! [`FlatWallTable`] (dummy particles on a regular lattice filling the half space behind
//! a flat wall).

use crate::boundary::FlatWallTable;
use crate::geometry::Vector;
use crate::mps::models::WallWeightModel;
use crate::mps::wall_terms::{Extra, WallSample};

/// `n_iw = W(d_i)` and the flat moments `S, G, T_nn, T_tt` at `d_i`, no correction
/// (`C_i = 1`).
#[derive(Clone, Copy, Debug)]
pub struct Flat<'a> {
    table: &'a FlatWallTable,
}

impl<'a> Flat<'a> {
    pub fn new(table: &'a FlatWallTable) -> Self {
        Self { table }
    }
}

impl<const D: usize> WallWeightModel<D> for Flat<'_> {
    #[inline]
    fn reach(&self) -> f64 {
        self.table.re()
    }

    /// The table at `max(d, 0)` (a particle behind the wall takes the value on it). This
    /// is [`super::Corrected`] with all correction ratios 1, without the products by 1
    /// (exact in floating point, so the values are the same bits).
    #[inline]
    fn sample(&self, _x: &Vector<D>, distance: f64, normal: Vector<D>) -> WallSample<D> {
        if distance >= self.table.re() {
            return WallSample::far();
        }
        WallSample::single(distance, normal, 1.0, self.table.eval(distance.max(0.0)))
    }

    /// Each surface's own flat sums: `n_iw = sum_k W(d_k)`.
    fn corner(&self, nearest: WallSample<D>, extra: &[(f64, Vector<D>)]) -> WallSample<D> {
        let mut s = nearest;
        for (e, &(d, n)) in s.extra.iter_mut().zip(extra) {
            *e = Extra {
                distance: d,
                normal: n,
                values: self.table.eval(d.max(0.0)),
            };
        }
        s
    }
}
