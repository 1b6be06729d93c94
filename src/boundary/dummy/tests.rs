//! Tests of the public placement API (2D circle of the paper, 3D sphere, flat walls).

use super::*;
use std::time::Instant;

const RE: f64 = 3.1;

fn circle(r0: f64) -> impl Fn(&Vector<2>) -> (f64, Vector<2>) + Sync {
    // Fluid inside the circle: f = (r0^2 - |x|^2) / (2 r0), f > 0 inside.
    move |x: &Vector<2>| ((r0 * r0 - x.norm_squared()) / (2.0 * r0), -x / r0)
}

fn sphere(r0: f64) -> impl Fn(&Vector<3>) -> (f64, Vector<3>) + Sync {
    // Signed distance, fluid inside.
    move |x: &Vector<3>| {
        let r = x.norm().max(1e-300);
        (r0 - r, -x / r)
    }
}

fn print_stats(name: &str, s: &SpacingStats) {
    eprintln!(
        "{name:>16}: n={:6} mean={:.4} std={:.4} cv={:.4} min={:.4} close={:.4}",
        s.count, s.mean, s.std, s.cv, s.min, s.close_fraction
    );
}

fn check_band<const D: usize, F: ImplicitField<D>>(
    wall: &F,
    region: &Aabb<D>,
    t: f64,
    l: f64,
    st: &DummyStages<D>,
) {
    for p in st.surface_raw.iter().chain(&st.surface_relaxed) {
        assert!(wall.distance_normal(p).0 < 1e-8 * l, "off surface: {p:?}");
        assert!(region.contains(p));
    }
    for p in st.volume_raw.iter().chain(&st.volume_relaxed) {
        let (f, _) = wall.eval(p);
        let (d, _) = wall.distance_normal(p);
        assert!(f < 0.0, "volume sample in the fluid: {p:?}");
        assert!(d <= t * (1.0 + 1e-9), "volume sample past the band: d={d}");
        assert!(region.contains(p));
    }
}

/// The paper's test: circle wall x^2 + y^2 = 0.4^2, fluid inside, l = 0.01,
/// r_e = 3.1 l, T = 1.5 r_e.
///
/// Measured (default settings and seed, 100 + 100 relaxation iterations; `cargo test
/// --release --lib boundary::dummy -- --nocapture`, 54 ms in release), nearest-neighbour
/// distances in units of l = 0.01:
/// ```text
///                    n     mean    cv      min    frac < 0.8 l
///  surface raw      251   0.86    0.165   0.66   0.36
///  surface relaxed  251   1.00    0.039   0.93   0
///  volume raw      1178   0.86    0.114   0.74   0.33
///  volume relaxed  1178   0.98    0.038   0.87   0
///  all relaxed     1429   0.98    0.039   0.87   0
/// ```
/// 251 = round(2 pi 0.4 / l); 1178 = round(V / l^2) for the band l/2 <= d <= T of this
/// field's first-order distance. "Raw" is Poisson disk + elimination to the lattice count.
#[test]
fn circle_2d_paper_case() {
    let l = 0.01;
    let t = 1.5 * RE * l;
    let wall = circle(0.4);
    let region = Aabb::new(Vector::<2>::repeat(-0.4), Vector::<2>::repeat(0.4)).inflated(t);
    let settings = DummySettings::new(l, t);
    let t0 = Instant::now();
    let st = place_dummies_staged(&wall, &region, &settings);
    eprintln!("circle 2D staged placement: {:?}", t0.elapsed());
    check_band(&wall, &region, t, l, &st);

    let circumference = std::f64::consts::TAU * 0.4;
    assert_eq!(st.surface_raw.len(), (circumference / l).round() as usize);
    // First-order distance of this field: d = (rho^2 - R^2) / (2 rho) => rho = d + sqrt(d^2 + R^2).
    let rho = |d: f64| d + (d * d + 0.16f64).sqrt();
    let annulus = std::f64::consts::PI * (rho(t).powi(2) - rho(0.5 * l).powi(2));
    let nv = st.volume_relaxed.len() as f64;
    assert!(
        (nv * l * l / annulus - 1.0).abs() < 0.01,
        "{nv} vs {}",
        annulus / (l * l)
    );

    let sr = spacing_stats(&st.surface_raw, l);
    let ss = spacing_stats(&st.surface_relaxed, l);
    let vr = spacing_stats(&st.volume_raw, l);
    let vs = spacing_stats(&st.volume_relaxed, l);
    let mut all_raw = st.surface_raw.clone();
    all_raw.extend_from_slice(&st.volume_raw);
    let mut all_rel = st.surface_relaxed.clone();
    all_rel.extend_from_slice(&st.volume_relaxed);
    let ar = spacing_stats(&all_raw, l);
    let ae = spacing_stats(&all_rel, l);
    for (n, s) in [
        ("surface raw", &sr),
        ("surface relaxed", &ss),
        ("volume raw", &vr),
        ("volume relaxed", &vs),
        ("all raw", &ar),
        ("all relaxed", &ae),
    ] {
        print_stats(n, s);
    }
    assert!(ss.cv <= sr.cv);
    assert!(vs.cv < vr.cv);
    assert!(ae.cv < ar.cv);
    assert!((ss.mean / l - 1.0).abs() < 0.02);
    assert!((vs.mean / l - 1.0).abs() < 0.1, "{}", vs.mean / l);
    assert!(vs.close_fraction < 0.05);
}

/// Sphere r = 0.2 with l = 0.02, fluid inside, T = 1.5 * 3.1 l.
///
/// Measured (defaults; about 2 s in release on 2 shared cores), distances in units of
/// l = 0.02:
/// ```text
///                    n     mean    cv      min    frac < 0.8 l
///  surface raw     1259   0.81    0.095   0.69   0.53
///  surface relaxed 1259   0.99    0.039   0.88   0
///  volume raw      8322   0.86    0.073   0.77   0.14
///  volume relaxed  8322   0.995   0.037   0.86   0
/// ```
#[test]
fn sphere_3d() {
    let l = 0.02;
    let t = 1.5 * RE * l;
    let wall = sphere(0.2);
    let region = Aabb::new(Vector::<3>::repeat(-0.2), Vector::<3>::repeat(0.2)).inflated(t);
    let settings = DummySettings::new(l, t);
    let t0 = Instant::now();
    let st = place_dummies_staged(&wall, &region, &settings);
    eprintln!("sphere 3D staged placement: {:?}", t0.elapsed());
    check_band(&wall, &region, t, l, &st);

    let area = 4.0 * std::f64::consts::PI * 0.04;
    let ns = st.surface_relaxed.len() as f64;
    assert!(
        (ns * l * l / area - 1.0).abs() < 0.01,
        "{ns} vs {}",
        area / (l * l)
    );
    let shell = 4.0 / 3.0 * std::f64::consts::PI * ((0.2 + t).powi(3) - (0.2 + 0.5 * l).powi(3));
    let nv = st.volume_relaxed.len() as f64;
    assert!(
        (nv * l.powi(3) / shell - 1.0).abs() < 0.01,
        "{nv} vs {}",
        shell / l.powi(3)
    );

    let sr = spacing_stats(&st.surface_raw, l);
    let ss = spacing_stats(&st.surface_relaxed, l);
    let vr = spacing_stats(&st.volume_raw, l);
    let vs = spacing_stats(&st.volume_relaxed, l);
    for (n, s) in [
        ("surface raw", &sr),
        ("surface relaxed", &ss),
        ("volume raw", &vr),
        ("volume relaxed", &vs),
    ] {
        print_stats(n, s);
    }
    assert!(ss.cv < sr.cv);
    assert!(vs.cv < vr.cv);
    assert!(vs.close_fraction < 0.1);
}

/// MPS weight `r_e / r - 1` summed over `pts` at `x`.
fn number_density<const D: usize>(pts: &[Vector<D>], x: &Vector<D>, re: f64) -> f64 {
    pts.iter()
        .map(|p| {
            let r = (p - x).norm();
            if r < re && r > 0.0 {
                re / r - 1.0
            } else {
                0.0
            }
        })
        .sum()
}

/// Flat floor `f = y` (2D): per unit length, relaxed Poisson dummies vs the lattice.
///
/// The lattice (layers y = 0, -l, ..., -4l for T = 4.65 l) has 5 dummies per l; the
/// Poisson arrangement has `1 + (T - l/2)/l = 5.15`. Measured in the window x in [0.2, 0.8]:
/// 5.117 per l (lattice 5.000, +2.3%), 3.067 per l within d < 2.5 l (lattice 3.000); wall
/// number density (MPS weight, r_e = 3.1 l) averaged over fluid points at height y,
/// Poisson / lattice: 1.024 at y = l/2, 1.014 at y = l, 1.029 at y = 2 l.
/// 3D (next test): 5.060 per l^2 (lattice 5), density ratio 1.002, 0.997, 1.005.
#[test]
fn flat_wall_2d_matches_lattice() {
    let l = 0.01;
    let t = 1.5 * RE * l;
    let re = RE * l;
    let wall = |x: &Vector<2>| (x.y, Vector::<2>::new(0.0, 1.0));
    let fluid = Aabb::new(Vector::<2>::new(0.0, 0.0), Vector::<2>::new(1.0, 0.3));
    let region = fluid.inflated(t);
    let settings = DummySettings::new(l, t);
    let pds = place_dummies(&wall, &region, &settings, Arrangement::PoissonRelaxed);
    let lat = place_dummies(&wall, &region, &settings, Arrangement::UniformGrid);
    let window = |p: &&Vector<2>| p.x >= 0.2 && p.x < 0.8;
    let per_l = |d: &DummyParticles<2>| d.all().filter(window).count() as f64 / (0.6 / l);
    let (cp, cl) = (per_l(&pds), per_l(&lat));
    eprintln!("flat 2D: dummies per l: poisson {cp:.3}, lattice {cl:.3}");
    assert!((cl - 5.0).abs() < 1e-9);
    assert!((cp / cl - 1.0).abs() < 0.05, "{cp} vs {cl}");
    // Near the wall (d < 2.5 l, the layers a fluid particle at y >= l/2 reaches): 3 layers.
    let near = |d: &DummyParticles<2>| {
        d.all().filter(window).filter(|p| p.y > -2.5 * l).count() as f64 / (0.6 / l)
    };
    let (np, nl) = (near(&pds), near(&lat));
    eprintln!("flat 2D: dummies per l with d < 2.5 l: poisson {np:.3}, lattice {nl:.3}");
    assert!((np / nl - 1.0).abs() < 0.05, "{np} vs {nl}");

    let all_p: Vec<_> = pds.all().copied().collect();
    let all_l: Vec<_> = lat.all().copied().collect();
    for h in [0.5, 1.0, 2.0] {
        let xs: Vec<Vector<2>> = (0..60)
            .map(|i| Vector::<2>::new(0.2 + (i as f64 + 0.37) * 0.01, h * l))
            .collect();
        let avg = |pts: &[Vector<2>]| {
            xs.iter().map(|x| number_density(pts, x, re)).sum::<f64>() / xs.len() as f64
        };
        let (a, b) = (avg(&all_p), avg(&all_l));
        eprintln!("flat 2D: wall number density at y = {h} l: poisson {a:.4}, lattice {b:.4}, ratio {:.4}", a / b);
        if h >= 1.0 {
            assert!((a / b - 1.0).abs() < 0.05, "y={h}l: {a} vs {b}");
        }
    }
}

/// Flat floor `f = z` (3D), l = 0.02: per unit area relaxed Poisson vs lattice.
#[test]
fn flat_wall_3d_matches_lattice() {
    let l = 0.02;
    let t = 1.5 * RE * l;
    let re = RE * l;
    let wall = |x: &Vector<3>| (x.z, Vector::<3>::new(0.0, 0.0, 1.0));
    let fluid = Aabb::new(Vector::<3>::zeros(), Vector::<3>::new(0.4, 0.4, 0.1));
    let region = fluid.inflated(t);
    let settings = DummySettings::new(l, t);
    let pds = place_dummies(&wall, &region, &settings, Arrangement::PoissonRelaxed);
    let lat = place_dummies(&wall, &region, &settings, Arrangement::UniformGrid);
    let window = |p: &&Vector<3>| p.x >= 0.1 && p.x < 0.3 && p.y >= 0.1 && p.y < 0.3;
    let per_a = |d: &DummyParticles<3>| d.all().filter(window).count() as f64 / (0.04 / (l * l));
    let (cp, cl) = (per_a(&pds), per_a(&lat));
    eprintln!("flat 3D: dummies per l^2: poisson {cp:.3}, lattice {cl:.3}");
    assert!((cl - 5.0).abs() < 1e-9);
    assert!((cp / cl - 1.0).abs() < 0.05, "{cp} vs {cl}");
    let all_p: Vec<_> = pds.all().copied().collect();
    let all_l: Vec<_> = lat.all().copied().collect();
    for h in [0.5, 1.0, 2.0] {
        let xs: Vec<Vector<3>> = (0..100)
            .map(|i| {
                Vector::<3>::new(
                    0.1 + ((i % 10) as f64 + 0.37) * 0.02,
                    0.1 + ((i / 10) as f64 + 0.61) * 0.02,
                    h * l,
                )
            })
            .collect();
        let avg = |pts: &[Vector<3>]| {
            xs.iter().map(|x| number_density(pts, x, re)).sum::<f64>() / xs.len() as f64
        };
        let (a, b) = (avg(&all_p), avg(&all_l));
        eprintln!("flat 3D: wall number density at z = {h} l: poisson {a:.4}, lattice {b:.4}, ratio {:.4}", a / b);
        if h >= 1.0 {
            assert!((a / b - 1.0).abs() < 0.05, "z={h}l: {a} vs {b}");
        }
    }
}

#[test]
fn reproducible_for_a_seed() {
    let l = 0.02;
    let t = 1.5 * RE * l;
    let wall = circle(0.3);
    let region = Aabb::new(Vector::<2>::repeat(-0.3), Vector::<2>::repeat(0.3)).inflated(t);
    let mut s = DummySettings::new(l, t);
    s.surface_iterations = 10;
    s.volume_iterations = 10;
    let a = place_dummies(&wall, &region, &s, Arrangement::PoissonRelaxed);
    let b = place_dummies(&wall, &region, &s, Arrangement::PoissonRelaxed);
    assert_eq!(a, b);
    s.seed += 1;
    let c = place_dummies(&wall, &region, &s, Arrangement::PoissonRelaxed);
    assert_ne!(a, c);
    // Raw arrangement: Poisson disk radii hold.
    let raw = place_dummies(&wall, &region, &s, Arrangement::PoissonRaw);
    let st = spacing_stats(&raw.surface, l);
    assert!(st.min >= 0.5 * l * (1.0 - 1e-9));
}

#[test]
fn region_limits_the_dummies() {
    // Only the part of the circle inside the region (upper half) gets dummies.
    let l = 0.01;
    let t = 1.5 * RE * l;
    let wall = circle(0.4);
    let region = Aabb::new(Vector::<2>::new(-0.5, 0.0), Vector::<2>::new(0.5, 0.5));
    let s = DummySettings::new(l, t);
    for arr in [
        Arrangement::PoissonRelaxed,
        Arrangement::PoissonRaw,
        Arrangement::UniformGrid,
    ] {
        let d = place_dummies(&wall, &region, &s, arr);
        assert!(!d.is_empty());
        assert!(d.all().all(|p| region.contains(p)), "{arr:?}");
    }
    let d = place_dummies(&wall, &region, &s, Arrangement::PoissonRelaxed);
    let half = std::f64::consts::PI * 0.4 / l;
    assert!((d.surface.len() as f64 / half - 1.0).abs() < 0.02);
}

/// A V-shaped wall (fluid above, apex at the origin) of opening `2 half_angle`: the
/// minimum of the two half-planes' signed distances.
fn vee(half_angle: f64) -> impl Fn(&Vector<2>) -> (f64, Vector<2>) + Sync {
    let (s, c) = half_angle.sin_cos();
    let right = Vector::<2>::new(-c, s);
    let left = Vector::<2>::new(c, s);
    move |x: &Vector<2>| {
        let (a, b) = (x.dot(&right), x.dot(&left));
        if a <= b {
            (a, right)
        } else {
            (b, left)
        }
    }
}

#[test]
fn surface_relaxation_does_not_pile_samples_into_a_sharp_corner() {
    // Before the thin-wall test also asked for the neighbour to lie behind the tangent
    // plane, the samples of the two faces of a 90- or 60-degree V ignored each other
    // (normals at 90 degrees or more) and slid into the apex: after 3000 iterations the
    // first 2 l of one face held 8 samples, several on the apex itself.
    let l = 0.01;
    let t = 1.5 * RE * l;
    let region = Aabb::new(Vector::<2>::new(-0.12, -0.08), Vector::<2>::new(0.12, 0.12));
    let mut s = DummySettings::new(l, t);
    s.surface_iterations = 3000;
    s.volume_iterations = 10;
    for half_angle in [std::f64::consts::FRAC_PI_4, std::f64::consts::FRAC_PI_6] {
        let wall = vee(half_angle);
        let st = place_dummies_staged(&wall, &region, &s);
        let near_apex = |pts: &[Vector<2>]| pts.iter().filter(|p| p.norm() < 1.5 * l).count();
        let raw = near_apex(&st.surface_raw);
        let relaxed = near_apex(&st.surface_relaxed);
        let sp = spacing_stats(&st.surface_relaxed, l);
        eprintln!(
            "half angle {half_angle:.3}: samples within 1.5 l of the apex raw {raw}, relaxed {relaxed}; relaxed min spacing {:.3} l",
            sp.min / l
        );
        // 3 l of wall within 1.5 l of the apex: about 3 samples at spacing l.
        assert!(relaxed <= 4, "{relaxed} samples within 1.5 l of the apex");
        assert!(sp.min > 0.6 * l, "min spacing {} l", sp.min / l);
    }
}

#[test]
fn momentum_evens_out_a_long_density_wave_faster() {
    // 251 samples on the paper's circle, bunched by a density wave of 8 periods around it
    // (about 31 samples long, spacing from 0.7 l to 1.3 l): plain repulsion evens it out slowly (the wave's
    // displacement diffuses), the heavy-ball relaxation several times faster (measured:
    // spacing cv 0.215 at the start; after 100 iterations 0.088 plain, 0.0008 with
    // `beta = 0.8`; after 300 plain 0.015).
    use super::relaxation::{relax_surface, RelaxParams};
    let (l, r0) = (0.01, 0.4);
    let wall = circle(r0);
    let region = Aabb::new(Vector::<2>::new(-0.5, -0.5), Vector::<2>::new(0.5, 0.5));
    let n = 251;
    let points: Vec<Vector<2>> = (0..n)
        .map(|k| {
            let phi = std::f64::consts::TAU * k as f64 / n as f64;
            let theta = phi + 0.3 * (8.0 * phi).sin() / 8.0;
            Vector::<2>::new(r0 * theta.cos(), r0 * theta.sin())
        })
        .collect();
    let cv = |beta: f64, iterations: usize| {
        let params = RelaxParams {
            momentum: beta,
            ..RelaxParams::new(iterations)
        };
        let relaxed = relax_surface(&wall, &region, &points, l, &params);
        spacing_stats(&relaxed, l).cv
    };
    let start = spacing_stats(&points, l).cv;
    let (plain, heavy, plain_long) = (cv(0.0, 100), cv(0.8, 100), cv(0.0, 300));
    eprintln!("spacing cv: start {start:.4}, 100 plain {plain:.4}, 100 with momentum {heavy:.4}, 300 plain {plain_long:.4}");
    assert!(heavy < 0.5 * plain, "momentum {heavy}, plain {plain}");
    assert!(
        heavy < plain_long,
        "momentum at 100 {heavy}, plain at 300 {plain_long}"
    );
}
