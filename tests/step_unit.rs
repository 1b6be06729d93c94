//! Fast unit tests of the MPS step on small lattices (a few hundred to a few thousand
//! particles, at most one step each), through the public API: a small inline case parsed
//! by `Scene::parse` and built by `Scene::build`, in a circular wall of radius 100 m around
//! a fluid box of a few tenths of a metre, so every wall term vanishes.
//!
//! * `n = n0` on a full lattice (2D and 3D);
//! * a uniform pressure has zero gradient, a linear one the exact gradient;
//! * the PPE matrix is symmetric positive definite with SPEC's row sums;
//! * particles at rest without gravity stay at rest.

use imps::geometry::Vector;
use imps::kernel::{for_each_lattice_offset, weight};
use imps::mps::{Particles, Simulation};
use imps::rng::SplitMix64;
use imps::scene::{Scene, Setup};
use std::collections::{HashMap, HashSet};

const L: f64 = 0.01;

/// A `D`-dimensional case: a box of half side `half` filled with a lattice of spacing
/// `L`, no gravity, the flat wall model in a circle (sphere) of radius 100 m.
fn case(dim: usize, half: f64, effects: &str, numerics: &str) -> String {
    let v = |x: f64| vec![format!("{x:?}"); dim].join(", ");
    format!(
        r#"
dimension = {dim}
effects = [{effects}]

[physics]
density = 1000.0
viscosity = 1e-6

[fluid]
regions = [{{ type = "box", center = [{zero}], half_extents = [{half}] }}]

[numerics]
spacing = {L:?}
re = 3.1
dt = 0.001
steps = 1
sound_speed = 20.0
{numerics}

[wall]
model = "flat"

[wall.shape]
type = "sphere"
center = [{zero}]
radius = 100.0
"#,
        zero = v(0.0),
        half = v(half),
    )
}

fn setup<const D: usize>(text: &str) -> Setup<D> {
    let scene = Scene::parse(text, "step_unit", "step_unit", &[]).unwrap();
    scene.build::<D>().unwrap()
}

fn simulation<const D: usize>(
    setup: Setup<D>,
    particles: Particles<D>,
) -> Simulation<D, imps::geometry::Wall<D>> {
    Simulation::new(setup.settings, setup.wall, None, particles)
}

/// Lattice index of a point `(k + 1/2) l`.
fn key<const D: usize>(x: &Vector<D>) -> [i64; D] {
    std::array::from_fn(|c| (x[c] / L - 0.5).round() as i64)
}

/// Particles of a lattice whose every lattice neighbour within `re` is present.
fn interior<const D: usize>(pos: &[Vector<D>], re: f64) -> Vec<bool> {
    let keys: HashSet<[i64; D]> = pos.iter().map(key).collect();
    let mut offsets = Vec::new();
    for_each_lattice_offset::<D>(L, re, |e| {
        offsets.push(std::array::from_fn::<i64, D, _>(|c| {
            (e[c] / L).round() as i64
        }))
    });
    pos.iter()
        .map(|x| {
            let k = key(x);
            offsets
                .iter()
                .all(|o| keys.contains(&std::array::from_fn::<i64, D, _>(|c| k[c] + o[c])))
        })
        .collect()
}

/// `sum_j w(|x_j - x_i|)` over all other particles (brute force).
fn brute_density<const D: usize>(pos: &[Vector<D>], i: usize, re: f64) -> f64 {
    pos.iter()
        .enumerate()
        .filter(|&(j, _)| j != i)
        .map(|(_, xj)| weight((xj - pos[i]).norm(), re))
        .sum()
}

fn full_lattice_has_n0<const D: usize>(half: f64) {
    let s = setup::<D>(&case(D, half, r#""compressibility""#, ""));
    let pos = s.particles.position.clone();
    let sim = simulation(s, Particles::at_rest(pos.clone()));
    let (n0, re) = (sim.constants().n0, sim.settings().re);
    let inside = interior(&pos, re);
    let count = inside.iter().filter(|&&b| b).count();
    assert!(count >= 16, "{D}D: only {count} interior particles");
    assert!(
        sim.wall_samples().iter().all(|w| !w.near()),
        "{D}D: the wall reaches a particle"
    );
    let mut w_min = f64::INFINITY;
    for_each_lattice_offset::<D>(L, re, |e| w_min = w_min.min(weight(e.norm(), re)));
    let nd = &sim.particles().number_density;
    for i in 0..pos.len() {
        let brute = brute_density(&pos, i, re);
        // Every particle: the neighbour list's sum is the brute-force sum (none missed).
        assert!(
            (nd[i] - brute).abs() <= 1e-12 * n0,
            "{D}D: particle {i}: n = {} but the sum over all particles is {brute}",
            nd[i]
        );
        if inside[i] {
            assert!(
                (nd[i] - n0).abs() <= 1e-12 * n0,
                "{D}D: interior particle {i} at {:?}: n = {} != n0 = {n0}",
                pos[i].as_slice(),
                nd[i]
            );
            assert!(
                !sim.particles().surface[i],
                "{D}D: interior particle {i} is surface"
            );
        } else {
            // A missing lattice neighbour lowers the density by at least the smallest
            // lattice weight (no wall share makes it up).
            assert!(
                nd[i] < n0 - 0.5 * w_min,
                "{D}D: edge particle {i}: n = {} (n0 = {n0})",
                nd[i]
            );
        }
    }
    eprintln!("{D}D: {} particles, {count} interior, n0 = {n0}", pos.len());
}

/// Property: an interior particle of a full lattice (every lattice neighbour within `re`
/// present, the wall out of reach) has `n_i = n0`, the constant the PPE source uses, to
/// 1e-12 relative; every particle's `n_i` is the brute-force `sum_j w_ij` (the neighbour
/// list misses nobody); a particle missing a neighbour has `n_i < n0`. Fails on an `n0`
/// that does not match the density sum (e.g. `r < re` against `r <= re`, or the wall share
/// added far from the wall) or a neighbour search that drops pairs.
#[test]
fn full_lattice_number_density_is_n0_2d() {
    full_lattice_has_n0::<2>(0.1);
}

#[test]
fn full_lattice_number_density_is_n0_3d() {
    full_lattice_has_n0::<3>(0.05);
}

fn pressure_gradient_checks<const D: usize>(half: f64) {
    let s = setup::<D>(&case(D, half, r#""compressibility""#, ""));
    let pos = s.particles.position.clone();
    let sim = simulation(s, Particles::at_rest(pos.clone()));
    let (rho, re) = (sim.settings().density, sim.settings().re);
    let inside = interior(&pos, re);
    // Uniform pressure: `p_j - phat_i = 0` for every pair, so exactly zero everywhere
    // (surface particles included: no wall term reaches them).
    let uniform = sim.pressure_acceleration(&vec![1234.5; pos.len()]);
    for (i, a) in uniform.iter().enumerate() {
        assert!(
            a.norm() == 0.0,
            "{D}D: uniform pressure gives acceleration {:?} at particle {i}",
            a.as_slice()
        );
    }
    // Linear pressure `p = p0 + c . x`: on a full lattice `sum_j r r^T w / r^2 = (n0/D) I`
    // and `sum_j r w / r^2 = 0`, so `<grad p>_i = c` exactly and `a_i = -c / rho`.
    let c = Vector::<D>::from_fn(|k, _| [3000.0, -2000.0, 1500.0][k]);
    let p0 = 5.0e4;
    let linear: Vec<f64> = pos.iter().map(|x| p0 + c.dot(x)).collect();
    let acc = sim.pressure_acceleration(&linear);
    let want = -c / rho;
    let mut checked = 0;
    for i in (0..pos.len()).filter(|&i| inside[i]) {
        let err = (acc[i] - want).norm();
        assert!(
            err <= 1e-9 * want.norm(),
            "{D}D: linear pressure at interior particle {i}: a = {:?}, want -grad p / rho = {:?}",
            acc[i].as_slice(),
            want.as_slice()
        );
        checked += 1;
    }
    assert!(checked >= 16);
}

/// Property: a uniform pressure exerts no force (`-<grad p>/rho = 0` for every particle,
/// exactly), and a linear pressure `p0 + c . x` gives interior particles exactly
/// `a = -c / rho`. Fails on a wrong sign, a missing `D / n0` factor, `r` instead of `r^2`
/// in the denominator, or a gradient not taken relative to a common reference pressure.
#[test]
fn uniform_pressure_gives_zero_gradient_linear_the_exact_one_2d() {
    pressure_gradient_checks::<2>(0.1);
}

#[test]
fn uniform_pressure_gives_zero_gradient_linear_the_exact_one_3d() {
    pressure_gradient_checks::<3>(0.05);
}

/// Dense Cholesky `A = L L^T` of a row-major `n x n` matrix: `Err(k)` at a pivot `<= 0`.
fn dense_cholesky(mut a: Vec<f64>, n: usize) -> Result<(), usize> {
    for k in 0..n {
        let d = a[k * n + k];
        if d.is_nan() || d <= 0.0 {
            return Err(k);
        }
        let d = d.sqrt();
        for i in k..n {
            a[i * n + k] /= d;
        }
        for j in k + 1..n {
            let ljk = a[j * n + k];
            for i in j..n {
                a[i * n + j] -= a[i * n + k] * ljk;
            }
        }
    }
    Ok(())
}

fn ppe_matrix_checks(compressibility: bool) {
    let effects = if compressibility {
        r#""collision", "compressibility""#
    } else {
        r#""collision""#
    };
    let s = setup::<2>(&case(2, 0.1, effects, ""));
    // A jittered lattice, so that no row sum holds by the lattice's symmetry alone.
    let mut rng = SplitMix64::new(7);
    let pos: Vec<Vector<2>> = s
        .particles
        .position
        .iter()
        .map(|x| x + Vector::<2>::from_fn(|_, _| rng.uniform(-0.05, 0.05) * L))
        .collect();
    let mut sim = simulation(s, Particles::at_rest(pos.clone()));
    let stats = sim.step().unwrap();
    let st = sim.settings();
    let (re, dt, cs) = (st.re, st.dt, st.sound_speed);
    let k = sim.constants();
    let a = 2.0 * 2.0 / (k.lambda * k.n0);
    let comp = if compressibility {
        1.0 / (dt * cs).powi(2)
    } else {
        0.0
    };
    // At rest without gravity the predictor and the collision model leave `x* = x`, so
    // the weights of the matrix are those of `pos`.
    let surface = sim.particles().surface.clone();
    let particle_of_row: Vec<usize> = (0..pos.len()).filter(|&i| !surface[i]).collect();
    let mut row_of = vec![usize::MAX; pos.len()];
    for (r, &i) in particle_of_row.iter().enumerate() {
        row_of[i] = r;
    }
    let m = sim.ppe_matrix();
    let n = m.n;
    assert_eq!(
        n,
        particle_of_row.len(),
        "one row per particle not on the surface"
    );
    assert_eq!(stats.ppe_unknowns, n);
    assert!(stats.ppe_converged, "the PPE solve did not converge");
    assert!(n > 100 && n < pos.len(), "{n} unknowns of {}", pos.len());
    let mut entries = HashMap::new();
    for r in 0..n {
        for e in m.row_ptr[r]..m.row_ptr[r + 1] {
            assert!(entries.insert((r, m.col[e]), m.val[e]).is_none());
        }
    }
    // Symmetric, bit for bit (`w_ij` and `w_ji` are computed from `x_j - x_i` and its
    // negation); off-diagonal `-a w_ij < 0` for the unknown neighbours within `re`.
    for (&(r, c), &v) in &entries {
        assert_eq!(
            entries.get(&(c, r)).map(|v| v.to_bits()),
            Some(v.to_bits()),
            "a[{r}][{c}] = {v} but a[{c}][{r}] = {:?}",
            entries.get(&(c, r))
        );
        if r != c {
            let w = weight(
                (pos[particle_of_row[c]] - pos[particle_of_row[r]]).norm(),
                re,
            );
            assert!(
                v < 0.0 && (v + a * w).abs() <= 1e-12 * a * w,
                "a[{r}][{c}] = {v}, want -a w = {}",
                -a * w
            );
        }
    }
    let (mut interior_rows, mut boundary_rows) = (0, 0);
    for r in 0..n {
        let i = particle_of_row[r];
        let diag = entries[&(r, r)];
        assert!(diag > 0.0, "row {r}: diagonal {diag}");
        let row_sum: f64 = (m.row_ptr[r]..m.row_ptr[r + 1]).map(|e| m.val[e]).sum();
        // SPEC: row i sums to comp + a * (sum of w_ij over its free-surface neighbours).
        let mut dirichlet = 0.0;
        let mut unknown_neighbours = 0;
        for j in 0..pos.len() {
            let w = if j == i {
                0.0
            } else {
                weight((pos[j] - pos[i]).norm(), re)
            };
            if w > 0.0 {
                if surface[j] {
                    dirichlet += w;
                } else {
                    unknown_neighbours += 1;
                }
            }
        }
        assert_eq!(
            m.row_ptr[r + 1] - m.row_ptr[r],
            unknown_neighbours + 1,
            "row {r}: the unknown neighbours within re and the diagonal"
        );
        let want = comp + a * dirichlet;
        assert!(
            (row_sum - want).abs() <= 1e-12 * diag,
            "row {r} (particle {i}): sum {row_sum}, want comp + a sum_surface w = {want} (diagonal {diag})"
        );
        if dirichlet == 0.0 {
            interior_rows += 1;
        } else {
            boundary_rows += 1;
        }
    }
    assert!(interior_rows > 0 && boundary_rows > 0);
    // Positive definite: `x^T A x > 0` for random `x`, and a dense Cholesky succeeds.
    let dense = m.to_dense();
    for _ in 0..5 {
        let x: Vec<f64> = (0..n).map(|_| rng.uniform(-1.0, 1.0)).collect();
        let mut ax = vec![0.0; n];
        m.mul_vec(&x, &mut ax);
        let q: f64 = x.iter().zip(&ax).map(|(x, y)| x * y).sum();
        assert!(q > 0.0, "x^T A x = {q}");
    }
    if let Err(k) = dense_cholesky(dense, n) {
        panic!("Cholesky of the {n} x {n} PPE matrix fails at pivot {k}");
    }
    eprintln!(
        "compressibility {compressibility}: {n} unknowns of {}, {interior_rows} interior rows, {boundary_rows} with surface neighbours",
        pos.len()
    );
}

/// Property (SPEC, PPE): after one step on a jittered 2D lattice the matrix has one row
/// per non-surface particle, is symmetric bit for bit with off-diagonals `-a w_ij`
/// (`a = 2D / (lambda n0)`), a positive diagonal, the row sums
/// `comp + a sum_{j surface} w_ij` (`comp = 1 / (dt c_s)^2` with compressibility, else 0;
/// an interior row sums to `comp`), and is positive definite (dense Cholesky). Fails on a
/// diagonal that drops the surface neighbours, a wrong sign or factor of `comp`, or
/// non-symmetric assembly.
#[test]
fn ppe_matrix_is_spd_with_the_spec_row_sums() {
    ppe_matrix_checks(true);
}

#[test]
fn ppe_matrix_is_spd_with_the_spec_row_sums_incompressible() {
    ppe_matrix_checks(false);
}

fn stays_at_rest<const D: usize>(half: f64) {
    // `beta` just below 1: the free surface is exactly the particles missing a lattice
    // neighbour (the smallest weight, at r = 3 l, is 3% of n0), so every unknown has
    // `n* = n0` and the PPE source vanishes.
    let text = case(
        D,
        half,
        r#""viscosity", "collision", "compressibility""#,
        "surface_threshold = 0.9999",
    );
    let s = setup::<D>(&text);
    let pos = s.particles.position.clone();
    let mut sim = simulation(s, Particles::at_rest(pos.clone()));
    let stats = sim.step().unwrap();
    assert!(stats.ppe_unknowns > 0);
    let p = sim.particles();
    for (i, x0) in pos.iter().enumerate() {
        let (v, dx) = (p.velocity[i].norm(), (p.position[i] - x0).norm());
        assert!(
            v <= 1e-12 && dx <= 1e-12 * L,
            "{D}D: particle {i} moved: |v| = {v:e}, |dx| = {dx:e}, p = {}",
            p.pressure[i]
        );
        assert!(
            p.pressure[i].abs() <= 1e-6,
            "{D}D: p[{i}] = {}",
            p.pressure[i]
        );
    }
}

/// Property: without gravity, particles at rest on a lattice stay at rest through a step
/// with viscosity, collision and compressibility on: velocities stay 0 and positions
/// unchanged (to 1e-12), the pressure stays uniform (0). Fails on a force at rest: a PPE
/// source that does not vanish at `n* = n0`, gravity leaking in when off, a collision or
/// viscosity term acting between particles at rest, or a wall term out of the wall's reach.
#[test]
fn particles_at_rest_without_gravity_stay_at_rest_2d() {
    stays_at_rest::<2>(0.1);
}

#[test]
fn particles_at_rest_without_gravity_stay_at_rest_3d() {
    stays_at_rest::<3>(0.05);
}
