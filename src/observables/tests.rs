//! Wall load against hydrostatics (synthetic fields on filled scenes, a settled run), and
//! the particle observables on known configurations.

use super::*;
use crate::geometry::{Aabb, Vector, Wall};
use crate::mps::{Particles, Simulation};
use crate::runner::build_simulation;
use crate::scene::Scene;
use std::f64::consts::PI;
use std::path::Path;
use std::time::Instant;

fn case(name: &str, sets: &[(&str, &str)]) -> Scene {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("cases")
        .join(name);
    let sets: Vec<(String, String)> = sets
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    Scene::load(&path, &sets).expect("case loads")
}

/// The simulation of `scene` and the probe over its fluid domain, sampled at `l`.
fn simulation<const D: usize>(scene: &Scene) -> (Simulation<D, Wall<D>>, WallLoadProbe<D>) {
    let (sim, _) = build_simulation::<D>(scene).expect("scene builds");
    let bounds = scene.domain_bounds(sim.wall()).expect("a bounded domain");
    let probe = WallLoadProbe::new(bounds, sim.settings().spacing);
    (sim, probe)
}

/// Set every particle's pressure to `ρ |g| (y_s - y)`, `y` the vertical coordinate and
/// `y_s` the top of the fluid (highest particle centre plus `l/2`); returns `y_s`.
fn hydrostatic<const D: usize>(sim: &mut Simulation<D, Wall<D>>) -> f64 {
    let s = sim.settings().clone();
    let up = up_direction(&gravity(&s));
    let p = sim.particles_mut();
    let top = p
        .position
        .iter()
        .map(|x| x.dot(&up))
        .fold(f64::MIN, f64::max)
        + 0.5 * s.spacing;
    let rho_g = s.density * s.gravity_norm();
    for (pi, x) in p.pressure.iter_mut().zip(&p.position) {
        *pi = rho_g * (top - x.dot(&up));
    }
    top
}

/// Vertical force (along gravity, positive down) and the horizontal force's magnitude.
fn split<const D: usize>(sim: &Simulation<D, Wall<D>>, load: &WallLoad<D>) -> (f64, f64) {
    let down = -up_direction(&gravity(sim.settings()));
    let v = load.force.dot(&down);
    (v, (load.force - down * v).norm())
}

/// The particles' weight `ρ |g| N l^D`.
fn particle_weight<const D: usize>(sim: &Simulation<D, Wall<D>>) -> f64 {
    let s = sim.settings();
    s.density * s.gravity_norm() * sim.particles().len() as f64 * s.spacing.powi(D as i32)
}

/// A synthetic hydrostatic field in `scene`: the vertical force against the weight of the
/// fluid the wall holds below `y_s` (`volume(y_s)`, exact), within `tol`; the horizontal
/// force below 0.5% of it. Returns the load and `y_s`.
fn synthetic<const D: usize>(
    label: &str,
    scene: &Scene,
    volume: impl Fn(f64) -> f64,
    tol: f64,
) -> (WallLoad<D>, f64) {
    let (mut sim, mut probe) = simulation::<D>(scene);
    let ys = hydrostatic(&mut sim);
    let t = Instant::now();
    let load = probe.measure(&sim);
    let first = t.elapsed();
    let t = Instant::now();
    let again = probe.measure(&sim);
    let cost = t.elapsed();
    assert_eq!(load, again);
    let s = sim.settings();
    let weight = s.density * s.gravity_norm() * volume(ys);
    let (v, hz) = split(&sim, &load);
    let pw = particle_weight(&sim);
    eprintln!(
        "{label}: {} particles, {} elements; vertical force {v:.3} vs exact weight {weight:.3} \
         ({:+.3}%), vs particles' weight {pw:.3} ({:+.3}%); horizontal {hz:.3e} ({:.4}%); \
         mean p {:.1} Pa, max p {:.1} Pa, wetted {:.4}; first measure {first:?} (draws the \
         wall), then {cost:?}",
        sim.particles().len(),
        probe.elements().len(),
        100.0 * (v / weight - 1.0),
        100.0 * (v / pw - 1.0),
        100.0 * hz / weight,
        load.mean_pressure,
        load.max_pressure,
        load.wetted_area
    );
    assert!(
        (v / weight - 1.0).abs() < tol,
        "{label}: vertical {v} vs {weight}"
    );
    assert!(hz < 0.005 * weight, "{label}: horizontal {hz} vs {weight}");
    (load, ys)
}

const FLAT_002: [(&str, &str); 2] = [("numerics.spacing", "0.02"), ("wall.model", "flat")];

#[test]
fn synthetic_hydrostatic_circle() {
    let r = 0.4;
    let scene = case("hydrostatic_circle.toml", &FLAT_002);
    // The disc below y_s = 0.
    let (load, ys) = synthetic::<2>("circle l = 0.02", &scene, |_| 0.5 * PI * r * r, 0.02);
    assert!(ys.abs() < 1e-9, "y_s = {ys}");
    let rho_g = 1000.0 * 9.81;
    let (max, mean) = (rho_g * r, rho_g * 2.0 * r / PI);
    let wet = PI * r;
    eprintln!(
        "  max p {:+.2}%, mean p {:+.2}% (vs rho g 2r/pi over the half circle), wetted {:+.2}%",
        100.0 * (load.max_pressure / max - 1.0),
        100.0 * (load.mean_pressure / mean - 1.0),
        100.0 * (load.wetted_area / wet - 1.0)
    );
    assert!((load.max_pressure / max - 1.0).abs() < 0.01);
    assert!((load.mean_pressure / mean - 1.0).abs() < 0.05);
    assert!((load.wetted_area / wet - 1.0).abs() < 0.02);
}

#[test]
fn synthetic_hydrostatic_circle_fine_and_cost() {
    // l = 0.01: about 2,400 particles, the size of the paper's case.
    let scene = case("hydrostatic_circle.toml", &[("wall.model", "flat")]);
    let r = 0.4;
    synthetic::<2>("circle l = 0.01", &scene, |_| 0.5 * PI * r * r, 0.01);
    let (mut sim, mut probe) = simulation::<2>(&scene);
    hydrostatic(&mut sim);
    probe.measure(&sim);
    let n = 200;
    let t = Instant::now();
    for _ in 0..n {
        std::hint::black_box(probe.measure(&sim));
    }
    let per = t.elapsed() / n;
    eprintln!(
        "measure: {per:?} per call ({} particles, {} elements)",
        sim.particles().len(),
        probe.elements().len()
    );
    assert_eq!(probe.draws(), 1);
    assert!(per.as_secs_f64() < 0.02, "{per:?} per measure");
}

/// A closed rectangular tank (sharp right-angled corners), 0.4 m by 0.3 m, water 0.2 m
/// deep.
const BOX_TANK: &str = r#"
name = "box_tank"
dimension = 2
effects = ["gravity", "collision", "compressibility"]

[physics]
density = 1000.0
gravity = [0.0, -9.81]

[fluid]
regions = [{ type = "box", center = [0.0, 0.1], half_extents = [0.2, 0.1] }]

[numerics]
spacing = 0.02
re = 3.1
dt = 0.002
steps = 1
sound_speed = 20.0

[wall]
model = "flat"

[wall.shape]
type = "box"
center = [0.0, 0.15]
half_extents = [0.2, 0.15]
"#;

#[test]
fn synthetic_hydrostatic_box_tank() {
    let scene = Scene::parse(BOX_TANK, "box_tank", "box_tank", &[]).unwrap();
    let (load, ys) = synthetic::<2>("box tank", &scene, |ys| 0.4 * ys, 0.02);
    let wet = 0.4 + 2.0 * ys;
    eprintln!(
        "  y_s {ys:.3}, max p {:.1} vs {:.1}, wetted {:.4} vs {wet:.4}",
        load.max_pressure,
        1000.0 * 9.81 * ys,
        load.wetted_area
    );
    assert!((load.max_pressure / (1000.0 * 9.81 * ys) - 1.0).abs() < 0.02);
    // The wetted edge within a particle of the surface on either side wall.
    assert!((load.wetted_area - wet).abs() <= 2.0 * 0.02 + 1e-9);
}

#[test]
fn synthetic_hydrostatic_wedge_tank() {
    // The CSG V (90-degree apex, 135-degree corners at (+-0.2, 0.2)).
    let scene = case("wedge_tank.toml", &FLAT_002);
    let (load, ys) = synthetic::<2>(
        "wedge tank",
        &scene,
        |ys| {
            let below = ys.min(0.2);
            below * below + 0.4 * (ys - 0.2).max(0.0)
        },
        0.02,
    );
    // The slopes and the sides' wetted part.
    let wet = 2.0 * 0.2 * 2f64.sqrt() + 2.0 * (ys - 0.2);
    eprintln!("  y_s {ys:.3}, wetted {:.4} vs {wet:.4}", load.wetted_area);
    assert!((load.wetted_area - wet).abs() <= 2.0 * 0.02 + 1e-9);
    assert!((load.max_pressure / (1000.0 * 9.81 * ys) - 1.0).abs() < 0.1);
}

#[test]
fn synthetic_hydrostatic_wedge_tank_60() {
    // The sharper V: a 60-degree apex.
    let scene = case("wedge_tank_60.toml", &FLAT_002);
    synthetic::<2>("60-degree wedge", &scene, |ys| ys * ys / 3f64.sqrt(), 0.02);
}

#[test]
fn synthetic_hydrostatic_sphere() {
    let r = 0.2;
    let scene = case("hydrostatic_sphere.toml", &[("wall.model", "flat")]);
    let (load, _) = synthetic::<3>(
        "sphere l = 0.02",
        &scene,
        |_| 2.0 / 3.0 * PI * r * r * r,
        0.03,
    );
    let rho_g = 1000.0 * 9.81;
    eprintln!(
        "  max p {:+.2}%, mean p {:+.2}% (vs rho g r/2), wetted {:+.2}% (vs 2 pi r^2)",
        100.0 * (load.max_pressure / (rho_g * r) - 1.0),
        100.0 * (load.mean_pressure / (0.5 * rho_g * r) - 1.0),
        100.0 * (load.wetted_area / (2.0 * PI * r * r) - 1.0)
    );
    assert!((load.max_pressure / (rho_g * r) - 1.0).abs() < 0.02);
    assert!((load.mean_pressure / (0.5 * rho_g * r) - 1.0).abs() < 0.06);
    assert!((load.wetted_area / (2.0 * PI * r * r) - 1.0).abs() < 0.06);
}

#[test]
fn probe_redraws_only_when_the_wall_changes() {
    let scene = case("hydrostatic_circle.toml", &FLAT_002);
    let (mut sim, mut probe) = simulation::<2>(&scene);
    hydrostatic(&mut sim);
    let before = probe.measure(&sim);
    probe.measure(&sim);
    assert_eq!(probe.draws(), 1);
    let n = probe.elements().len();
    let mut wall = sim.wall().clone();
    wall.set_param("radius", 0.3).unwrap();
    sim.replace_wall(wall, None);
    let after = probe.measure(&sim);
    assert_eq!(probe.draws(), 2);
    assert!(probe.elements().len() < n);
    assert_ne!(before, after);
}

#[test]
fn settled_hydrostatic_circle_balances_the_weight() {
    // Flat model, l = 0.02 (r = 20 l): the 300 settling steps, then 400 at rest, measuring
    // at each of the last 200.
    let r: f64 = 0.4;
    let scene = case("hydrostatic_circle.toml", &FLAT_002);
    let (mut sim, mut probe) = simulation::<2>(&scene);
    let weight = particle_weight(&sim);
    let (steps, avg) = (700, 200);
    let (mut mean, mut fit, mut fits) = (0.0, 0.0, 0);
    let (mut lo, mut hi, mut hz_max) = (f64::MAX, f64::MIN, 0.0f64);
    let mut cost = std::time::Duration::ZERO;
    for k in 0..steps {
        sim.step().expect("step");
        if k < steps - avg {
            continue;
        }
        let t = Instant::now();
        let load = probe.measure(&sim);
        cost += t.elapsed();
        let (v, hz) = split(&sim, &load);
        mean += v / avg as f64;
        (lo, hi, hz_max) = (lo.min(v), hi.max(v), hz_max.max(hz));
        if k % 10 == 0 {
            // The weight of the hydrostatic field the solver's bulk pressures fit: the
            // disc below their surface height y_s.
            let (rep, _) = crate::analysis::hydrostatic::hydrostatic_report(&sim, None);
            let theta = (-rep.surface_height / r).acos();
            fit += 1000.0 * 9.81 * r * r * (theta - theta.sin() * theta.cos());
            fits += 1;
        }
    }
    fit /= fits as f64;
    let pct = |x: f64, y: f64| 100.0 * (x / y - 1.0);
    eprintln!(
        "settled circle: {} particles, weight {weight:.1} N/m; over the last {avg} steps the \
         vertical force is {:+.2}% of it (per step {:+.2}%..{:+.2}%), the horizontal at most \
         {:.2}%; the bulk-fitted hydrostatic field's weight is {:+.2}% of it and the force \
         {:+.2}% of that; measure {:?} per call",
        sim.particles().len(),
        pct(mean, weight),
        pct(lo, weight),
        pct(hi, weight),
        100.0 * hz_max / weight,
        pct(fit, weight),
        pct(mean, fit),
        cost / avg as u32
    );
    assert!(
        pct(mean, weight).abs() < 3.0,
        "mean vertical {mean} vs {weight}"
    );
    assert!(
        pct(lo, weight) > -5.0 && pct(hi, weight) < 5.0,
        "{lo}..{hi}"
    );
    assert!(
        pct(mean, fit).abs() < 2.0,
        "mean vertical {mean} vs the fit's {fit}"
    );
    assert!(hz_max < 0.01 * weight, "horizontal {hz_max}");
}

/// A `D`-dimensional lattice block `n` particles wide (`(i + 1/2) l`), `rows` high, in a
/// sphere of radius 100 m (no wall near), with the given gravity.
fn block<const D: usize>(n: usize, rows: usize, gravity: &str) -> Simulation<D, Wall<D>> {
    let zero = vec!["0.0"; D].join(", ");
    let text = format!(
        r#"
dimension = {D}
effects = ["gravity"]
[physics]
density = 1000.0
gravity = [{gravity}]
[fluid]
regions = [{{ type = "box", center = [{zero}], half_extents = [{half}] }}]
[numerics]
spacing = 0.1
re = 3.1
dt = 0.001
steps = 1
sound_speed = 20.0
[wall]
model = "flat"
[wall.shape]
type = "sphere"
center = [{zero}]
radius = 100.0
"#,
        half = vec!["0.3"; D].join(", "),
    );
    let setup = Scene::parse(&text, "block", "block", &[])
        .unwrap()
        .build::<D>()
        .unwrap();
    let l = setup.settings.spacing;
    let mut pos = Vec::new();
    let total = n.pow(D as u32 - 1) * rows;
    for t in 0..total {
        let mut rest = t;
        let x = Vector::<D>::from_fn(|k, _| {
            let m = if k + 1 == D { rows } else { n };
            let i = rest % m;
            rest /= m;
            (i as f64 + 0.5) * l
        });
        pos.push(x);
    }
    Simulation::new(setup.settings, setup.wall, None, Particles::at_rest(pos))
}

#[test]
fn kinetic_energy_of_uniform_motion() {
    let mut sim = block::<2>(3, 4, "0.0, -9.81");
    assert_eq!(kinetic_energy(&sim), 0.0);
    for v in &mut sim.particles_mut().velocity {
        *v = Vector::<2>::new(1.0, 2.0);
    }
    // 12 particles of 1000 * 0.1^2 = 10 kg/m, |v|^2 = 5.
    let e = kinetic_energy(&sim);
    assert!((e - 0.5 * 12.0 * 10.0 * 5.0).abs() < 1e-9, "{e}");
    let mut sim = block::<3>(2, 3, "0.0, 0.0, -9.81");
    sim.particles_mut().velocity[0] = Vector::<3>::new(0.0, 0.0, 3.0);
    // One particle of 1000 * 0.1^3 = 1 kg at 3 m/s.
    assert!((kinetic_energy(&sim) - 4.5).abs() < 1e-9);
}

#[test]
fn centroid_of_a_block() {
    let sim = block::<2>(3, 4, "0.0, -9.81");
    let c = centroid(&sim);
    assert!((c - Vector::<2>::new(0.15, 0.2)).norm() < 1e-12, "{c}");
    let sim = block::<3>(2, 3, "0.0, 0.0, -9.81");
    let c = centroid(&sim);
    assert!((c - Vector::<3>::new(0.1, 0.1, 0.15)).norm() < 1e-12, "{c}");
    let mut sim = block::<2>(1, 1, "0.0, -9.81");
    sim.particles_mut().position.clear();
    assert_eq!(centroid(&sim), Vector::<2>::zeros());
}

#[test]
fn surface_height_of_a_block() {
    // Columns at x = 0.05, 0.15, 0.25, top particles at y = 0.35: the top at 0.4.
    let sim = block::<2>(3, 4, "0.0, -9.81");
    let h = |x: f64, y: f64| surface_height(&sim, &Vector::<2>::new(x, y));
    assert!((h(0.08, -1.0) - 1.4).abs() < 1e-12);
    assert!((h(0.15, 0.0) - 0.4).abs() < 1e-12);
    // From inside the fluid: the height of the top above the probe.
    assert!((h(0.15, 0.1) - 0.3).abs() < 1e-12);
    // Just beside the block (horizontal distance 0.09 < l to the last column).
    assert!((h(0.34, 0.0) - 0.4).abs() < 1e-12);
    // Dry columns: beyond the block, or above the fluid.
    assert_eq!(h(0.36, 0.0), 0.0);
    assert_eq!(h(-0.06, 0.0), 0.0);
    assert_eq!(h(0.15, 0.5), 0.0);
    // Gravity along -x: "up" is +x, the block's far side at x = 0.3.
    let sim = block::<2>(3, 4, "-9.81, 0.0");
    assert!((surface_height(&sim, &Vector::<2>::new(0.0, 0.2)) - 0.3).abs() < 1e-12);
    // No gravity: the last axis is up.
    let sim = block::<3>(2, 3, "0.0, 0.0, 0.0");
    let h = surface_height(&sim, &Vector::<3>::new(0.1, 0.1, 0.0));
    assert!((h - 0.3).abs() < 1e-12, "{h}");
}

#[test]
fn wall_elements_of_a_circle_are_outward_and_close() {
    let r = 0.4;
    let circle = move |x: &Vector<2>| (r * r - x.norm_squared(), -2.0 * x);
    let b = Aabb::new(Vector::<2>::repeat(-0.4), Vector::<2>::repeat(0.4));
    let el = wall_elements(&circle, &b, 0.02);
    let len: f64 = el.iter().map(|e| e.area).sum();
    let sum_n: Vector<2> = el.iter().map(|e| e.normal * e.area).sum();
    assert!((len / (2.0 * PI * r) - 1.0).abs() < 1e-3, "{len}");
    assert!(sum_n.norm() < 1e-9, "{sum_n}");
    for e in &el {
        assert!(e.normal.dot(&e.centre) / r > 0.99, "{e:?}");
    }
}
