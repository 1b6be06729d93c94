//! Primitive implicit fields with analytic gradients, all resolved to plain numbers.
//!
//! Convention: `f > 0` inside the primitive. Every primitive here is an exact signed
//! distance function (`f` = +distance to the surface inside, -distance outside), so
//! `|grad f| = 1` almost everywhere and `|f| / |grad f|` is the exact distance.
//! Where the gradient is undefined (a sphere's center, the axis of a cylinder, a box's
//! medial surface) a valid unit-length one-sided gradient is returned.

use super::Vector;

/// Value and gradient of a field at a point.
pub type ValueGrad<const D: usize> = (f64, Vector<D>);

/// `v / |v|`, or the first basis vector when `v = 0`.
fn unit_or_e0<const D: usize>(v: Vector<D>) -> Vector<D> {
    let n = v.norm();
    if n > 0.0 {
        v / n
    } else {
        let mut e = Vector::<D>::zeros();
        e[0] = 1.0;
        e
    }
}

/// Sign with `sign(0) = +1`.
fn sign(v: f64) -> f64 {
    if v < 0.0 {
        -1.0
    } else {
        1.0
    }
}

/// Half-space through `point` keeping the side `normal` points into:
/// `f = n·(x - point)` with `n = normal/|normal|`.
pub fn half_space<const D: usize>(
    x: &Vector<D>,
    point: &Vector<D>,
    normal: &Vector<D>,
) -> ValueGrad<D> {
    half_space_unit(x, point, &unit(normal))
}

/// [`half_space`] with the unit normal `n = unit(normal)` given.
pub fn half_space_unit<const D: usize>(
    x: &Vector<D>,
    point: &Vector<D>,
    n: &Vector<D>,
) -> ValueGrad<D> {
    (n.dot(&(x - point)), *n)
}

/// The unit vector `v / |v|` of a normal or an axis (the first basis vector for `v = 0`),
/// as the primitives normalise them.
pub fn unit<const D: usize>(v: &Vector<D>) -> Vector<D> {
    unit_or_e0(*v)
}

/// Ball (circle in 2D): `f = radius - |x - center|`.
pub fn sphere<const D: usize>(x: &Vector<D>, center: &Vector<D>, radius: f64) -> ValueGrad<D> {
    let d = x - center;
    (radius - d.norm(), -unit_or_e0(d))
}

/// Axis-aligned box `|x_k - center_k| <= half_k` (exact SDF, also outside the corners).
pub fn cuboid<const D: usize>(x: &Vector<D>, center: &Vector<D>, half: &Vector<D>) -> ValueGrad<D> {
    let d = x - center;
    let q = d.abs() - half;
    let outside = q.map(|v| v.max(0.0));
    let out_norm = outside.norm();
    if out_norm > 0.0 {
        let g = Vector::<D>::from_fn(|k, _| outside[k] / out_norm * sign(d[k]));
        (-out_norm, -g)
    } else {
        let k = q.imax();
        let mut g = Vector::<D>::zeros();
        g[k] = -sign(d[k]);
        (-q[k], g)
    }
}

/// Capsule: all points within `radius` of the segment `a`–`b`.
pub fn capsule<const D: usize>(
    x: &Vector<D>,
    a: &Vector<D>,
    b: &Vector<D>,
    radius: f64,
) -> ValueGrad<D> {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let t = if len2 > 0.0 {
        ((x - a).dot(&ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let d = x - (a + ab * t);
    (radius - d.norm(), -unit_or_e0(d))
}

/// Cylinder of `radius` around the line through `center` along `axis`; infinite when
/// `half_length` is `None`, otherwise capped at `|(x - center)·axis| <= half_length`
/// (exact SDF of the capped cylinder). In 2D this is a slab of width `2 radius` around the
/// line (infinite) or an oriented rectangle `2 half_length × 2 radius` (finite).
pub fn cylinder<const D: usize>(
    x: &Vector<D>,
    center: &Vector<D>,
    axis: &Vector<D>,
    radius: f64,
    half_length: Option<f64>,
) -> ValueGrad<D> {
    cylinder_unit(x, center, &unit(axis), radius, half_length)
}

/// [`cylinder`] with the unit axis `a = unit(axis)` given.
pub fn cylinder_unit<const D: usize>(
    x: &Vector<D>,
    center: &Vector<D>,
    a: &Vector<D>,
    radius: f64,
    half_length: Option<f64>,
) -> ValueGrad<D> {
    let a = *a;
    let d = x - center;
    let s = d.dot(&a);
    let perp = d - a * s;
    let rho = perp.norm();
    let u = if rho > 0.0 {
        perp / rho
    } else {
        // Any direction normal to the axis.
        let mut e = Vector::<D>::zeros();
        e[a.iamin()] = 1.0;
        unit_or_e0(e - a * e.dot(&a))
    };
    let Some(h) = half_length else {
        return (radius - rho, -u);
    };
    let along = a * sign(s);
    let (q0, q1) = (rho - radius, s.abs() - h);
    if q0 > 0.0 || q1 > 0.0 {
        let (w0, w1) = (q0.max(0.0), q1.max(0.0));
        let n = w0.hypot(w1);
        (-n, -(u * w0 + along * w1) / n)
    } else if q0 > q1 {
        (-q0, -u)
    } else {
        (-q1, -along)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{vector, Vector2, Vector3};

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    fn vclose<const D: usize>(a: &Vector<D>, b: &Vector<D>) -> bool {
        (a - b).norm() < 1e-12
    }

    #[test]
    fn half_space_keeps_normal_side() {
        let (f, g) = half_space(&vector![1.0, 3.0], &vector![0.0, 1.0], &vector![0.0, 2.0]);
        assert!(close(f, 2.0));
        assert!(vclose(&g, &vector![0.0, 1.0]));
        let (f, _) = half_space(
            &vector![1.0, -1.0, 0.0],
            &Vector3::zeros(),
            &vector![0.0, 1.0, 0.0],
        );
        assert!(close(f, -1.0));
    }

    #[test]
    fn sphere_values() {
        let c = vector![1.0, 1.0];
        let (f, g) = sphere(&vector![1.0, 1.5], &c, 2.0);
        assert!(close(f, 1.5));
        assert!(vclose(&g, &vector![0.0, -1.0]));
        let (f, g) = sphere(&vector![4.0, 5.0], &c, 2.0);
        assert!(close(f, -3.0));
        assert!(vclose(&g, &vector![-0.6, -0.8]));
        let (f, g) = sphere(&c, &c, 2.0);
        assert!(close(f, 2.0) && close(g.norm(), 1.0));
        let (f, _) = sphere(&vector![0.0, 0.0, 3.0], &Vector3::zeros(), 1.0);
        assert!(close(f, -2.0));
    }

    #[test]
    fn box_values() {
        let c = Vector2::zeros();
        let h = vector![2.0, 1.0];
        // inside, nearest face y = 1
        let (f, g) = cuboid(&vector![0.5, 0.25], &c, &h);
        assert!(close(f, 0.75));
        assert!(vclose(&g, &vector![0.0, -1.0]));
        // outside a face
        let (f, g) = cuboid(&vector![-3.0, 0.0], &c, &h);
        assert!(close(f, -1.0));
        assert!(vclose(&g, &vector![1.0, 0.0]));
        // outside a corner: distance to (2, 1)
        let (f, g) = cuboid(&vector![5.0, 5.0], &c, &h);
        assert!(close(f, -5.0));
        assert!(vclose(&g, &vector![-0.6, -0.8]));
        // 3D inside
        let (f, g) = cuboid(
            &vector![0.0, 0.0, 0.9],
            &Vector3::zeros(),
            &vector![1.0, 1.0, 1.0],
        );
        assert!(close(f, 0.1));
        assert!(vclose(&g, &vector![0.0, 0.0, -1.0]));
    }

    #[test]
    fn capsule_values() {
        let a = vector![0.0, 0.0, 0.0];
        let b = vector![2.0, 0.0, 0.0];
        let (f, g) = capsule(&vector![1.0, 0.5, 0.0], &a, &b, 1.0);
        assert!(close(f, 0.5));
        assert!(vclose(&g, &vector![0.0, -1.0, 0.0]));
        let (f, g) = capsule(&vector![5.0, 4.0, 0.0], &a, &b, 1.0);
        assert!(close(f, -4.0));
        assert!(vclose(&g, &vector![-0.6, -0.8, 0.0]));
    }

    #[test]
    fn cylinder_values() {
        let c = Vector3::zeros();
        let ax = vector![0.0, 0.0, 2.0];
        // infinite: radial distance only
        let (f, g) = cylinder(&vector![0.3, 0.4, 100.0], &c, &ax, 1.0, None);
        assert!(close(f, 0.5));
        assert!(vclose(&g, &vector![-0.6, -0.8, 0.0]));
        // finite, inside nearer the cap
        let (f, g) = cylinder(&vector![0.0, 0.0, 1.8], &c, &ax, 1.0, Some(2.0));
        assert!(close(f, 0.2));
        assert!(vclose(&g, &vector![0.0, 0.0, -1.0]));
        // finite, outside the rim: distance to the circle edge
        let (f, g) = cylinder(&vector![4.0, 0.0, 6.0], &c, &ax, 1.0, Some(2.0));
        assert!(close(f, -5.0));
        assert!(vclose(&g, &vector![-0.6, 0.0, -0.8]));
        // on the axis the gradient is still a unit vector
        let (_, g) = cylinder(&vector![0.0, 0.0, 0.1], &c, &ax, 1.0, None);
        assert!(close(g.norm(), 1.0) && close(g[2], 0.0));
        // 2D: slab around the x axis
        let (f, g) = cylinder(
            &vector![7.0, -0.25],
            &Vector2::zeros(),
            &vector![1.0, 0.0],
            0.5,
            None,
        );
        assert!(close(f, 0.25));
        assert!(vclose(&g, &vector![0.0, 1.0]));
    }
}
