//! The FMU's variables of a case: what `modelDescription.xml` declares and what the
//! shared library's get and set calls address, in one table so the two cannot disagree.
//! The value reference of a variable is its index in [`Variables::list`].
//!
//! - `time`, the independent variable [s];
//! - fixed parameters: `dt` (the solver's time step) and `threads` (the instance's worker
//!   threads);
//! - tunable parameters: `probe.x`, `probe.y` (and `probe.z`), the point the free-surface
//!   height is measured above, and `wall.NAME` for every wall parameter of the case that
//!   its schedule does not drive;
//! - continuous inputs `input.NAME`, the same wall parameters for a master that drives
//!   them as signals (a write to either variable sets the parameter; both read its value);
//! - outputs: the fluid's force on the wall (`force.x`, ...), the mean and max wall
//!   pressure, the kinetic energy, the centroid, the free-surface height above the probe,
//!   the particle count, the PPE iterations, substeps and seconds of the last `doStep`,
//!   and the solver's own time (`docs/fmu.md`).

use crate::geometry::Vector;
use crate::observables::{gravity, up_direction};
use crate::scene::{Scene, SceneError};

/// FMI causality.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Causality {
    Independent,
    Parameter,
    Input,
    Output,
}

/// FMI variability.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Variability {
    Fixed,
    Tunable,
    Discrete,
    Continuous,
}

/// The variable's FMI type (FMI 3.0 `Float64`/`Int32`; FMI 2.0 `Real`/`Integer`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Type {
    Float64,
    Int32,
}

/// The quantities the outputs report.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Output {
    Force(usize),
    MeanPressure,
    MaxPressure,
    KineticEnergy,
    Centroid(usize),
    SurfaceHeight,
    ParticleCount,
    PpeIterations,
    Substeps,
    StepSeconds,
    SolverTime,
}

/// What a variable stands for.
#[derive(Clone, Debug, PartialEq)]
pub enum Role {
    Time,
    Dt,
    Threads,
    /// A coordinate of the surface-height probe.
    Probe(usize),
    /// A wall parameter, by its index among [`Variables::wall_params`].
    Wall(usize),
    Output(Output),
}

#[derive(Clone, Debug, PartialEq)]
pub struct Variable {
    pub name: String,
    pub ty: Type,
    pub causality: Causality,
    pub variability: Variability,
    pub unit: Option<String>,
    pub start: Option<f64>,
    pub min: Option<f64>,
    pub max: Option<f64>,
    pub description: String,
    pub role: Role,
}

/// A wall parameter the FMU exposes.
#[derive(Clone, Debug, PartialEq)]
pub struct WallParam {
    pub name: String,
    pub value: f64,
    pub min: Option<f64>,
    pub max: Option<f64>,
    pub unit: Option<String>,
}

/// The variables of one case.
#[derive(Clone, Debug, PartialEq)]
pub struct Variables {
    pub dimension: usize,
    pub list: Vec<Variable>,
    pub wall_params: Vec<WallParam>,
    /// The case's time step [s].
    pub dt: f64,
    /// The default probe: below the middle of the fluid's initial extent.
    pub probe: Vec<f64>,
}

const AXES: [&str; 3] = ["x", "y", "z"];

/// Units of the outputs in 2D (per unit depth) and 3D.
fn force_unit(d: usize) -> &'static str {
    if d == 2 {
        "N/m"
    } else {
        "N"
    }
}

fn energy_unit(d: usize) -> &'static str {
    if d == 2 {
        "J/m"
    } else {
        "J"
    }
}

impl Variables {
    /// The variables of `scene` (its fluid is filled to place the default probe; nothing
    /// is precomputed).
    pub fn of(scene: &Scene) -> Result<Self, SceneError> {
        match scene.case.dimension {
            2 => Self::of_dimension::<2>(scene),
            _ => Self::of_dimension::<3>(scene),
        }
    }

    fn of_dimension<const D: usize>(scene: &Scene) -> Result<Self, SceneError> {
        let setup = scene.build::<D>()?;
        let scheduled: Vec<&str> = setup.schedule.iter().map(|s| s.0.as_str()).collect();
        let wall_params: Vec<WallParam> = setup
            .wall
            .params()
            .iter()
            .filter(|(d, _)| !scheduled.contains(&d.name.as_str()))
            .map(|(d, v)| WallParam {
                name: d.name.clone(),
                value: v,
                min: d.min,
                max: d.max,
                unit: d.unit.clone(),
            })
            .collect();
        let s = &setup.settings;
        let up = up_direction(&gravity(s));
        let probe = default_probe(&setup.particles.position, &up, s.spacing);
        let dt = setup.settings.dt;
        let mut list = vec![Variable {
            name: "time".into(),
            ty: Type::Float64,
            causality: Causality::Independent,
            variability: Variability::Continuous,
            unit: Some("s".into()),
            start: None,
            min: None,
            max: None,
            description: "Simulation time (the communication points)".into(),
            role: Role::Time,
        }];
        let param =
            |name: &str, variability, unit: Option<&str>, start, description: &str| Variable {
                name: name.into(),
                ty: Type::Float64,
                causality: Causality::Parameter,
                variability,
                unit: unit.map(String::from),
                start: Some(start),
                min: None,
                max: None,
                description: description.into(),
                role: Role::Dt,
            };
        list.push(Variable {
            min: Some(1e-9),
            ..param(
                "dt",
                Variability::Fixed,
                Some("s"),
                dt,
                "The solver's time step: doStep takes whole steps of it",
            )
        });
        list.push(Variable {
            ty: Type::Int32,
            min: Some(1.0),
            max: Some(1024.0),
            role: Role::Threads,
            ..param(
                "threads",
                Variability::Fixed,
                None,
                1.0,
                "Worker threads of this instance (results do not depend on it)",
            )
        });
        for (k, &p) in probe.iter().enumerate() {
            list.push(Variable {
                role: Role::Probe(k),
                ..param(
                    &format!("probe.{}", AXES[k]),
                    Variability::Tunable,
                    Some("m"),
                    p,
                    "The point surface_height is measured above",
                )
            });
        }
        for (i, w) in wall_params.iter().enumerate() {
            let base = Variable {
                unit: w.unit.clone(),
                min: w.min,
                max: w.max,
                role: Role::Wall(i),
                ..param(
                    &format!("wall.{}", w.name),
                    Variability::Tunable,
                    None,
                    w.value,
                    &format!("Wall parameter `{}` of f(x) (applied at the next doStep; C_m recomputed where the wall moved)", w.name),
                )
            };
            list.push(base.clone());
            list.push(Variable {
                name: format!("input.{}", w.name),
                causality: Causality::Input,
                variability: Variability::Continuous,
                description: format!(
                    "Wall parameter `{}` as an input signal (the same parameter as wall.{})",
                    w.name, w.name
                ),
                ..base
            });
        }
        let out =
            |name: String, unit: &str, o: Output, variability, description: String| Variable {
                name,
                ty: Type::Float64,
                causality: Causality::Output,
                variability,
                unit: Some(unit.into()),
                start: None,
                min: None,
                max: None,
                description,
                role: Role::Output(o),
            };
        let c = Variability::Continuous;
        for (k, axis) in AXES.iter().take(D).enumerate() {
            list.push(out(
                format!("force.{axis}"),
                force_unit(D),
                Output::Force(k),
                c,
                format!("Net force of the fluid on the wall along {axis} (pressure integrated over the wetted wall)"),
            ));
        }
        list.push(out(
            "wall_pressure.mean".into(),
            "Pa",
            Output::MeanPressure,
            c,
            "Mean pressure over the wetted wall".into(),
        ));
        list.push(out(
            "wall_pressure.max".into(),
            "Pa",
            Output::MaxPressure,
            c,
            "Largest pressure on the wall".into(),
        ));
        list.push(out(
            "kinetic_energy".into(),
            energy_unit(D),
            Output::KineticEnergy,
            c,
            "Kinetic energy of the fluid".into(),
        ));
        for (k, axis) in AXES.iter().take(D).enumerate() {
            list.push(out(
                format!("centroid.{axis}"),
                "m",
                Output::Centroid(k),
                c,
                format!("The fluid's centroid, {axis}"),
            ));
        }
        list.push(out(
            "surface_height".into(),
            "m",
            Output::SurfaceHeight,
            c,
            "Height of the free surface above the probe point (0 when dry)".into(),
        ));
        let d = Variability::Discrete;
        list.push(out(
            "particle_count".into(),
            "1",
            Output::ParticleCount,
            d,
            "Fluid particles".into(),
        ));
        list.push(out(
            "ppe_iterations".into(),
            "1",
            Output::PpeIterations,
            d,
            "Pressure-solver iterations of the last internal step".into(),
        ));
        list.push(out(
            "substeps".into(),
            "1",
            Output::Substeps,
            d,
            "Internal steps of dt the last doStep took".into(),
        ));
        list.push(out(
            "step_seconds".into(),
            "s",
            Output::StepSeconds,
            d,
            "Wall-clock seconds the last doStep took".into(),
        ));
        list.push(out(
            "solver_time".into(),
            "s",
            Output::SolverTime,
            c,
            "The solver's time: within dt/2 of the communication point".into(),
        ));
        Ok(Self {
            dimension: D,
            list,
            wall_params,
            dt,
            probe,
        })
    }

    /// The variable of value reference `vr`.
    pub fn get(&self, vr: u32) -> Option<&Variable> {
        self.list.get(vr as usize)
    }

    /// The value reference of the variable `name`.
    pub fn reference(&self, name: &str) -> Option<u32> {
        self.list
            .iter()
            .position(|v| v.name == name)
            .map(|i| i as u32)
    }

    /// The units the variables use, each once, in order of first use.
    pub fn units(&self) -> Vec<String> {
        let mut units: Vec<String> = Vec::new();
        for u in self.list.iter().filter_map(|v| v.unit.as_ref()) {
            if !units.contains(u) {
                units.push(u.clone());
            }
        }
        units
    }
}

/// The SI base-unit exponents `(kg, m, s, rad)` of the units this crate writes; `None`
/// for a unit a case names that is not among them (declared without base units).
pub fn base_units(unit: &str) -> Option<[i32; 4]> {
    Some(match unit {
        "1" => [0, 0, 0, 0],
        "s" => [0, 0, 1, 0],
        "m" => [0, 1, 0, 0],
        "m/s" => [0, 1, -1, 0],
        "Pa" => [1, -1, -2, 0],
        "N" => [1, 1, -2, 0],
        "N/m" => [1, 0, -2, 0],
        "J" => [1, 2, -2, 0],
        "J/m" => [1, 1, -2, 0],
        "rad" => [0, 0, 0, 1],
        _ => return None,
    })
}

/// The default probe: the horizontal middle of the fluid's initial extent, half a spacing
/// below its lowest particle, along the axis nearest the vertical `up` (the one
/// `surface_height` measures along).
fn default_probe<const D: usize>(
    positions: &[Vector<D>],
    up: &Vector<D>,
    spacing: f64,
) -> Vec<f64> {
    let up = up.iamax();
    let mut lo = [f64::INFINITY; D];
    let mut hi = [f64::NEG_INFINITY; D];
    for x in positions {
        for k in 0..D {
            lo[k] = lo[k].min(x[k]);
            hi[k] = hi[k].max(x[k]);
        }
    }
    if positions.is_empty() {
        return vec![0.0; D];
    }
    (0..D)
        .map(|k| {
            if k == up {
                lo[k] - 0.5 * spacing
            } else {
                0.5 * (lo[k] + hi[k])
            }
        })
        .collect()
}
