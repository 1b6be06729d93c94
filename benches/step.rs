//! Benchmarks of one MPS step, of the corrected model's `C_m` precomputation and of one
//! wall evaluation, 2D and 3D.
//!
//! `cargo bench --bench step` (criterion medians). Each step benchmark reports the time per
//! step; divide by the particle count printed at start for microseconds per
//! fluid-particle-step.

use criterion::{criterion_group, criterion_main, Criterion};
use imps::boundary::{precompute, FlatWallTable};
use imps::geometry::{ImplicitField, Vector};
use imps::mps::wall_terms::wall_distance;
use imps::mps::DistanceEstimate;
use imps::run::build_simulation;
use imps::scene::plan::{correction_region, precompute_settings};
use imps::scene::Scene;
use std::path::Path;

fn scene(case: &str, model: &str) -> Scene {
    Scene::load(
        Path::new(case),
        &[("wall.model".to_string(), model.to_string())],
    )
    .expect("case loads")
}

fn bench_steps(c: &mut Criterion) {
    let mut group = c.benchmark_group("step");
    group.sample_size(30);
    for (case, model) in [
        ("cases/hydrostatic_circle.toml", "flat"),
        ("cases/hydrostatic_circle.toml", "corrected"),
    ] {
        let (mut sim, _) = build_simulation::<2>(&scene(case, model)).unwrap();
        for _ in 0..200 {
            sim.step().unwrap();
        }
        eprintln!("{case} {model}: {} particles", sim.particles().len());
        group.bench_function(format!("2d_{model}_{}p", sim.particles().len()), |b| {
            b.iter(|| sim.step().unwrap())
        });
    }
    let (mut sim, _) =
        build_simulation::<3>(&scene("cases/hydrostatic_sphere.toml", "corrected")).unwrap();
    for _ in 0..50 {
        sim.step().unwrap();
    }
    eprintln!("sphere: {} particles", sim.particles().len());
    group.sample_size(10);
    group.bench_function(format!("3d_corrected_{}p", sim.particles().len()), |b| {
        b.iter(|| sim.step().unwrap())
    });
    group.finish();
}

fn bench_precompute(c: &mut Criterion) {
    let mut group = c.benchmark_group("precompute");
    group.sample_size(10);
    for (case, dim) in [
        ("cases/hydrostatic_circle.toml", 2),
        ("cases/hydrostatic_sphere.toml", 3),
    ] {
        let sc = scene(case, "corrected");
        if dim == 2 {
            bench_one::<2>(&mut group, &sc);
        } else {
            bench_one::<3>(&mut group, &sc);
        }
    }
    group.finish();
}

fn bench_one<const D: usize>(
    group: &mut criterion::BenchmarkGroup<criterion::measurement::WallTime>,
    sc: &Scene,
) {
    let setup = sc.build::<D>().unwrap();
    let s = &setup.settings;
    let table = FlatWallTable::new::<D>(s.spacing, s.re, s.table_min_distance * s.spacing);
    let region = correction_region(sc, &setup.wall, &setup.particles, s.re);
    let pre = precompute_settings(sc, s);
    let wall = &setup.wall;
    let dist = |x: &Vector<D>| wall.distance_normal(x);
    group.bench_function(format!("{}_{D}d", sc.name), |b| {
        b.iter(|| precompute(wall, dist, &table, &region, &pre))
    });
}

/// One evaluation of the wall (`f` and `grad f`) and one projected wall distance at points
/// just inside it (the compiled expression tape of `src/geometry/tape.rs`;
/// `docs/performance.md`, "Wall expressions as straight-line code: tried, not kept").
/// Reports the time per 1,000 points.
fn bench_wall(c: &mut Criterion) {
    let mut group = c.benchmark_group("wall");
    wall_one::<2>(&mut group, "cases/hydrostatic_circle.toml", 0.39);
    wall_one::<3>(&mut group, "cases/hydrostatic_sphere.toml", 0.19);
    group.finish();
}

fn wall_one<const D: usize>(
    group: &mut criterion::BenchmarkGroup<criterion::measurement::WallTime>,
    case: &str,
    radius: f64,
) {
    let sc = scene(case, "corrected");
    let wall = sc.build::<D>().unwrap().wall;
    // Points on a sphere of `radius` by a golden-angle spiral (a circle in 2D).
    let points: Vec<Vector<D>> = (0..1000)
        .map(|i| {
            let t = i as f64 * 2.399_963;
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / 1000.0;
            let mut p = Vector::<D>::zeros();
            let r = if D == 3 { (1.0 - z * z).sqrt() } else { 1.0 };
            p[0] = radius * r * t.cos();
            p[1] = radius * r * t.sin();
            if D == 3 {
                p[2] = radius * z;
            }
            p
        })
        .collect();
    group.bench_function(format!("eval_{}_{D}d_1000", sc.name), |b| {
        b.iter(|| points.iter().map(|p| wall.eval(p).0).sum::<f64>())
    });
    group.bench_function(format!("projected_distance_{}_{D}d_1000", sc.name), |b| {
        b.iter(|| {
            points
                .iter()
                .map(|p| wall_distance(&wall, p, DistanceEstimate::Projected, 1e-8).0)
                .sum::<f64>()
        })
    });
}

criterion_group!(benches, bench_steps, bench_precompute, bench_wall);
criterion_main!(benches);
