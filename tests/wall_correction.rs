//! Contracts of the corrected wall model's precomputation (Kanetsuki & Nakata, Sec. 2.2
//! and 3): `C_m` is about 1 behind a flat wall, above 1 inside a circle (the wall is concave
//! seen from the fluid) and below 1 outside a convex obstacle; relaxation makes the dummy
//! spacing more uniform.

use imps::boundary::dummy::{place_dummies_staged, spacing_stats, Arrangement, DummySettings};
use imps::boundary::{precompute, CorrectionBand, FlatWallTable, PrecomputeSettings};
use imps::geometry::{Aabb, ImplicitField, Vector};

const L: f64 = 0.01;
const RE: f64 = 3.1 * L;

/// The 2D cases' settings: long relaxation, `Z` averaged over `3 l` along the wall.
fn settings(arrangement: Arrangement) -> PrecomputeSettings {
    let mut dummy = DummySettings::new(L, 1.5 * RE);
    dummy.surface_iterations = 3000;
    dummy.volume_iterations = 3000;
    PrecomputeSettings {
        arrangement,
        grid_spacing: 0.5 * L,
        band: CorrectionBand {
            d_lo: 0.5 * L,
            d_hi: 2.1 * L,
        },
        dummy,
        calibrate: true,
        smoothing: 3.0 * L,
        corners: Default::default(),
    }
}

/// Mean `C` at points at distance `d` from the wall along `points`.
fn mean_c<F: ImplicitField<2>>(
    wall: &F,
    region: Aabb<2>,
    points: &[Vector<2>],
    arrangement: Arrangement,
) -> f64 {
    let table = FlatWallTable::new::<2>(L, RE, 0.2 * L);
    let dist = |x: &Vector<2>| wall.distance_normal(x);
    let pre = precompute(wall, dist, &table, &region, &settings(arrangement));
    points.iter().map(|x| pre.grid.eval(x)).sum::<f64>() / points.len() as f64
}

fn circle(r: f64, inside: bool) -> impl Fn(&Vector<2>) -> (f64, Vector<2>) + Sync {
    move |x: &Vector<2>| {
        let rho = x.norm();
        let n = x / rho;
        if inside {
            (r - rho, -n)
        } else {
            (rho - r, n)
        }
    }
}

/// Points at distance `d` from a circle of radius `r` on the fluid side, lower half.
fn ring(r: f64, d: f64, inside: bool) -> Vec<Vector<2>> {
    let rho = if inside { r - d } else { r + d };
    (0..40)
        .map(|k| {
            let a = -std::f64::consts::PI * (0.1 + 0.8 * k as f64 / 39.0);
            Vector::<2>::new(rho * a.cos(), rho * a.sin())
        })
        .collect()
}

#[test]
fn correction_is_one_for_a_flat_wall() {
    let flat = |x: &Vector<2>| (x[1], Vector::<2>::new(0.0, 1.0));
    let region = Aabb::new(Vector::<2>::new(-0.3, 0.0), Vector::<2>::new(0.3, 0.2));
    for arrangement in [Arrangement::PoissonRelaxed, Arrangement::UniformGrid] {
        let pts: Vec<Vector<2>> = (0..40)
            .map(|k| Vector::<2>::new(-0.2 + 0.01 * k as f64, L))
            .collect();
        let c = mean_c(&flat, region, &pts, arrangement);
        eprintln!("flat wall, {arrangement:?}: C(l) = {c:.4}");
        assert!((c - 1.0).abs() < 0.02, "{arrangement:?}: flat-wall C = {c}");
    }
}

#[test]
fn correction_is_above_one_inside_a_circle_and_below_one_outside_an_obstacle() {
    let r = 0.15;
    let region = Aabb::new(Vector::<2>::repeat(-r), Vector::<2>::repeat(r));
    let c_in = mean_c(
        &circle(r, true),
        region,
        &ring(r, L, true),
        Arrangement::PoissonRelaxed,
    );
    eprintln!("circle r = 0.15 inside: C(l) = {c_in:.4}");
    assert!(c_in > 1.02, "inside the circle C = {c_in}");
    let region_out = Aabb::new(
        Vector::<2>::repeat(-r - 0.06),
        Vector::<2>::repeat(r + 0.06),
    );
    let c_out = mean_c(
        &circle(r, false),
        region_out,
        &ring(r, L, false),
        Arrangement::PoissonRelaxed,
    );
    eprintln!("obstacle r = 0.15 outside: C(l) = {c_out:.4}");
    assert!(c_out < 0.98, "outside the obstacle C = {c_out}");
    // A wider circle is flatter: its correction is closer to 1.
    let r2 = 0.4;
    let region2 = Aabb::new(Vector::<2>::repeat(-r2), Vector::<2>::repeat(r2));
    let c_wide = mean_c(
        &circle(r2, true),
        region2,
        &ring(r2, L, true),
        Arrangement::PoissonRelaxed,
    );
    assert!(
        c_wide > 1.0 && c_wide < c_in,
        "r = 0.4: C = {c_wide}, r = 0.15: C = {c_in}"
    );
}

/// Relaxation evens out the dummy spacing: the coefficient of variation of the
/// nearest-neighbour distance falls and no dummy keeps a neighbour closer than `0.8 l`.
#[test]
fn relaxation_makes_dummy_spacing_more_uniform() {
    let r = 0.4;
    let wall = circle(r, true);
    let region = Aabb::new(Vector::<2>::repeat(-r), Vector::<2>::repeat(r)).inflated(1.5 * RE + RE);
    let st = place_dummies_staged(&wall, &region, &DummySettings::new(L, 1.5 * RE));
    for (name, raw, relaxed) in [
        ("surface", &st.surface_raw, &st.surface_relaxed),
        ("volume", &st.volume_raw, &st.volume_relaxed),
    ] {
        let a = spacing_stats(raw, L);
        let b = spacing_stats(relaxed, L);
        eprintln!(
            "{name}: CV {:.3} -> {:.3}, close fraction {:.3} -> {:.3}",
            a.cv, b.cv, a.close_fraction, b.close_fraction
        );
        assert!(b.cv < 0.6 * a.cv, "{name}: CV {} -> {}", a.cv, b.cv);
        assert!(b.close_fraction < a.close_fraction && b.close_fraction < 0.01);
    }
}
