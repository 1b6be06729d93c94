//! The cost of the logs (`docs/logs.md`): the ParaView files (`--vtu DIR`,
//! `src/io/vtu.rs`) and the MCAP log (`--mcap FILE`, `src/io/mcap.rs`), on the paper's case,
//! `cases/hydrostatic_circle.toml` (2420 particles), after 100 steps:
//!
//! - `vtu/encode`: one frame's `.vtu` bytes, in memory;
//! - `vtu/frame_direct`: one frame through `VtuSink` on the calling thread (encode, write,
//!   rename, rewrite the `.pvd`);
//! - `vtu/frame_handoff`: one frame through a `Background` writer whose sink does nothing:
//!   what a frame costs the stepping thread behind the writer thread (the copy of the
//!   particles and the queue);
//! - `mcap/encode`: one frame's `foxglove.PointCloud` bytes;
//! - `log_run/{none,vtu_direct,vtu_background,mcap_direct,mcap_background}`: 20 steps with a
//!   frame after every step, from the same saved state, without a log, with the sink on the
//!   stepping thread and behind `Background` (as `--vtu` / `--mcap` run it); the
//!   differences per frame, against the step time, are the logging cost.
//!
//! `cargo bench --bench logs` (criterion medians).

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use imps::io::background::Background;
use imps::io::foxglove::encode_point_cloud;
use imps::io::mcap::McapSink;
use imps::io::summary::Summary;
use imps::io::vtu::{vtu_bytes, VtuSink};
use imps::io::{Frame, Sink, SinkResult};
use imps::runner::Runner;
use imps::scene::Scene;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// A sink that does nothing: [`Background`]'s own cost.
struct Discard;

impl Sink<2> for Discard {
    fn name(&self) -> String {
        "discard".into()
    }
    fn finish(&mut self, _frame: &Frame<2>, _summary: &Summary) -> SinkResult {
        Ok(())
    }
}

fn out_dir(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("bench-vtu-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn bench_vtu(c: &mut Criterion) {
    let scene = Scene::load(Path::new("cases/hydrostatic_circle.toml"), &[]).unwrap();
    let mut runner = Runner::<2>::new(&scene).unwrap();
    runner.run_steps(100).unwrap();
    let state = runner.state();
    let sim = runner.simulation();
    let frame = Frame::of(sim);
    let (mut out, mut raw) = (Vec::new(), Vec::new());
    vtu_bytes(&mut out, &mut raw, &frame).unwrap();
    eprintln!(
        "{}: {} particles, {} bytes a frame",
        scene.name,
        sim.particles().len(),
        out.len()
    );

    let mut group = c.benchmark_group("vtu");
    group.bench_function("encode", |b| {
        b.iter(|| {
            out.clear();
            vtu_bytes(&mut out, &mut raw, &frame).unwrap();
        })
    });
    let dir = out_dir("direct");
    let info = runner.info().clone();
    group.bench_function("frame_direct", |b| {
        b.iter_batched(
            || {
                let mut s = VtuSink::new(dir.clone());
                Sink::<2>::begin(&mut s, &info).unwrap();
                s
            },
            |mut s| s.frame(&frame).unwrap(),
            BatchSize::SmallInput,
        )
    });
    let mut bg = Background::new(Discard);
    bg.begin(&info).unwrap();
    group.bench_function("frame_handoff", |b| b.iter(|| bg.frame(&frame).unwrap()));
    bg.finish(&frame, &Summary::default()).unwrap();
    group.finish();
    let mut group = c.benchmark_group("mcap");
    group.bench_function("encode", |b| b.iter(|| encode_point_cloud(&frame)));
    // A frame and a step's stats through the sink on the calling thread: encoding, the
    // chunk's zstd compression (amortised) and the write.
    let dir = out_dir("mcap_direct");
    std::fs::create_dir_all(&dir).unwrap();
    let mut log = McapSink::create(&dir.join("frames.mcap"), None).unwrap();
    Sink::<2>::begin(&mut log, &info).unwrap();
    group.bench_function("frame_direct", |b| b.iter(|| log.frame(&frame).unwrap()));
    let st = imps::mps::StepStats::default();
    let wall = Default::default();
    let view = imps::io::StepView {
        stats: &st,
        particles: sim.particles(),
        particle_count: sim.particles().len(),
        params: sim.wall().params(),
        step_seconds: 0.0,
        wall_updates: &wall,
    };
    group.bench_function("step_direct", |b| b.iter(|| log.step(&view).unwrap()));
    let mut bg = Background::new(Discard);
    bg.begin(&info).unwrap();
    group.bench_function("step_handoff", |b| b.iter(|| bg.step(&view).unwrap()));
    bg.finish(&frame, &Summary::default()).unwrap();
    log.finish(&frame, &Summary::default()).unwrap();
    group.finish();

    let mut group = c.benchmark_group("log_run");
    group.sample_size(10);
    let kinds = [
        "none",
        "vtu_direct",
        "vtu_background",
        "mcap_direct",
        "mcap_background",
    ];
    for kind in kinds {
        let dir = out_dir(kind);
        let log = || {
            std::fs::create_dir_all(&dir).unwrap();
            McapSink::create(&dir.join("run.mcap"), None).unwrap()
        };
        group.bench_function(kind, |b| {
            b.iter_custom(|iters| {
                let mut total = Duration::ZERO;
                for _ in 0..iters {
                    let mut r = Runner::<2>::restore(&scene, state.clone()).unwrap();
                    r.set_interval(1);
                    match kind {
                        "vtu_direct" => r.add_sink(Box::new(VtuSink::new(dir.clone()))),
                        "vtu_background" => {
                            r.add_sink(Box::new(Background::new(VtuSink::new(dir.clone()))))
                        }
                        "mcap_direct" => r.add_sink(Box::new(log())),
                        "mcap_background" => r.add_sink(Box::new(Background::new(log()))),
                        _ => {}
                    }
                    let t = Instant::now();
                    r.run_steps(20).unwrap();
                    r.finish().unwrap();
                    total += t.elapsed();
                }
                total
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench_vtu);
criterion_main!(benches);
