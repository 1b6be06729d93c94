//! A recorded run fed to any [`Sink`], as the runner would have fed it: `begin` with the
//! run's facts, `scene` with the wall rebuilt from the attached case file, then the
//! recorded wall updates, step stats and frames in the order they were written, and
//! `finish` with the last frame and the recorded summary. `imps replay FILE.mcap --rrd
//! OUT.rrd` converts a log this way.
//!
//! What a log does not hold stays empty: the dummy particles and the `C_m` grid
//! ([`SceneView`]), the free-surface flags of the particles, and the step stats
//! `ppe_unknowns` and `surface_particles`.

use super::recording::{Event, Recording};
use crate::geometry::Vector;
use crate::io::foxglove::{columns, decode_point_cloud};
use crate::io::summary::Summary;
use crate::io::{field_names, Frame, RunInfo, SceneView, Sink};
use crate::mps::{Particles, StepStats};
use crate::scene::Scene;
use crate::wall_driver::{WallUpdate, WallUpdateStats};
use serde_json::Value;

type Error = Box<dyn std::error::Error + Send + Sync>;

/// A frame's point cloud as particles.
pub fn particles_of<const D: usize>(bytes: &[u8]) -> Result<Particles<D>, Error> {
    let pc = decode_point_cloud(bytes)?;
    let cols = columns(&pc)?;
    let col = |name: &str| -> Result<&Vec<f64>, Error> {
        cols.iter()
            .find(|(n, _)| n == name)
            .map(|(_, c)| c)
            .ok_or_else(|| format!("a frame without the field `{name}`").into())
    };
    let axes = ["x", "y", "z"];
    let x: Vec<&Vec<f64>> = axes[..D].iter().map(|a| col(a)).collect::<Result<_, _>>()?;
    let v: Vec<&Vec<f64>> = axes[..D]
        .iter()
        .map(|a| col(&format!("v{a}")))
        .collect::<Result<_, _>>()?;
    let n = x[0].len();
    let mut p = Particles::<D>::at_rest(
        (0..n)
            .map(|i| Vector::<D>::from_fn(|k, _| x[k][i]))
            .collect(),
    );
    p.velocity = (0..n)
        .map(|i| Vector::<D>::from_fn(|k, _| v[k][i]))
        .collect();
    p.pressure = col("pressure")?.clone();
    p.number_density = col("number_density")?.clone();
    p.id = col("id")?.iter().map(|&i| i as u32).collect();
    Ok(p)
}

fn stats_of(v: &Value) -> StepStats {
    let f = |k: &str| v[k].as_f64().unwrap_or(f64::NAN);
    let u = |k: &str| v[k].as_u64().unwrap_or(0) as usize;
    StepStats {
        step: u("step"),
        time: f("time"),
        dt: f("dt"),
        ppe_iterations: u("ppe_iterations"),
        ppe_residual: f("ppe_residual"),
        ppe_converged: v["ppe_converged"].as_bool().unwrap_or(false),
        max_speed: f("max_speed"),
        ..Default::default()
    }
}

/// Feed `rec` (a log of a `D`-dimensional run) to `sink`.
pub fn feed<const D: usize>(rec: &Recording, sink: &mut dyn Sink<D>) -> Result<(), Error> {
    let scene = Scene::parse(&rec.case_text, "the log's case.toml", "recorded", &[])?;
    let mut setup = scene.build::<D>()?;
    let fact = |k: &str| rec.facts.get(k).cloned().unwrap_or_default();
    let num = |k: &str| fact(k).parse::<f64>().unwrap_or(f64::NAN);
    let recorded: Value = rec.params();
    for (name, p) in recorded.as_object().into_iter().flatten() {
        if let Some(v) = p["value"].as_f64() {
            setup.wall.set_param(name, v)?;
        }
    }
    let info = RunInfo {
        case: fact("case"),
        dimension: D,
        spacing: num("spacing"),
        re: num("re"),
        n0: num("n0"),
        lambda: num("lambda"),
        dt: num("dt"),
        wall_model: fact("wall_model"),
        effects: serde_json::from_str(&fact("effects")).unwrap_or_default(),
        params: setup.wall.params().clone(),
        scheduled: setup.schedule.iter().map(|s| s.0.clone()).collect(),
        fields: field_names(D),
        case_text: rec.case_text.clone(),
        start_step: fact("start_step").parse().unwrap_or(0),
        start_time: num("start_time"),
        particles: fact("particles").parse().unwrap_or(0),
    };
    let bounds =
        crate::scene::plan::correction_region(&scene, &setup.wall, &setup.particles, info.re);
    sink.begin(&info)?;
    sink.scene(&SceneView {
        wall: &setup.wall,
        bounds,
        dummies_raw: &[],
        dummies: &[],
        correction: None,
    })?;
    let mut params = setup.wall.params().clone();
    let mut last: Option<(usize, f64, Particles<D>)> = None;
    for ev in &rec.order {
        match *ev {
            Event::WallUpdate(i) => {
                let u: WallUpdate = serde_json::from_str(&rec.wall_updates[i].text)?;
                for (name, v) in &u.params {
                    params.set(name, *v)?;
                }
                sink.wall_update(&u)?;
            }
            Event::Stats(step) => {
                let v: Value = serde_json::from_str(&rec.stats[&step].text)?;
                let wall: WallUpdateStats =
                    serde_json::from_value(v["wall_updates"].clone()).unwrap_or_default();
                sink.step(&crate::io::StepView {
                    stats: &stats_of(&v),
                    particles: &Particles::at_rest(Vec::new()),
                    particle_count: v["particles"].as_u64().unwrap_or(0) as usize,
                    params: &params,
                    step_seconds: v["step_seconds"].as_f64().unwrap_or(0.0),
                    wall_updates: &wall,
                })?;
            }
            Event::Frame(i) => {
                let f = &rec.frames[i];
                let p = particles_of::<D>(&f.data)?;
                // The attachment's time is exact; the log time is rounded to ns.
                let time = serde_json::from_str::<Value>(&f.attachment)
                    .ok()
                    .and_then(|a| a["time"].as_f64())
                    .unwrap_or(f.log_time as f64 * 1e-9);
                if i + 1 < rec.frames.len() || rec.summary.is_none() {
                    sink.frame(&Frame {
                        step: f.step,
                        time,
                        particles: &p,
                    })?;
                }
                last = Some((f.step, time, p));
            }
        }
    }
    let summary: Summary = match &rec.summary {
        Some(s) => serde_json::from_str(s)?,
        None => Summary::default(),
    };
    let (step, time, particles) = last.unwrap_or((0, 0.0, Particles::at_rest(Vec::new())));
    sink.finish(
        &Frame {
            step,
            time,
            particles: &particles,
        },
        &summary,
    )?;
    Ok(())
}
