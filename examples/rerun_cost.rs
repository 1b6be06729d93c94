//! The cost of the Rerun recording on the stepping thread (docs/logs.md, "Rerun
//! recordings"): a case run for a number of steps without a recording, with the
//! [`RerunSink`] called directly on the stepping thread, and behind the writer thread
//! ([`Background`]), `REPEATS` times in turn. For each it prints the medians of the step
//! itself (wall driver and solver: `us_per_particle_step` of the summary) and of the time
//! the stepping thread spent outside it (`wall_seconds` less the steps: the sinks), per
//! step and as a share of a step, and the file's size.
//!
//! `cargo run --release --example rerun_cost --features rerun -- CASE STEPS INTERVAL [REPEATS]`
//! (e.g. `taskset -c 0 target/release/examples/rerun_cost cases/hydrostatic_circle.toml 300 10`).

use imps::io::background::Background;
use imps::io::rerun::RerunSink;
use imps::runner::Runner;
use imps::scene::Scene;
use std::path::Path;

/// One run of `steps` steps with frames every `interval`: seconds per step in the step
/// itself and in the sinks, and the recording's size in bytes.
fn run<const D: usize>(
    scene: &Scene,
    steps: usize,
    interval: usize,
    how: &str,
    rrd: &Path,
) -> Result<(f64, f64, u64), Box<dyn std::error::Error + Send + Sync>> {
    let mut runner = Runner::<D>::new(scene)?;
    runner.set_interval(interval);
    match how {
        "none" => {}
        "direct" => runner.add_sink(Box::new(RerunSink::new(rrd, scene)?)),
        _ => runner.add_sink(Box::new(Background::new(RerunSink::new(rrd, scene)?))),
    }
    runner.run_steps(steps)?;
    let s = runner.finish()?.summary;
    let stepping = s.us_per_particle_step * 1e-6 * (s.particles * s.steps) as f64;
    let per_step = stepping / steps as f64;
    let sinks = (s.wall_seconds - stepping) / steps as f64;
    let bytes = if how == "none" {
        0
    } else {
        std::fs::metadata(rrd)?.len()
    };
    Ok((per_step, sinks, bytes))
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 3 {
        return Err("usage: rerun_cost CASE STEPS INTERVAL [REPEATS]".into());
    }
    let scene = Scene::load(Path::new(&args[0]), &[])?;
    let steps: usize = args[1].parse()?;
    let interval: usize = args[2].parse::<usize>()?.max(1);
    let repeats: usize = args.get(3).map_or(Ok(3), |r| r.parse())?;
    let rrd = std::env::temp_dir().join(format!("imps-rerun-cost-{}.rrd", std::process::id()));
    let hows = ["none", "direct", "background"];
    let mut results = vec![(Vec::new(), Vec::new(), 0u64); hows.len()];
    for _ in 0..repeats {
        for (k, how) in hows.iter().enumerate() {
            let (step, sinks, bytes) = imps::with_dimension!(scene.case.dimension, D => {
                run::<D>(&scene, steps, interval, how, &rrd)
            })?;
            results[k].0.push(step);
            results[k].1.push(sinks);
            results[k].2 = bytes;
        }
    }
    // Interval frames and the final state when it is off the interval.
    let frames = steps / interval + usize::from(steps % interval != 0);
    for (how, (step, sinks, bytes)) in hows.iter().zip(results) {
        let (step, sinks) = (median(step), median(sinks));
        print!(
            "{how}: step {:.3} ms, outside the step {:.4} ms per step ({:.2}% of a step)",
            1e3 * step,
            1e3 * sinks,
            100.0 * sinks / step
        );
        if bytes > 0 {
            print!(", {bytes} bytes for {frames} frames and {steps} steps");
        }
        println!();
    }
    let _ = std::fs::remove_file(&rrd);
    Ok(())
}
