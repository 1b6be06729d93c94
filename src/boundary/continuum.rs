//! `C_m` of a corner from the continuum limit of the dummy sums (issue 13,
//! docs/method.md "Corners").
//!
//! The paper's `Z_m` sums the kernel over dummy particles on and behind the wall
//! (Kanetsuki & Nakata, Sec. 2.2, 3). That sum is noisy near the wall (the weight is
//! singular at `r = 0`), so `crate::boundary::corrected` averages it over a window of
//! `smoothing` (1 to 3 `l`) along the wall. At a corner the window blurs the corner's
//! peak: at a 135-degree corner, one spacing from both walls, the grid gave `C = 1.14`
//! against 1.40 for the exact solid, and the particle there was taken for free surface.
//!
//! At nodes where more than one surface of the wall lies within reach (the surfaces of
//! `crate::geometry::surfaces`), `Z` is instead the integral of the kernel over the solid
//! at the fluid's number density `1 / l^D`, which the dummy sum approximates, and `W` the
//! same integral behind a flat wall at the node's distance:
//! `C_m = int_solid w / int_flat w`, one for a flat wall by construction, and noise-free.
//!
//! The solid is the one a lattice of particles sees (the "cell picture"): a particle at rest
//! sits `l` from the wall and stands for the cell of width `l` around it, and the flat
//! table's first dummy row lies on the wall (`crate::boundary::flat_wall`), so the solid
//! reaches `l / 2` in front of the wall. Fluid space no particle cell can reach (the tip
//! of an acute wedge, narrower than a particle) is solid too: a point is reachable when
//! some point within `l / 2` of it is at least `l` from the wall. On the bisector of a
//! 90-degree corner aligned with the lattice this gives about the lattice's own `C` (1.73
//! against 1.70 at `d = l`); the plain solid `f <= 0` gives 1.83 there. Near a corner the
//! grid stores these values over the flat sum of the corner's surfaces (`K`, see
//! `crate::boundary::corrected`), and nodes near a lone plane take exactly 1.
//!
//! Each integral is taken along rays from the node (polar or spherical coordinates), where
//! the kernel's moments are polynomials in `r` times `r^{D-1}` (the kernel `re / r - 1`,
//! Koshizuka & Oka 1996): the solid's intervals along each ray are found by sampling and
//! bisection, and each interval is integrated exactly.

use super::flat_wall::FlatWallValues;
use crate::geometry::{ImplicitField, Surfaces, Vector, MAX_SURFACES};
use serde::{Deserialize, Serialize};

/// Where a grid node's `C_m` comes from near a corner (`wall.correction.corners`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CornerValues {
    /// The continuum integral over the cell-picture solid (this module).
    #[default]
    Continuum,
    /// The dummies, as everywhere else (the paper's method unchanged).
    Dummies,
}

/// Samples per `l` along a ray before bisection.
const SAMPLES_PER_L: f64 = 4.0;
/// Bisection steps per crossing (the crossing is found to `l / (4 2^8)`).
const BISECTIONS: usize = 8;
/// Directions of the angular quadrature: in 2D evenly spaced, in 3D a Fibonacci sphere.
const DIRECTIONS_2D: usize = 256;
const DIRECTIONS_3D: usize = 256;

/// The continuum wall sums of a kernel of radius `re` at number density `1 / l^D`.
#[derive(Clone, Debug)]
pub struct ContinuumSums<const D: usize> {
    re: f64,
    l: f64,
    /// Unit directions of the angular quadrature, each of weight `solid_angle`.
    directions: Vec<Vector<D>>,
    solid_angle: f64,
}

impl<const D: usize> ContinuumSums<D> {
    pub fn new(re: f64, l: f64) -> Self {
        let (directions, solid_angle) = if D == 2 {
            let n = DIRECTIONS_2D;
            let dirs = (0..n)
                .map(|k| {
                    let t = (k as f64 + 0.5) / n as f64 * std::f64::consts::TAU;
                    unit::<D>(&[t.cos(), t.sin(), 0.0])
                })
                .collect();
            (dirs, std::f64::consts::TAU / n as f64)
        } else {
            let n = DIRECTIONS_3D;
            (
                fibonacci_sphere::<D>(n),
                4.0 * std::f64::consts::PI / n as f64,
            )
        };
        Self {
            re,
            l,
            directions,
            solid_angle,
        }
    }

    /// The correction ratios at `x` (signed distance `s >= l / 2` from the wall along the
    /// unit normal `n`): the sums over the cell-picture solid of `wall` over the sums
    /// behind a flat wall at distance `s`, moment by moment.
    pub fn ratios<F, G>(
        &self,
        wall: &F,
        distance: &G,
        x: &Vector<D>,
        s: f64,
        n: &Vector<D>,
    ) -> FlatWallValues
    where
        F: ImplicitField<D>,
        G: Fn(&Vector<D>) -> (f64, Vector<D>),
    {
        let solid = |y: &Vector<D>| self.cell_solid(wall, distance, y);
        let corner = self.sums(x, n, &solid);
        let flat = self.flat(s - 0.5 * self.l);
        corner.ratio(&flat)
    }

    /// Whether `y` belongs to the solid the particles see: behind the wall, within `l / 2`
    /// in front of it, or fluid space no particle cell reaches.
    fn cell_solid<F, G>(&self, wall: &F, distance: &G, y: &Vector<D>) -> bool
    where
        F: ImplicitField<D>,
        G: Fn(&Vector<D>) -> (f64, Vector<D>),
    {
        if wall.value(y) <= 0.0 {
            return true;
        }
        let (d, normal) = distance(y);
        let l = self.l;
        if d < 0.5 * l {
            return true;
        }
        if d >= l {
            return false;
        }
        // Reachable if a step of `l / 2` gets at least `l` from the wall: along the
        // normal, or, in a corner, the shortest step that clears every plane of the
        // corner within `1.5 l` (a step `t u` raises the distance to surface `k` by
        // `t u.n_k`), checked against the wall itself.
        let clear = |u: &Vector<D>| {
            let c = y + u * (0.5 * l);
            wall.value(&c) > 0.0 && distance(&c).0 >= l * (1.0 - 1e-9)
        };
        if clear(&normal) {
            return false;
        }
        let mut near = Surfaces::new();
        wall.corner_surfaces(y, 1.5 * l, &mut near);
        let mut need = [(0.0, Vector::<D>::zeros()); MAX_SURFACES];
        for (slot, &(d, n)) in need.iter_mut().zip(near.as_slice()) {
            *slot = ((l - d) / (0.5 * l), n);
        }
        let need = &need[..near.len()];
        !matches!(shortest_step(need), Some(u) if u.norm() <= 1.0 && clear(&u))
    }

    /// The sums at `x` in the frame of `n` over the region where `solid` holds.
    pub fn sums(
        &self,
        x: &Vector<D>,
        n: &Vector<D>,
        solid: &dyn Fn(&Vector<D>) -> bool,
    ) -> FlatWallValues {
        let re = self.re;
        let samples = (SAMPLES_PER_L * re / self.l).ceil() as usize;
        let dr = re / samples as f64;
        let mut out = FlatWallValues::default();
        for e in &self.directions {
            let at = |r: f64| solid(&(x + e * r));
            let mut start = if at(0.5 * dr) { Some(0.0) } else { None };
            let mut prev = (0.5 * dr, start.is_some());
            for k in 1..samples {
                let r = (k as f64 + 0.5) * dr;
                let inside = at(r);
                if inside != prev.1 {
                    let cross = bisect(&at, prev.0, r, prev.1);
                    match start.take() {
                        Some(a) => self.add_interval(&mut out, e.dot(n), a, cross),
                        None => start = Some(cross),
                    }
                }
                prev = (r, inside);
            }
            if let Some(a) = start {
                self.add_interval(&mut out, e.dot(n), a, re);
            }
        }
        out.scaled(self.solid_angle / self.l.powi(D as i32))
    }

    /// The same sums over the half-space behind a flat wall at distance `d` (positive:
    /// the wall is in front of the point), exact along each ray.
    pub fn flat(&self, d: f64) -> FlatWallValues {
        let mut out = FlatWallValues::default();
        for e in &self.directions {
            // With `n` the last axis, the ray enters the solid at `r c = -d`.
            let c = e[D - 1];
            if c < 0.0 {
                let a = (d / -c).max(0.0);
                if a < self.re {
                    self.add_interval(&mut out, c, a, self.re);
                }
            }
        }
        out.scaled(self.solid_angle / self.l.powi(D as i32))
    }

    /// Add the moments of the interval `[a, b]` of a ray whose direction makes cosine `c`
    /// with the normal: `e.n = r c`, the kernel `w = re / r - 1`, the measure `r^(D-1) dr`.
    fn add_interval(&self, out: &mut FlatWallValues, c: f64, a: f64, b: f64) {
        // The gradient's moment is `log`-singular at `r = 0`, reached only when the point
        // itself is solid; cut it at a small radius.
        let a = a.max(1e-3 * self.l);
        if b <= a {
            return;
        }
        let m = D as i32;
        let density = kernel_moment(self.re, m - 1, a, b);
        out.density += density;
        out.first_moment += c * kernel_moment(self.re, m, a, b);
        out.gradient += c * kernel_moment(self.re, m - 2, a, b);
        out.t_nn += c * c * density;
        out.t_tt += (1.0 - c * c) / (D - 1) as f64 * density;
    }
}

/// The shortest `u` with `u.n_k >= a_k` for every `(a_k, n_k)` of `need` (at most three):
/// over the sets of active constraints, `u = sum lambda_i n_i` with `lambda >= 0` solving
/// the Gram system, the shortest that satisfies all; `None` if none does.
fn shortest_step<const D: usize>(need: &[(f64, Vector<D>)]) -> Option<Vector<D>> {
    let k = need.len();
    let mut best: Option<Vector<D>> = None;
    for mask in 1u32..(1 << k) {
        let mut act = [0usize; MAX_SURFACES];
        let mut m = 0;
        for i in (0..k).filter(|i| mask & (1 << i) != 0) {
            act[m] = i;
            m += 1;
        }
        let act = &act[..m];
        // The Gram system of the active set, padded to 3 x 3 with the identity (the
        // padding's zeros leave the active block's elimination as it is).
        let mut g = nalgebra::Matrix3::<f64>::identity();
        let mut a = nalgebra::Vector3::<f64>::zeros();
        for (r, &i) in act.iter().enumerate() {
            a[r] = need[i].0;
            for (c, &j) in act.iter().enumerate() {
                g[(r, c)] = need[i].1.dot(&need[j].1);
            }
        }
        let Some(lambda) = g.lu().solve(&a) else {
            continue;
        };
        let lambda = &lambda.as_slice()[..m];
        if lambda.iter().any(|&v| v < 0.0 || !v.is_finite()) {
            continue;
        }
        let u = act
            .iter()
            .zip(lambda)
            .fold(Vector::<D>::zeros(), |u, (&i, &v)| u + need[i].1 * v);
        let feasible = need.iter().all(|(a, n)| u.dot(n) >= a - 1e-12);
        if feasible && best.is_none_or(|b| u.norm() < b.norm()) {
            best = Some(u);
        }
    }
    best
}

/// `int_a^b (re / r - 1) r^k dr`.
fn kernel_moment(re: f64, k: i32, a: f64, b: f64) -> f64 {
    let p = |r: f64, j: i32| {
        if j == 0 {
            r.ln()
        } else {
            r.powi(j) / j as f64
        }
    };
    re * (p(b, k) - p(a, k)) - (p(b, k + 1) - p(a, k + 1))
}

/// The crossing between `lo` (state `inside_lo`) and `hi` (the other state).
fn bisect(at: &dyn Fn(f64) -> bool, mut lo: f64, mut hi: f64, inside_lo: bool) -> f64 {
    for _ in 0..BISECTIONS {
        let mid = 0.5 * (lo + hi);
        if at(mid) == inside_lo {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

fn unit<const D: usize>(c: &[f64; 3]) -> Vector<D> {
    let mut v = Vector::<D>::zeros();
    for k in 0..D {
        v[k] = c[k];
    }
    v / v.norm()
}

/// `n` nearly uniform unit vectors in 3D (the Fibonacci sphere), equal weights.
fn fibonacci_sphere<const D: usize>(n: usize) -> Vec<Vector<D>> {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..n)
        .map(|k| {
            let z = 1.0 - (2.0 * k as f64 + 1.0) / n as f64;
            let r = (1.0 - z * z).sqrt();
            let t = golden * k as f64;
            unit::<D>(&[r * t.cos(), r * t.sin(), z])
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::boundary::FlatWallTable;

    /// The lattice table is the continuum of the cell picture (the solid reaching `l / 2`
    /// in front of the wall), not of the solid behind the wall: measured within 6-13% of
    /// the cell picture at `d = 1 .. 2.5 l`; the plain solid's is 45-77% below it.
    #[test]
    fn the_lattice_table_is_the_cell_pictures_continuum() {
        let (l, re) = (1.0, 3.1);
        let c = ContinuumSums::<2>::new(re, l);
        let table = FlatWallTable::new::<2>(l, re, 0.2 * l);
        for d in [1.0, 1.5, 2.0, 2.5] {
            let cell = c.flat(d - 0.5 * l).density;
            let plain = c.flat(d).density;
            let lattice = table.mean_density(d);
            assert!(
                (cell / lattice - 1.0).abs() < 0.15 && (plain / lattice - 1.0).abs() > 0.4,
                "d = {d}: cell picture {cell}, plain solid {plain}, lattice {lattice}"
            );
        }
    }

    /// The sampled sums over a half-space match the exact ones (the bisection finds the
    /// crossings), so a flat wall gets ratios of one.
    #[test]
    fn sampled_half_space_matches_the_exact_sums() {
        let (l, re) = (0.01, 0.031);
        for dim3 in [false, true] {
            let (got, want) = if dim3 {
                let c = ContinuumSums::<3>::new(re, l);
                let x = Vector::<3>::new(0.3, -0.2, 0.013);
                let n = Vector::<3>::new(0.0, 0.0, 1.0);
                let s = c.sums(&x, &n, &|y| y[2] < 0.5 * l);
                (s, c.flat(0.013 - 0.5 * l))
            } else {
                let c = ContinuumSums::<2>::new(re, l);
                let x = Vector::<2>::new(0.3, 0.013);
                let n = Vector::<2>::new(0.0, 1.0);
                let s = c.sums(&x, &n, &|y| y[1] < 0.5 * l);
                (s, c.flat(0.013 - 0.5 * l))
            };
            let r = got.ratio(&want);
            for (name, v) in [
                ("density", r.density),
                ("first", r.first_moment),
                ("gradient", r.gradient),
                ("t_nn", r.t_nn),
                ("t_tt", r.t_tt),
            ] {
                assert!((v - 1.0).abs() < 1e-3, "3D {dim3}: {name} ratio {v}");
            }
        }
    }
}
