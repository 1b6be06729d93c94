//! The solver's exchangeable models, one trait per seam and one file per published method:
//!
//! | seam | trait | methods |
//! |---|---|---|
//! | wall weight (the wall's share of the number density and of the wall moments) | [`WallWeightModel`] | [`wall_weight::Flat`] (Nakata & Sakamoto 2015 table), [`wall_weight::Corrected`] (Kanetsuki & Nakata `C_m = Z_m / W(d_m)`) |
//! | viscosity, `<nu lap v>_i` | [`ViscosityModel`] | [`viscosity::Laplacian`] (Koshizuka & Oka 1996) |
//! | free-surface detection | [`FreeSurfaceModel`] | [`free_surface::NumberDensity`] (Koshizuka & Oka 1996), [`free_surface::Distribution`] (Khayyer, Gotoh & Shao 2009) |
//! | collision | [`CollisionModel`] | [`collision::Pairwise`] (Zhang et al. 2017 / MPS-Basic) |
//!
//! The step calls the models inside its per-particle loops through generic functions, so
//! each loop is compiled once per model (monomorphic, inlined and vectorised as before):
//! the choice is a `match` on the settings' enum outside the loop, never a `dyn` call per
//! particle.
//!
//! # Adding a model
//! 1. Write one file next to the existing methods of the seam, say
//!    `src/mps/models/wall_weight/my_model.rs`, with a struct implementing the seam's trait
//!    (cite the paper and equation in its doc comments), and declare it in the seam's
//!    module below (`pub mod my_model; pub use my_model::MyModel;`).
//! 2. Register it where the settings choose the model; the `match`es are exhaustive, so
//!    the compiler lists every place a new variant must be handled:
//!    - wall weight: a variant of [`super::WallModelKind`] (its `serde` name is the case
//!      file's `wall.model`; add it to `name()` too) and an arm constructing the model in
//!      the `match` of `Simulation::update_wall_samples` (and in `Simulation::new`, which
//!      keeps the `C_m` grid only for the models that use it);
//!    - free surface: a variant of [`super::FreeSurface`] (with `name()`) and an arm in
//!      `Simulation::update_number_density`; the case file's `free_surface.method` names
//!      are the scene loader's (`SurfaceMethodName` in `crate::scene`);
//!    - viscosity and collision have one method each and no settings enum yet: the model
//!      is constructed in `Simulation::predict` / `Simulation::collide`; a second method
//!      adds the enum to [`super::Settings`] and a `match` there.

use super::wall_terms::WallSample;
use crate::geometry::Vector;

/// The wall-weight model: the wall data of a particle from its signed distance to the
/// wall (Kanetsuki & Nakata, Sec. 2.1, Eq. 4) and the wall's inward unit normal there.
///
/// `n_iw = sample(..).values.density` enters the number density `n*_i = sum_j w_ij + n_iw`
/// (Kanetsuki & Nakata, Sec. 2.1), the other values the wall terms of the PPE and the
/// pressure gradient (see [`super::wall_terms`]).
pub trait WallWeightModel<const D: usize>: Sync {
    /// The wall's reach: a particle at a signed distance `>= reach()` has no wall terms,
    /// and its sample is [`WallSample::far`] (the step skips evaluating the wall there; the
    /// skip is sized for a reach up to the flat table's `re`, a larger one is still correct
    /// but evaluates the wall more often).
    fn reach(&self) -> f64;

    /// The wall sample of a particle at `x` at signed distance `distance` (positive in the
    /// fluid) with inward unit normal `normal`.
    fn sample(&self, x: &Vector<D>, distance: f64, normal: Vector<D>) -> WallSample<D>;

    /// The sample of a particle in a corner (docs/method.md "Corners"): `nearest` is
    /// [`WallWeightModel::sample`] of the nearest surface, `extra` the further surfaces
    /// within reach as `(distance, normal)`, nearest first; each gets its own flat-wall
    /// sums.
    fn corner(&self, nearest: WallSample<D>, extra: &[(f64, Vector<D>)]) -> WallSample<D>;
}

/// The viscosity model: the viscous acceleration `<nu lap v>_i` of a particle, at the
/// positions and velocities of the start of the step (the explicit part, Koshizuka & Oka
/// 1996; Kanetsuki & Nakata, Sec. 2.1).
pub trait ViscosityModel<const D: usize>: Sync {
    /// The viscous acceleration of particle `i`: `near` are its neighbour candidates,
    /// `wall` its wall sample and `wall_speed` the wall's normal velocity `u_w . n` there
    /// (0 for a wall at rest).
    fn acceleration(
        &self,
        i: usize,
        pos: &[Vector<D>],
        vel: &[Vector<D>],
        near: &[u32],
        wall: &WallSample<D>,
        wall_speed: f64,
    ) -> Vector<D>;
}

/// The free-surface detection: which particles get the Dirichlet condition `p = 0` of the
/// pressure Poisson equation (Koshizuka & Oka 1996; Kanetsuki & Nakata, Sec. 2.1).
pub trait FreeSurfaceModel<const D: usize>: Sync {
    /// Whether particle `i`, of number density `n` (with the wall part), is on the free
    /// surface. `near` and `weights` are its pairs within `re` with their weights `w_ij`
    /// (the zero weights included), `wall` its wall sample.
    fn is_surface(
        &self,
        i: usize,
        n: f64,
        pos: &[Vector<D>],
        near: &[u32],
        weights: &[f64],
        wall: &WallSample<D>,
    ) -> bool;
}

/// The collision model: a velocity change of the predicted state that keeps particles
/// from coming too close to each other and to the wall (Zhang et al. 2017).
pub trait CollisionModel<const D: usize>: Sync {
    /// The distance from the wall within which [`CollisionModel::wall_part`] can act: the
    /// step evaluates the wall distance only for particles that may be that close.
    fn wall_reach(&self) -> f64;

    /// The particle-particle part of the velocity change of particle `i`, with its pairs
    /// within `re` (`near`, in ascending order, and their squared distances `dist2`, as
    /// [`crate::mps::pairs::NearPairs::with_dist2`] gives them): the collision distance is
    /// below `re`.
    fn particle_part(
        &self,
        i: usize,
        pos: &[Vector<D>],
        vel: &[Vector<D>],
        near: &[u32],
        dist2: &[f64],
    ) -> Vector<D>;

    /// The velocity change `dv` (the particle part) with the wall part added, for a particle
    /// of velocity `v` (`v_i + dv`) at signed distance `distance` from the wall with inward
    /// normal `normal`; `wall_speed` is the wall's normal velocity `u_w . n` there.
    fn wall_part(
        &self,
        dv: Vector<D>,
        v: Vector<D>,
        distance: f64,
        normal: Vector<D>,
        wall_speed: f64,
    ) -> Vector<D>;
}

/// Wall-weight models.
pub mod wall_weight {
    pub mod corrected;
    pub mod flat;

    pub use corrected::Corrected;
    pub use flat::Flat;
}

/// Viscosity models.
pub mod viscosity {
    pub mod laplacian;

    pub use laplacian::Laplacian;
}

/// Free-surface detections.
pub mod free_surface {
    pub mod distribution;
    pub mod number_density;

    pub use distribution::Distribution;
    pub use number_density::NumberDensity;
}

/// Collision models.
pub mod collision {
    pub mod pairwise;

    pub use pairwise::Pairwise;
}
