//! The wall `f = 0` cut into elements for surface integrals: the segments of its 2D
//! contour lines, the triangles of its 3D mesh ([`crate::io::wall_shape`]: marching
//! squares, surface nets, sampled at spacing `h`).

use crate::geometry::{Aabb, ImplicitField, Vector};
use crate::io::wall_shape::{wall_shape, WallShape};

/// One wall element: a 2D segment or a 3D triangle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WallElement<const D: usize> {
    /// Midpoint (segment) or centroid (triangle) `x_w` [m].
    pub centre: Vector<D>,
    /// Unit normal pointing out of the fluid (into the wall).
    pub normal: Vector<D>,
    /// Length (2D) [m] or area (3D) [m²] `A`.
    pub area: f64,
}

/// The elements of `wall` within `bounds` (the wall drawn one sample beyond it), sampled
/// at spacing `h`. The drawn points (2D) and vertices (3D) are then projected onto
/// `f = 0` along the gradient (Newton): surface nets put a vertex at the mean of its
/// cell's edge crossings, inside a convex wall, which shrank a sphere's volume by 1% at
/// `r = 10 h`.
///
/// Each element's normal is its own geometric normal (the segment's perpendicular, the
/// triangle's `(b - a) × (c - a)` normalised), so that `Σ n A` over a closed wall is 0
/// and `Σ p(x_w) n A` integrates a linear pressure exactly over the drawn polygon /
/// polyhedron. Its sign is not taken from the line's or mesh's winding but from the
/// wall: the normal points out of the fluid, `n · grad f(x_w) < 0` (`f > 0` in the
/// fluid); where the two are perpendicular, `n = -grad f / |grad f|`. Degenerate
/// elements (length or area below `1e-9 h^(D-1)`) and elements where `grad f` is zero
/// or not finite are left out.
pub fn wall_elements<const D: usize, F: ImplicitField<D>>(
    wall: &F,
    bounds: &Aabb<D>,
    h: f64,
) -> Vec<WallElement<D>> {
    let mut out = Vec::new();
    match wall_shape(wall, bounds, h) {
        WallShape::Lines(lines) => {
            for seg in lines.iter().flat_map(|l| l.windows(2)) {
                let a = on_wall(wall, Vector::<D>::from_fn(|k, _| seg[0][k]), h);
                let b = on_wall(wall, Vector::<D>::from_fn(|k, _| seg[1][k]), h);
                let t = b - a;
                let len = t.norm();
                // (t_y, -t_x) / |t|: D = 2 here.
                let n = Vector::<D>::from_fn(|k, _| if k == 0 { t[1] } else { -t[0] });
                out.extend(element(wall, (a + b) * 0.5, n, len, h));
            }
        }
        WallShape::Mesh {
            vertices,
            triangles,
            ..
        } => {
            let v: Vec<Vector<D>> = vertices
                .iter()
                .map(|p| on_wall(wall, Vector::<D>::from_fn(|k, _| f64::from(p[k])), h))
                .collect();
            for t in &triangles {
                let (a, b, c) = (v[t[0] as usize], v[t[1] as usize], v[t[2] as usize]);
                let (u, w) = (b - a, c - a);
                // u × w: D = 3 here.
                let n = Vector::<D>::from_fn(|k, _| {
                    let (i, j) = ((k + 1) % 3, (k + 2) % 3);
                    u[i] * w[j] - u[j] * w[i]
                });
                let area = 0.5 * n.norm();
                out.extend(element(wall, (a + b + c) / 3.0, n, area, h * h));
            }
        }
    }
    out
}

/// `x` projected onto `f = 0` ([`ImplicitField::project`], to `1e-6 h`); `x` itself when
/// the projection fails or would move it by `h` or more.
fn on_wall<const D: usize, F: ImplicitField<D>>(wall: &F, x: Vector<D>, h: f64) -> Vector<D> {
    match wall.project(&x, 1e-6 * h, 20) {
        Some(p) if (p - x).norm() < h => p,
        _ => x,
    }
}

/// The element at `centre` with the (unnormalised) geometric normal `n` oriented out of
/// the fluid; `None` when degenerate (`area` below `1e-9 size`, `size` the sampling
/// spacing's `h^(D-1)`).
fn element<const D: usize, F: ImplicitField<D>>(
    wall: &F,
    centre: Vector<D>,
    n: Vector<D>,
    area: f64,
    size: f64,
) -> Option<WallElement<D>> {
    let len = n.norm();
    if !(area > 1e-9 * size && len > 0.0 && area.is_finite() && len.is_finite()) {
        return None;
    }
    let (_, g) = wall.eval(&centre);
    let gn = g.norm();
    if !(gn > 0.0 && gn.is_finite()) {
        return None;
    }
    let n = n / len;
    let s = n.dot(&g);
    let normal = if s < 0.0 {
        n
    } else if s > 0.0 {
        -n
    } else {
        -g / gn
    };
    Some(WallElement {
        centre,
        normal,
        area,
    })
}
