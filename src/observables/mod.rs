//! Observables: what a coupled model (an FMI co-simulation master) reads from a running
//! simulation, one concept per file.
//!
//! - [`WallLoad`] / [`WallLoadProbe`]: the fluid's load on the wall `f = 0`: net force
//!   `F = ∫ p n dA` over the wetted wall, mean and max wall pressure, wetted area. The wall
//!   is cut into elements ([`wall_elements`]), the pressure at each is a Shepard average of
//!   the nearby particles' pressures extrapolated hydrostatically to the element.
//! - [`kinetic_energy`]: `E = Σ ½ m |v|²`, `m = ρ l^D`.
//! - [`centroid`]: the mean particle position.
//! - [`surface_height`]: the free-surface height above a probe point.
//!
//! Units: SI; in 2D the extensive quantities are per unit depth (force [N/m], energy
//! [J/m], wetted area [m]).

mod centroid;
mod gravity;
mod half_space;
mod kinetic_energy;
mod particle_grid;
mod surface_height;
mod wall_elements;
mod wall_load;

#[cfg(test)]
mod tests;

pub use centroid::centroid;
pub use gravity::{gravity, up_direction};
pub use half_space::half_space_count;
pub use kinetic_energy::kinetic_energy;
pub use surface_height::surface_height;
pub use wall_elements::{wall_elements, WallElement};
pub use wall_load::{WallLoad, WallLoadProbe, DRY_FRACTION};
