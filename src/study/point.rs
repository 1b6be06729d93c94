//! One run of a study (`imps study --point K --out DIR`): the point's scene run on a pool
//! of the plan's threads, judged by the case's analysis, its cost measured; the result is
//! `DIR/points/K.json`.

use super::plan::{Plan, Point};
use crate::analysis::dam_break::{load_datasets, run_dam_break};
use crate::analysis::{hydrostatic_report, Averages};
use crate::io::summary::Summary;
use crate::mps::Simulation;
use crate::run::{run_dim, RunOptions};
use crate::scene::Scene;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::time::Instant;

/// The dam-break dataset the study's `front_rms` is measured against (the experiment at
/// the case's aspect ratio; the others are kept as further columns).
pub const DAM_BREAK_REFERENCE: &str = "martin_moyce_1952_225";

/// What one run cost.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct Cost {
    pub particles: usize,
    pub steps: usize,
    pub threads: usize,
    /// The corrected model's precomputation (dummies and `C_m` grid) [s].
    pub precompute_seconds: f64,
    /// The whole run: building the scene, the precomputation, the steps, the analysis [s].
    pub run_seconds: f64,
    /// Seconds per step of the stepping alone, and per fluid particle and step [us].
    pub seconds_per_step: f64,
    pub us_per_particle_step: f64,
    /// Seconds per step of each phase of the step.
    pub phases: BTreeMap<String, f64>,
    pub ppe_iterations_mean: f64,
    pub ppe_iterations_max: usize,
    /// The process's peak resident memory [MB] (`VmHWM`).
    pub peak_memory_mb: f64,
}

/// Whether a run stayed sound.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct Stability {
    /// No error, no non-finite value, no particle outside the wall.
    pub stable: bool,
    pub escaped: usize,
    pub non_finite: usize,
    pub max_speed: f64,
    pub median_speed: f64,
    pub ppe_unconverged_steps: usize,
}

/// `DIR/points/K.json`: one run's settings, accuracy, stability and cost.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct PointResult {
    pub index: usize,
    pub combo: usize,
    pub start: usize,
    pub repeat: usize,
    /// Every swept key's value.
    pub settings: BTreeMap<String, String>,
    /// The machine that ran it: host name and CPU model (a study's points may run on many).
    pub host: String,
    pub cpu: String,
    /// The start's lattice offset (none: the case's own).
    pub lattice_offset: Option<Vec<f64>>,
    /// `ok`, or `failed` (the run stopped: `error` says why).
    pub status: String,
    pub error: Option<String>,
    /// The analysis' figures, fractions of `rho g H` (hydrostatic) or of `L` (dam break).
    pub accuracy: BTreeMap<String, f64>,
    /// Facts of the analysis that are not numbers (the surface fit used).
    pub notes: BTreeMap<String, String>,
    pub stability: Stability,
    pub cost: Cost,
}

/// The peak resident memory of this process [MB] (Linux `VmHWM`; 0 elsewhere).
pub fn peak_memory_mb() -> f64 {
    super::machine::peak_memory_bytes().map_or(0.0, |b| b as f64 / 1048576.0)
}

fn cost_of(summary: &Summary, threads: usize) -> Cost {
    let steps = summary.steps.max(1) as f64;
    Cost {
        particles: summary.particles,
        steps: summary.steps,
        threads,
        precompute_seconds: summary
            .precompute
            .as_ref()
            .map_or(0.0, |p| p.dummy_seconds + p.grid_seconds),
        run_seconds: 0.0,
        seconds_per_step: summary.us_per_particle_step * summary.particles as f64 * 1e-6,
        us_per_particle_step: summary.us_per_particle_step,
        phases: summary
            .seconds_per_phase
            .iter()
            .map(|(k, v)| (k.clone(), v / steps))
            .collect(),
        ppe_iterations_mean: summary.ppe_iterations_mean,
        ppe_iterations_max: summary.ppe_iterations_max,
        peak_memory_mb: 0.0,
    }
}

fn stability_of(summary: &Summary) -> Stability {
    Stability {
        stable: summary.error.is_none()
            && summary.non_finite == 0
            && summary.escaped == 0
            && summary.max_speed.is_finite(),
        escaped: summary.escaped,
        non_finite: summary.non_finite,
        max_speed: summary.max_speed,
        median_speed: summary.median_speed,
        ppe_unconverged_steps: summary.ppe_unconverged_steps,
    }
}

/// The mean signed error of the averaged pressure against `rho g (y_s - y_avg)` over the
/// first layer (wall distance below `1.5 l`, deeper than `re` below `y_s`), a fraction of
/// `rho g H`: how the wall's share of the number density biases the pressure next to it.
fn first_layer_bias<const D: usize, F: crate::geometry::ImplicitField<D>>(
    sim: &Simulation<D, F>,
    avg: Averages<'_>,
    surface: f64,
    depth: f64,
) -> f64 {
    let s = sim.settings();
    let rho_g = s.density * s.gravity_norm();
    let errors: Vec<f64> = (0..sim.particles().len())
        .filter(|&i| {
            sim.wall_samples()[i].distance < 1.5 * s.spacing
                && sim.particles().position[i][D - 1] < surface - s.re
        })
        .map(|i| (avg.pressure[i] - rho_g * (surface - avg.height[i])) / (rho_g * depth))
        .collect();
    errors.iter().sum::<f64>() / errors.len().max(1) as f64
}

/// Run a hydrostatic point: the near-wall and bulk RMS of the time-averaged pressure, the
/// bias, the first layer's bias and the near-wall spacing.
fn hydrostatic<const D: usize>(
    scene: &Scene,
    opts: RunOptions,
    r: &mut PointResult,
) -> Result<Summary, crate::run::RunError> {
    let res = run_dim::<D>(scene, opts)?;
    let avg = res.averages();
    let (h, _) = hydrostatic_report(&res.simulation, avg);
    if h.near_wall == 0 {
        // No figure rather than a zero error (a run too short to settle, a tank too small).
        r.notes.insert(
            "near_wall".into(),
            "no particle within re of the wall below the surface".into(),
        );
        return Ok(res.summary);
    }
    let mut put = |k: &str, v: f64| {
        r.accuracy.insert(k.into(), v);
    };
    put("near_wall_rms", h.rms_averaged);
    put("near_wall_rms_instantaneous", h.rms_instantaneous);
    put("bulk_rms", h.rms_bulk);
    put("near_wall_bias", h.bias_averaged);
    if let Some(a) = avg {
        put(
            "first_layer_bias",
            first_layer_bias(&res.simulation, a, h.surface_height, h.depth),
        );
    }
    put("near_wall_spacing", h.mean_nn_near_wall);
    put("near_wall_spacing_std", h.std_nn_near_wall);
    put("close_fraction", h.close_fraction);
    put("bottom_rms", h.rms_bottom);
    put("surface_height", h.surface_height);
    if let Ok(serde_json::Value::Object(m)) = serde_json::to_value(&h) {
        for (k, v) in m {
            if let (true, Some(s)) = (k.starts_with("surface_fit"), v.as_str()) {
                r.notes.insert(k, s.to_string());
            } else if k.starts_with("surface_fit") {
                if let Some(x) = v.as_f64() {
                    r.accuracy.insert(k, x);
                }
            }
        }
    }
    Ok(res.summary)
}

/// Run point `index` of `plan` and return its result; a run that stops (diverges) is a
/// result with status `failed`, an invalid point an error.
pub fn run_point(plan: &Plan, index: usize) -> Result<PointResult, String> {
    let p: Point = plan.point(index).ok_or_else(|| {
        format!(
            "the plan has {} runs: no point {index} (0 to {})",
            plan.runs(),
            plan.runs().saturating_sub(1)
        )
    })?;
    let scene = plan.scene(&p).map_err(|e| e.to_string())?;
    let mut r = PointResult {
        index,
        combo: p.combo,
        start: p.start,
        repeat: p.repeat,
        settings: p.settings.iter().cloned().collect(),
        lattice_offset: p.lattice_offset.clone(),
        host: super::machine::host_name(),
        cpu: super::machine::cpu_model(),
        ..PointResult::default()
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(plan.threads)
        .build()
        .map_err(|e| format!("cannot start {} threads: {e}", plan.threads))?;
    let opts = RunOptions {
        steps: plan.steps,
        ..RunOptions::default()
    };
    let clock = Instant::now();
    let ran = pool.install(|| match plan.analysis.as_str() {
        "hydrostatic" => {
            // The flag, else the case's `output.average_last` (0 here), else 100 steps.
            let average_last = match (plan.average_last, scene.case.output.average_last) {
                (0, 0) => 100,
                (k, _) => k,
            };
            let opts = RunOptions {
                average_last,
                ..opts
            };
            crate::with_dimension!(scene.case.dimension, D => hydrostatic::<D>(&scene, opts, &mut r))
        }
        "dam_break" => {
            let dir = plan
                .data_dir
                .clone()
                .map(std::path::PathBuf::from)
                .unwrap_or_else(crate::analysis::dam_break::default_data_dir);
            let data = load_datasets(&dir).map_err(|e| crate::run::RunError::Io(std::io::Error::other(e)))?;
            let run = run_dam_break(&scene, opts, &data)?;
            for c in &run.report.comparisons {
                let key = if c.dataset == DAM_BREAK_REFERENCE {
                    "front_rms".to_string()
                } else {
                    format!("front_rms_{}", c.dataset)
                };
                r.accuracy.insert(key, c.rms);
            }
            if let Some(c) = run.report.against(DAM_BREAK_REFERENCE) {
                r.accuracy.insert("front_lead_T".into(), c.lead_t);
            }
            Ok(run.report.summary)
        }
        _ => crate::run::run_case(&scene, opts),
    });
    match ran {
        Ok(summary) => {
            r.status = if summary.error.is_some() {
                "failed"
            } else {
                "ok"
            }
            .into();
            r.error = summary.error.clone();
            r.stability = stability_of(&summary);
            r.cost = cost_of(&summary, plan.threads);
        }
        Err(e) => {
            r.status = "failed".into();
            r.error = Some(e.to_string());
            r.accuracy.clear();
        }
    }
    r.cost.threads = plan.threads;
    r.cost.run_seconds = clock.elapsed().as_secs_f64();
    r.cost.peak_memory_mb = peak_memory_mb();
    Ok(r)
}

/// The result file of point `index` in `dir`.
pub fn result_path(dir: &std::path::Path, index: usize) -> std::path::PathBuf {
    dir.join("points").join(format!("{index:05}.json"))
}

/// Write a result atomically (a half-written file never looks like a result).
pub fn write_result(dir: &std::path::Path, r: &PointResult) -> Result<(), String> {
    let path = result_path(dir, r.index);
    let tmp = path.with_extension("json.tmp");
    let text = serde_json::to_string_pretty(r).map_err(|e| e.to_string())? + "\n";
    std::fs::write(&tmp, text)
        .and_then(|_| std::fs::rename(&tmp, &path))
        .map_err(|e| format!("cannot write {}: {e}", path.display()))
}
