//! Bad input never panics (issue 13): property-based tests drive the parsers of everything
//! that reaches `imps` from outside with arbitrary input: case files and their `--set`
//! overrides, wall expressions, the Zenoh payloads (step counts, point clouds), the study's
//! sweeps and saved states (an FMU's serialised state, a checkpoint). Each call returns a
//! value or an error with a message; a panic fails the test with the input that caused it
//! (proptest shrinks it to a small one).

use imps::geometry::{Expr, Params, Vector};
use imps::io::foxglove::decode_point_cloud;
use imps::mps::SimState;
use imps::run::Runner;
use imps::scene::Scene;
use imps::serve::stepper::{parse_number, parse_step_count};
use imps::study::plan::Sweep;
use proptest::prelude::*;
use std::path::Path;
use std::sync::OnceLock;

/// A small valid case: the paper's circle at l = 0.04 (a few dozen particles), the flat
/// model, so building it is quick.
const CASE: &str = "cases/hydrostatic_circle.toml";
fn case_text() -> &'static str {
    static TEXT: OnceLock<String> = OnceLock::new();
    TEXT.get_or_init(|| std::fs::read_to_string(CASE).unwrap())
}

/// Keys a user would set, right and wrong: real sections and fields, typos, indices.
const KEYS: &[&str] = &[
    "numerics.spacing",
    "numerics.dt",
    "numerics.steps",
    "numerics.re",
    "numerics.ppe.method",
    "numerics.ppe.tolerance",
    "numerics.ppe.max_iterations",
    "numerics.sound_speed",
    "wall.model",
    "wall.distance",
    "wall.max_step_displacement",
    "wall.max_step_retreat",
    "wall.params.radius",
    "wall.params.radius.value",
    "wall.params.radius.min",
    "wall.shape.f",
    "wall.shape.type",
    "wall.bounds",
    "wall.correction.grid_spacing",
    "wall.correction.arrangement",
    "wall.correction.surface_iterations",
    "wall.correction.refresh_momentum",
    "fluid.regions",
    "fluid.lattice_offset",
    "physics.gravity",
    "physics.density",
    "start.settle_steps",
    "effects",
    "schedule",
    "dimension",
    "output.interval",
    "numerics",
    "wall..model",
    "",
    ".",
    "wall.params.radius.value.x",
    "fluid.regions[0]",
];

/// Values a user would type, right and wrong.
const VALUES: &[&str] = &[
    "0",
    "-1",
    "1e308",
    "-1e308",
    "1e-308",
    "NaN",
    "inf",
    "-inf",
    "0.01",
    "3",
    "1.5",
    "true",
    "\"corrected\"",
    "flat",
    "corrected",
    "[]",
    "[0.1]",
    "[0.1, 0.2, 0.3]",
    "[[1]]",
    "{}",
    "{ value = 0.4 }",
    "\"x^2 +\"",
    "\"radius^2 - x^2 - y^2\"",
    "\"\"",
    "[",
    "]",
    "\"",
    "18446744073709551616",
    "-0",
    "1e-12",
    "9999999999",
];

fn overrides() -> impl Strategy<Value = Vec<(String, String)>> {
    let key = prop_oneof![
        3 => proptest::sample::select(KEYS).prop_map(String::from),
        1 => any::<String>(),
    ];
    let value = prop_oneof![
        3 => proptest::sample::select(VALUES).prop_map(String::from),
        1 => any::<String>(),
        1 => any::<f64>().prop_map(|v| v.to_string()),
    ];
    proptest::collection::vec((key, value), 0..4)
}

/// A state of the small case after a few steps, to mutate.
fn saved_state() -> &'static Vec<u8> {
    static BYTES: OnceLock<Vec<u8>> = OnceLock::new();
    BYTES.get_or_init(|| {
        let mut runner = Runner::<2>::new(&small()).unwrap();
        for _ in 0..3 {
            runner.step().unwrap();
        }
        runner.state().to_bytes()
    })
}

fn small() -> Scene {
    let set: Vec<(String, String)> = [("numerics.spacing", "0.04"), ("wall.model", "flat")]
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    Scene::load(Path::new(CASE), &set).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    /// `--set` overrides of a valid case: loading and validating it either succeeds or
    /// names what is wrong.
    #[test]
    fn case_overrides_never_panic(set in overrides()) {
        if let Err(e) = Scene::parse(case_text(), CASE, "case", &set) {
            prop_assert!(!e.to_string().is_empty());
        }
    }

    /// A case file cut short or with bytes changed.
    #[test]
    fn mangled_case_files_never_panic(cut in 0usize..4000, at in 0usize..4000, byte in any::<u8>()) {
        let mut text = case_text().as_bytes().to_vec();
        text.truncate(cut.min(text.len()));
        if !text.is_empty() {
            let i = at % text.len();
            text[i] = byte;
        }
        let text = String::from_utf8_lossy(&text);
        if let Err(e) = Scene::parse(&text, CASE, "case", &[]) {
            prop_assert!(!e.to_string().is_empty());
        }
    }

    /// Wall expressions: parsing arbitrary text, and evaluating what parses anywhere.
    #[test]
    fn expressions_never_panic(text in any::<String>(), x in any::<f64>(), y in any::<f64>()) {
        let params = Params::new().with("radius", 0.4).unwrap();
        if let Ok(e) = Expr::<2>::new(&text, &params) {
            let _ = e.eval(&Vector::<2>::new(x, y), &[0.4]);
        }
    }

    /// Expressions made of the grammar's own pieces (more of them parse).
    #[test]
    fn composed_expressions_never_panic(
        parts in proptest::collection::vec(proptest::sample::select(&[
            "x", "y", "z", "radius", "+", "-", "*", "/", "^", "(", ")", "2", "0", "1e300",
            "sqrt", "abs", "sin", "min", "max", ",", "exp", "ln", "-0.5", "t",
        ][..]), 0..12),
        x in -1.0f64..1.0,
        y in -1.0f64..1.0,
    ) {
        let text = parts.join(" ");
        let params = Params::new().with("radius", 0.4).unwrap();
        if let Ok(e) = Expr::<2>::new(&text, &params) {
            let _ = e.eval(&Vector::<2>::new(x, y), &[0.4]);
        }
    }

    /// The Zenoh step request's payload.
    #[test]
    fn step_counts_never_panic(payload in proptest::collection::vec(any::<u8>(), 0..24)) {
        if let Err(e) = parse_step_count(&payload) {
            prop_assert!(!e.is_empty());
        }
    }

    /// The Zenoh parameter put's payload.
    #[test]
    fn parameter_payloads_never_panic(payload in proptest::collection::vec(any::<u8>(), 0..24)) {
        if let Err(e) = parse_number(&payload) {
            prop_assert!(!e.is_empty());
        }
    }

    /// Point clouds (the frames `imps replay` and clients decode).
    #[test]
    fn point_clouds_never_panic(payload in proptest::collection::vec(any::<u8>(), 0..256)) {
        let _ = decode_point_cloud(&payload);
    }

    /// The study's sweeps.
    #[test]
    fn sweeps_never_panic(text in any::<String>()) {
        if let Err(e) = Sweep::parse(&text) {
            prop_assert!(!e.is_empty());
        }
    }

    /// A saved state with bytes changed or cut (an FMU master's serialised state, a
    /// checkpoint): decoding it and restoring a run from it is an error or a run, and a
    /// restored run steps or fails with an error.
    #[test]
    fn mangled_states_never_panic(
        cut in 0usize..100_000,
        flips in proptest::collection::vec((any::<usize>(), any::<u8>()), 0..4),
    ) {
        let mut bytes = saved_state().clone();
        bytes.truncate(cut.max(1).min(bytes.len()));
        for (i, b) in flips {
            let n = bytes.len();
            bytes[i % n] = b;
        }
        if let Ok(state) = SimState::<2>::from_bytes(&bytes) {
            let mut runner = Runner::<2>::new(&small()).unwrap();
            if runner.set_state(state).is_ok() {
                let _ = runner.step();
            }
        }
    }
}
