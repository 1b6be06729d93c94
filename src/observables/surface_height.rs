//! The free-surface height above a probe point (a wave gauge).

use super::gravity::{gravity, up_direction};
use crate::geometry::{ImplicitField, Vector};
use crate::mps::Simulation;

/// Free-surface height above `probe` [m]: with `e` the vertical ([`up_direction`] of
/// [`gravity`]) and `l` the particle spacing, over the particles `i` in the probe's
/// column, `|(x_i - probe) - ((x_i - probe)·e) e| < l` (horizontal distance below `l`),
/// that lie above it, `(x_i - probe)·e > 0`,
///
/// `h = max_i (x_i - probe)·e + l/2`
///
/// (the top of the highest particle, measured from the probe); 0 when the column above
/// the probe holds no particle (dry).
pub fn surface_height<const D: usize, F: ImplicitField<D>>(
    sim: &Simulation<D, F>,
    probe: &Vector<D>,
) -> f64 {
    let s = sim.settings();
    let (l, up) = (s.spacing, up_direction(&gravity(s)));
    let mut top: Option<f64> = None;
    for x in &sim.particles().position {
        let d = x - probe;
        let v = d.dot(&up);
        if v > 0.0 && (d - up * v).norm_squared() < l * l {
            top = Some(top.map_or(v, |t| t.max(v)));
        }
    }
    top.map_or(0.0, |t| t + 0.5 * l)
}
