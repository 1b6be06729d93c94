//! A wall: a [`Shape`] together with the [`Params`] it reads.

use super::compiled::Field;
use super::error::{GeometryError, GeometryErrorKind};
use super::params::{ParamError, Params};
use super::shape::Shape;
use super::{Aabb, ImplicitField, Vector};

/// An implicit wall `f(x)` with named, changeable parameters: `f > 0` inside the fluid
/// domain, `f < 0` outside (in the wall), `f = 0` on the wall surface. It evaluates its
/// shape compiled for the parameters' current values (`compiled.rs`), recompiled at every
/// change.
#[derive(Clone)]
pub struct Wall<const D: usize> {
    shape: Shape<D>,
    params: Params,
    field: Field<D>,
}

impl<const D: usize> PartialEq for Wall<D> {
    fn eq(&self, other: &Self) -> bool {
        self.shape == other.shape && self.params == other.params
    }
}

impl<const D: usize> std::fmt::Debug for Wall<D> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Wall")
            .field("shape", &self.shape)
            .field("params", &self.params)
            .finish()
    }
}

impl<const D: usize> Wall<D> {
    /// Fails if `D` is not 2 or 3 or the shape refers to a parameter index `params` lacks.
    pub fn new(shape: Shape<D>, params: Params) -> Result<Self, GeometryError> {
        if !(2..=3).contains(&D) {
            return Err(GeometryError::new("wall", GeometryErrorKind::Dimension(D)));
        }
        if let Some(i) = shape.param_refs().into_iter().find(|&i| i >= params.len()) {
            return Err(GeometryError::invalid(
                "wall.shape",
                format!(
                    "parameter index {i} out of bounds ({} parameters)",
                    params.len()
                ),
            ));
        }
        let field = shape.compile(params.values());
        Ok(Self {
            shape,
            params,
            field,
        })
    }

    pub fn shape(&self) -> &Shape<D> {
        &self.shape
    }

    pub fn params(&self) -> &Params {
        &self.params
    }

    /// Change a parameter (see [`Params::set`]); bumps [`revision`](Wall::revision).
    pub fn set_param(&mut self, name: &str, value: f64) -> Result<(), ParamError> {
        self.params.set(name, value)?;
        self.field = self.shape.compile(self.params.values());
        Ok(())
    }

    /// Counter bumped on every successful parameter change.
    pub fn revision(&self) -> u64 {
        self.params.revision()
    }

    /// A conservative box around the fluid region `f > 0`, `None` when that region is
    /// unbounded or no bound is known (half-spaces, complements, expressions).
    pub fn bounds(&self) -> Option<Aabb<D>> {
        self.shape.bounds(self.params.values(), 0.0)
    }
}

impl<const D: usize> ImplicitField<D> for Wall<D> {
    fn eval(&self, x: &Vector<D>) -> (f64, Vector<D>) {
        (self.field)(x)
    }

    fn corner_surfaces(&self, x: &Vector<D>, reach: f64, out: &mut super::Surfaces<D>) -> bool {
        if !self.shape.has_corners() {
            return false;
        }
        self.shape
            .corner_surfaces(x, self.params.values(), reach, out);
        true
    }
}
