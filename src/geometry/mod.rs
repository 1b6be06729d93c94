//! Implicit walls: fields `f(x)` with value, gradient and named parameters.
//!
//! Conventions throughout: `f > 0` inside the fluid domain, `f < 0` outside (in the wall),
//! `f = 0` on the wall. Primitives ([`Shape::Sphere`], [`Shape::Box`], ...) are exact
//! signed distance functions, so `|f| / |grad f|` is the exact distance to their surface.
//!
//! - [`Params`]: ordered table of named parameters with optional ranges and a revision.
//! - [`Shape`]: the shape tree; its scalars are [`Scalar::Const`] or [`Scalar::Param`].
//! - [`Wall`]: a shape plus its parameters, an [`ImplicitField`].
//! - [`ShapeSpec`] / [`build_wall`]: the case-file (TOML) form and its validation.

mod compiled;
mod error;
mod expr;
mod field;
mod params;
mod primitives;
mod quadric;
mod shape;
mod spec;
mod surfaces;
mod tape;
mod wall;

#[cfg(test)]
mod tests;

pub use error::{GeometryError, GeometryErrorKind};
pub use expr::{Expr, ExprError};
pub use field::{distance_normal_of, Aabb, ImplicitField, Vector};
pub use params::{ParamDef, ParamError, Params};
pub use primitives::ValueGrad;
pub use shape::{constant, resolve, SVec, Scalar, Shape};
pub use spec::{build_wall, build_wall_at, ScalarSpec, ShapeSpec, VecSpec};
pub use surfaces::{Surfaces, MAX_SURFACES};
pub use wall::Wall;
