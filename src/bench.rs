//! `imps bench`: the speed of the step on a set of cases (`docs/performance.md`). Each run
//! is a process of its own (`imps run CASE --out DIR`, `RAYON_NUM_THREADS` set), so the
//! thread count, the peak memory and the precomputation are each run's own; the figures
//! are medians over the repeats, read from each run's `summary.json`.

use crate::io::summary::Summary;
use crate::study::table::{median, Spread};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The cases `imps bench` runs without arguments (issue 14's suite): MPS-Basic's dam
/// break at three resolutions, the paper's case, the sphere, and three wall changes (a
/// radius step, a radius ramp, the piston).
pub const DEFAULT_CASES: [&str; 8] = [
    "cases/bench/dam_break_mps_basic_l025.toml",
    "cases/bench/dam_break_mps_basic_l0125.toml",
    "cases/bench/dam_break_mps_basic_l005.toml",
    "cases/hydrostatic_circle.toml",
    "cases/hydrostatic_sphere.toml",
    "cases/bench/paper_radius_step.toml",
    "cases/bench/paper_radius_ramp.toml",
    "cases/piston_tank.toml",
];

/// What to run.
#[derive(Clone, Debug)]
pub struct BenchPlan {
    pub cases: Vec<PathBuf>,
    pub threads: Vec<usize>,
    pub repeat: usize,
    /// Steps of each run (default: the case's).
    pub steps: Option<usize>,
    pub set: Vec<(String, String)>,
}

/// One case at one thread count: medians over the repeats.
#[derive(Clone, Debug, Serialize)]
pub struct BenchRow {
    pub case: String,
    pub threads: usize,
    pub runs: usize,
    pub particles: usize,
    pub steps: usize,
    pub seconds_per_step: f64,
    pub us_per_particle_step: f64,
    /// The spread of `us_per_particle_step` over the repeats.
    pub us_per_particle_step_min: f64,
    pub us_per_particle_step_max: f64,
    pub ppe_iterations_mean: f64,
    /// Seconds per step in each phase.
    pub phase_seconds_per_step: BTreeMap<String, f64>,
    pub peak_memory_bytes: Option<u64>,
    /// Dummy placement and `C_m` grid of the corrected model [s].
    pub precompute_seconds: Option<f64>,
    /// Wall changes: seconds of `C_m` estimates and merges, and of wall updates, on the
    /// stepping thread, and the longest wait for an exact `C_m` [s].
    pub wall_recompute_seconds: Option<f64>,
    pub wall_update_seconds: Option<f64>,
    pub max_refresh_latency: Option<f64>,
}

/// One run of `case` with `threads` worker threads into `out`.
fn run_once(
    exe: &Path,
    case: &Path,
    threads: usize,
    plan: &BenchPlan,
    out: &Path,
) -> Result<Summary, String> {
    let mut cmd = Command::new(exe);
    cmd.arg("run")
        .arg(case)
        .arg("--quiet")
        .arg("--out")
        .arg(out);
    if let Some(n) = plan.steps {
        cmd.arg("--steps").arg(n.to_string());
    }
    for (k, v) in &plan.set {
        cmd.arg("--set").arg(format!("{k}={v}"));
    }
    let output = cmd
        .env("RAYON_NUM_THREADS", threads.to_string())
        .output()
        .map_err(|e| format!("cannot start {}: {e}", exe.display()))?;
    if !output.status.success() {
        let err = String::from_utf8_lossy(&output.stderr);
        return Err(format!("{}: {}", case.display(), err.trim()));
    }
    let text = std::fs::read_to_string(out.join("summary.json"))
        .map_err(|e| format!("{}: no summary.json: {e}", case.display()))?;
    serde_json::from_str(&text).map_err(|e| format!("{}: summary.json: {e}", case.display()))
}

/// The medians of `runs` of `case` at `threads`.
fn row(case: &Path, threads: usize, runs: &[Summary]) -> BenchRow {
    let med = |f: &dyn Fn(&Summary) -> f64| median(&runs.iter().map(f).collect::<Vec<_>>());
    let opt = |f: &dyn Fn(&Summary) -> Option<f64>| {
        let v: Vec<f64> = runs.iter().filter_map(f).collect();
        (!v.is_empty()).then(|| median(&v))
    };
    let us: Vec<f64> = runs.iter().map(|s| s.us_per_particle_step).collect();
    let spread = Spread::of(&us).unwrap_or_default();
    let first = &runs[0];
    let mut phases = BTreeMap::new();
    for name in first.seconds_per_phase.keys() {
        let per_step = |s: &Summary| {
            s.seconds_per_phase.get(name).copied().unwrap_or(0.0) / s.steps.max(1) as f64
        };
        phases.insert(name.clone(), med(&per_step));
    }
    BenchRow {
        case: case.display().to_string(),
        threads,
        runs: runs.len(),
        particles: first.particles,
        steps: first.steps,
        seconds_per_step: med(&|s| s.wall_seconds / s.steps.max(1) as f64),
        us_per_particle_step: median(&us),
        us_per_particle_step_min: spread.min,
        us_per_particle_step_max: spread.max,
        ppe_iterations_mean: med(&|s| s.ppe_iterations_mean),
        phase_seconds_per_step: phases,
        peak_memory_bytes: opt(&|s| s.peak_memory_bytes.map(|b| b as f64)).map(|b| b as u64),
        precompute_seconds: opt(&|s| {
            s.precompute
                .as_ref()
                .map(|p| p.dummy_seconds + p.grid_seconds)
        }),
        wall_recompute_seconds: opt(&|s| s.wall_updates.as_ref().map(|w| w.recompute_seconds)),
        wall_update_seconds: opt(&|s| s.wall_updates.as_ref().map(|w| w.update_seconds)),
        max_refresh_latency: opt(&|s| s.wall_updates.as_ref().map(|w| w.max_refresh_latency)),
    }
}

/// Run the plan with the program `exe` (this one), runs in `scratch`; `progress(done,
/// total)` after each run. Cases run in turn, the repeats of a case interleaved over the
/// thread counts (drifts of the machine then touch every count alike).
pub fn run(
    plan: &BenchPlan,
    exe: &Path,
    scratch: &Path,
    progress: &dyn Fn(usize, usize),
) -> Result<Vec<BenchRow>, String> {
    if plan.cases.is_empty() || plan.threads.is_empty() || plan.repeat == 0 {
        return Err(
            "nothing to run: give a case, a thread count and a repeat of at least 1".into(),
        );
    }
    if let Some(&t) = plan.threads.iter().find(|&&t| t == 0) {
        return Err(format!("thread count {t}: must be at least 1"));
    }
    for c in &plan.cases {
        if !c.is_file() {
            return Err(format!("case file {} not found", c.display()));
        }
    }
    let total = plan.cases.len() * plan.threads.len() * plan.repeat;
    let mut done = 0;
    let mut rows = Vec::new();
    for case in &plan.cases {
        let mut runs: Vec<Vec<Summary>> = vec![Vec::new(); plan.threads.len()];
        for _ in 0..plan.repeat {
            for (k, &t) in plan.threads.iter().enumerate() {
                let out = scratch.join(format!("run{done}"));
                runs[k].push(run_once(exe, case, t, plan, &out)?);
                let _ = std::fs::remove_dir_all(&out);
                done += 1;
                progress(done, total);
            }
        }
        for (k, &t) in plan.threads.iter().enumerate() {
            rows.push(row(case, t, &runs[k]));
        }
    }
    Ok(rows)
}

/// The rows as a Markdown table.
pub fn table(rows: &[BenchRow]) -> String {
    let mut s = String::from(
        "| case | threads | particles | s/step | us/particle-step (min-max) | PPE it. | peak MiB | precompute s | wall changes s (estimates / updates) |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    let or_dash = |v: Option<String>| v.unwrap_or_else(|| "-".into());
    for r in rows {
        s += &format!(
            "| {} | {} | {} | {:.3e} | {:.3} ({:.3}-{:.3}) | {:.1} | {} | {} | {} |\n",
            r.case,
            r.threads,
            r.particles,
            r.seconds_per_step,
            r.us_per_particle_step,
            r.us_per_particle_step_min,
            r.us_per_particle_step_max,
            r.ppe_iterations_mean,
            or_dash(
                r.peak_memory_bytes
                    .map(|b| format!("{:.0}", b as f64 / 1048576.0))
            ),
            or_dash(r.precompute_seconds.map(|v| format!("{v:.2}"))),
            or_dash(
                r.wall_recompute_seconds
                    .zip(r.wall_update_seconds)
                    .map(|(a, b)| format!("{a:.2} / {b:.2}"))
            ),
        );
    }
    s
}
