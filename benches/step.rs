//! Benchmarks of one MPS step and of the corrected model's `C_m` precomputation, 2D and 3D.
//!
//! `cargo bench --bench step` (criterion medians). Each step benchmark reports the time per
//! step; divide by the particle count printed at start for microseconds per
//! fluid-particle-step.

use criterion::{criterion_group, criterion_main, Criterion};
use imps::boundary::{precompute, FlatWallTable};
use imps::geometry::{ImplicitField, Vector};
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

criterion_group!(benches, bench_steps, bench_precompute);
criterion_main!(benches);
