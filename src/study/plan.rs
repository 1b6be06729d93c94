//! The plan of a study (`DIR/plan.json`): the case, its sweeps and how often each
//! combination runs. A run of the study is one [`Point`] of the plan, named by its index,
//! so that any process (a local job, a batch engine's task) can run it from the plan
//! alone.

use crate::scene::{Scene, SceneError};
use serde::{Deserialize, Serialize};

/// One `--sweep`: keys swept together (`A:B=a1:b1,a2:b2`) and their values, one entry of
/// `values` per setting, one string per key.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Sweep {
    pub keys: Vec<String>,
    pub values: Vec<Vec<String>>,
}

/// Split `s` at `sep` outside brackets and quotes (`[0.3, 0.5]` stays one value).
fn split_top(s: &str, sep: char) -> Vec<String> {
    let mut parts = vec![String::new()];
    let (mut depth, mut quoted) = (0i32, false);
    for c in s.chars() {
        match c {
            '"' => quoted = !quoted,
            '[' | '{' if !quoted => depth += 1,
            ']' | '}' if !quoted => depth -= 1,
            _ => {}
        }
        if c == sep && depth == 0 && !quoted {
            parts.push(String::new());
        } else if let Some(last) = parts.last_mut() {
            last.push(c);
        }
    }
    parts.into_iter().map(|p| p.trim().to_string()).collect()
}

impl Sweep {
    /// Parse `KEY=V1,V2,...`, or `KEY1:KEY2=A1:A2,B1:B2,...` for keys that change together
    /// (a resolution with its time step). Values are `--set` values: a comma inside
    /// brackets belongs to the value.
    pub fn parse(s: &str) -> Result<Self, String> {
        let (k, v) = s
            .split_once('=')
            .ok_or_else(|| format!("`{s}` is not KEY=V1,V2,..."))?;
        let keys = split_top(k, ':');
        if keys.iter().any(|k| k.is_empty()) {
            return Err(format!("`{s}` has an empty key"));
        }
        let values: Vec<Vec<String>> = split_top(v, ',')
            .iter()
            .map(|setting| split_top(setting, ':'))
            .collect();
        for (n, setting) in values.iter().enumerate() {
            if setting.len() != keys.len() || setting.iter().any(|x| x.is_empty()) {
                return Err(format!(
                    "`{s}`: value {} has {} part(s) for {} key(s) (`{}`)",
                    n + 1,
                    setting.iter().filter(|x| !x.is_empty()).count(),
                    keys.len(),
                    keys.join(":")
                ));
            }
        }
        Ok(Self { keys, values })
    }
}

/// What `imps study` runs: the case text (so the plan stands alone), the fixed `--set`
/// overrides, the sweeps, and the runs of each combination.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Plan {
    /// Where the case came from, its name and text.
    pub case_origin: String,
    pub case_name: String,
    pub case_text: String,
    /// Overrides applied to every run, before the swept values.
    pub set: Vec<(String, String)>,
    pub sweeps: Vec<Sweep>,
    /// Runs of each setting for timing (`--repeat`) and initial lattices for the spread
    /// of the accuracy figures (`--starts`).
    pub repeat: usize,
    pub starts: usize,
    /// Steps per run (default: the case's).
    pub steps: Option<usize>,
    /// Worker threads of each run.
    pub threads: usize,
    /// Steps over which the hydrostatic analysis averages pressure (0: the case's
    /// `output.average_last`, else 100).
    pub average_last: usize,
    /// The analysis judging accuracy: `hydrostatic`, `dam_break` or `stability`.
    pub analysis: String,
    /// The dam-break reference data (`data/dambreak/`).
    pub data_dir: Option<String>,
    /// The command that made the study.
    pub command: String,
}

/// One run of a plan: a combination of swept values, a start and a repeat.
#[derive(Clone, Debug, PartialEq)]
pub struct Point {
    pub index: usize,
    /// The combination of swept values (row-major over the sweeps).
    pub combo: usize,
    pub start: usize,
    pub repeat: usize,
    /// `(key, value)` of every swept key.
    pub settings: Vec<(String, String)>,
    /// The lattice offset of the start (`fluid.lattice_offset`); none: the case's own.
    pub lattice_offset: Option<Vec<f64>>,
}

/// The lattice offset of start `k` (in `l` per axis): start 0 keeps the case's; the others
/// shift it along the additive recurrence of the generalised golden ratio (Roberts' `R_d`
/// sequence), so any number of starts spreads evenly over the unit cell.
pub fn lattice_offset(base: &[f64], k: usize) -> Vec<f64> {
    let d = base.len();
    // phi_d: the positive root of x^(d+1) = x + 1.
    let mut phi = 2.0f64;
    for _ in 0..50 {
        phi = (1.0 + phi).powf(1.0 / (d as f64 + 1.0));
    }
    (0..d)
        .map(|i| (base[i] + k as f64 / phi.powi(i as i32 + 1)).rem_euclid(1.0))
        .collect()
}

impl Plan {
    /// The number of combinations of the swept values.
    pub fn combos(&self) -> usize {
        self.sweeps.iter().map(|s| s.values.len()).product()
    }

    /// The number of runs: combinations times starts times repeats.
    pub fn runs(&self) -> usize {
        self.combos() * self.starts * self.repeat
    }

    /// Every swept key, in sweep order.
    pub fn keys(&self) -> Vec<String> {
        self.sweeps.iter().flat_map(|s| s.keys.clone()).collect()
    }

    /// The keys that name a combination in a plot's label: of each sweep, its keys in
    /// order up to the first set whose values tell the sweep's rows apart (`spacing` for
    /// the zipped `spacing:dt:steps`; `model` and `correction.arrangement` for
    /// `flat:poisson,corrected:poisson,corrected:uniform_grid`).
    pub fn label_keys(&self) -> Vec<String> {
        let mut out = Vec::new();
        for s in &self.sweeps {
            let mut n = 1;
            while n < s.keys.len() {
                let mut rows: Vec<&[String]> = s.values.iter().map(|v| &v[..n]).collect();
                rows.sort();
                rows.dedup();
                if rows.len() == s.values.len() {
                    break;
                }
                n += 1;
            }
            out.extend(s.keys[..n].iter().cloned());
        }
        out
    }

    /// The swept values of combination `combo`.
    pub fn settings(&self, combo: usize) -> Vec<(String, String)> {
        let mut rest = combo;
        let mut picks = vec![0; self.sweeps.len()];
        for (i, s) in self.sweeps.iter().enumerate().rev() {
            picks[i] = rest % s.values.len();
            rest /= s.values.len();
        }
        self.sweeps
            .iter()
            .zip(picks)
            .flat_map(|(s, k)| s.keys.iter().cloned().zip(s.values[k].iter().cloned()))
            .collect()
    }

    /// Run `index`. Repeats are the outer loop: every combination runs once before any
    /// runs again, so a drift of the machine's speed spreads over all of them.
    pub fn point(&self, index: usize) -> Option<Point> {
        if index >= self.runs() {
            return None;
        }
        let combos = self.combos();
        let combo = index % combos;
        let start = (index / combos) % self.starts;
        let repeat = index / (combos * self.starts);
        let lattice_offset = if start == 0 {
            None
        } else {
            let base = self.scene_of(&self.settings(combo), None).ok().map(|s| {
                s.case
                    .fluid
                    .lattice_offset
                    .clone()
                    .unwrap_or_else(|| vec![0.5; s.case.dimension])
            })?;
            Some(lattice_offset(&base, start))
        };
        Some(Point {
            index,
            combo,
            start,
            repeat,
            settings: self.settings(combo),
            lattice_offset,
        })
    }

    fn scene_of(
        &self,
        settings: &[(String, String)],
        offset: Option<&[f64]>,
    ) -> Result<Scene, SceneError> {
        let mut set = self.set.clone();
        set.extend(settings.iter().cloned());
        if let Some(o) = offset {
            let list: Vec<String> = o.iter().map(|x| format!("{x}")).collect();
            set.push((
                "fluid.lattice_offset".into(),
                format!("[{}]", list.join(", ")),
            ));
        }
        Scene::parse(&self.case_text, &self.case_origin, &self.case_name, &set)
    }

    /// The scene of a point: the case with the fixed overrides, the swept values and the
    /// start's lattice offset.
    pub fn scene(&self, p: &Point) -> Result<Scene, SceneError> {
        self.scene_of(&p.settings, p.lattice_offset.as_deref())
    }

    /// Check every combination before anything runs: an error names the setting.
    pub fn validate(&self) -> Result<(), String> {
        if self.repeat == 0 || self.starts == 0 || self.threads == 0 {
            return Err("--repeat, --starts and --threads must be at least 1".into());
        }
        for combo in 0..self.combos() {
            let settings = self.settings(combo);
            self.scene_of(&settings, None).map_err(|e| {
                let s: Vec<String> = settings.iter().map(|(k, v)| format!("{k}={v}")).collect();
                format!("setting {}: {e}", s.join(" "))
            })?;
        }
        Ok(())
    }

    /// Read `DIR/plan.json`.
    pub fn read(dir: &std::path::Path) -> Result<Self, String> {
        let path = dir.join("plan.json");
        let text = std::fs::read_to_string(&path)
            .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
        serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))
    }

    /// Write `DIR/plan.json` (creating DIR).
    pub fn write(&self, dir: &std::path::Path) -> Result<(), String> {
        std::fs::create_dir_all(dir.join("points"))
            .map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
        let text = serde_json::to_string_pretty(self).map_err(|e| e.to_string())? + "\n";
        std::fs::write(dir.join("plan.json"), text)
            .map_err(|e| format!("cannot write {}/plan.json: {e}", dir.display()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sweeps_split_values_at_top_level_commas_and_zip_keys() {
        let s = Sweep::parse("fluid.lattice_offset=[0.3, 0.5],[0.5,0.5]").unwrap();
        assert_eq!(s.values, vec![vec!["[0.3, 0.5]"], vec!["[0.5,0.5]"]]);
        let z = Sweep::parse("numerics.spacing:numerics.dt=0.02:0.004,0.01:0.002").unwrap();
        assert_eq!(z.keys, vec!["numerics.spacing", "numerics.dt"]);
        assert_eq!(z.values[1], vec!["0.01", "0.002"]);
        assert!(Sweep::parse("a:b=1:2,3").is_err());
        assert!(Sweep::parse("novalue").is_err());
        assert!(Sweep::parse("=1,2").is_err());
    }

    #[test]
    fn points_cover_every_combination_start_and_repeat_once() {
        let plan = Plan {
            case_origin: "t".into(),
            case_name: "t".into(),
            case_text: String::new(),
            set: vec![],
            sweeps: vec![
                Sweep::parse("a=1,2,3").unwrap(),
                Sweep::parse("b:c=x:y,z:w").unwrap(),
            ],
            repeat: 2,
            starts: 1,
            steps: None,
            threads: 1,
            average_last: 0,
            analysis: "stability".into(),
            data_dir: None,
            command: String::new(),
        };
        assert_eq!(plan.combos(), 6);
        let mut seen = std::collections::BTreeSet::new();
        for i in 0..plan.runs() {
            let p = plan.point(i).unwrap();
            assert!(seen.insert((p.settings.clone(), p.repeat)));
        }
        assert_eq!(seen.len(), 12);
        assert!(plan.point(12).is_none());
        assert_eq!(
            plan.settings(5),
            vec![
                ("a".to_string(), "3".to_string()),
                ("b".into(), "z".into()),
                ("c".into(), "w".into())
            ]
        );
        // "b:c=x:y,z:w": b alone tells the rows apart.
        assert_eq!(plan.label_keys(), vec!["a".to_string(), "b".into()]);
        let models = Sweep::parse("m:arr=flat:p,corr:p,corr:grid").unwrap();
        let plan = Plan {
            sweeps: vec![models],
            ..plan
        };
        assert_eq!(plan.label_keys(), vec!["m".to_string(), "arr".into()]);
    }

    #[test]
    fn lattice_offsets_of_starts_differ_and_stay_in_the_cell() {
        let offs: Vec<Vec<f64>> = (0..8).map(|k| lattice_offset(&[0.5, 0.5], k)).collect();
        assert_eq!(offs[0], vec![0.5, 0.5]);
        for (i, a) in offs.iter().enumerate() {
            assert!(a.iter().all(|x| (0.0..1.0).contains(x)));
            for b in &offs[..i] {
                assert!((a[0] - b[0]).abs() + (a[1] - b[1]).abs() > 0.05);
            }
        }
    }
}
