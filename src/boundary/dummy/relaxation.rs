//! Repulsion relaxation of sampled particles, after the sampling stage of
//! H. Schechter & R. Bridson, "Ghost SPH for animating water", ACM Trans. Graph. 31(4)
//! (SIGGRAPH 2012), Sec. 4: Poisson disk samples of the boundary and of the ghost
//! (air / solid) layer are relaxed by a few iterations of mutual repulsion, re-projecting
//! boundary samples onto the surface after every step, so that their spacing becomes as
//! regular as the fluid particles'.
//!
//! One iteration (Jacobi: all displacements from the same state, so the result does not
//! depend on the thread count):
//!
//! ```text
//! dx_i = s * l * sum_{j : r_ij < h} (x_i - x_j) / r_ij * (1 - r_ij / h)^2,   |dx_i| <= c * l
//! ```
//!
//! with support `h = support * l` (default `1.5 l`, beyond the nearest-neighbour distance
//! of a packing at density `1 / l^m`, short of the second shell), strength `s` (default
//! 0.5) and cap `c` (default 0.2). The sample count is kept, so the equilibrium is the
//! most even arrangement at the density fixed by the count.
//!
//! With momentum `beta > 0` (the heavy-ball method of B. T. Polyak, "Some methods of
//! speeding up the convergence of iteration methods", USSR Comput. Math. Math. Phys. 4(5),
//! 1964) a sample's move adds `beta` times its last one, `v_i` (tangential on the surface),
//! before the cap: `dx_i <- dx_i + beta v_i`, unless `v_i . dx_i <= 0` (the sample
//! overshot: it restarts from rest, a per-sample version of the restart of B. O'Donoghue &
//! E. Candes, "Adaptive restart for accelerated gradient schemes", Found. Comput. Math.
//! 15, 2015). The long, smooth density variations that plain repulsion evens out slowly
//! go several times faster (`docs/method.md`, "Dummies that follow the wall"). `v_i` is
//! the move actually made (after the projection or the band's constraint; zero for a
//! rejected one), so the result still does not depend on the thread count. `beta = 0`
//! is plain repulsion, bit for bit.
//!
//! * Surface ([`relax_surface`]): the displacement's normal component is removed, the moved
//!   sample is projected back onto `f = 0`, and neighbours on the other side of a thin wall
//!   (opposite normals and behind the sample's tangent plane) are ignored. A move that fails to project or leaves the region is
//!   rejected (the sample stays).
//! * Volume ([`relax_volume`]): the surface samples are fixed repellers. A sample that
//!   crosses to `f >= 0` is reflected through the wall's tangent plane (`x - 2 d n`); one that
//!   drifts past the band (`d > T`) is pulled back along the normal to `d = T`; coordinates
//!   are clamped to the region. If the corrected position is still outside the band the move
//!   is rejected. Hence no sample is ever removed and every sample stays in the band
//!   `{f < 0, d <= T}`.
//!
//! The neighbours of each sample come from Verlet lists (`verlet.rs`) reaching `h + l/2`,
//! rebuilt when a sample has moved `l/4` since the last build, instead of a cell grid
//! built and searched at every iteration. The wall's value and gradient at a moved
//! sample's new position, which the projection (surface) or the band's constraint
//! (volume) evaluated last, give its normal (surface) or its distance and normal for its
//! ghost (volume) at the next iteration: one wall evaluation less per sample and
//! iteration, the same bits.

use rayon::prelude::*;

use super::grid::PointGrid;
use super::poisson_disk::in_band;
use super::verlet::VerletList;
use crate::geometry::{distance_normal_of, Aabb, ImplicitField, Vector};

/// Iteration count and strength of the repulsion (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RelaxParams {
    pub iterations: usize,
    /// `s`: displacement per unit kernel sum, in units of the spacing.
    pub strength: f64,
    /// `c`: largest displacement per iteration, in units of the spacing.
    pub cap: f64,
    /// `h / l`: kernel support in units of the spacing.
    pub support: f64,
    /// `beta`: the fraction of a sample's last move carried into its next one (0: none).
    pub momentum: f64,
}

impl RelaxParams {
    pub fn new(iterations: usize) -> Self {
        Self {
            iterations,
            strength: 0.5,
            cap: 0.2,
            support: 1.5,
            momentum: 0.0,
        }
    }
}

const PROJECT_TOL: f64 = 1e-9;
const PROJECT_ITER: usize = 40;

/// The repulsion kernel's sum at `x` over the points `others[j]` within `h` for the
/// candidates `j` (`keep(j)` false: skipped).
fn repulsion<const D: usize>(
    x: &Vector<D>,
    others: &[Vector<D>],
    candidates: impl Iterator<Item = usize>,
    h: f64,
    mut keep: impl FnMut(usize) -> bool,
) -> Vector<D> {
    let tiny = 1e-12 * h;
    let mut acc = Vector::<D>::zeros();
    for j in candidates {
        let e = x - others[j];
        let r2 = e.norm_squared();
        if r2 < h * h {
            let r = r2.sqrt();
            if r > tiny && keep(j) {
                acc += e * push_weight(r, h);
            }
        }
    }
    acc
}

/// The repulsion kernel `(1 - r/h)^2 / r` (times the offset `x_i - x_j`: the module docs).
fn push_weight(r: f64, h: f64) -> f64 {
    (1.0 - r / h).powi(2) / r
}

/// The ghosts' repulsion at `x` (every ghost within `h`).
fn ghost_repulsion<const D: usize>(
    x: &Vector<D>,
    ghosts: &[Vector<D>],
    grid: &PointGrid<D>,
    h: f64,
) -> Vector<D> {
    let tiny = 1e-12 * h;
    let mut acc = Vector::<D>::zeros();
    grid.for_each_within(ghosts, x, h, |j, d2| {
        let r = d2.sqrt();
        if r > tiny {
            acc += (x - ghosts[j]) * push_weight(r, h);
        }
    });
    acc
}

/// The Verlet lists' margin, in units of the spacing (the lists reach `h + skin`).
const SKIN: f64 = 0.5;

/// Whether a surface neighbour at offset `e` with normal `nj` repels a sample with normal
/// `ni`: not when it is on the other side of a thin wall, i.e. the normals are opposite
/// *and* the neighbour lies behind the sample's tangent plane (`e . ni < 0`). At a sharp
/// corner that is concave seen from the fluid (the apex of a V, a box's inner corner) the
/// normals differ by 90 degrees or more but the neighbour on the other face lies in front
/// of the tangent plane: it must repel, else the samples of both faces slide into the
/// corner unopposed and pile up on its apex (the projection of a sample pushed past the
/// apex lands on the apex itself).
fn same_side<const D: usize>(ni: &Vector<D>, nj: &Vector<D>, e: &Vector<D>) -> bool {
    nj.dot(ni) > 0.0 || e.dot(ni) >= 0.0
}

/// The displacement `dx` with the fraction `beta` of the last one, `v`, added (its
/// component along `normal`, when given, removed), unless `v` opposes `dx`: then the
/// sample restarts from rest.
#[inline]
fn with_momentum<const D: usize>(
    dx: Vector<D>,
    mut v: Vector<D>,
    beta: f64,
    normal: Option<&Vector<D>>,
) -> Vector<D> {
    if beta == 0.0 || v.dot(&dx) <= 0.0 {
        return dx;
    }
    if let Some(n) = normal {
        v -= n * n.dot(&v);
    }
    dx + v * beta
}

/// A volume sample's wall distance and normal, when its last move evaluated the wall there.
type Known<const D: usize> = Option<(f64, Vector<D>)>;

fn unzip3<A, B, C>(v: Vec<(A, B, C)>) -> (Vec<A>, Vec<B>, Vec<C>) {
    let mut out = (
        Vec::with_capacity(v.len()),
        Vec::with_capacity(v.len()),
        Vec::with_capacity(v.len()),
    );
    for (a, b, c) in v {
        out.0.push(a);
        out.1.push(b);
        out.2.push(c);
    }
    out
}

fn capped<const D: usize>(mut dx: Vector<D>, cap: f64) -> Vector<D> {
    let n = dx.norm();
    if n > cap {
        dx *= cap / n;
    }
    dx
}

/// Relaxes surface samples towards spacing `spacing`, keeping them on `f = 0` in `region`.
pub fn relax_surface<const D: usize, F: ImplicitField<D>>(
    wall: &F,
    region: &Aabb<D>,
    points: &[Vector<D>],
    spacing: f64,
    params: &RelaxParams,
) -> Vec<Vector<D>> {
    let h = params.support * spacing;
    let cap = params.cap * spacing;
    let tol = PROJECT_TOL * spacing;
    let mut pts = points.to_vec();
    let mut lists = VerletList::new(h, SKIN * spacing);
    // Each sample's normal: from the projection's last evaluation after a move (the
    // same bits as evaluating the wall there again).
    let mut normals: Vec<Vector<D>> = pts.par_iter().map(|p| wall.distance_normal(p).1).collect();
    let beta = params.momentum;
    let mut velocity = vec![Vector::<D>::zeros(); pts.len()];
    for _ in 0..params.iterations {
        lists.update(&pts, None);
        let repellers = all_ghosts(wall, region, None, &pts, None, h);
        let ghost_grid = PointGrid::from_points(h, &repellers);
        let moved: Vec<(Vector<D>, Vector<D>, Vector<D>)> = (0..pts.len())
            .into_par_iter()
            .map(|i| {
                let x = pts[i];
                let n = normals[i];
                let near = lists.of(i).iter().map(|&j| j as usize);
                let mut dx = (repulsion(&x, &pts, near, h, |j| {
                    same_side(&n, &normals[j], &(pts[j] - x))
                }) + ghost_repulsion(&x, &repellers, &ghost_grid, h))
                    * (params.strength * spacing);
                dx -= n * n.dot(&dx);
                let dx = with_momentum(dx, velocity[i], beta, Some(&n));
                let y = x + capped(dx, cap);
                match wall.project_with_value(&y, wall.eval(&y), tol, PROJECT_ITER) {
                    Some((q, at_q)) if region.contains(&q) => {
                        (q, distance_normal_of(at_q).1, q - x)
                    }
                    _ => (x, n, Vector::<D>::zeros()),
                }
            })
            .collect();
        (pts, normals, velocity) = unzip3(moved);
    }
    pts
}

/// Mirror images of `x` (pushed onto `out`) across the region faces and (if `thickness` is given) across the
/// band's outer edge `d = T`, for those closer than `h` to it (nearer ones are repelled by their own image): the ghost particles of
/// Schechter & Bridson, which make an open boundary look like a continued arrangement, so
/// that samples settle half a spacing inside it instead of piling up on it.
fn ghosts<const D: usize, F: ImplicitField<D>>(
    wall: &F,
    region: &Aabb<D>,
    thickness: Option<f64>,
    x: &Vector<D>,
    known: Option<(f64, Vector<D>)>,
    h: f64,
    out: &mut Vec<Vector<D>>,
) {
    for d in 0..D {
        if x[d] - region.min[d] < h {
            let mut g = *x;
            g[d] = 2.0 * region.min[d] - x[d];
            out.push(g);
        }
        if region.max[d] - x[d] < h {
            let mut g = *x;
            g[d] = 2.0 * region.max[d] - x[d];
            out.push(g);
        }
    }
    if let Some(t) = thickness {
        let (dist, n) = known.unwrap_or_else(|| wall.distance_normal(x));
        if dist.is_finite() && t - dist < h {
            out.push(x - n * (2.0 * (t - dist)));
        }
    }
}

/// The ghosts of all of `pts`, in order (in parallel: the band's ghosts cost a wall
/// distance per sample, unless `known` gives each sample's distance and normal).
fn all_ghosts<const D: usize, F: ImplicitField<D>>(
    wall: &F,
    region: &Aabb<D>,
    thickness: Option<f64>,
    pts: &[Vector<D>],
    known: Option<&[Option<(f64, Vector<D>)>]>,
    h: f64,
) -> Vec<Vector<D>> {
    // (One vector per piece of the split, joined in order: the samples' order, whatever
    // the thread count, without a vector per sample.)
    pts.par_iter()
        .enumerate()
        .fold(Vec::new, |mut out, (i, x)| {
            let k = known.and_then(|k| k[i]);
            ghosts(wall, region, thickness, x, k, h, &mut out);
            out
        })
        .reduce(Vec::new, |mut a, b| {
            a.extend(b);
            a
        })
}

/// Pulls `x` back into the band, or `None` if that fails (see the module docs); with the
/// wall's distance and normal at the point when its last evaluation was there.
fn constrain<const D: usize, F: ImplicitField<D>>(
    wall: &F,
    region: &Aabb<D>,
    thickness: f64,
    mut x: Vector<D>,
) -> Option<(Vector<D>, Option<(f64, Vector<D>)>)> {
    for _ in 0..4 {
        for d in 0..D {
            x[d] = x[d].clamp(region.min[d], region.max[d]);
        }
        let (f, g) = wall.eval(&x);
        let gn = g.norm();
        if gn == 0.0 || !gn.is_finite() {
            return None;
        }
        let n = g / gn;
        let d = f.abs() / gn;
        if f >= 0.0 {
            // Crossed into the fluid: mirror through the tangent plane (plus a hair).
            x -= n * (2.0 * d + 1e-9 * thickness);
        } else if d > thickness {
            x += n * (d - thickness) * (1.0 + 1e-9);
        } else if region.contains(&x) {
            return Some((x, Some((d, n))));
        }
    }
    in_band(wall, region, thickness, &x).then_some((x, None))
}

/// Relaxes volume samples in the band `{f < 0, d <= thickness}` with the surface samples
/// `fixed` held in place.
pub fn relax_volume<const D: usize, F: ImplicitField<D>>(
    wall: &F,
    region: &Aabb<D>,
    fixed: &[Vector<D>],
    points: &[Vector<D>],
    spacing: f64,
    thickness: f64,
    params: &RelaxParams,
) -> Vec<Vector<D>> {
    let h = params.support * spacing;
    let cap = params.cap * spacing;
    let mut pts = points.to_vec();
    let mut lists = VerletList::new(h, SKIN * spacing);
    let mut fixed_lists = VerletList::new(h, SKIN * spacing);
    // Each sample's wall distance and normal, when the last move evaluated the wall there.
    let mut known: Vec<Option<(f64, Vector<D>)>> = vec![None; pts.len()];
    let beta = params.momentum;
    let mut velocity = vec![Vector::<D>::zeros(); pts.len()];
    for _ in 0..params.iterations {
        lists.update(&pts, None);
        fixed_lists.update(&pts, Some(fixed));
        // Further repellers: this iteration's ghosts.
        let repellers = all_ghosts(wall, region, Some(thickness), &pts, Some(&known), h);
        let ghost_grid = PointGrid::from_points(h, &repellers);
        let moved: Vec<(Vector<D>, Known<D>, Vector<D>)> = (0..pts.len())
            .into_par_iter()
            .map(|i| {
                let x = pts[i];
                let near = lists.of(i).iter().map(|&j| j as usize);
                let near_fixed = fixed_lists.of(i).iter().map(|&j| j as usize);
                let dx = (repulsion(&x, &pts, near, h, |_| true)
                    + repulsion(&x, fixed, near_fixed, h, |_| true)
                    + ghost_repulsion(&x, &repellers, &ghost_grid, h))
                    * (params.strength * spacing);
                let dx = capped(with_momentum(dx, velocity[i], beta, None), cap);
                match constrain(wall, region, thickness, x + dx) {
                    Some((y, k)) => (y, k, y - x),
                    None => (x, known[i], Vector::<D>::zeros()),
                }
            })
            .collect();
        (pts, known, velocity) = unzip3(moved);
    }
    pts
}
