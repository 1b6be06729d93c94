//! The wall `f(x) = 0` (Kanetsuki & Nakata, Sec. 2.1) as a shape a viewer draws: in 2D
//! its contour lines, in 3D a triangle mesh. Logs draw the wall with it (the MCAP log's
//! `foxglove.SceneUpdate`, the Rerun recording's `LineStrips2D` / `Mesh3D`), at the start
//! and after every wall change.
//!
//! `f` is sampled on a regular grid of spacing `h` over a box (one node beyond it on every
//! side, so a wall on the box's edge is drawn); the 2D lines come from marching squares
//! (the `contour` crate), linearly interpolated between nodes, the 3D mesh from naive
//! surface nets (the `fast-surface-nets` crate). Either is accurate to a fraction of `h`
//! where the wall is smooth; corners sharper than `h` are rounded.

use crate::geometry::{Aabb, ImplicitField, ParamError, Vector, Wall};
use fast_surface_nets::ndshape::{RuntimeShape, Shape};
use fast_surface_nets::{surface_nets, SurfaceNetsBuffer};

/// A drawable wall.
#[derive(Clone, Debug, PartialEq)]
pub enum WallShape {
    /// 2D: polylines along `f = 0` (closed ones end where they start).
    Lines(Vec<Vec<[f64; 2]>>),
    /// 3D: a triangle mesh of `f = 0`, its vertex normals pointing into the fluid
    /// (`grad f` direction, normalised).
    Mesh {
        vertices: Vec<[f32; 3]>,
        normals: Vec<[f32; 3]>,
        triangles: Vec<[u32; 3]>,
    },
}

impl WallShape {
    /// Points (2D) or vertices (3D).
    pub fn len(&self) -> usize {
        match self {
            WallShape::Lines(l) => l.iter().map(Vec::len).sum(),
            WallShape::Mesh { vertices, .. } => vertices.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Draws a run's wall as its parameters change, in either dimension: a sink makes one in
/// [`super::Sink::scene`] and calls [`WallDrawer::draw`] after wall updates.
pub struct WallDrawer {
    draw: Box<DrawFn>,
}

type DrawFn = dyn FnMut(&[(String, f64)]) -> Result<WallShape, ParamError> + Send;

impl WallDrawer {
    /// A drawer of `wall` within `bounds`, sampled at spacing `h`.
    pub fn new<const D: usize>(wall: &Wall<D>, bounds: Aabb<D>, h: f64) -> Self {
        let mut wall = wall.clone();
        Self {
            draw: Box::new(move |params| {
                for (name, v) in params {
                    wall.set_param(name, *v)?;
                }
                Ok(wall_shape(&wall, &bounds, h))
            }),
        }
    }

    /// The wall with `params` (by name; the others as before).
    pub fn draw(&mut self, params: &[(String, f64)]) -> Result<WallShape, ParamError> {
        (self.draw)(params)
    }
}

/// The wall within `bounds`, sampled at spacing `h` (`h > 0`; 2D and 3D only).
pub fn wall_shape<const D: usize, F: ImplicitField<D>>(
    wall: &F,
    bounds: &Aabb<D>,
    h: f64,
) -> WallShape {
    assert!(
        h > 0.0 && h.is_finite(),
        "wall_shape needs a positive spacing"
    );
    let b = bounds.inflated(h);
    let n: Vec<usize> = (0..D)
        .map(|k| ((b.max[k] - b.min[k]) / h).ceil() as usize + 1)
        .collect();
    let node = |idx: &[usize]| Vector::<D>::from_fn(|k, _| b.min[k] + idx[k] as f64 * h);
    match D {
        2 => {
            let mut values = Vec::with_capacity(n[0] * n[1]);
            for j in 0..n[1] {
                for i in 0..n[0] {
                    values.push(finite(wall.value(&node(&[i, j]))));
                }
            }
            WallShape::Lines(contour_lines(&values, n[0], n[1], [b.min[0], b.min[1]], h))
        }
        3 => {
            let shape = RuntimeShape::<u32, 3>::new([n[0] as u32, n[1] as u32, n[2] as u32]);
            let mut sdf = vec![0f32; shape.size() as usize];
            for (s, v) in sdf.iter_mut().enumerate() {
                let [i, j, k] = shape.delinearize(s as u32);
                *v = finite(wall.value(&node(&[i as usize, j as usize, k as usize]))) as f32;
            }
            let mut buf = SurfaceNetsBuffer::default();
            let max = [n[0] as u32 - 1, n[1] as u32 - 1, n[2] as u32 - 1];
            surface_nets(&sdf, &shape, [0; 3], max, &mut buf);
            let o = [b.min[0], b.min[1], b.min[2]];
            let vertices = buf
                .positions
                .iter()
                .map(|p| std::array::from_fn(|k| (o[k] + f64::from(p[k]) * h) as f32))
                .collect();
            let normals = buf
                .normals
                .iter()
                .map(|g| {
                    let len = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
                    if len > 0.0 {
                        [g[0] / len, g[1] / len, g[2] / len]
                    } else {
                        [0.0; 3]
                    }
                })
                .collect();
            let triangles = buf
                .indices
                .chunks_exact(3)
                .map(|t| [t[0], t[1], t[2]])
                .collect();
            WallShape::Mesh {
                vertices,
                normals,
                triangles,
            }
        }
        _ => panic!("wall_shape supports D = 2, 3"),
    }
}

/// A field value the samplers can use: a non-finite value (a wall expression's
/// singularity) counts as far outside the fluid.
fn finite(f: f64) -> f64 {
    if f.is_finite() {
        f.clamp(-1e30, 1e30)
    } else {
        -1e30
    }
}

/// Marching squares of `values` (`nx` by `ny` nodes, x fastest) at level 0.
fn contour_lines(
    values: &[f64],
    nx: usize,
    ny: usize,
    origin: [f64; 2],
    h: f64,
) -> Vec<Vec<[f64; 2]>> {
    // The crate puts value `(i, j)` at the centre of cell `(i, j)`, half a step in.
    let builder = contour::ContourBuilder::new(nx, ny, true)
        .x_origin(origin[0] - 0.5 * h)
        .y_origin(origin[1] - 0.5 * h)
        .x_step(h)
        .y_step(h);
    let Ok(lines) = builder.lines(values, &[0.0]) else {
        return Vec::new();
    };
    // The crate closes every ring around the grid's edge, half a cell outside the nodes:
    // those points are not on the wall, and a ring through them is cut there.
    let eps = 1e-9 * h;
    let hi = [
        origin[0] + (nx - 1) as f64 * h,
        origin[1] + (ny - 1) as f64 * h,
    ];
    let inside = |p: &[f64; 2]| (0..2).all(|k| p[k] >= origin[k] - eps && p[k] <= hi[k] + eps);
    let mut out = Vec::new();
    for ring in lines.iter().flat_map(|l| l.geometry().0.iter()) {
        let mut pts: Vec<[f64; 2]> = ring.0.iter().map(|c| [c.x, c.y]).collect();
        let Some(cut) = pts.iter().position(|p| !inside(p)) else {
            out.push(pts);
            continue;
        };
        if pts.len() > 1 && pts.first() == pts.last() {
            pts.pop();
        }
        pts.rotate_left(cut);
        let mut run = Vec::new();
        for p in pts.into_iter().chain(std::iter::once([f64::NAN; 2])) {
            if inside(&p) {
                run.push(p);
            } else if run.len() > 1 {
                out.push(std::mem::take(&mut run));
            } else {
                run.clear();
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn circle(r: f64) -> impl Fn(&Vector<2>) -> (f64, Vector<2>) + Sync {
        move |x: &Vector<2>| (r * r - x.norm_squared(), -2.0 * x)
    }

    #[test]
    fn circle_contour_lies_on_the_circle() {
        let r = 0.4;
        let b = Aabb::new(Vector::<2>::new(-0.5, -0.5), Vector::<2>::new(0.5, 0.5));
        let h = 0.01;
        let WallShape::Lines(lines) = wall_shape(&circle(r), &b, h) else {
            panic!("2D gives lines");
        };
        assert_eq!(lines.len(), 1, "one closed contour");
        let ring = &lines[0];
        assert!(ring.len() > 200, "{} points", ring.len());
        assert_eq!(ring.first(), ring.last(), "closed");
        for p in ring {
            let d = (p[0].hypot(p[1]) - r).abs();
            assert!(d < 0.05 * h, "point {p:?} is {d} off the circle");
        }
    }

    #[test]
    fn half_plane_is_an_open_line_across_the_box() {
        // The floor y = 0 with fluid above.
        let floor = |x: &Vector<2>| (x[1], Vector::<2>::new(0.0, 1.0));
        let b = Aabb::new(Vector::<2>::new(0.0, -0.2), Vector::<2>::new(1.0, 0.5));
        let WallShape::Lines(lines) = wall_shape(&floor, &b, 0.05) else {
            panic!("2D gives lines");
        };
        assert_eq!(lines.len(), 1);
        let xs: Vec<f64> = lines[0].iter().map(|p| p[0]).collect();
        assert!(lines[0].iter().all(|p| p[1].abs() < 1e-12));
        let (lo, hi) = xs
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
        assert!(lo <= 0.0 && hi >= 1.0, "spans the box: {lo}..{hi}");
    }

    #[test]
    fn sphere_mesh_lies_on_the_sphere_with_outward_fluid_normals() {
        let r = 0.3;
        let sphere = move |x: &Vector<3>| (r * r - x.norm_squared(), -2.0 * x);
        let b = Aabb::new(Vector::<3>::repeat(-0.35), Vector::<3>::repeat(0.35));
        let h = 0.02;
        let WallShape::Mesh {
            vertices,
            normals,
            triangles,
        } = wall_shape(&sphere, &b, h)
        else {
            panic!("3D gives a mesh");
        };
        assert!(triangles.len() > 1000, "{} triangles", triangles.len());
        assert_eq!(vertices.len(), normals.len());
        assert!(triangles
            .iter()
            .flatten()
            .all(|&i| (i as usize) < vertices.len()));
        for (v, nrm) in vertices.iter().zip(&normals) {
            let rv = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt() as f64;
            assert!((rv - r).abs() < 0.25 * h, "vertex {v:?} at radius {rv}");
            // The fluid is inside the sphere: normals point inwards.
            let radial = (v[0] * nrm[0] + v[1] * nrm[1] + v[2] * nrm[2]) as f64 / rv;
            assert!(radial < -0.9, "normal {nrm:?} at {v:?}");
        }
    }
}
