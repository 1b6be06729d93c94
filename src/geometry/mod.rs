//! Implicit walls: fields `f(x)` with value, gradient and named parameters.

mod field;

pub use field::{Aabb, ImplicitField, Vector};
