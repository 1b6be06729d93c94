//! The fluid's centroid.

use crate::geometry::{ImplicitField, Vector};
use crate::mps::Simulation;

/// The mean particle position `x̄ = (1/N) Σ_i x_i` [m] (every particle has the same mass
/// `ρ l^D`, so this is the centre of mass); the zero vector when there are no particles.
pub fn centroid<const D: usize, F: ImplicitField<D>>(sim: &Simulation<D, F>) -> Vector<D> {
    let pos = &sim.particles().position;
    if pos.is_empty() {
        return Vector::<D>::zeros();
    }
    pos.iter().sum::<Vector<D>>() / pos.len() as f64
}
