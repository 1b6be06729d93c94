//! `modelDescription.xml` of a case's FMU, FMI 3.0 or FMI 2.0 Co-Simulation, from its
//! [`Variables`] (the same table the shared library answers get and set calls with), and
//! the FMU's `documentation/index.html`.

use super::instance::token;
use super::variables::{base_units, Causality, Type, Variability, Variable, Variables};
use crate::io::vtu::xml_escape as esc;
use std::fmt::Write;

/// The FMI version of an FMU.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FmiVersion {
    V2,
    V3,
}

/// What the description says about the case beyond its variables.
pub struct Description<'a> {
    pub model_name: &'a str,
    /// The shared library's name without `.so` (a C identifier).
    pub model_identifier: &'a str,
    pub case_text: &'a str,
    /// The case's run: `steps * dt` [s].
    pub stop_time: f64,
}

/// A number as an `xs:double` (shortest round-trip form).
fn num(x: f64) -> String {
    format!("{x:?}")
}

fn causality(c: Causality) -> &'static str {
    match c {
        Causality::Independent => "independent",
        Causality::Parameter => "parameter",
        Causality::Input => "input",
        Causality::Output => "output",
    }
}

fn variability(v: Variability) -> &'static str {
    match v {
        Variability::Fixed => "fixed",
        Variability::Tunable => "tunable",
        Variability::Discrete => "discrete",
        Variability::Continuous => "continuous",
    }
}

/// The attributes of a variable's value (unit, start, min, max), shared by both versions.
fn value_attributes(v: &Variable) -> String {
    let mut a = String::new();
    if v.ty == Type::Float64 {
        if let Some(u) = &v.unit {
            let _ = write!(a, r#" unit="{}""#, esc(u));
        }
    }
    for (name, x) in [("min", v.min), ("max", v.max), ("start", v.start)] {
        if let Some(x) = x {
            let x = if v.ty == Type::Int32 {
                format!("{}", x as i64)
            } else {
                num(x)
            };
            let _ = write!(a, r#" {name}="{x}""#);
        }
    }
    a
}

fn units_xml(vars: &Variables, out: &mut String) {
    out.push_str("  <UnitDefinitions>\n");
    for u in vars.units() {
        match base_units(&u) {
            Some([kg, m, s, rad]) => {
                let mut b = String::new();
                for (name, e) in [("kg", kg), ("m", m), ("s", s), ("rad", rad)] {
                    if e != 0 {
                        let _ = write!(b, r#" {name}="{e}""#);
                    }
                }
                let _ = writeln!(out, r#"    <Unit name="{}"><BaseUnit{b}/></Unit>"#, esc(&u));
            }
            None => {
                let _ = writeln!(out, r#"    <Unit name="{}"/>"#, esc(&u));
            }
        }
    }
    out.push_str("  </UnitDefinitions>\n");
}

fn header(d: &Description, vars: &Variables, version: FmiVersion, out: &mut String) {
    let tok = token(d.case_text, vars);
    let (ver, tok_attr) = match version {
        FmiVersion::V3 => ("3.0", "instantiationToken"),
        FmiVersion::V2 => ("2.0", "guid"),
    };
    let _ = writeln!(out, r#"<?xml version="1.0" encoding="UTF-8"?>"#);
    let _ = write!(
        out,
        r#"<fmiModelDescription fmiVersion="{ver}" modelName="{}" {tok_attr}="{tok}" description="{}" generationTool="imps {}" version="{}" variableNamingConvention="flat""#,
        esc(d.model_name),
        esc(&format!(
            "MPS particle fluid (imps) of the case `{}`, {}D, with the wall f(x) = 0 moved through its parameters",
            d.model_name, vars.dimension
        )),
        env!("CARGO_PKG_VERSION"),
        env!("CARGO_PKG_VERSION"),
    );
    if version == FmiVersion::V2 {
        out.push_str(r#" numberOfEventIndicators="0""#);
    }
    out.push_str(">\n");
    let cs = match version {
        FmiVersion::V3 => format!(
            r#"  <CoSimulation modelIdentifier="{}" canHandleVariableCommunicationStepSize="true" fixedInternalStepSize="{}" canGetAndSetFMUState="true" canSerializeFMUState="true" hasEventMode="false" providesIntermediateUpdate="false" mightReturnEarlyFromDoStep="false" canReturnEarlyAfterIntermediateUpdate="false"/>"#,
            esc(d.model_identifier),
            num(vars.dt)
        ),
        FmiVersion::V2 => format!(
            r#"  <CoSimulation modelIdentifier="{}" canHandleVariableCommunicationStepSize="true" canGetAndSetFMUstate="true" canSerializeFMUstate="true" canNotUseMemoryManagementFunctions="true"/>"#,
            esc(d.model_identifier)
        ),
    };
    out.push_str(&cs);
    out.push('\n');
    units_xml(vars, out);
    out.push_str("  <LogCategories>\n");
    for (name, what) in [
        ("logStatusError", "Errors: bad values, failed steps"),
        ("logStatusWarning", "Warnings"),
        (
            "logEvents",
            "Initialisation, wall updates and their C_m recomputes",
        ),
    ] {
        let _ = writeln!(out, r#"    <Category name="{name}" description="{what}"/>"#);
    }
    out.push_str("  </LogCategories>\n");
    let _ = writeln!(
        out,
        r#"  <DefaultExperiment startTime="0.0" stopTime="{}" stepSize="{}"/>"#,
        num(d.stop_time),
        num(10.0 * vars.dt)
    );
}

/// `modelDescription.xml` of the FMU.
pub fn model_description(d: &Description, vars: &Variables, version: FmiVersion) -> String {
    let mut out = String::new();
    header(d, vars, version, &mut out);
    out.push_str("  <ModelVariables>\n");
    for (vr, v) in vars.list.iter().enumerate() {
        let mut attrs = format!(
            r#"name="{}" valueReference="{vr}" description="{}" causality="{}" variability="{}""#,
            esc(&v.name),
            esc(&v.description),
            causality(v.causality),
            variability(v.variability)
        );
        if v.causality == Causality::Output {
            attrs.push_str(r#" initial="calculated""#);
        } else if v.causality == Causality::Parameter {
            attrs.push_str(r#" initial="exact""#);
        }
        let values = value_attributes(v);
        let _ = match (version, v.ty) {
            (FmiVersion::V3, Type::Float64) => writeln!(out, "    <Float64 {attrs}{values}/>"),
            (FmiVersion::V3, Type::Int32) => writeln!(out, "    <Int32 {attrs}{values}/>"),
            (FmiVersion::V2, ty) => {
                let tag = if ty == Type::Float64 {
                    "Real"
                } else {
                    "Integer"
                };
                writeln!(
                    out,
                    "    <ScalarVariable {attrs}>\n      <{tag}{values}/>\n    </ScalarVariable>"
                )
            }
        };
    }
    out.push_str("  </ModelVariables>\n  <ModelStructure>\n");
    let outputs: Vec<usize> = (0..vars.list.len())
        .filter(|&i| vars.list[i].causality == Causality::Output)
        .collect();
    match version {
        FmiVersion::V3 => {
            for &i in &outputs {
                let _ = writeln!(out, r#"    <Output valueReference="{i}"/>"#);
            }
            for &i in &outputs {
                let _ = writeln!(out, r#"    <InitialUnknown valueReference="{i}"/>"#);
            }
        }
        FmiVersion::V2 => {
            // FMI 2.0 refers to variables by their 1-based position in ModelVariables.
            out.push_str("    <Outputs>\n");
            for &i in &outputs {
                let _ = writeln!(out, r#"      <Unknown index="{}"/>"#, i + 1);
            }
            out.push_str("    </Outputs>\n    <InitialUnknowns>\n");
            for &i in &outputs {
                let _ = writeln!(out, r#"      <Unknown index="{}"/>"#, i + 1);
            }
            out.push_str("    </InitialUnknowns>\n");
        }
    }
    out.push_str("  </ModelStructure>\n</fmiModelDescription>\n");
    out
}

/// The FMU's `documentation/index.html`: what it simulates, its variables, and how it
/// steps.
pub fn documentation(d: &Description, vars: &Variables, version: FmiVersion) -> String {
    let mut rows = String::new();
    for (vr, v) in vars.list.iter().enumerate() {
        let fmt = |x: Option<f64>| x.map_or(String::new(), num);
        let _ = writeln!(
            rows,
            "<tr><td><code>{}</code></td><td>{vr}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            esc(&v.name),
            causality(v.causality),
            variability(v.variability),
            esc(v.unit.as_deref().unwrap_or("")),
            fmt(v.start),
            fmt(v.min),
            fmt(v.max),
            esc(&v.description)
        );
    }
    let ver = if version == FmiVersion::V3 {
        "3.0"
    } else {
        "2.0"
    };
    format!(
        r#"<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>{name}: imps FMU</title></head>
<body>
<h1>{name}</h1>
<p>An FMI {ver} Co-Simulation FMU made by <code>imps fmu</code> (imps {pkg}): a Moving
Particle Semi-implicit (MPS) fluid in {dim}D whose wall is the implicit function
<i>f</i>(x) = 0 of the case, with the wall boundary condition of Kanetsuki &amp; Nakata. The
case file is <code>resources/case.toml</code>.</p>
<h2>Stepping</h2>
<p><code>doStep(t, h)</code> takes whole internal steps of <code>dt</code> = {dt} s until the
solver's time is within <code>dt/2</code> of <code>t + h</code> (measured from the start time):
a communication step that is not a whole number of <code>dt</code> is rounded to the nearest
number of steps, and the difference does not grow over many steps
(<code>solver_time</code> reports the solver's own time). Any communication step size is
accepted (<code>canHandleVariableCommunicationStepSize</code>); there is no early return
and no event mode. Parameters and inputs set before <code>doStep</code> are applied at its
start; a wall change recomputes the correction grid <i>C</i><sub>m</sub> where the wall
moved. A step that diverges returns <code>Discard</code> with the reason through the
logger; the master may roll back with <code>SetFMUState</code>.</p>
<p>In 2D forces are per metre of depth (N/m) and energies J/m.</p>
<h2>Variables</h2>
<table border="1" cellspacing="0" cellpadding="3">
<tr><th>name</th><th>value reference</th><th>causality</th><th>variability</th><th>unit</th><th>start</th><th>min</th><th>max</th><th>description</th></tr>
{rows}</table>
</body></html>
"#,
        name = esc(d.model_name),
        pkg = env!("CARGO_PKG_VERSION"),
        dim = vars.dimension,
        dt = num(vars.dt),
    )
}
