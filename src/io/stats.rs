//! The per-step stats as JSON: one record shared by the Zenoh stats (`imps/<NAME>/stats`,
//! `docs/zenoh.md`, which adds its publishing counters) and the MCAP log's stats channel
//! (`docs/logs.md`), so the two carry the same fields with the same meaning.

use crate::mps::StepStats;
use crate::wall_driver::{WallUpdate, WallUpdateStats};
use serde_json::{json, Map, Value};

/// The wall parameters by name as a JSON object `{"radius": 0.4}`.
pub fn params_json(params: &[(String, f64)]) -> Value {
    Value::Object(params.iter().map(|(k, v)| (k.clone(), json!(v))).collect())
}

/// The wall parameters with their ranges, as the Zenoh `params` query answers them and
/// the MCAP metadata records them: `{"<PARAM>": {"value", "min", "max", "scheduled"}}`
/// (`min` / `max` only where set).
pub fn params_with_ranges(params: &crate::geometry::Params, scheduled: &[String]) -> Value {
    let m: Map<String, Value> = params
        .iter()
        .map(|(d, v)| {
            let mut o = Map::new();
            o.insert("value".into(), json!(v));
            if let Some(lo) = d.min {
                o.insert("min".into(), json!(lo));
            }
            if let Some(hi) = d.max {
                o.insert("max".into(), json!(hi));
            }
            o.insert("scheduled".into(), json!(scheduled.contains(&d.name)));
            (d.name.clone(), Value::Object(o))
        })
        .collect();
    Value::Object(m)
}

/// A frame's attachment on Zenoh (and its MCAP `frame_attachment` message): JSON
/// `{"step", "time", "params"}` (`docs/zenoh.md`).
pub fn frame_attachment(step: usize, time: f64, params: &[(String, f64)]) -> String {
    json!({ "step": step, "time": time, "params": params_json(params) }).to_string()
}

/// A step's stats: `step`, `time`, `dt`, `particles`, `ppe_iterations`, `ppe_residual`,
/// `ppe_converged`, `max_speed`, `guard_retries` (attempts the step guard rolled back),
/// `reinserted` (particles put back from behind the wall), `params`, `wall_updates`,
/// `last_update` (null before any wall change) and `step_seconds`.
pub fn step_stats(
    st: &StepStats,
    particles: usize,
    params: &[(String, f64)],
    wall_updates: &WallUpdateStats,
    last_update: Option<&WallUpdate>,
    step_seconds: f64,
) -> Map<String, Value> {
    let v = json!({
        "step": st.step,
        "time": st.time,
        "dt": st.dt,
        "particles": particles,
        "ppe_iterations": st.ppe_iterations,
        "ppe_residual": st.ppe_residual,
        "ppe_converged": st.ppe_converged,
        "max_speed": st.max_speed,
        "guard_retries": st.retries,
        "reinserted": st.reinserted,
        "params": params_json(params),
        "wall_updates": wall_updates,
        "last_update": last_update,
        "step_seconds": step_seconds,
    });
    match v {
        Value::Object(m) => m,
        _ => unreachable!("a JSON object"),
    }
}

/// The JSON Schema (draft 2020-12) of [`step_stats`]' records.
pub const STEP_STATS_SCHEMA: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "imps.StepStats",
  "description": "The stats of one step of an imps run (docs/logs.md).",
  "type": "object",
  "required": ["step", "time", "dt", "particles", "ppe_iterations", "ppe_residual",
               "ppe_converged", "max_speed", "guard_retries", "reinserted", "params",
               "wall_updates", "last_update", "step_seconds"],
  "properties": {
    "step": {"type": "integer", "minimum": 0},
    "time": {"type": "number", "description": "simulation time after the step [s]"},
    "dt": {"type": "number", "description": "the step's time step [s]"},
    "particles": {"type": "integer", "minimum": 0},
    "ppe_iterations": {"type": "integer", "minimum": 0},
    "ppe_residual": {"type": ["number", "null"]},
    "ppe_converged": {"type": "boolean"},
    "max_speed": {"type": ["number", "null"], "description": "[m/s]"},
    "guard_retries": {"type": "integer", "minimum": 0,
                      "description": "attempts of the step the step guard rolled back and retried with half the dt"},
    "reinserted": {"type": "integer", "minimum": 0,
                   "description": "particles found behind the wall and put back in front of it"},
    "params": {"type": "object", "additionalProperties": {"type": "number"},
               "description": "the wall parameters the step was computed with"},
    "wall_updates": {"type": "object", "description": "the wall driver's counters so far"},
    "last_update": {"type": ["object", "null"], "description": "the last wall change"},
    "step_seconds": {"type": "number", "description": "seconds the step took"}
  }
}"#;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_record_has_the_fields_its_schema_requires() {
        let st = StepStats {
            step: 3,
            time: 0.009,
            ..Default::default()
        };
        let params = vec![("radius".to_string(), 0.4)];
        let m = step_stats(&st, 10, &params, &Default::default(), None, 0.5);
        let schema: Value = serde_json::from_str(STEP_STATS_SCHEMA).unwrap();
        let required: Vec<&str> = schema["required"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap())
            .collect();
        let mut keys: Vec<&str> = m.keys().map(String::as_str).collect();
        keys.sort();
        let mut want = required.clone();
        want.sort();
        assert_eq!(keys, want);
        assert_eq!(m["params"]["radius"], 0.4);
        assert_eq!(m["last_update"], Value::Null);
    }
}
