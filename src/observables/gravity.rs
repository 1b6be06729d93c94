//! Gravity and the vertical as the observables see them.

use crate::geometry::Vector;
use crate::mps::Settings;

/// The gravity the simulation applies (after its settling ramp): `settings.gravity` with
/// the gravity effect on, zero with it off [m/s²].
pub fn gravity<const D: usize>(settings: &Settings<D>) -> Vector<D> {
    if settings.effects.gravity {
        Vector::<D>::from_column_slice(&settings.gravity)
    } else {
        Vector::<D>::zeros()
    }
}

/// The vertical unit vector: against gravity, `-g / |g|`; the last axis when gravity is
/// zero (or not finite).
pub fn up_direction<const D: usize>(gravity: &Vector<D>) -> Vector<D> {
    let n = gravity.norm();
    if n > 0.0 && n.is_finite() {
        -gravity / n
    } else {
        Vector::<D>::from_fn(|k, _| if k + 1 == D { 1.0 } else { 0.0 })
    }
}
