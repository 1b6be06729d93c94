//! `imps study`: what accuracy costs in time (docs/study.md). A study sweeps case keys,
//! runs every combination over several initial lattices (`--starts`, the spread of the
//! accuracy figures) and repeats (`--repeat`, the timing's median), and writes
//! `study.csv`, `study.json` and plots; `--report` turns study directories into a
//! Markdown report.
//!
//! Every run is a separate process (`imps study --point K --out DIR`), given only the
//! plan `DIR/plan.json` and writing `DIR/points/K.json`: its timing and peak memory are its
//! own, and the same command runs under `--jobs N` locally or as a task of any batch
//! engine (`--emit-jobs`), whose results `--collect` merges.

pub mod machine;
pub mod plan;
#[cfg(feature = "figures")]
pub mod plots;
pub mod point;
pub mod report;
pub mod table;

pub use plan::{Plan, Sweep};
pub use point::{run_point, PointResult};
pub use table::Study;

use std::path::{Path, PathBuf};
use std::process::Command;

/// Quote `s` for a POSIX shell (single quotes).
pub fn shell_quote(s: &str) -> String {
    if !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./=:,+@%".contains(c))
    {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}

/// The command that runs point `index` of the study in `dir` with the program `exe`.
pub fn point_command(exe: &Path, dir: &Path, index: usize) -> Vec<String> {
    vec![
        exe.display().to_string(),
        "study".into(),
        "--point".into(),
        index.to_string(),
        "--out".into(),
        dir.display().to_string(),
    ]
}

/// `--emit-jobs FILE`: one shell command per run, each self-contained (absolute paths;
/// the plan holds the case's text) and writing its own result file.
pub fn emit_jobs(plan: &Plan, exe: &Path, dir: &Path, file: &Path) -> Result<usize, String> {
    let dir = std::path::absolute(dir).map_err(|e| e.to_string())?;
    let exe = std::path::absolute(exe).map_err(|e| e.to_string())?;
    let lines: Vec<String> = (0..plan.runs())
        .map(|i| {
            point_command(&exe, &dir, i)
                .iter()
                .map(|a| shell_quote(a))
                .collect::<Vec<_>>()
                .join(" ")
        })
        .collect();
    std::fs::write(file, lines.join("\n") + "\n")
        .map_err(|e| format!("cannot write {}: {e}", file.display()))?;
    Ok(lines.len())
}

/// Run every point of the plan in `dir` that has no result yet, `jobs` at a time, each a
/// child process `exe study --point K`; a child's standard error goes to
/// `DIR/points/K.log`. `done(k, total)` is called as runs end. A child that ends without a
/// result leaves a `failed` result naming its exit status.
pub fn run_local(
    plan: &Plan,
    exe: &Path,
    dir: &Path,
    jobs: usize,
    done: &(dyn Fn(usize, usize) + Sync),
) -> Result<(), String> {
    let todo: Vec<usize> = (0..plan.runs())
        .filter(|&i| !point::result_path(dir, i).exists())
        .collect();
    let next = std::sync::atomic::AtomicUsize::new(0);
    let finished = std::sync::atomic::AtomicUsize::new(0);
    let failures = std::sync::Mutex::new(Vec::<String>::new());
    std::thread::scope(|s| {
        for _ in 0..jobs.max(1).min(todo.len().max(1)) {
            s.spawn(|| loop {
                let k = next.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                let Some(&i) = todo.get(k) else { break };
                if let Err(e) = run_child(plan, exe, dir, i) {
                    failures.lock().unwrap_or_else(|e| e.into_inner()).push(e);
                }
                let n = finished.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1;
                done(n, todo.len());
            });
        }
    });
    let failures = failures.into_inner().unwrap_or_default();
    match failures.first() {
        Some(e) => Err(e.clone()),
        None => Ok(()),
    }
}

/// One child run; its result file, or a `failed` result when it wrote none.
fn run_child(plan: &Plan, exe: &Path, dir: &Path, index: usize) -> Result<(), String> {
    let cmd = point_command(exe, dir, index);
    let log = dir.join("points").join(format!("{index:05}.log"));
    let stderr =
        std::fs::File::create(&log).map_err(|e| format!("cannot create {}: {e}", log.display()))?;
    let status = Command::new(&cmd[0])
        .args(&cmd[1..])
        .stdout(std::process::Stdio::null())
        .stderr(stderr)
        .status()
        .map_err(|e| format!("cannot start {}: {e}", cmd[0]))?;
    if point::result_path(dir, index).exists() {
        return Ok(());
    }
    let tail = std::fs::read_to_string(&log).unwrap_or_default();
    let p = plan.point(index).ok_or("no such point")?;
    let r = PointResult {
        index,
        combo: p.combo,
        start: p.start,
        repeat: p.repeat,
        settings: p.settings.into_iter().collect(),
        lattice_offset: p.lattice_offset,
        status: "failed".into(),
        error: Some(format!(
            "the run ended with {status} and no result: {}",
            tail.lines().last().unwrap_or("")
        )),
        ..PointResult::default()
    };
    point::write_result(dir, &r)
}

/// What `--collect` (and a local study) wrote.
#[derive(Debug, serde::Serialize)]
pub struct Collected {
    pub dir: PathBuf,
    pub runs: usize,
    pub ok: usize,
    pub failed: usize,
    pub missing: Vec<usize>,
    pub files: Vec<PathBuf>,
}

/// Merge the results in `dir` into `study.csv`, `study.json` (the machine, the plan, each
/// combination's figures, the Pareto front, the convergence) and the plots.
pub fn collect(dir: &Path) -> Result<Collected, String> {
    let study = Study::load(dir)?;
    let csv = dir.join("study.csv");
    study
        .write_csv(&csv)
        .map_err(|e| format!("cannot write {}: {e}", csv.display()))?;
    let combos = study.combos();
    let primary = study.primary();
    let hosts: std::collections::BTreeSet<(String, String)> = study
        .results
        .iter()
        .map(|r| (r.host.clone(), r.cpu.clone()))
        .collect();
    let json = serde_json::json!({
        "machine": machine::Machine::here(),
        "hosts": hosts.iter().map(|(h, c)| serde_json::json!({"host": h, "cpu": c})).collect::<Vec<_>>(),
        "case": study.plan.case_name,
        "case_origin": study.plan.case_origin,
        "analysis": study.plan.analysis,
        "primary": primary,
        "sweeps": study.plan.sweeps,
        "set": study.plan.set,
        "repeat": study.plan.repeat,
        "starts": study.plan.starts,
        "steps": study.plan.steps,
        "threads": study.plan.threads,
        "command": study.plan.command,
        "runs": study.plan.runs(),
        "results": study.results.len(),
        "missing": study.missing,
        "combos": combos,
        "pareto": primary.map(|p| table::pareto(&combos, p)),
        "convergence": primary.map(|p| table::convergence(&study.plan, &combos, p)),
    });
    let path = dir.join("study.json");
    std::fs::write(
        &path,
        serde_json::to_string_pretty(&json).map_err(|e| e.to_string())? + "\n",
    )
    .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    #[allow(unused_mut)]
    let mut files = vec![csv, path];
    #[cfg(feature = "figures")]
    files.extend(plots::draw_all(&study, dir).map_err(|e| format!("plots: {e}"))?);
    let ok = study.results.iter().filter(|r| r.status == "ok").count();
    Ok(Collected {
        dir: dir.to_path_buf(),
        runs: study.plan.runs(),
        ok,
        failed: study.results.len() - ok,
        missing: study.missing,
        files,
    })
}
