//! Free surface by number density and neighbour distribution: `n*_i < beta n0` (Koshizuka
//! & Oka 1996) and an asymmetric neighbourhood,
//! `|(1/n0) sum_j (x_j - x_i) w_ij + S(d_i) n_i| > alpha l`, the auxiliary condition of
//! Khayyer, Gotoh & Shao (2009) (`alpha = 0.2`), with the wall's first moment `S` of the
//! flat-wall table: interior particles that lost a neighbour keep their pressure.

use crate::geometry::Vector;
use crate::mps::models::FreeSurfaceModel;
use crate::mps::wall_terms::WallSample;

/// `n*_i < beta n0` and `|(1/n0) sum_j (x_j - x_i) w_ij + S n| > alpha l`.
#[derive(Clone, Copy, Debug)]
pub struct Distribution {
    /// `beta n0`.
    beta_n0: f64,
    n0: f64,
    alpha: f64,
    /// The particle spacing `l`.
    spacing: f64,
}

impl Distribution {
    /// The test with `beta_n0 = beta n0`, the lattice's `n0`, `alpha` and the spacing `l`.
    pub fn new(beta_n0: f64, n0: f64, alpha: f64, spacing: f64) -> Self {
        Self {
            beta_n0,
            n0,
            alpha,
            spacing,
        }
    }
}

impl<const D: usize> FreeSurfaceModel<D> for Distribution {
    #[inline]
    fn is_surface(
        &self,
        i: usize,
        n: f64,
        pos: &[Vector<D>],
        near: &[u32],
        weights: &[f64],
        wall: &WallSample<D>,
    ) -> bool {
        n < self.beta_n0 && {
            let xi = pos[i];
            // The wall's virtual particles lie along `-n`: their first moment is `S(d) n`
            // (`S < 0`).
            let mut m = Vector::<D>::zeros();
            for (_, n, v) in wall.surfaces() {
                m += n * v.first_moment;
            }
            for (&j, &w) in near.iter().zip(weights) {
                m += (pos[j as usize] - xi) * w;
            }
            m.norm() / self.n0 > self.alpha * self.spacing
        }
    }
}
