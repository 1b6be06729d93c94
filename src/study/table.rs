//! A study's results: the points of `DIR/points/` read back, `study.csv` (one row per
//! run) and the figures of each combination over its starts and repeats.

use super::plan::Plan;
use super::point::{result_path, PointResult};
use serde::Serialize;
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// The plan and the results found for it.
pub struct Study {
    pub plan: Plan,
    /// Results by run index (only the runs that wrote one).
    pub results: Vec<PointResult>,
    /// Runs of the plan with no result file.
    pub missing: Vec<usize>,
}

/// Mean, standard deviation and range of a figure over runs.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Spread {
    pub n: usize,
    pub mean: f64,
    pub std: f64,
    pub min: f64,
    pub max: f64,
}

impl Spread {
    pub fn of(v: &[f64]) -> Option<Self> {
        if v.is_empty() {
            return None;
        }
        let n = v.len() as f64;
        let mean = v.iter().sum::<f64>() / n;
        Some(Self {
            n: v.len(),
            mean,
            std: (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt(),
            min: v.iter().copied().fold(f64::INFINITY, f64::min),
            max: v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        })
    }
}

/// The median of `v` (0 for none).
pub fn median(v: &[f64]) -> f64 {
    let mut s: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    s.sort_by(f64::total_cmp);
    match s.len() {
        0 => 0.0,
        n if n % 2 == 1 => s[n / 2],
        n => 0.5 * (s[n / 2 - 1] + s[n / 2]),
    }
}

/// One combination of swept values over its starts and repeats: accuracy as the spread
/// over the runs that finished, cost as medians.
#[derive(Clone, Debug, Serialize)]
pub struct Combo {
    pub combo: usize,
    pub settings: Vec<(String, String)>,
    pub runs: usize,
    pub ok: usize,
    /// Every accuracy figure's spread over the finished runs.
    pub accuracy: BTreeMap<String, Spread>,
    pub particles: usize,
    pub seconds_per_step: f64,
    pub us_per_particle_step: f64,
    pub precompute_seconds: f64,
    pub run_seconds: f64,
    pub steps: usize,
    pub phases: BTreeMap<String, f64>,
    pub ppe_iterations_mean: f64,
    pub peak_memory_mb: f64,
    /// The first failure's message.
    pub failure: Option<String>,
}

impl Combo {
    /// `key=value ...` of the swept values.
    pub fn label(&self) -> String {
        let s: Vec<String> = self
            .settings
            .iter()
            .map(|(k, v)| format!("{}={v}", short_key(k)))
            .collect();
        s.join(" ")
    }

    /// `key=value ...` of the swept keys in `keys` only ([`super::plan::Plan::label_keys`]).
    pub fn label_with(&self, keys: &[String]) -> String {
        let s: Vec<String> = self
            .settings
            .iter()
            .filter(|(k, _)| keys.contains(k))
            .map(|(k, v)| format!("{}={v}", short_key(k)))
            .collect();
        s.join(" ")
    }

    /// The spread of accuracy figure `key`.
    pub fn figure(&self, key: &str) -> Option<&Spread> {
        self.accuracy.get(key)
    }
}

/// The last segment of a dotted key (`wall.model` -> `model`), unless that is ambiguous
/// in common use (`numerics.ppe.tolerance` -> `ppe.tolerance`).
pub fn short_key(k: &str) -> String {
    let parts: Vec<&str> = k.split('.').collect();
    match parts.as_slice() {
        [.., a, b] if matches!(*a, "ppe" | "correction" | "collision" | "params") => {
            format!("{a}.{b}")
        }
        [.., b] => b.to_string(),
        [] => k.to_string(),
    }
}

impl Study {
    /// Read `DIR/plan.json` and every `DIR/points/*.json`.
    pub fn load(dir: &Path) -> Result<Self, String> {
        let plan = Plan::read(dir)?;
        let mut results = Vec::new();
        let mut missing = Vec::new();
        for i in 0..plan.runs() {
            let path = result_path(dir, i);
            match std::fs::read_to_string(&path) {
                Ok(text) => results.push(
                    serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?,
                ),
                Err(_) => missing.push(i),
            }
        }
        Ok(Self {
            plan,
            results,
            missing,
        })
    }

    /// The accuracy figure plots and the Pareto front use: `near_wall_rms` (hydrostatic),
    /// `front_rms` (dam break); none when only stability is judged.
    pub fn primary(&self) -> Option<&'static str> {
        match self.plan.analysis.as_str() {
            "hydrostatic" => Some("near_wall_rms"),
            "dam_break" => Some("front_rms"),
            _ => None,
        }
    }

    /// Every combination's figures, in combination order.
    pub fn combos(&self) -> Vec<Combo> {
        (0..self.plan.combos())
            .map(|c| {
                let runs: Vec<&PointResult> =
                    self.results.iter().filter(|r| r.combo == c).collect();
                let ok: Vec<&PointResult> =
                    runs.iter().copied().filter(|r| r.status == "ok").collect();
                let keys: BTreeSet<&String> = ok.iter().flat_map(|r| r.accuracy.keys()).collect();
                let accuracy = keys
                    .into_iter()
                    .filter_map(|k| {
                        let v: Vec<f64> = ok
                            .iter()
                            .filter_map(|r| r.accuracy.get(k))
                            .copied()
                            .collect();
                        Spread::of(&v).map(|s| (k.clone(), s))
                    })
                    .collect();
                let med = |f: &dyn Fn(&PointResult) -> f64| {
                    median(&ok.iter().map(|r| f(r)).collect::<Vec<_>>())
                };
                let phase_names: BTreeSet<&String> =
                    ok.iter().flat_map(|r| r.cost.phases.keys()).collect();
                Combo {
                    combo: c,
                    settings: self.plan.settings(c),
                    runs: runs.len(),
                    ok: ok.len(),
                    accuracy,
                    particles: med(&|r| r.cost.particles as f64) as usize,
                    seconds_per_step: med(&|r| r.cost.seconds_per_step),
                    us_per_particle_step: med(&|r| r.cost.us_per_particle_step),
                    precompute_seconds: med(&|r| r.cost.precompute_seconds),
                    run_seconds: med(&|r| r.cost.run_seconds),
                    steps: med(&|r| r.cost.steps as f64) as usize,
                    phases: phase_names
                        .into_iter()
                        .map(|k| {
                            (
                                k.clone(),
                                med(&|r| r.cost.phases.get(k).copied().unwrap_or(0.0)),
                            )
                        })
                        .collect(),
                    ppe_iterations_mean: med(&|r| r.cost.ppe_iterations_mean),
                    peak_memory_mb: ok.iter().map(|r| r.cost.peak_memory_mb).fold(0.0, f64::max),
                    failure: runs.iter().find_map(|r| r.error.clone()),
                }
            })
            .collect()
    }

    /// `study.csv`: one row per run, in run order. Columns: the run's index, combination,
    /// start and repeat, every swept key, the lattice offset, status, host, then the
    /// accuracy figures (the union over runs), stability, cost, the seconds per step of
    /// each phase (`phase_NAME`), and the error message last.
    pub fn write_csv(&self, path: &Path) -> std::io::Result<()> {
        let keys = self.plan.keys();
        let acc: BTreeSet<&String> = self
            .results
            .iter()
            .flat_map(|r| r.accuracy.keys())
            .collect();
        let phases: BTreeSet<&String> = self
            .results
            .iter()
            .flat_map(|r| r.cost.phases.keys())
            .collect();
        // The analyses' words (which free-surface fit, why a figure is missing).
        let notes: BTreeSet<&String> = self.results.iter().flat_map(|r| r.notes.keys()).collect();
        let quote = |s: &str| {
            if s.contains([',', '"', '\n']) {
                format!("\"{}\"", s.replace('"', "\"\""))
            } else {
                s.to_string()
            }
        };
        let mut head: Vec<String> = ["index", "combo", "start", "repeat"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        head.extend(keys.iter().cloned());
        head.extend(["lattice_offset", "status", "host"].map(String::from));
        head.extend(acc.iter().map(|s| s.to_string()));
        head.extend(notes.iter().map(|s| s.to_string()));
        head.extend(
            [
                "stable",
                "escaped",
                "non_finite",
                "max_speed",
                "ppe_unconverged_steps",
                "median_speed",
                "particles",
                "steps",
                "threads",
                "precompute_seconds",
                "run_seconds",
                "seconds_per_step",
                "us_per_particle_step",
                "ppe_iterations_mean",
                "ppe_iterations_max",
                "peak_memory_mb",
            ]
            .map(String::from),
        );
        head.extend(phases.iter().map(|p| format!("phase_{p}")));
        head.push("error".into());
        let mut out = head.iter().map(|h| quote(h)).collect::<Vec<_>>().join(",") + "\n";
        let mut rows: Vec<&PointResult> = self.results.iter().collect();
        rows.sort_by_key(|r| r.index);
        for r in rows {
            let mut row: Vec<String> = vec![
                r.index.to_string(),
                r.combo.to_string(),
                r.start.to_string(),
                r.repeat.to_string(),
            ];
            row.extend(
                keys.iter()
                    .map(|k| r.settings.get(k).cloned().unwrap_or_default()),
            );
            row.push(
                r.lattice_offset
                    .as_ref()
                    .map(|o| {
                        let v: Vec<String> = o.iter().map(|x| format!("{x:.6}")).collect();
                        v.join(" ")
                    })
                    .unwrap_or_default(),
            );
            row.push(r.status.clone());
            row.push(r.host.clone());
            row.extend(acc.iter().map(|k| {
                r.accuracy
                    .get(*k)
                    .map(|v| v.to_string())
                    .unwrap_or_default()
            }));
            row.extend(
                notes
                    .iter()
                    .map(|k| r.notes.get(*k).cloned().unwrap_or_default()),
            );
            let (s, c) = (&r.stability, &r.cost);
            row.extend([
                s.stable.to_string(),
                s.escaped.to_string(),
                s.non_finite.to_string(),
                s.max_speed.to_string(),
                s.ppe_unconverged_steps.to_string(),
                s.median_speed.to_string(),
                c.particles.to_string(),
                c.steps.to_string(),
                c.threads.to_string(),
                c.precompute_seconds.to_string(),
                c.run_seconds.to_string(),
                c.seconds_per_step.to_string(),
                c.us_per_particle_step.to_string(),
                c.ppe_iterations_mean.to_string(),
                c.ppe_iterations_max.to_string(),
                c.peak_memory_mb.to_string(),
            ]);
            row.extend(
                phases
                    .iter()
                    .map(|p| c.phases.get(*p).map(|v| v.to_string()).unwrap_or_default()),
            );
            row.push(r.error.clone().unwrap_or_default());
            out += &(row.iter().map(|v| quote(v)).collect::<Vec<_>>().join(",") + "\n");
        }
        std::fs::write(path, out)
    }
}

/// Combinations on the Pareto front of (seconds per step, `primary` error): none is both
/// at least as fast and at least as accurate with one of the two strictly better.
pub fn pareto(combos: &[Combo], primary: &str) -> Vec<usize> {
    let pts: Vec<(usize, f64, f64)> = combos
        .iter()
        .filter(|c| c.ok > 0)
        .filter_map(|c| Some((c.combo, c.seconds_per_step, c.figure(primary)?.mean)))
        .collect();
    pts.iter()
        .filter(|a| {
            !pts.iter()
                .any(|b| b.1 <= a.1 && b.2 <= a.2 && (b.1 < a.1 || b.2 < a.2))
        })
        .map(|a| a.0)
        .collect()
}

/// The convergence of the `primary` error with the particle spacing `numerics.spacing`:
/// one series per setting of the other swept keys, each with its fitted order (the
/// least-squares slope of `ln error` against `ln l`).
#[derive(Clone, Debug, Serialize)]
pub struct Convergence {
    pub series: String,
    /// `(l, mean error, std over starts)`.
    pub points: Vec<(f64, f64, f64)>,
    pub order: Option<f64>,
}

/// The least-squares slope of `ln y` against `ln x` (two points or more, all positive).
pub fn fitted_order(pts: &[(f64, f64)]) -> Option<f64> {
    let v: Vec<(f64, f64)> = pts
        .iter()
        .filter(|(x, y)| *x > 0.0 && *y > 0.0)
        .map(|(x, y)| (x.ln(), y.ln()))
        .collect();
    if v.len() < 2 {
        return None;
    }
    let n = v.len() as f64;
    let (mx, my) = (
        v.iter().map(|p| p.0).sum::<f64>() / n,
        v.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let sxx: f64 = v.iter().map(|p| (p.0 - mx).powi(2)).sum();
    (sxx > 0.0).then(|| v.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum::<f64>() / sxx)
}

/// The convergence series of a study whose sweeps include `numerics.spacing`.
pub fn convergence(plan: &Plan, combos: &[Combo], primary: &str) -> Vec<Convergence> {
    const SPACING: &str = "numerics.spacing";
    let Some(sweep) = plan
        .sweeps
        .iter()
        .position(|s| s.keys.iter().any(|k| k == SPACING))
    else {
        return Vec::new();
    };
    let partners = &plan.sweeps[sweep].keys;
    let mut series: BTreeMap<String, Vec<(f64, f64, f64)>> = BTreeMap::new();
    for c in combos.iter().filter(|c| c.ok > 0) {
        let (Some(l), Some(e)) = (
            c.settings
                .iter()
                .find(|(k, _)| k == SPACING)
                .and_then(|(_, v)| v.parse::<f64>().ok()),
            c.figure(primary),
        ) else {
            continue;
        };
        let rest: Vec<String> = c
            .settings
            .iter()
            .filter(|(k, _)| !partners.contains(k))
            .map(|(k, v)| format!("{}={v}", short_key(k)))
            .collect();
        series
            .entry(rest.join(" "))
            .or_default()
            .push((l, e.mean, e.std));
    }
    series
        .into_iter()
        .map(|(name, mut points)| {
            points.sort_by(|a, b| a.0.total_cmp(&b.0));
            let xy: Vec<(f64, f64)> = points.iter().map(|p| (p.0, p.1)).collect();
            Convergence {
                series: if name.is_empty() { "all".into() } else { name },
                order: fitted_order(&xy),
                points,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn order_of_a_power_law_and_median() {
        let pts: Vec<(f64, f64)> = [0.02, 0.01, 0.005]
            .iter()
            .map(|&l: &f64| (l, 3.0 * l.powf(1.5)))
            .collect();
        assert!((fitted_order(&pts).unwrap() - 1.5).abs() < 1e-12);
        assert!(fitted_order(&pts[..1]).is_none());
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), 2.5);
    }

    #[test]
    fn short_keys() {
        assert_eq!(short_key("wall.model"), "model");
        assert_eq!(short_key("numerics.ppe.tolerance"), "ppe.tolerance");
        assert_eq!(
            short_key("wall.correction.grid_spacing"),
            "correction.grid_spacing"
        );
    }
}
