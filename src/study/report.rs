//! `imps study --report DIR... -o FILE`: a Markdown report of study directories: for each,
//! the command, the machine, a table of every combination, the plots, and a reading of
//! the trade-offs in numbers (each swept value against the first, the Pareto front, the
//! fitted order, the precomputation against the run).

use super::table::{convergence, median, pareto, short_key, Combo, Study};
use std::fmt::Write as _;
use std::path::{Component, Path, PathBuf};

/// `path` relative to the directory `base` (both made absolute), with `/` separators.
fn relative(path: &Path, base: &Path) -> String {
    let abs = |p: &Path| std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
    let (p, b) = (abs(path), abs(base));
    let pc: Vec<Component> = p.components().collect();
    let bc: Vec<Component> = b.components().collect();
    let common = pc.iter().zip(&bc).take_while(|(a, b)| a == b).count();
    let mut parts: Vec<String> = vec!["..".into(); bc.len() - common];
    parts.extend(
        pc[common..]
            .iter()
            .map(|c| c.as_os_str().to_string_lossy().into_owned()),
    );
    parts.join("/")
}

/// A figure as printed: percent of `rho g H` for the hydrostatic fractions, `Z/L` as is.
fn show(primary: &str, v: f64) -> String {
    if primary == "front_rms" || primary == "front_lead_T" {
        format!("{v:.4}")
    } else {
        format!("{:.2}%", v * 100.0)
    }
}

fn unit(primary: &str) -> &'static str {
    if primary == "front_rms" {
        "Z/L"
    } else {
        "% of rho g H"
    }
}

/// The combination equal to `c` except for the keys of sweep `sweep`, which take `values`.
fn partner<'a>(
    combos: &'a [Combo],
    c: &Combo,
    keys: &[String],
    values: &[String],
) -> Option<&'a Combo> {
    combos.iter().find(|o| {
        o.settings.iter().zip(&c.settings).all(|((k, v), (_, w))| {
            match keys.iter().position(|x| x == k) {
                Some(j) => v == &values[j],
                None => v == w,
            }
        })
    })
}

/// The reading of one study: each swept value against the sweep's first, as medians over
/// the matching settings of the other keys.
fn reading(study: &Study, combos: &[Combo], primary: Option<&str>) -> String {
    let mut out = String::new();
    let ok: Vec<&Combo> = combos.iter().filter(|c| c.ok > 0).collect();
    if ok.is_empty() {
        return "No run finished.\n".into();
    }
    for sweep in &study.plan.sweeps {
        let name: Vec<String> = sweep.keys.iter().map(|k| short_key(k)).collect();
        let first = &sweep.values[0];
        for values in &sweep.values[1..] {
            let mut time = Vec::new();
            let mut err = Vec::new();
            let mut pre = Vec::new();
            for c in &ok {
                let mine: Vec<&String> = sweep
                    .keys
                    .iter()
                    .filter_map(|k| c.settings.iter().find(|(x, _)| x == k).map(|(_, v)| v))
                    .collect();
                if mine != values.iter().collect::<Vec<_>>() {
                    continue;
                }
                let Some(base) = partner(combos, c, &sweep.keys, first).filter(|b| b.ok > 0) else {
                    continue;
                };
                if base.seconds_per_step > 0.0 {
                    time.push(c.seconds_per_step / base.seconds_per_step);
                }
                pre.push(c.precompute_seconds - base.precompute_seconds);
                if let Some(p) = primary {
                    if let (Some(a), Some(b)) = (c.figure(p), base.figure(p)) {
                        err.push((a.mean, b.mean));
                    }
                }
            }
            if time.is_empty() {
                continue;
            }
            let _ = write!(
                out,
                "- `{}` = `{}` against `{}`: time per step x{:.2}",
                name.join(":"),
                values.join(":"),
                first.join(":"),
                median(&time)
            );
            if let (Some(p), false) = (primary, err.is_empty()) {
                let a = median(&err.iter().map(|e| e.0).collect::<Vec<_>>());
                let b = median(&err.iter().map(|e| e.1).collect::<Vec<_>>());
                let _ = write!(out, ", error {} against {}", show(p, a), show(p, b));
            }
            let dp = median(&pre);
            if dp.abs() > 0.005 {
                let _ = write!(out, ", precomputation {dp:+.2} s");
            }
            let _ = writeln!(out, " (median over {} matching setting(s)).", time.len());
        }
    }
    if let Some(p) = primary {
        let with: Vec<&&Combo> = ok.iter().filter(|c| c.figure(p).is_some()).collect();
        let by = |f: &dyn Fn(&Combo) -> f64| {
            with.iter()
                .min_by(|a, b| f(a).total_cmp(&f(b)))
                .map(|c| (**c).clone())
        };
        if let (Some(fast), Some(best)) = (
            by(&|c| c.seconds_per_step),
            by(&|c| c.figure(p).map_or(f64::INFINITY, |s| s.mean)),
        ) {
            let _ = writeln!(
                out,
                "- Fastest: `{}` ({:.2} ms per step, error {}); most accurate: `{}` (error {}, {:.2} ms per step).",
                fast.label(),
                fast.seconds_per_step * 1e3,
                show(p, fast.figure(p).map_or(0.0, |s| s.mean)),
                best.label(),
                show(p, best.figure(p).map_or(0.0, |s| s.mean)),
                best.seconds_per_step * 1e3
            );
        }
        let front: Vec<String> = pareto(combos, p)
            .iter()
            .map(|&i| format!("`{}`", combos[i].label()))
            .collect();
        let _ = writeln!(
            out,
            "- Pareto front (no setting both faster and more accurate): {}.",
            front.join(", ")
        );
        for s in convergence(&study.plan, combos, p) {
            if let Some(order) = s.order {
                let pts: Vec<String> = s
                    .points
                    .iter()
                    .map(|q| format!("{} at l = {}", show(p, q.1), q.0))
                    .collect();
                let _ = writeln!(
                    out,
                    "- Convergence, `{}`: fitted order {order:.2} ({}).",
                    s.series,
                    pts.join(", ")
                );
            }
        }
    }
    let shares: Vec<f64> = ok
        .iter()
        .filter(|c| c.precompute_seconds > 0.0 && c.seconds_per_step > 0.0)
        .map(|c| {
            c.precompute_seconds / (c.precompute_seconds + c.seconds_per_step * c.steps as f64)
        })
        .collect();
    if !shares.is_empty() {
        let lo = shares.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = shares.iter().copied().fold(0.0, f64::max);
        let _ = writeln!(
            out,
            "- The precomputation is {:.0}-{:.0}% of precomputation plus stepping where it runs (runs of {} steps).",
            lo * 100.0,
            hi * 100.0,
            steps_range(combos)
        );
    }
    let failed: Vec<String> = combos
        .iter()
        .filter(|c| c.ok < c.runs)
        .map(|c| {
            format!(
                "`{}` ({} of {} failed: {})",
                c.label(),
                c.runs - c.ok,
                c.runs,
                c.failure.clone().unwrap_or_default()
            )
        })
        .collect();
    if !failed.is_empty() {
        let _ = writeln!(out, "- Runs that did not finish: {}.", failed.join("; "));
    }
    out
}

/// The steps of the combinations that ran: `1500`, or `750-3000` when they differ.
fn steps_range(combos: &[Combo]) -> String {
    let steps = combos.iter().filter(|c| c.ok > 0).map(|c| c.steps);
    match (steps.clone().min(), steps.max()) {
        (Some(a), Some(b)) if a != b => format!("{a}-{b}"),
        (Some(a), _) => a.to_string(),
        _ => "0".into(),
    }
}

/// The table of one study: a row per combination.
fn table(combos: &[Combo], primary: Option<&str>, keys: &[String]) -> String {
    let mut out = String::new();
    let heads: Vec<String> = keys.iter().map(|k| format!("`{}`", short_key(k))).collect();
    let acc_heads = match primary {
        Some("near_wall_rms") => vec![
            "near-wall RMS, mean ± std (min-max)",
            "bulk RMS",
            "near-wall bias",
            "first-layer bias",
            "near-wall spacing [l]",
        ],
        Some(_) => vec!["front RMS [Z/L], mean ± std (min-max)", "lead [T]"],
        None => vec![],
    };
    let _ = writeln!(
        out,
        "| {} | particles | {}{}ms/step | us/particle-step | precompute [s] | PPE it | peak MB | finished |",
        heads.join(" | "),
        acc_heads.join(" | "),
        if acc_heads.is_empty() { "" } else { " | " }
    );
    let cols = keys.len() + acc_heads.len() + 7;
    let _ = writeln!(out, "|{}", "---|".repeat(cols));
    for c in combos {
        let vals: Vec<String> = c.settings.iter().map(|(_, v)| format!("`{v}`")).collect();
        let mut acc: Vec<String> = Vec::new();
        if let Some(p) = primary {
            let f = |k: &str| c.figure(k).map_or("-".into(), |s| show(p, s.mean));
            acc.push(c.figure(p).map_or("-".into(), |s| {
                format!(
                    "{} ± {} ({}-{})",
                    show(p, s.mean),
                    show(p, s.std),
                    show(p, s.min),
                    show(p, s.max)
                )
            }));
            if p == "near_wall_rms" {
                acc.push(f("bulk_rms"));
                acc.push(f("near_wall_bias"));
                acc.push(f("first_layer_bias"));
                acc.push(
                    c.figure("near_wall_spacing")
                        .map_or("-".into(), |s| format!("{:.3}", s.mean)),
                );
            } else {
                acc.push(
                    c.figure("front_lead_T")
                        .map_or("-".into(), |s| format!("{:+.3}", s.mean)),
                );
            }
        }
        let _ = writeln!(
            out,
            "| {} | {} | {}{}{:.3} | {:.3} | {:.2} | {:.1} | {:.0} | {}/{} |",
            vals.join(" | "),
            c.particles,
            acc.join(" | "),
            if acc.is_empty() { "" } else { " | " },
            c.seconds_per_step * 1e3,
            c.us_per_particle_step,
            c.precompute_seconds,
            c.ppe_iterations_mean,
            c.peak_memory_mb,
            c.ok,
            c.runs
        );
    }
    out
}

/// What `--report` wrote.
#[derive(Debug, serde::Serialize)]
pub struct Written {
    pub report: PathBuf,
    pub figures: Vec<PathBuf>,
}

/// Write the report of `dirs` to `output`, copying each study's plots into `figures`
/// (named `<study dir name>-<plot>.png`); `command` is the command that made the report.
pub fn write_report(
    dirs: &[PathBuf],
    output: &Path,
    figures: &Path,
    command: &str,
    preface: Option<&str>,
) -> Result<Written, String> {
    let base = output.parent().unwrap_or(Path::new(".")).to_path_buf();
    std::fs::create_dir_all(figures)
        .map_err(|e| format!("cannot create {}: {e}", figures.display()))?;
    let here = super::machine::Machine::here();
    let mut md = String::from("# Accuracy against time\n\n");
    let _ = writeln!(
        md,
        "Generated by `{command}` on {} from {} study director{}: do not edit by hand; \
         rerun the study commands below and then this one (docs/study.md).\n",
        here.date,
        dirs.len(),
        if dirs.len() == 1 { "y" } else { "ies" }
    );
    if let Some(p) = preface {
        md.push_str(p.trim_end());
        md.push_str("\n\n");
    }
    let mut copied = Vec::new();
    for dir in dirs {
        let study = Study::load(dir)?;
        let combos = study.combos();
        let primary = study.primary();
        let name = dir
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "study".into());
        let meta: serde_json::Value = std::fs::read_to_string(dir.join("study.json"))
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok())
            .unwrap_or_default();
        let keys: Vec<String> = study.plan.keys().iter().map(|k| format!("`{k}`")).collect();
        let _ = writeln!(md, "## `{}`: {}\n", study.plan.case_name, keys.join(", "));
        let _ = writeln!(md, "```sh\n{}\n```\n", study.plan.command);
        let m = &meta["machine"];
        let _ = writeln!(
            md,
            "{} runs ({} combinations x {} start(s) x {} repeat(s)), {} thread(s) each, {} steps; \
             accuracy by the `{}` analysis{}. Ran on {} ({} logical CPUs, {} GB), `imps` {} ({}, {} build), collected {}.\n",
            study.plan.runs(),
            study.plan.combos(),
            study.plan.starts,
            study.plan.repeat,
            study.plan.threads,
            steps_range(&combos),
            study.plan.analysis,
            primary.map_or(String::new(), |p| format!(" (errors in {})", unit(p))),
            m["cpu"].as_str().unwrap_or("?"),
            m["logical_cpus"],
            m["memory_gb"],
            m["imps_version"].as_str().unwrap_or("?"),
            m["commit"].as_str().unwrap_or("?"),
            m["profile"].as_str().unwrap_or("?"),
            m["date"].as_str().unwrap_or("?"),
        );
        // The analyses' words, counted: which free-surface fit the runs used, and so on.
        let mut notes: std::collections::BTreeMap<(&str, &str), usize> = Default::default();
        for r in &study.results {
            for (k, v) in &r.notes {
                *notes.entry((k.as_str(), v.as_str())).or_default() += 1;
            }
        }
        if !notes.is_empty() {
            let words: Vec<String> = notes
                .iter()
                .map(|((k, v), n)| format!("`{k}` = {v} ({n} run(s))"))
                .collect();
            let _ = writeln!(md, "Analysis notes: {}.\n", words.join("; "));
        }
        if !study.missing.is_empty() {
            let _ = writeln!(
                md,
                "**{} run(s) have no result** (indices {:?}).\n",
                study.missing.len(),
                study.missing
            );
        }
        md.push_str(&table(&combos, primary, &study.plan.keys()));
        md.push('\n');
        md.push_str(&reading(&study, &combos, primary));
        md.push('\n');
        for plot in ["error_vs_time", "convergence", "spread", "phases"] {
            let src = dir.join(format!("{plot}.png"));
            if !src.exists() {
                continue;
            }
            let dst = figures.join(format!("{name}-{plot}.png"));
            std::fs::copy(&src, &dst).map_err(|e| format!("cannot copy {}: {e}", src.display()))?;
            let _ = writeln!(md, "![{plot}]({})\n", relative(&dst, &base));
            copied.push(dst);
        }
    }
    std::fs::write(output, md).map_err(|e| format!("cannot write {}: {e}", output.display()))?;
    Ok(Written {
        report: output.to_path_buf(),
        figures: copied,
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn relative_paths() {
        assert_eq!(
            super::relative("/a/b/c.png".as_ref(), "/a".as_ref()),
            "b/c.png"
        );
        assert_eq!(
            super::relative("/a/b/c.png".as_ref(), "/a/d".as_ref()),
            "../b/c.png"
        );
    }
}
