//! The Laplacian model of the viscous term (Koshizuka & Oka 1996; Kanetsuki & Nakata,
//! Sec. 2.1): `<nu lap v>_i = nu 2D/(lambda n0) sum_j (v_j - v_i) w(|x_j - x_i|)`, plus
//! the wall part of a no-slip wall, `nu 2D/(lambda n0) (u_w - v_i) n_iw` with the wall's
//! normal velocity `u_w = u_n n` (free-slip walls have no wall part).

use crate::geometry::Vector;
use crate::kernel::LatticeConstants;
use crate::mps::models::ViscosityModel;
use crate::mps::pairs::for_each_near;
use crate::mps::settings::Settings;
use crate::mps::wall_terms::WallSample;

/// The MPS Laplacian of the velocity times `nu`, with a no-slip or free-slip wall.
#[derive(Clone, Copy, Debug)]
pub struct Laplacian {
    /// `nu 2D / (lambda n0)`.
    coef: f64,
    re: f64,
    no_slip: bool,
}

impl Laplacian {
    /// The model of the settings' `viscosity`, `re` and `no_slip`.
    pub fn new<const D: usize>(s: &Settings<D>, constants: LatticeConstants) -> Self {
        Self {
            coef: s.viscosity * 2.0 * D as f64 / (constants.lambda * constants.n0),
            re: s.re,
            no_slip: s.no_slip,
        }
    }
}

impl<const D: usize> ViscosityModel<D> for Laplacian {
    #[inline]
    fn acceleration(
        &self,
        i: usize,
        pos: &[Vector<D>],
        vel: &[Vector<D>],
        near: &[u32],
        wall: &WallSample<D>,
        wall_speed: f64,
    ) -> Vector<D> {
        let (xi, vi) = (pos[i], vel[i]);
        let mut lap = Vector::<D>::zeros();
        for_each_near(near, pos, &xi, self.re, |j, w| {
            if w > 0.0 {
                lap += (vel[j] - vi) * w;
            }
        });
        // Wall part: a no-slip wall, `nu 2D/(lambda n0) (u_w - v_i) n_iw`, with the wall's
        // normal velocity `u_w = u_n n`.
        if self.no_slip {
            let uw = wall.normal * wall_speed;
            lap += (uw - vi) * wall.density();
        }
        lap * self.coef
    }
}
