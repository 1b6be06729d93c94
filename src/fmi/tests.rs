//! The FMU core without a master: the variable table of a case, the phases and checks of
//! an instance, and the description's consistency with the table.

use super::instance::token;
use super::model_description::{model_description, Description, FmiVersion};
use super::variables::{Causality, Role, Type, Variability, Variables};
use super::{Instance, Severity};
use crate::scene::Scene;

/// The paper's case at l = 0.02 with the flat model (no precomputation).
fn scene() -> Scene {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("cases/hydrostatic_circle.toml");
    let set = [("numerics.spacing", "0.02"), ("wall.model", "flat")]
        .map(|(k, v)| (k.to_string(), v.to_string()));
    Scene::load(&path, &set).unwrap()
}

fn instance() -> Instance {
    let s = scene();
    let t = token(&s.text, &Variables::of(&s).unwrap());
    Instance::new(&s.text, "case.toml", &t).unwrap()
}

#[test]
fn variables_of_the_paper_case() {
    let v = Variables::of(&scene()).unwrap();
    assert_eq!(v.dimension, 2);
    let names: Vec<&str> = v.list.iter().map(|x| x.name.as_str()).collect();
    for n in [
        "time",
        "dt",
        "wall.radius",
        "input.radius",
        "force.x",
        "force.y",
        "surface_height",
    ] {
        assert!(names.contains(&n), "{n} missing from {names:?}");
    }
    let p = v.get(v.reference("wall.radius").unwrap()).unwrap();
    let i = v.get(v.reference("input.radius").unwrap()).unwrap();
    assert_eq!(
        (p.causality, p.variability),
        (Causality::Parameter, Variability::Tunable)
    );
    assert_eq!(
        (i.causality, i.variability),
        (Causality::Input, Variability::Continuous)
    );
    for x in [p, i] {
        assert_eq!((x.min, x.max, x.start), (Some(0.05), Some(2.0), Some(0.4)));
        assert_eq!(x.unit.as_deref(), Some("m"));
    }
    assert_eq!(p.role, i.role);
    // Every Float64 variable has a unit; value references are positions.
    for (k, x) in v.list.iter().enumerate() {
        assert_eq!(v.reference(&x.name), Some(k as u32));
        assert!(
            x.ty == Type::Int32 || x.unit.is_some(),
            "{} has no unit",
            x.name
        );
    }
    assert!(v.units().contains(&"N/m".to_string()));
}

#[test]
fn a_scheduled_parameter_is_not_a_variable() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("cases/piston_tank.toml");
    let flat = [("wall.model".to_string(), "flat".to_string())];
    let v = Variables::of(&Scene::load(&path, &flat).unwrap()).unwrap();
    assert!(v.reference("input.piston").is_none());
    let mut free = flat.to_vec();
    free.push(("schedule".into(), "[]".into()));
    let v = Variables::of(&Scene::load(&path, &free).unwrap()).unwrap();
    assert!(v.reference("input.piston").is_some());
}

#[test]
fn the_token_names_the_case() {
    let s = scene();
    let vars = Variables::of(&s).unwrap();
    let e = Instance::new(&s.text, "case.toml", "{not-this}")
        .err()
        .unwrap();
    assert!(e.message.contains("instantiation token"), "{e}");
    let other = s.text.replace("density = 1000.0", "density = 999.0");
    assert_ne!(token(&other, &vars), token(&s.text, &vars));
}

#[test]
fn values_are_checked_and_phases_kept() {
    let mut inst = instance();
    let v = inst.variables().clone();
    let input = v.reference("input.radius").unwrap();
    let param = v.reference("wall.radius").unwrap();
    let dt = v.reference("dt").unwrap();
    let force = v.reference("force.y").unwrap();
    let err = |r: Result<(), super::FmiError>| r.unwrap_err();
    assert!(err(inst.set(input, Type::Float64, 3.0))
        .message
        .contains("out of its range"));
    assert!(err(inst.set(input, Type::Float64, f64::NAN))
        .message
        .contains("not finite"));
    assert!(err(inst.set(force, Type::Float64, 1.0))
        .message
        .contains("output"));
    assert!(err(inst.set(input, Type::Int32, 1.0))
        .message
        .contains("Float64"));
    assert!(inst.set(99, Type::Float64, 1.0).is_err());
    // One wall parameter behind both variables.
    inst.set(input, Type::Float64, 0.41).unwrap();
    assert_eq!(inst.get(param, Type::Float64).unwrap(), 0.41);
    assert!(
        inst.do_step(0.0, 0.01).is_err(),
        "no step before initialisation"
    );
    inst.enter_initialization(0.0).unwrap();
    inst.set(dt, Type::Float64, 0.002).unwrap();
    inst.exit_initialization().unwrap();
    // The run was built with the wall set before initialisation ended.
    assert_eq!(inst.wall_value("radius"), Some(0.41));
    assert!(err(inst.set(dt, Type::Float64, 0.001))
        .message
        .contains("fixed"));
    let e = inst.do_step(1.0, 0.01).unwrap_err();
    assert_eq!(e.severity, Severity::Error);
    // 0.01 s is 5 steps of the dt set before initialisation; the wall is the one set then.
    let stepped = inst.do_step(0.0, 0.01).unwrap();
    assert_eq!(stepped.substeps, 5);
    assert_eq!(inst.get(param, Type::Float64).unwrap(), 0.41);
    // A change while stepping reaches the wall from the next doStep on, at most 0.05 l per
    // step into the fluid (`wall.max_step_displacement`): 0.01 m is 0.5 l at l = 0.02,
    // ten steps.
    inst.set(param, Type::Float64, 0.40).unwrap();
    assert_eq!(inst.wall_value("radius"), Some(0.41));
    inst.do_step(0.01, 0.01).unwrap();
    let r = inst.wall_value("radius").unwrap();
    assert!((r - 0.405).abs() < 1e-6, "after 5 steps the wall is at {r}");
    inst.do_step(0.02, 0.01).unwrap();
    assert_eq!(inst.wall_value("radius"), Some(0.40));
    let fy = inst.get(force, Type::Float64).unwrap();
    assert!(fy.is_finite());
    inst.terminate().unwrap();
    assert!(inst.do_step(0.02, 0.01).is_err());
    inst.reset();
    assert_eq!(inst.get(param, Type::Float64).unwrap(), 0.4);
}

#[test]
fn a_communication_step_not_a_whole_number_of_steps() {
    let mut inst = instance();
    inst.enter_initialization(10.0).unwrap();
    inst.exit_initialization().unwrap();
    let dt = 0.003;
    // 0.004 s steps: 1, 2, 1, 2 ... internal steps, the solver never more than dt/2 off.
    let mut t = 10.0;
    let mut total = 0;
    for _ in 0..20 {
        total += inst.do_step(t, 0.004).unwrap().substeps;
        t += 0.004;
        assert!((inst.solver_time() - t).abs() <= 0.5 * dt + 1e-12);
    }
    assert_eq!(total, (0.08f64 / dt).round() as usize);
}

#[test]
fn description_lists_every_variable_once() {
    let s = scene();
    let vars = Variables::of(&s).unwrap();
    let d = Description {
        model_name: "a<b",
        model_identifier: "a_b",
        case_text: &s.text,
        stop_time: 1.0,
    };
    for version in [FmiVersion::V3, FmiVersion::V2] {
        let xml = model_description(&d, &vars, version);
        assert!(xml.contains("modelName=\"a&lt;b\""));
        assert!(xml.contains(&token(&s.text, &vars)));
        for v in &vars.list {
            assert_eq!(
                xml.matches(&format!("name=\"{}\"", v.name)).count(),
                1,
                "{}",
                v.name
            );
        }
        let outputs = vars
            .list
            .iter()
            .filter(|v| v.causality == Causality::Output)
            .count();
        let listed = match version {
            FmiVersion::V3 => xml.matches("<Output ").count(),
            FmiVersion::V2 => xml.matches("<Unknown ").count() / 2,
        };
        assert_eq!(listed, outputs);
        for u in vars.units() {
            assert!(xml.contains(&format!("<Unit name=\"{u}\"")), "unit {u}");
        }
    }
    assert!(vars
        .list
        .iter()
        .any(|v| v.role == Role::Threads && v.ty == Type::Int32));
}
