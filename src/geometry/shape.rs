//! The shape tree: primitives, CSG, transforms and expressions, with scalar fields that are
//! either constants or references to wall parameters.
//!
//! Convention for every node: `f > 0` inside the node, `f < 0` outside. Primitives are
//! exact signed distance functions (see [`primitives`](super::primitives)); CSG by
//! `min`/`max` keeps `f` a lower bound of the exact distance inside and an exact or
//! under-estimated distance outside, and rigid transforms keep exactness.

use nalgebra::SMatrix;

use super::expr::Expr;
use super::primitives::{self, ValueGrad};
use super::{Aabb, Vector};

/// A scalar field of a shape: a constant or the current value of a wall parameter
/// (index into [`Params::values`](super::Params::values)).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Scalar {
    Const(f64),
    Param(usize),
}

impl Scalar {
    /// The value with the given parameter values.
    pub fn get(&self, params: &[f64]) -> f64 {
        match *self {
            Scalar::Const(v) => v,
            Scalar::Param(i) => params[i],
        }
    }
}

impl From<f64> for Scalar {
    fn from(v: f64) -> Self {
        Scalar::Const(v)
    }
}

/// A vector of [`Scalar`]s.
pub type SVec<const D: usize> = [Scalar; D];

/// Resolve a [`SVec`] to numbers.
pub fn resolve<const D: usize>(v: &SVec<D>, params: &[f64]) -> Vector<D> {
    Vector::<D>::from_fn(|k, _| v[k].get(params))
}

/// A constant [`SVec`].
pub fn constant<const D: usize>(v: [f64; D]) -> SVec<D> {
    v.map(Scalar::Const)
}

/// An implicit shape in `D` dimensions (2 or 3); `f > 0` inside.
#[derive(Clone, Debug, PartialEq)]
pub enum Shape<const D: usize> {
    /// `f = n·(x - point)`, `n = normal/|normal|`: keeps the side the normal points into.
    HalfSpace { point: SVec<D>, normal: SVec<D> },
    /// Ball (circle in 2D), exact SDF `radius - |x - center|`.
    Sphere { center: SVec<D>, radius: Scalar },
    /// Axis-aligned box `|x_k - center_k| <= half_extents_k`, exact SDF.
    Box {
        center: SVec<D>,
        half_extents: SVec<D>,
    },
    /// Cylinder of `radius` around the line through `center` along `axis` (normalized on
    /// use); infinite when `half_length` is `None`, else capped at `±half_length` from
    /// `center` along the axis. Exact SDF. In 2D: a slab (infinite) or an oriented
    /// rectangle (finite).
    Cylinder {
        center: SVec<D>,
        axis: SVec<D>,
        radius: Scalar,
        half_length: Option<Scalar>,
    },
    /// Points within `radius` of the segment `a`–`b`, exact SDF.
    Capsule {
        a: SVec<D>,
        b: SVec<D>,
        radius: Scalar,
    },
    /// `max` of the children (inside any child).
    Union(Vec<Shape<D>>),
    /// `min` of the children (inside every child).
    Intersection(Vec<Shape<D>>),
    /// Smooth union with blend width `k`: left fold of the polynomial smooth max
    /// (each step `>= max` and `<= max + k/4`).
    SmoothUnion { children: Vec<Shape<D>>, k: Scalar },
    /// Smooth intersection with blend width `k`: left fold of the polynomial smooth min
    /// (each step `<= min` and `>= min - k/4`).
    SmoothIntersection { children: Vec<Shape<D>>, k: Scalar },
    /// `a` minus `b`: `min(f_a, -f_b)`.
    Difference(Box<Shape<D>>, Box<Shape<D>>),
    /// Outside of the child: `-f`.
    Complement(Box<Shape<D>>),
    /// The child moved by `offset`: `f(x - offset)`.
    Translate {
        offset: SVec<D>,
        shape: Box<Shape<D>>,
    },
    /// The child rotated by `angle` (radians, counter-clockwise / right-handed about
    /// `axis`) about `center` (origin if `None`): `f(R^T (x - c) + c)`. In 2D `axis` must
    /// be `None`; in 3D it is required.
    Rotate {
        angle: Scalar,
        axis: Option<SVec<D>>,
        center: Option<SVec<D>>,
        shape: Box<Shape<D>>,
    },
    /// A user-written expression of the coordinates and parameters.
    Expr(Expr<D>),
}

/// Rotation matrix for `angle` (about the unit `axis` in 3D).
pub(super) fn rotation<const D: usize>(angle: f64, axis: Option<Vector<D>>) -> SMatrix<f64, D, D> {
    let (s, c) = angle.sin_cos();
    match D {
        2 => SMatrix::from_fn(|i, j| match (i, j) {
            (0, 0) | (1, 1) => c,
            (0, 1) => -s,
            _ => s,
        }),
        3 => {
            let k = axis.map(|a| a.normalize()).unwrap_or_else(|| {
                let mut z = Vector::<D>::zeros();
                z[2] = 1.0;
                z
            });
            // Rodrigues: R = c I + s [k]x + (1 - c) k k^T
            let cross = |i: usize, j: usize| match (i, j) {
                (0, 1) => -k[2],
                (0, 2) => k[1],
                (1, 0) => k[2],
                (1, 2) => -k[0],
                (2, 0) => -k[1],
                (2, 1) => k[0],
                _ => 0.0,
            };
            SMatrix::from_fn(|i, j| {
                let id = if i == j { c } else { 0.0 };
                id + s * cross(i, j) + (1.0 - c) * k[i] * k[j]
            })
        }
        _ => SMatrix::identity(),
    }
}

/// Polynomial smooth min with blend width `k > 0` and its weight on `a`:
/// returns `(smin, h)` with `d smin/da = h`, `d smin/db = 1 - h`.
/// Among the children's values, the one `keep_first(a, b)` prefers (max or min, left to
/// right); the gradient is the active child's. NaN without children.
#[inline]
pub(super) fn pick<const D: usize>(
    mut values: impl Iterator<Item = ValueGrad<D>>,
    keep_first: fn(&ValueGrad<D>, &ValueGrad<D>) -> bool,
) -> ValueGrad<D> {
    let first = values.next().unwrap_or((f64::NAN, Vector::<D>::zeros()));
    values.fold(first, |a, b| if keep_first(&a, &b) { a } else { b })
}

/// The union's choice: the larger value.
pub(super) fn max_first<const D: usize>(a: &ValueGrad<D>, b: &ValueGrad<D>) -> bool {
    a.0 >= b.0
}

/// The intersection's choice: the smaller value.
pub(super) fn min_first<const D: usize>(a: &ValueGrad<D>, b: &ValueGrad<D>) -> bool {
    a.0 <= b.0
}

/// The left fold of the smooth min with blend width `k` over the children's values (the
/// smooth max when `union`). NaN without children.
#[inline]
pub(super) fn smooth_fold<const D: usize>(
    mut values: impl Iterator<Item = ValueGrad<D>>,
    k: f64,
    union: bool,
) -> ValueGrad<D> {
    let sgn = if union { -1.0 } else { 1.0 };
    let Some((f, g)) = values.next() else {
        return (f64::NAN, Vector::<D>::zeros());
    };
    let (mut f, mut g) = (sgn * f, g * sgn);
    for (fb, gb) in values {
        let (fb, gb) = (sgn * fb, gb * sgn);
        let (m, h) = smooth_min(f, fb, k);
        (f, g) = (m, g * h + gb * (1.0 - h));
    }
    (sgn * f, g * sgn)
}

/// `a` minus `b`: `min(f_a, -f_b)` with the active side's gradient.
#[inline]
pub(super) fn difference<const D: usize>(fa: ValueGrad<D>, fb: ValueGrad<D>) -> ValueGrad<D> {
    let fb = neg(fb);
    if fa.0 <= fb.0 {
        fa
    } else {
        fb
    }
}

#[inline]
pub(super) fn smooth_min(a: f64, b: f64, k: f64) -> (f64, f64) {
    if k <= 0.0 {
        return if a <= b { (a, 1.0) } else { (b, 0.0) };
    }
    let h = (0.5 + 0.5 * (b - a) / k).clamp(0.0, 1.0);
    (b * (1.0 - h) + a * h - k * h * (1.0 - h), h)
}

pub(super) fn neg<const D: usize>((f, g): ValueGrad<D>) -> ValueGrad<D> {
    (-f, -g)
}

fn union_boxes<const D: usize>(a: Aabb<D>, b: Aabb<D>) -> Aabb<D> {
    Aabb::new(a.min.inf(&b.min), a.max.sup(&b.max))
}

fn intersect_boxes<const D: usize>(a: Aabb<D>, b: Aabb<D>) -> Aabb<D> {
    let min = a.min.sup(&b.min);
    // An empty intersection collapses to a point rather than an inverted box.
    Aabb::new(min, a.max.inf(&b.max).sup(&min))
}

impl<const D: usize> Shape<D> {
    /// Value and gradient at `x` with the given parameter values.
    pub fn eval(&self, x: &Vector<D>, p: &[f64]) -> ValueGrad<D> {
        let r = |v: &SVec<D>| resolve(v, p);
        match self {
            Shape::HalfSpace { point, normal } => primitives::half_space(x, &r(point), &r(normal)),
            Shape::Sphere { center, radius } => primitives::sphere(x, &r(center), radius.get(p)),
            Shape::Box {
                center,
                half_extents,
            } => primitives::cuboid(x, &r(center), &r(half_extents)),
            Shape::Cylinder {
                center,
                axis,
                radius,
                half_length,
            } => primitives::cylinder(
                x,
                &r(center),
                &r(axis),
                radius.get(p),
                half_length.map(|h| h.get(p)),
            ),
            Shape::Capsule { a, b, radius } => primitives::capsule(x, &r(a), &r(b), radius.get(p)),
            Shape::Union(children) => pick(children.iter().map(|c| c.eval(x, p)), max_first),
            Shape::Intersection(children) => pick(children.iter().map(|c| c.eval(x, p)), min_first),
            Shape::SmoothIntersection { children, k } => {
                smooth_fold(children.iter().map(|c| c.eval(x, p)), k.get(p), false)
            }
            Shape::SmoothUnion { children, k } => {
                smooth_fold(children.iter().map(|c| c.eval(x, p)), k.get(p), true)
            }
            Shape::Difference(a, b) => difference(a.eval(x, p), b.eval(x, p)),
            Shape::Complement(s) => neg(s.eval(x, p)),
            Shape::Translate { offset, shape } => shape.eval(&(x - r(offset)), p),
            Shape::Rotate {
                angle,
                axis,
                center,
                shape,
            } => {
                let rot = rotation(angle.get(p), axis.as_ref().map(r));
                let c = center.as_ref().map_or(Vector::<D>::zeros(), r);
                let (f, g) = shape.eval(&(rot.transpose() * (x - c) + c), p);
                (f, rot * g)
            }
            Shape::Expr(e) => e.eval(x, p),
        }
    }

    /// A box containing `{f > -eps}`, `None` if unknown or unbounded. Relies on the
    /// primitives being 1-Lipschitz (exact SDFs); expressions give `None`.
    pub fn bounds(&self, p: &[f64], eps: f64) -> Option<Aabb<D>> {
        let r = |v: &SVec<D>| resolve(v, p);
        let around =
            |c: Vector<D>, half: Vector<D>| Some(Aabb::new(c - half, c + half).inflated(eps));
        match self {
            Shape::HalfSpace { .. } | Shape::Complement(_) | Shape::Expr(_) => None,
            Shape::Sphere { center, radius } => {
                around(r(center), Vector::<D>::repeat(radius.get(p).max(0.0)))
            }
            Shape::Box {
                center,
                half_extents,
            } => around(r(center), r(half_extents).map(|h| h.max(0.0))),
            Shape::Cylinder {
                center,
                axis,
                radius,
                half_length,
            } => {
                let h = half_length.as_ref()?.get(p).max(0.0);
                let a = r(axis).normalize();
                let rad = radius.get(p).max(0.0);
                let half = a.map(|ak| h * ak.abs() + rad * (1.0 - ak * ak).max(0.0).sqrt());
                around(r(center), half)
            }
            Shape::Capsule { a, b, radius } => {
                let (a, b) = (r(a), r(b));
                let rad = radius.get(p).max(0.0);
                Some(Aabb::new(a.inf(&b).add_scalar(-rad), a.sup(&b).add_scalar(rad)).inflated(eps))
            }
            Shape::Union(children) => children
                .iter()
                .map(|c| c.bounds(p, eps))
                .reduce(|a, b| Some(union_boxes(a?, b?)))?,
            Shape::SmoothUnion { children, k } => {
                // Each pairwise smooth max exceeds the max by at most k/4.
                let extra = children.len().saturating_sub(1) as f64 * k.get(p).max(0.0) / 4.0;
                let eps = eps + extra;
                children
                    .iter()
                    .map(|c| c.bounds(p, eps))
                    .reduce(|a, b| Some(union_boxes(a?, b?)))?
            }
            Shape::Intersection(children) | Shape::SmoothIntersection { children, .. } => children
                .iter()
                .filter_map(|c| c.bounds(p, eps))
                .reduce(intersect_boxes),
            Shape::Difference(a, _) => a.bounds(p, eps),
            Shape::Translate { offset, shape } => {
                let b = shape.bounds(p, eps)?;
                let t = r(offset);
                Some(Aabb::new(b.min + t, b.max + t))
            }
            Shape::Rotate {
                angle,
                axis,
                center,
                shape,
            } => {
                let b = shape.bounds(p, eps)?;
                let rot = rotation(angle.get(p), axis.as_ref().map(r));
                let c = center.as_ref().map_or(Vector::<D>::zeros(), r);
                (0..1usize << D)
                    .map(|corner| {
                        let v = Vector::<D>::from_fn(|k, _| {
                            if corner >> k & 1 == 1 {
                                b.max[k]
                            } else {
                                b.min[k]
                            }
                        });
                        let y = rot * (v - c) + c;
                        Aabb::new(y, y)
                    })
                    .reduce(union_boxes)
            }
        }
    }

    /// Every parameter index this shape reads (may repeat).
    pub fn param_refs(&self) -> Vec<usize> {
        let mut out = Vec::new();
        self.visit_scalars(&mut |s| {
            if let Scalar::Param(i) = s {
                out.push(*i);
            }
        });
        out
    }

    fn visit_scalars(&self, f: &mut impl FnMut(&Scalar)) {
        fn vec<const D: usize>(v: &SVec<D>, f: &mut dyn FnMut(&Scalar)) {
            v.iter().for_each(f)
        }
        match self {
            Shape::HalfSpace { point, normal } => {
                vec(point, f);
                vec(normal, f);
            }
            Shape::Sphere { center, radius } => {
                vec(center, f);
                f(radius);
            }
            Shape::Box {
                center,
                half_extents,
            } => {
                vec(center, f);
                vec(half_extents, f);
            }
            Shape::Cylinder {
                center,
                axis,
                radius,
                half_length,
            } => {
                vec(center, f);
                vec(axis, f);
                f(radius);
                half_length.iter().for_each(&mut *f);
            }
            Shape::Capsule { a, b, radius } => {
                vec(a, f);
                vec(b, f);
                f(radius);
            }
            Shape::Union(children) | Shape::Intersection(children) => {
                children.iter().for_each(|c| c.visit_scalars(f))
            }
            Shape::SmoothUnion { children, k } | Shape::SmoothIntersection { children, k } => {
                f(k);
                children.iter().for_each(|c| c.visit_scalars(f));
            }
            Shape::Difference(a, b) => {
                a.visit_scalars(f);
                b.visit_scalars(f);
            }
            Shape::Complement(s) => s.visit_scalars(f),
            Shape::Translate { offset, shape } => {
                vec(offset, f);
                shape.visit_scalars(f);
            }
            Shape::Rotate {
                angle,
                axis,
                center,
                shape,
            } => {
                f(angle);
                axis.iter().for_each(|v| vec(v, f));
                center.iter().for_each(|v| vec(v, f));
                shape.visit_scalars(f);
            }
            Shape::Expr(e) => e.param_indices().for_each(|i| f(&Scalar::Param(i))),
        }
    }
}
