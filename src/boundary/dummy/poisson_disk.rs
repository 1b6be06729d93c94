//! Poisson disk sampling of the wall surface and of the band behind it.
//!
//! R. Bridson, "Fast Poisson disk sampling in arbitrary dimensions", ACM SIGGRAPH 2007
//! sketches. The algorithm keeps an *active list*; for a random active sample it tries up
//! to `k` candidates in the annulus `[r, 2r]` around it, accepts the first one that is
//! farther than `r` from every sample (checked on a background grid of cell `r / sqrt(D)`,
//! so each cell holds at most one sample), and retires the active sample when all `k`
//! candidates fail.
//!
//! * [`sample_surface`]: candidates are drawn in the tangent plane of the active sample and
//!   projected onto `f = 0` with Newton steps ([`ImplicitField::project`]), the usual
//!   extension of Bridson's method to implicit surfaces. Because the wall may have several
//!   disconnected components, seeds come from a coarse lattice over the region: every lattice
//!   node within one lattice spacing of the surface (`|f| / |grad f| < spacing`) is projected
//!   and, if it lands in an uncovered spot, starts a new growth front.
//! * [`sample_volume`]: ordinary Bridson sampling of the band `{f < 0, d <= T}` behind the
//!   wall (`d = |f| / |grad f|`), treating given surface samples as fixed, already-accepted
//!   samples (they also act as the first active samples, so the band grows off the wall),
//!   followed by coarse-lattice seeds for any part of the band not reached from the surface.
//!
//! Both return samples no two of which are closer than `r`, inside `region`.

use rayon::prelude::*;

use super::grid::PointGrid;
use crate::geometry::{Aabb, ImplicitField, Vector};
use crate::rng::SplitMix64;

/// Newton projection tolerance relative to the sampling radius, and its iteration cap.
const PROJECT_TOL: f64 = 1e-9;
const PROJECT_ITER: usize = 40;

/// A standard normal variate (Box–Muller).
fn gaussian(rng: &mut SplitMix64) -> f64 {
    let u1 = 1.0 - rng.next_f64(); // (0, 1]
    let u2 = rng.next_f64();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// A uniformly distributed unit vector in `D` dimensions.
pub(crate) fn random_unit<const D: usize>(rng: &mut SplitMix64) -> Vector<D> {
    loop {
        let v = Vector::<D>::from_fn(|_, _| gaussian(rng));
        let n = v.norm();
        if n > 1e-12 {
            return v / n;
        }
    }
}

/// Radius in `[r, 2r]` distributed uniformly in the measure of an `m`-dimensional annulus.
fn annulus_radius(rng: &mut SplitMix64, r: f64, m: usize) -> f64 {
    let m = m.max(1) as i32;
    let lo = r.powi(m);
    let hi = (2.0 * r).powi(m);
    root(rng.uniform(lo, hi), m)
}

/// `x^(1/m)` by `sqrt` / `cbrt`, not `powf`: the compiler may rewrite `powf(x, 0.5)` as
/// `sqrt(x)` in one instantiation of a generic caller and not in another, and the two
/// can differ in the last bit, which made runs differ between front ends.
pub(crate) fn root(x: f64, m: i32) -> f64 {
    match m {
        1 => x,
        2 => x.sqrt(),
        3 => x.cbrt(),
        _ => x.powf(1.0 / m as f64),
    }
}

/// Nodes of a lattice of spacing `step` covering `region` (inclusive), in a fixed order.
pub(crate) fn lattice_nodes<const D: usize>(region: &Aabb<D>, step: f64) -> Vec<Vector<D>> {
    let ext = region.extent();
    let mut n = [1usize; D];
    for d in 0..D {
        n[d] = (ext[d] / step).floor() as usize + 1;
    }
    let total: usize = n.iter().product();
    (0..total)
        .map(|mut i| {
            let mut x = region.min;
            for d in 0..D {
                x[d] += (i % n[d]) as f64 * step;
                i /= n[d];
            }
            x
        })
        .collect()
}

/// Bridson sampling on the surface `f = 0` with disk radius `r` inside `region`.
///
/// `k` is the number of candidates per active sample (Bridson uses 30), `seed_spacing` the
/// spacing of the seeding lattice (e.g. `2r`; components smaller than about this may be
/// missed).
pub fn sample_surface<const D: usize, F: ImplicitField<D>>(
    wall: &F,
    region: &Aabb<D>,
    r: f64,
    k: usize,
    seed_spacing: f64,
    rng: &mut SplitMix64,
) -> Vec<Vector<D>> {
    assert!(r > 0.0, "sampling radius must be positive");
    let tol = PROJECT_TOL * r;
    let mut grid = PointGrid::<D>::new(r / (D as f64).sqrt(), &region.min, &region.max);
    let mut samples: Vec<Vector<D>> = Vec::new();
    let mut active: Vec<usize> = Vec::new();

    // Seeds: lattice nodes near the surface, projected (evaluated in parallel, used in order).
    let seeds: Vec<Vector<D>> = lattice_nodes(region, seed_spacing)
        .into_par_iter()
        .filter_map(|x| {
            let (d, _) = wall.distance_normal(&x);
            if d < seed_spacing {
                wall.project(&x, tol, PROJECT_ITER)
            } else {
                None
            }
        })
        .collect();

    let accept = |q: &Vector<D>, grid: &PointGrid<D>, samples: &[Vector<D>]| {
        region.contains(q) && !grid.any_within(samples, q, r)
    };

    for seed in seeds {
        if !accept(&seed, &grid, &samples) {
            continue;
        }
        grid.insert(samples.len(), &seed);
        active.push(samples.len());
        samples.push(seed);
        while !active.is_empty() {
            let a = rng.index(active.len());
            let p = samples[active[a]];
            let (_, normal) = wall.distance_normal(&p);
            let mut placed = false;
            for _ in 0..k {
                // Random tangent direction at p, radius in the (D-1)-dimensional annulus.
                let mut t = random_unit::<D>(rng);
                t -= normal * normal.dot(&t);
                let tn = t.norm();
                if tn < 1e-6 {
                    continue;
                }
                let rho = annulus_radius(rng, r, D - 1);
                let c = p + t * (rho / tn);
                let Some(q) = wall.project(&c, tol, PROJECT_ITER) else {
                    continue;
                };
                if accept(&q, &grid, &samples) {
                    grid.insert(samples.len(), &q);
                    active.push(samples.len());
                    samples.push(q);
                    placed = true;
                    break;
                }
            }
            if !placed {
                active.swap_remove(a);
            }
        }
    }
    samples
}

/// Whether `x` is in the dummy band: inside `region`, behind the wall (`f < 0`) and at
/// first-order distance `d = |f| / |grad f| <= thickness`.
pub(crate) fn in_band<const D: usize, F: ImplicitField<D>>(
    wall: &F,
    region: &Aabb<D>,
    thickness: f64,
    x: &Vector<D>,
) -> bool {
    if !region.contains(x) {
        return false;
    }
    let (f, g) = wall.eval(x);
    if f >= 0.0 {
        return false;
    }
    let gn = g.norm();
    gn > 0.0 && gn.is_finite() && -f / gn <= thickness
}

/// Bridson sampling of the band `{f < 0, d <= thickness}` inside `region` with disk radius
/// `r`, keeping at least `r` away from the fixed points `fixed` (the surface samples).
/// Returns the new volume samples only.
#[allow(clippy::too_many_arguments)]
pub fn sample_volume<const D: usize, F: ImplicitField<D>>(
    wall: &F,
    region: &Aabb<D>,
    r: f64,
    thickness: f64,
    fixed: &[Vector<D>],
    k: usize,
    seed_spacing: f64,
    rng: &mut SplitMix64,
) -> Vec<Vector<D>> {
    assert!(r > 0.0, "sampling radius must be positive");
    let mut grid = PointGrid::<D>::new(r / (D as f64).sqrt(), &region.min, &region.max);
    let mut samples: Vec<Vector<D>> = fixed.to_vec();
    for (i, p) in samples.iter().enumerate() {
        grid.insert(i, p);
    }
    let mut active: Vec<usize> = (0..samples.len()).collect();

    let seeds: Vec<Vector<D>> = lattice_nodes(region, seed_spacing.min(0.5 * thickness).max(r))
        .into_par_iter()
        .filter(|x| in_band(wall, region, thickness, x))
        .collect();
    let mut seeds = seeds.into_iter();

    loop {
        while !active.is_empty() {
            let a = rng.index(active.len());
            let p = samples[active[a]];
            let mut placed = false;
            for _ in 0..k {
                let u = random_unit::<D>(rng);
                let q = p + u * annulus_radius(rng, r, D);
                if in_band(wall, region, thickness, &q) && !grid.any_within(&samples, &q, r) {
                    grid.insert(samples.len(), &q);
                    active.push(samples.len());
                    samples.push(q);
                    placed = true;
                    break;
                }
            }
            if !placed {
                active.swap_remove(a);
            }
        }
        // Next seed from the lattice that is still uncovered, if any.
        let next = seeds.by_ref().find(|s| !grid.any_within(&samples, s, r));
        match next {
            Some(s) => {
                grid.insert(samples.len(), &s);
                active.push(samples.len());
                samples.push(s);
            }
            None => break,
        }
    }
    samples.split_off(fixed.len())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn min_pair_distance<const D: usize>(pts: &[Vector<D>]) -> f64 {
        let mut m = f64::INFINITY;
        for i in 0..pts.len() {
            for j in i + 1..pts.len() {
                m = m.min((pts[i] - pts[j]).norm());
            }
        }
        m
    }

    fn circle(r0: f64) -> impl Fn(&Vector<2>) -> (f64, Vector<2>) + Sync {
        move |x: &Vector<2>| {
            let r = x.norm().max(1e-300);
            (r0 - r, -x / r)
        }
    }

    #[test]
    fn surface_samples_on_surface_and_disjoint_2d() {
        let wall = circle(0.4);
        let region = Aabb::new(Vector::<2>::repeat(-0.45), Vector::<2>::repeat(0.45));
        let r = 0.006;
        let mut rng = SplitMix64::new(1);
        let s = sample_surface(&wall, &region, r, 30, 2.0 * r, &mut rng);
        assert!(s.len() > 200, "{}", s.len());
        for p in &s {
            assert!(wall.value(p).abs() < 1e-8);
        }
        assert!(min_pair_distance(&s) >= r * (1.0 - 1e-12));
    }

    #[test]
    fn disconnected_components_are_all_seeded() {
        // Two separate circles: both must be covered.
        let wall = |x: &Vector<2>| {
            let c1 = Vector::<2>::new(-0.3, 0.0);
            let c2 = Vector::<2>::new(0.3, 0.0);
            let (a, b) = ((x - c1).norm(), (x - c2).norm());
            if a < b {
                (a - 0.1, (x - c1) / a.max(1e-300))
            } else {
                (b - 0.1, (x - c2) / b.max(1e-300))
            }
        };
        let region = Aabb::new(Vector::<2>::new(-0.5, -0.2), Vector::<2>::new(0.5, 0.2));
        let mut rng = SplitMix64::new(3);
        let s = sample_surface(&wall, &region, 0.01, 30, 0.02, &mut rng);
        let left = s.iter().filter(|p| p.x < 0.0).count();
        let right = s.len() - left;
        assert!(left > 40 && right > 40, "{left} {right}");
    }

    #[test]
    fn volume_samples_in_band_and_disjoint_3d() {
        let r0 = 0.2;
        let wall = |x: &Vector<3>| {
            let r = x.norm().max(1e-300);
            (r0 - r, -x / r)
        };
        let t = 0.05;
        let region = Aabb::new(Vector::<3>::repeat(-0.26), Vector::<3>::repeat(0.26));
        let mut rng = SplitMix64::new(5);
        let rs = 0.015;
        let surf = sample_surface(&wall, &region, rs, 30, 2.0 * rs, &mut rng);
        let vol = sample_volume(&wall, &region, rs, t, &surf, 30, 2.0 * rs, &mut rng);
        assert!(vol.len() > 1000);
        let mut all = surf.clone();
        all.extend_from_slice(&vol);
        let grid = PointGrid::from_points(rs, &all);
        for (i, p) in all.iter().enumerate() {
            grid.for_each_within(&all, p, rs * (1.0 - 1e-12), |j, _| assert_eq!(i, j));
        }
        for p in &vol {
            let (f, _) = wall.eval(p);
            assert!(f < 0.0 && -f <= t + 1e-12);
        }
    }
}
