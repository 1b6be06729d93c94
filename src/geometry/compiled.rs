//! A shape compiled for one set of parameter values: the tree of closures a [`Wall`]
//! evaluates (`f` and `grad f`) until a parameter changes.
//!
//! [`Shape::eval`] walks the shape tree at every point, resolving each parameter and
//! normalising each normal and axis as it goes, and an expression runs its tape with the
//! parameters as slots. Compiled once per parameter set, the walk is a closure call per
//! node, the parameters are numbers, the normals and rotations are computed once, and an
//! expression's subterms free of the coordinates are folded to constants
//! ([`Expr::fixed`]). It gives [`Shape::eval`]'s bits: the same operations on the same
//! numbers (`tests.rs`, `the_compiled_shape_gives_the_walks_bits`).
//!
//! [`Wall`]: super::Wall
//! [`Expr::fixed`]: super::Expr::fixed

use std::sync::Arc;

use super::primitives::{self, ValueGrad};
use super::shape::{
    difference, max_first, min_first, neg, pick, resolve, rotation, smooth_fold, Shape,
};
use super::Vector;

/// A field compiled for fixed parameter values.
pub type Field<const D: usize> = Arc<dyn Fn(&Vector<D>) -> ValueGrad<D> + Send + Sync>;

impl<const D: usize> Shape<D> {
    /// This shape's field with the parameter values `p` fixed.
    pub fn compile(&self, p: &[f64]) -> Field<D> {
        let r = |v| resolve(v, p);
        let all = |children: &[Shape<D>]| children.iter().map(|c| c.compile(p)).collect();
        match self {
            Shape::HalfSpace { point, normal } => {
                let (point, n) = (r(point), primitives::unit(&r(normal)));
                Arc::new(move |x| primitives::half_space_unit(x, &point, &n))
            }
            Shape::Sphere { center, radius } => {
                let (center, radius) = (r(center), radius.get(p));
                Arc::new(move |x| primitives::sphere(x, &center, radius))
            }
            Shape::Box {
                center,
                half_extents,
            } => {
                let (center, half) = (r(center), r(half_extents));
                Arc::new(move |x| primitives::cuboid(x, &center, &half))
            }
            Shape::Cylinder {
                center,
                axis,
                radius,
                half_length,
            } => {
                let (center, axis) = (r(center), primitives::unit(&r(axis)));
                let (radius, half) = (radius.get(p), half_length.map(|h| h.get(p)));
                Arc::new(move |x| primitives::cylinder_unit(x, &center, &axis, radius, half))
            }
            Shape::Capsule { a, b, radius } => {
                let (a, b, radius) = (r(a), r(b), radius.get(p));
                Arc::new(move |x| primitives::capsule(x, &a, &b, radius))
            }
            Shape::Union(children) => {
                let cs: Vec<Field<D>> = all(children);
                Arc::new(move |x| pick(cs.iter().map(|c| c(x)), max_first))
            }
            Shape::Intersection(children) => {
                let cs: Vec<Field<D>> = all(children);
                Arc::new(move |x| pick(cs.iter().map(|c| c(x)), min_first))
            }
            Shape::SmoothIntersection { children, k } => {
                let (cs, k): (Vec<Field<D>>, _) = (all(children), k.get(p));
                Arc::new(move |x| smooth_fold(cs.iter().map(|c| c(x)), k, false))
            }
            Shape::SmoothUnion { children, k } => {
                let (cs, k): (Vec<Field<D>>, _) = (all(children), k.get(p));
                Arc::new(move |x| smooth_fold(cs.iter().map(|c| c(x)), k, true))
            }
            Shape::Difference(a, b) => {
                let (a, b) = (a.compile(p), b.compile(p));
                Arc::new(move |x| difference(a(x), b(x)))
            }
            Shape::Complement(s) => {
                let s = s.compile(p);
                Arc::new(move |x| neg(s(x)))
            }
            Shape::Translate { offset, shape } => {
                let (offset, s) = (r(offset), shape.compile(p));
                Arc::new(move |x| s(&(x - offset)))
            }
            Shape::Rotate {
                angle,
                axis,
                center,
                shape,
            } => {
                let rot = rotation(angle.get(p), axis.as_ref().map(r));
                let c = center.as_ref().map_or(Vector::<D>::zeros(), r);
                let (s, back) = (shape.compile(p), rot.transpose());
                Arc::new(move |x| {
                    let (f, g) = s(&(back * (x - c) + c));
                    (f, rot * g)
                })
            }
            Shape::Expr(e) => Arc::new(e.fixed(p)),
        }
    }
}
