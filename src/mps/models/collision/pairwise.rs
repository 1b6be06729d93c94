//! The collision model of Zhang et al. (2017) as in MPS-Basic: approaching particle pairs
//! closer than `collision_distance l` exchange normal momentum with restitution `e`;
//! particles closer than `wall_collision_distance l` to the wall and moving into it (relative
//! to the possibly moving wall) have their normal velocity reflected with restitution `e`.

use crate::geometry::Vector;
use crate::mps::models::CollisionModel;
use crate::mps::settings::Settings;

/// Pairwise normal-momentum exchange and wall reflection, restitution `e`.
#[derive(Clone, Copy, Debug)]
pub struct Pairwise {
    /// Particle-particle collision distance [m].
    distance: f64,
    /// Particle-wall collision distance [m].
    wall_distance: f64,
    /// Restitution coefficient `e`.
    restitution: f64,
}

impl Pairwise {
    /// The model of the settings' collision distances (fractions of `l`) and restitution.
    pub fn new<const D: usize>(s: &Settings<D>) -> Self {
        let l = s.spacing;
        Self {
            distance: s.collision_distance * l,
            wall_distance: s.wall_collision_distance * l,
            restitution: s.restitution,
        }
    }
}

impl<const D: usize> CollisionModel<D> for Pairwise {
    #[inline]
    fn wall_reach(&self) -> f64 {
        self.wall_distance
    }

    /// `dv_i = -sum_j (1 + e)/2 ((v_i - v_j) . r_ij / |r_ij|) r_ij / |r_ij|` over the
    /// neighbours `j` closer than the collision distance and approaching (`r_ij = x_j - x_i`).
    #[inline]
    fn particle_part(
        &self,
        i: usize,
        pos: &[Vector<D>],
        vel: &[Vector<D>],
        near: &[u32],
        dist2: &[f64],
    ) -> Vector<D> {
        let (cd, e) = (self.distance, self.restitution);
        let (xi, vi) = (pos[i], vel[i]);
        let mut d = Vector::<D>::zeros();
        // `dist2` is `(x_j - x_i).norm_squared()`, as `r` below gives it.
        for (&j, &dist2) in near.iter().zip(dist2) {
            if dist2 < cd * cd && dist2 > 0.0 {
                let j = j as usize;
                let r = pos[j] - xi;
                let dist = dist2.sqrt();
                let approach = (vi - vel[j]).dot(&r) / dist;
                if approach > 0.0 {
                    d -= r * (0.5 * (1.0 + e) * approach / dist);
                }
            }
        }
        d
    }

    /// `dv -= (1 + e) (v . n - u_w) n` when closer than the wall collision distance and
    /// moving into the wall.
    #[inline]
    fn wall_part(
        &self,
        mut dv: Vector<D>,
        v: Vector<D>,
        distance: f64,
        normal: Vector<D>,
        wall_speed: f64,
    ) -> Vector<D> {
        if distance < self.wall_distance {
            // Normal velocity relative to the (possibly moving) wall.
            let into = v.dot(&normal) - wall_speed;
            if into < 0.0 {
                dv -= normal * ((1.0 + self.restitution) * into);
            }
        }
        dv
    }
}
