//! Free surface by number density (Koshizuka & Oka 1996; the criterion of Kanetsuki &
//! Nakata, Sec. 2.1, with `beta = 0.97`): `n*_i < beta n0` means `p_i = 0`.

use crate::geometry::Vector;
use crate::mps::models::FreeSurfaceModel;
use crate::mps::wall_terms::WallSample;

/// `n*_i < beta n0`.
#[derive(Clone, Copy, Debug)]
pub struct NumberDensity {
    /// `beta n0`.
    beta_n0: f64,
}

impl NumberDensity {
    /// The test `n*_i < beta_n0` (`beta_n0 = beta n0`).
    pub fn new(beta_n0: f64) -> Self {
        Self { beta_n0 }
    }
}

impl<const D: usize> FreeSurfaceModel<D> for NumberDensity {
    #[inline]
    fn is_surface(
        &self,
        _i: usize,
        n: f64,
        _pos: &[Vector<D>],
        _near: &[u32],
        _weights: &[f64],
        _wall: &WallSample<D>,
    ) -> bool {
        n < self.beta_n0
    }
}
