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
use super::shape::{neg, resolve, rotation, smooth_min, Shape};
use super::Vector;

/// A field compiled for fixed parameter values.
pub type Field<const D: usize> = Arc<dyn Fn(&Vector<D>) -> ValueGrad<D> + Send + Sync>;

/// The children's fields, picked by `keep_first(a, b)` (max or min) as [`Shape::eval`].
fn folded<const D: usize>(
    children: Vec<Field<D>>,
    keep_first: fn(&ValueGrad<D>, &ValueGrad<D>) -> bool,
) -> Field<D> {
    Arc::new(move |x| {
        let mut it = children.iter().map(|c| c(x));
        let first = it.next().unwrap_or((f64::NAN, Vector::<D>::zeros()));
        it.fold(first, |a, b| if keep_first(&a, &b) { a } else { b })
    })
}

/// The left fold of the smooth min (smooth max when `union`), as [`Shape::eval`].
fn smooth_folded<const D: usize>(children: Vec<Field<D>>, k: f64, union: bool) -> Field<D> {
    let sgn = if union { -1.0 } else { 1.0 };
    Arc::new(move |x| {
        let Some((first, rest)) = children.split_first() else {
            return (f64::NAN, Vector::<D>::zeros());
        };
        let (f, g) = first(x);
        let (mut f, mut g) = (sgn * f, g * sgn);
        for c in rest {
            let (fb, gb) = c(x);
            let (fb, gb) = (sgn * fb, gb * sgn);
            let (m, h) = smooth_min(f, fb, k);
            (f, g) = (m, g * h + gb * (1.0 - h));
        }
        (sgn * f, g * sgn)
    })
}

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
            Shape::Union(children) => folded(all(children), |a, b| a.0 >= b.0),
            Shape::Intersection(children) => folded(all(children), |a, b| a.0 <= b.0),
            Shape::SmoothIntersection { children, k } => {
                smooth_folded(all(children), k.get(p), false)
            }
            Shape::SmoothUnion { children, k } => smooth_folded(all(children), k.get(p), true),
            Shape::Difference(a, b) => {
                let (a, b) = (a.compile(p), b.compile(p));
                Arc::new(move |x| {
                    let fa = a(x);
                    let fb = neg(b(x));
                    if fa.0 <= fb.0 {
                        fa
                    } else {
                        fb
                    }
                })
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
