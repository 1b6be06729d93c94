//! The fluid's kinetic energy.

use crate::geometry::ImplicitField;
use crate::mps::Simulation;

/// `E = Σ_i ½ m |v_i|²` with the particle mass `m = ρ l^D` (`ρ` the density, `l` the
/// particle spacing) [J/m in 2D (per unit depth), J in 3D]; 0 without particles.
pub fn kinetic_energy<const D: usize, F: ImplicitField<D>>(sim: &Simulation<D, F>) -> f64 {
    let s = sim.settings();
    let mass = s.density * s.spacing.powi(D as i32);
    let v2: f64 = sim
        .particles()
        .velocity
        .iter()
        .map(|v| v.norm_squared())
        .sum();
    0.5 * mass * v2
}
