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
//! The wall load needs the wall's outline (`crate::io::wall_shape`), so it is built with the
//! `wall-shape` feature; the rest is part of the library core.
//!
//! Units: SI; in 2D the extensive quantities are per unit depth (force [N/m], energy
//! [J/m], wetted area [m]).

mod centroid;
mod gravity;
mod half_space;
mod kinetic_energy;
#[cfg(feature = "wall-shape")]
mod particle_grid;
mod surface_height;
#[cfg(feature = "wall-shape")]
mod wall_elements;
#[cfg(feature = "wall-shape")]
mod wall_load;

#[cfg(all(test, feature = "wall-shape"))]
mod tests;

pub use centroid::centroid;
pub use gravity::{gravity, up_direction};
pub use half_space::half_space_count;
pub use kinetic_energy::kinetic_energy;
pub use surface_height::surface_height;
#[cfg(feature = "wall-shape")]
pub use wall_elements::{wall_elements, WallElement};
#[cfg(feature = "wall-shape")]
pub use wall_load::{WallLoad, WallLoadProbe, DRY_FRACTION};
