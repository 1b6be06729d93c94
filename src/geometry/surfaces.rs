//! The surfaces of a wall that meet at a corner (issue 13, docs/method.md "Corners").
//!
//! A CSG intersection (a tank of half-spaces, a `box`, a `difference` with an obstacle)
//! is `f = min_k f_k`: its value and gradient are those of the nearest child alone, so a
//! particle in a corner sees one wall and not the other until it crosses the corner's
//! bisector, where the normal jumps. [`Shape::corner_surfaces`] lists instead every
//! surface of such a node within reach of `x`, each with its own value and gradient: the
//! children of `intersection` nodes, both sides of a `difference`, and the faces of a
//! `box` seen from inside it. Every other node (unions, smooth blends, complements,
//! spheres, expressions) is one surface, its own `(f, grad f)`. The solver then sums the
//! wall terms of every listed surface (`crate::mps::wall_terms`).

use super::primitives::ValueGrad;
use super::shape::{resolve, rotation, Shape};
use super::Vector;

/// The most surfaces kept per point (the nearest ones): three faces meet at a box's
/// corner.
pub const MAX_SURFACES: usize = 3;

/// Up to [`MAX_SURFACES`] surfaces near a point, nearest first: `(distance, unit normal
/// into the fluid)` with the first-order distance `f / |grad f|` (exact for the
/// primitives, which are signed distance functions).
#[derive(Clone, Copy, Debug)]
pub struct Surfaces<const D: usize> {
    len: usize,
    items: [(f64, Vector<D>); MAX_SURFACES],
    /// Whether a surface within reach is not a plane (a sphere, an expression, a box
    /// seen from outside, a blend...).
    curved: bool,
}

impl<const D: usize> Default for Surfaces<D> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const D: usize> Surfaces<D> {
    pub fn new() -> Self {
        Self {
            len: 0,
            items: [(f64::INFINITY, Vector::<D>::zeros()); MAX_SURFACES],
            curved: false,
        }
    }

    /// Whether every surface within reach is a plane (a `half_space` or a face of a `box`
    /// seen from inside).
    pub fn planar(&self) -> bool {
        !self.curved
    }

    /// [`Surfaces::push`] for a surface that need not be a plane: it makes the set
    /// curved unless it is certainly out of reach.
    fn push_curved(&mut self, (f, g): ValueGrad<D>, reach: f64) {
        let norm = g.norm();
        let far = norm > 0.0 && norm.is_finite() && f.is_finite() && f / norm >= reach;
        self.curved |= !far;
        self.push((f, g), reach);
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn as_slice(&self) -> &[(f64, Vector<D>)] {
        &self.items[..self.len]
    }

    /// The surfaces whose normal differs from `normal` (the nearest surface's): a corner's
    /// further surfaces.
    pub fn others<'a>(
        &'a self,
        normal: &'a Vector<D>,
    ) -> impl Iterator<Item = (f64, Vector<D>)> + 'a {
        self.as_slice()
            .iter()
            .filter(|s| s.1.dot(normal) < 1.0 - 1e-9)
            .copied()
    }

    /// Add the surface `(f, grad f)` if its distance is below `reach`, keeping the nearest
    /// [`MAX_SURFACES`] in order.
    pub fn push(&mut self, (f, g): ValueGrad<D>, reach: f64) {
        let norm = g.norm();
        if !(norm > 0.0 && norm.is_finite() && f.is_finite()) {
            return;
        }
        let d = f / norm;
        if d >= reach {
            return;
        }
        let mut k = self.len.min(MAX_SURFACES - 1);
        if self.len == MAX_SURFACES && self.items[k].0 <= d {
            return;
        }
        while k > 0 && self.items[k - 1].0 > d {
            self.items[k] = self.items[k - 1];
            k -= 1;
        }
        self.items[k] = (d, g / norm);
        self.len = (self.len + 1).min(MAX_SURFACES);
    }

    /// Rotate every normal by `rot` (the surfaces of a rotated child).
    fn rotated(mut self, rot: &nalgebra::SMatrix<f64, D, D>) -> Self {
        for s in &mut self.items[..self.len] {
            s.1 = rot * s.1;
        }
        self
    }
}

impl<const D: usize> Shape<D> {
    /// Whether [`Shape::corner_surfaces`] can list more than one surface (the shape has an
    /// intersection, a difference or a box outside any union, blend or complement).
    pub fn has_corners(&self) -> bool {
        match self {
            Shape::Intersection(_) | Shape::Difference(..) | Shape::Box { .. } => true,
            Shape::Translate { shape, .. } | Shape::Rotate { shape, .. } => shape.has_corners(),
            _ => false,
        }
    }

    /// Every surface within `reach` of `x` that meets at a corner, into `out` (see the
    /// module's documentation).
    pub fn corner_surfaces(&self, x: &Vector<D>, p: &[f64], reach: f64, out: &mut Surfaces<D>) {
        match self {
            Shape::Intersection(children) => {
                for c in children {
                    c.corner_surfaces(x, p, reach, out);
                }
            }
            Shape::Difference(a, b) => {
                a.corner_surfaces(x, p, reach, out);
                let (f, g) = b.eval(x, p);
                if b.is_plane() {
                    out.push((-f, -g), reach);
                } else {
                    out.push_curved((-f, -g), reach);
                }
            }
            Shape::Box {
                center,
                half_extents,
            } => {
                let d = x - resolve(center, p);
                let h = resolve(half_extents, p);
                if (0..D).all(|k| d[k].abs() <= h[k]) {
                    for k in 0..D {
                        let mut g = Vector::<D>::zeros();
                        g[k] = if d[k] < 0.0 { 1.0 } else { -1.0 };
                        out.push((h[k] - d[k].abs(), g), reach);
                    }
                } else {
                    out.push_curved(self.eval(x, p), reach);
                }
            }
            Shape::Translate { offset, shape } => {
                shape.corner_surfaces(&(x - resolve(offset, p)), p, reach, out)
            }
            Shape::Rotate {
                angle,
                axis,
                center,
                shape,
            } => {
                let rot = rotation(angle.get(p), axis.as_ref().map(|a| resolve(a, p)));
                let c = center
                    .as_ref()
                    .map_or(Vector::<D>::zeros(), |c| resolve(c, p));
                let mut inner = Surfaces::new();
                shape.corner_surfaces(&(rot.transpose() * (x - c) + c), p, reach, &mut inner);
                out.curved |= inner.curved;
                for &(d, n) in inner.rotated(&rot).as_slice() {
                    out.push((d, n), reach);
                }
            }
            Shape::HalfSpace { .. } => out.push(self.eval(x, p), reach),
            _ => out.push_curved(self.eval(x, p), reach),
        }
    }

    /// Whether the shape is a plane (a `half_space`, possibly moved).
    fn is_plane(&self) -> bool {
        match self {
            Shape::HalfSpace { .. } => true,
            Shape::Translate { shape, .. } | Shape::Rotate { shape, .. } => shape.is_plane(),
            _ => false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::constant;

    fn half(point: [f64; 2], normal: [f64; 2]) -> Shape<2> {
        Shape::HalfSpace {
            point: constant(point),
            normal: constant(normal),
        }
    }

    #[test]
    fn a_box_corner_lists_both_sides_nearest_first() {
        let b = Shape::<2>::Box {
            center: constant([0.5, 0.5]),
            half_extents: constant([0.5, 0.5]),
        };
        assert!(b.has_corners());
        let mut s = Surfaces::new();
        b.corner_surfaces(&Vector::<2>::new(0.02, 0.01), &[], 0.031, &mut s);
        let got = s.as_slice();
        assert_eq!(got.len(), 2);
        assert!((got[0].0 - 0.01).abs() < 1e-15 && got[0].1 == Vector::<2>::new(0.0, 1.0));
        assert!((got[1].0 - 0.02).abs() < 1e-15 && got[1].1 == Vector::<2>::new(1.0, 0.0));
        // Far from the corner: one side.
        let mut s = Surfaces::new();
        b.corner_surfaces(&Vector::<2>::new(0.5, 0.01), &[], 0.031, &mut s);
        assert_eq!(s.len(), 1);
    }

    #[test]
    fn a_rotated_wedge_lists_rotated_normals_and_unions_are_one_surface() {
        let wedge = Shape::Intersection(vec![
            half([0.0, 0.0], [-1.0, 1.0]),
            half([0.0, 0.0], [1.0, 1.0]),
        ]);
        let rot = Shape::Rotate {
            angle: crate::geometry::Scalar::Const(std::f64::consts::FRAC_PI_2),
            axis: None,
            center: None,
            shape: Box::new(wedge.clone()),
        };
        let mut s = Surfaces::new();
        // (0, 0.01) in the wedge is (-0.01, 0) in the rotated one.
        rot.corner_surfaces(&Vector::<2>::new(-0.01, 0.0), &[], 0.1, &mut s);
        assert_eq!(s.len(), 2);
        let r = std::f64::consts::FRAC_1_SQRT_2;
        for (d, n) in s.as_slice() {
            assert!((d - 0.01 * r).abs() < 1e-12);
            assert!(
                (n.x + r).abs() < 1e-12 && (n.y.abs() - r).abs() < 1e-12,
                "{n}"
            );
        }
        let u = Shape::Union(vec![wedge.clone(), half([0.0, 0.0], [0.0, 1.0])]);
        assert!(!u.has_corners());
        let mut s = Surfaces::new();
        u.corner_surfaces(&Vector::<2>::new(0.0, 0.01), &[], 0.1, &mut s);
        assert_eq!(s.len(), 1);
    }

    #[test]
    fn only_the_nearest_surfaces_are_kept() {
        let mut s = Surfaces::<2>::new();
        for d in [0.5, 0.1, 0.4, 0.2, 0.05, 2.0] {
            s.push((d, Vector::<2>::new(0.0, 2.0)), 1.0);
        }
        let ds: Vec<f64> = s.as_slice().iter().map(|x| x.0).collect();
        assert_eq!(ds, vec![0.025, 0.05, 0.1]);
    }
}
