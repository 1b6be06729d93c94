//! One FMU instance apart from its C calls: the variables' values, the phases of the FMI
//! state machine, `doStep` over the stepping core ([`Runner::advance_to`]) and saved FMU
//! states ([`SimState`]). The shared library (`fmu/`) wraps it for FMI 3.0 and 2.0 alike;
//! an instance owns everything it uses (its runner, its worker threads), so instances in
//! one process are independent.
//!
//! - Parameters and inputs set before `doStep` are applied at its start through
//!   [`Runner::set_params`], the path a Zenoh put takes (`C_m` recomputed where the wall
//!   moved). Before initialisation ends they change the case itself, so the
//!   precomputation is made for the wall the master asked for.
//! - `doStep(t, h)` steps whole steps of `dt` until the solver's time is within `dt / 2`
//!   of `t + h - startTime` ([`Runner::advance_to`]): a communication step that is not a
//!   whole number of steps is rounded to the nearest, and the difference never grows over
//!   many calls (`solver_time` reports the solver's own time).

use super::variables::{Causality, Output, Role, Type, Variability, Variables};
use crate::geometry::Vector;
use crate::mps::SimState;
use crate::observables::{centroid, kinetic_energy, surface_height, WallLoadProbe};
use crate::runner::Runner;
use crate::scene::Scene;
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// How a failed call is reported: `fmi3Discard` (the step could not be computed; the
/// master may roll back) or `fmi3Error`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Severity {
    Discard,
    Error,
}

#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{message}")]
pub struct FmiError {
    pub severity: Severity,
    pub message: String,
}

fn error(message: impl Into<String>) -> FmiError {
    FmiError {
        severity: Severity::Error,
        message: message.into(),
    }
}

/// The FMI co-simulation states this implementation distinguishes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    Instantiated,
    Initialization,
    Stepping,
    Terminated,
}

/// The instantiation token (FMI 2.0 `guid`) of a case: a hash of the case text and the
/// variable table, so an FMU whose resources were changed is refused.
pub fn token(case_text: &str, vars: &Variables) -> String {
    // FNV-1a, 128 bits.
    let mut h: u128 = 0x6c62272e07bb014262b821756295c58d;
    let mut eat = |bytes: &[u8]| {
        for b in bytes {
            h ^= *b as u128;
            h = h.wrapping_mul(0x0000000001000000000000000000013b);
        }
    };
    eat(env!("CARGO_PKG_VERSION").as_bytes());
    eat(case_text.as_bytes());
    for v in &vars.list {
        eat(v.name.as_bytes());
        eat(&[0]);
    }
    let x = format!("{h:032x}");
    format!(
        "{{{}-{}-{}-{}-{}}}",
        &x[0..8],
        &x[8..12],
        &x[12..16],
        &x[16..20],
        &x[20..32]
    )
}

/// A running case of either dimension.
enum Model {
    Two(Box<Sim<2>>),
    Three(Box<Sim<3>>),
}

struct Sim<const D: usize> {
    runner: Runner<D>,
    probe: WallLoadProbe<D>,
}

/// What one `doStep` did.
#[derive(Clone, Copy, Debug, Default)]
pub struct Stepped {
    pub substeps: usize,
    pub seconds: f64,
}

impl<const D: usize> Sim<D> {
    fn new(scene: &Scene) -> Result<Self, FmiError> {
        let mut runner = Runner::<D>::new(scene).map_err(|e| error(e.to_string()))?;
        runner.set_interval(0);
        let h = runner.simulation().settings().spacing;
        let probe = WallLoadProbe::new(runner.wall_bounds(), h);
        Ok(Self { runner, probe })
    }

    /// Queue `changes` and step to the solver time `t`.
    fn advance(&mut self, changes: &[(String, f64)], t: f64) -> Result<usize, FmiError> {
        self.runner
            .set_params(changes)
            .map_err(|e| error(e.to_string()))?;
        self.runner.advance_to(t).map_err(|e| FmiError {
            severity: Severity::Discard,
            message: e.to_string(),
        })
    }

    fn params(&self) -> &crate::geometry::Params {
        self.runner.simulation().wall().params()
    }

    /// The value of output `o` (`probe`: the probe point).
    fn observe(&mut self, outputs: &[Output], probe: &[f64]) -> Vec<f64> {
        let load = self.probe.measure(self.runner.simulation());
        let sim = self.runner.simulation();
        let c = centroid(sim);
        let last = sim.last_stats();
        let p = Vector::<D>::from_fn(|k, _| probe[k]);
        let height = surface_height(sim, &p);
        outputs
            .iter()
            .map(|o| match *o {
                Output::Force(k) => load.force[k],
                Output::MeanPressure => load.mean_pressure,
                Output::MaxPressure => load.max_pressure,
                Output::KineticEnergy => kinetic_energy(sim),
                Output::Centroid(k) => c[k],
                Output::SurfaceHeight => height,
                Output::ParticleCount => sim.particles().len() as f64,
                Output::PpeIterations => last.ppe_iterations as f64,
                Output::SolverTime => sim.time(),
                // Set by the instance.
                Output::Substeps | Output::StepSeconds => 0.0,
            })
            .collect()
    }
}

/// An instance's worker threads. Dropping them waits (up to a second each) for the threads
/// to exit, so a master that unloads the library after `FreeInstance` finds none of them
/// still running in it.
struct Workers {
    pool: Option<rayon::ThreadPool>,
    exited: mpsc::Receiver<()>,
    threads: usize,
}

impl Workers {
    fn new(threads: usize) -> Result<Self, FmiError> {
        let (tx, exited) = mpsc::channel();
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("imps-fmu-{i}"))
            .exit_handler(move |_| {
                let _ = tx.send(());
            })
            .build()
            .map_err(|e| error(format!("cannot start {threads} worker threads: {e}")))?;
        Ok(Self {
            pool: Some(pool),
            exited,
            threads,
        })
    }

    fn install<R: Send>(&self, f: impl FnOnce() -> R + Send) -> R {
        self.pool.as_ref().expect("a pool until dropped").install(f)
    }
}

impl Drop for Workers {
    fn drop(&mut self) {
        drop(self.pool.take());
        for _ in 0..self.threads {
            if self.exited.recv_timeout(Duration::from_secs(1)).is_err() {
                break;
            }
        }
    }
}

/// A saved FMU state: the variables' values and the simulation's state.
#[derive(Clone)]
pub struct Saved {
    /// The master's start time (the case's time 0).
    start_time: f64,
    values: Vec<f64>,
    sim: Option<SavedSim>,
}

#[derive(Clone)]
enum SavedSim {
    Two(SimState<2>),
    Three(SimState<3>),
}

/// The serialised form of [`Saved`].
#[derive(serde::Serialize, serde::Deserialize)]
struct SavedBytes {
    format: u32,
    token: String,
    start_time: f64,
    values: Vec<f64>,
    sim: Option<Vec<u8>>,
}

const SAVED_FORMAT: u32 = 1;

/// One FMU instance.
pub struct Instance {
    case_text: String,
    origin: String,
    token: String,
    vars: Variables,
    /// Every variable's value by value reference (integers as `f64`).
    values: Vec<f64>,
    phase: Phase,
    start_time: f64,
    model: Option<Model>,
    pool: Option<Workers>,
    /// Value references of the outputs and what they report.
    outputs: Vec<(usize, Output)>,
}

impl Instance {
    /// An instance of the case `case_text` (read from `origin`), refusing a `token` that
    /// is not this case's.
    pub fn new(case_text: &str, origin: &str, given_token: &str) -> Result<Self, FmiError> {
        let scene =
            Scene::parse(case_text, origin, "case", &[]).map_err(|e| error(e.to_string()))?;
        let vars = Variables::of(&scene).map_err(|e| error(e.to_string()))?;
        let token = token(case_text, &vars);
        if given_token != token {
            return Err(error(format!(
                "instantiation token {given_token:?} is not this FMU's ({token}): the \
                 modelDescription.xml and {origin} do not belong together"
            )));
        }
        let outputs = vars
            .list
            .iter()
            .enumerate()
            .filter_map(|(i, v)| match v.role {
                Role::Output(o) => Some((i, o)),
                _ => None,
            })
            .collect();
        let mut instance = Self {
            case_text: case_text.to_string(),
            origin: origin.to_string(),
            token,
            values: Vec::new(),
            vars,
            phase: Phase::Instantiated,
            start_time: 0.0,
            model: None,
            pool: None,
            outputs,
        };
        instance.reset();
        Ok(instance)
    }

    pub fn variables(&self) -> &Variables {
        &self.vars
    }

    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// Back to the state after instantiation: the simulation and its threads are freed.
    pub fn reset(&mut self) {
        self.model = None;
        self.pool = None;
        self.values = self
            .vars
            .list
            .iter()
            .map(|v| v.start.unwrap_or(0.0))
            .collect();
        self.phase = Phase::Instantiated;
        self.start_time = 0.0;
    }

    /// `EnterInitializationMode`: the master's start time maps to the case's time 0.
    pub fn enter_initialization(&mut self, start_time: f64) -> Result<(), FmiError> {
        self.expect(&[Phase::Instantiated], "enter initialization mode")?;
        if !start_time.is_finite() {
            return Err(error(format!("start time {start_time} is not finite")));
        }
        self.start_time = start_time;
        self.values[0] = start_time;
        self.phase = Phase::Initialization;
        Ok(())
    }

    /// `ExitInitializationMode`: builds the run (and the corrected model's
    /// precomputation) from the case with the parameters set so far.
    pub fn exit_initialization(&mut self) -> Result<(), FmiError> {
        self.expect(&[Phase::Initialization], "exit initialization mode")?;
        let mut overrides = Vec::new();
        let dt = self.value_of(Role::Dt);
        if dt != self.vars.dt {
            overrides.push(("numerics.dt".to_string(), format!("{dt:?}")));
        }
        let scene = Scene::parse(&self.case_text, &self.origin, "case", &overrides)
            .map_err(|e| error(e.to_string()))?;
        let mut changed = Vec::new();
        for (i, w) in self.vars.wall_params.iter().enumerate() {
            let v = self.value_of(Role::Wall(i));
            if v != w.value {
                changed.push((w.name.clone(), v));
            }
        }
        let scene = with_wall_params(scene, &changed)?;
        let pool = Workers::new(self.value_of(Role::Threads) as usize)?;
        let model = pool.install(|| match self.vars.dimension {
            2 => Sim::<2>::new(&scene).map(|s| Model::Two(Box::new(s))),
            _ => Sim::<3>::new(&scene).map(|s| Model::Three(Box::new(s))),
        })?;
        self.model = Some(model);
        self.pool = Some(pool);
        self.observe();
        self.phase = Phase::Stepping;
        Ok(())
    }

    /// `Terminate`: the simulation is freed; the last values stay readable.
    pub fn terminate(&mut self) -> Result<(), FmiError> {
        self.expect(&[Phase::Stepping, Phase::Initialization], "terminate")?;
        self.model = None;
        self.pool = None;
        self.phase = Phase::Terminated;
        Ok(())
    }

    fn expect(&self, phases: &[Phase], what: &str) -> Result<(), FmiError> {
        if phases.contains(&self.phase) {
            Ok(())
        } else {
            Err(error(format!(
                "cannot {what} in the {:?} state",
                self.phase
            )))
        }
    }

    fn value_of(&self, role: Role) -> f64 {
        let i = self.vars.list.iter().position(|v| v.role == role);
        self.values[i.expect("a variable of every role")]
    }

    fn variable(&self, vr: u32) -> Result<&super::variables::Variable, FmiError> {
        self.vars
            .get(vr)
            .ok_or_else(|| error(format!("no variable has value reference {vr}")))
    }

    /// The value of variable `vr` (Float64 or Int32 as `f64`).
    pub fn get(&self, vr: u32, ty: Type) -> Result<f64, FmiError> {
        let v = self.variable(vr)?;
        if v.ty != ty {
            return Err(error(format!(
                "`{}` is a {:?} variable, not {ty:?}",
                v.name, v.ty
            )));
        }
        Ok(self.values[vr as usize])
    }

    /// Set variable `vr`: a parameter or an input, checked against its range and the
    /// phase (fixed parameters only before initialisation ends).
    pub fn set(&mut self, vr: u32, ty: Type, value: f64) -> Result<(), FmiError> {
        let v = self.variable(vr)?;
        let name = v.name.clone();
        if v.ty != ty {
            return Err(error(format!(
                "`{name}` is a {:?} variable, not {ty:?}",
                v.ty
            )));
        }
        match v.causality {
            Causality::Parameter | Causality::Input => {}
            Causality::Output => {
                return Err(error(format!("`{name}` is an output: it cannot be set")))
            }
            Causality::Independent => {
                return Err(error(format!(
                    "`{name}` is the independent variable: doStep advances it"
                )))
            }
        }
        let before_init = matches!(self.phase, Phase::Instantiated | Phase::Initialization);
        if v.variability == Variability::Fixed && !before_init {
            return Err(error(format!(
                "`{name}` is a fixed parameter: set it before initialisation ends"
            )));
        }
        if self.phase == Phase::Terminated {
            return Err(error(format!("cannot set `{name}` after terminate")));
        }
        if !value.is_finite() {
            return Err(error(format!("`{name}` = {value} is not finite")));
        }
        let below = v.min.is_some_and(|m| value < m);
        let above = v.max.is_some_and(|m| value > m);
        if below || above {
            let lo = v.min.map_or("-inf".into(), |m| m.to_string());
            let hi = v.max.map_or("inf".into(), |m| m.to_string());
            return Err(error(format!(
                "`{name}` = {value} is out of its range [{lo}, {hi}]"
            )));
        }
        if let Role::Wall(i) = v.role {
            // The parameter and the input are one wall parameter.
            let role = Role::Wall(i);
            for (k, w) in self.vars.list.iter().enumerate() {
                if w.role == role {
                    self.values[k] = value;
                }
            }
        } else {
            self.values[vr as usize] = value;
        }
        Ok(())
    }

    /// `doStep(t, h)`: the inputs set since the last step, then steps of `dt` to the
    /// solver time nearest `t + h` (see the module doc).
    pub fn do_step(&mut self, t: f64, h: f64) -> Result<Stepped, FmiError> {
        self.expect(&[Phase::Stepping], "do a step")?;
        let now = self.values[0];
        if !(t.is_finite() && (t - now).abs() <= 1e-9 * now.abs().max(1.0)) {
            return Err(error(format!(
                "currentCommunicationPoint {t} is not the FMU's time {now}"
            )));
        }
        if !(h.is_finite() && h >= 0.0) {
            return Err(error(format!(
                "communicationStepSize {h} is not a finite step >= 0"
            )));
        }
        let mut changes = Vec::new();
        let model = self.model.as_ref().expect("stepping has a model");
        let current = match model {
            Model::Two(s) => s.params().clone(),
            Model::Three(s) => s.params().clone(),
        };
        for (i, w) in self.vars.wall_params.iter().enumerate() {
            let v = self.value_of(Role::Wall(i));
            if current.get(&w.name) != Some(v) {
                changes.push((w.name.clone(), v));
            }
        }
        let target = t + h - self.start_time;
        let t0 = Instant::now();
        let (kinds, probe) = self.output_kinds();
        let pool = self.pool.as_ref().expect("stepping has threads");
        let model = self.model.as_mut().expect("stepping has a model");
        // One hand-off to the instance's threads: the steps, then the outputs.
        let (substeps, values) = pool.install(|| match model {
            Model::Two(s) => s
                .advance(&changes, target)
                .map(|n| (n, s.observe(&kinds, &probe))),
            Model::Three(s) => s
                .advance(&changes, target)
                .map(|n| (n, s.observe(&kinds, &probe))),
        })?;
        self.values[0] = t + h;
        self.store_outputs(values);
        let seconds = t0.elapsed().as_secs_f64();
        self.set_output(Output::Substeps, substeps as f64);
        self.set_output(Output::StepSeconds, seconds);
        Ok(Stepped { substeps, seconds })
    }

    /// The running wall's value of parameter `name` (none before initialisation ends).
    pub fn wall_value(&self, name: &str) -> Option<f64> {
        match self.model.as_ref()? {
            Model::Two(s) => s.params().get(name),
            Model::Three(s) => s.params().get(name),
        }
    }

    /// The master time the solver has reached (`lastSuccessfulTime` after a failed step).
    pub fn solver_time(&self) -> f64 {
        let t = match &self.model {
            Some(Model::Two(s)) => s.runner.simulation().time(),
            Some(Model::Three(s)) => s.runner.simulation().time(),
            None => return self.values[0],
        };
        self.start_time + t
    }

    fn set_output(&mut self, o: Output, value: f64) {
        if let Some(&(i, _)) = self.outputs.iter().find(|(_, p)| *p == o) {
            self.values[i] = value;
        }
    }

    /// The outputs' kinds and the probe point.
    fn output_kinds(&self) -> (Vec<Output>, Vec<f64>) {
        let kinds = self.outputs.iter().map(|(_, o)| *o).collect();
        let d = self.vars.dimension;
        let probe = (0..d).map(|k| self.value_of(Role::Probe(k))).collect();
        (kinds, probe)
    }

    /// Compute the outputs of the current state.
    fn observe(&mut self) {
        let (kinds, probe) = self.output_kinds();
        let (Some(model), Some(pool)) = (self.model.as_mut(), self.pool.as_ref()) else {
            return;
        };
        let values = pool.install(|| match model {
            Model::Two(s) => s.observe(&kinds, &probe),
            Model::Three(s) => s.observe(&kinds, &probe),
        });
        self.store_outputs(values);
    }

    /// Keep the outputs [`Sim::observe`] computed (all but the instance's own).
    fn store_outputs(&mut self, values: Vec<f64>) {
        for ((i, o), v) in self.outputs.iter().zip(values) {
            if !matches!(o, Output::Substeps | Output::StepSeconds) {
                self.values[*i] = v;
            }
        }
    }

    /// `GetFMUState`: cheap (the `C_m` grid is shared, not copied).
    pub fn save(&self) -> Saved {
        let sim = self.model.as_ref().map(|m| match m {
            Model::Two(s) => SavedSim::Two(s.runner.state()),
            Model::Three(s) => SavedSim::Three(s.runner.state()),
        });
        Saved {
            start_time: self.start_time,
            values: self.values.clone(),
            sim,
        }
    }

    /// `SetFMUState`: the values and the simulation of `saved`; the steps that follow
    /// give the same bits as those that followed the save.
    pub fn restore(&mut self, saved: &Saved) -> Result<(), FmiError> {
        if saved.values.len() != self.values.len() {
            return Err(error("the FMU state is not one of this FMU's"));
        }
        match (&mut self.model, &saved.sim) {
            (Some(Model::Two(s)), Some(SavedSim::Two(st))) => s.runner.set_state(st.clone()),
            (Some(Model::Three(s)), Some(SavedSim::Three(st))) => s.runner.set_state(st.clone()),
            (None, None) => Ok(()),
            (None, Some(_)) => {
                return Err(error(
                    "this FMU state was saved after initialisation: set it after \
                     ExitInitializationMode",
                ))
            }
            _ => return Err(error("the FMU state does not match this instance's phase")),
        }
        .map_err(|e| error(e.to_string()))?;
        self.start_time = saved.start_time;
        self.values.clone_from(&saved.values);
        Ok(())
    }

    /// A saved state as bytes (`SerializeFMUState`).
    pub fn serialize(&self, saved: &Saved) -> Vec<u8> {
        let sim = saved.sim.as_ref().map(|s| match s {
            SavedSim::Two(st) => st.to_bytes(),
            SavedSim::Three(st) => st.to_bytes(),
        });
        let bytes = SavedBytes {
            format: SAVED_FORMAT,
            token: self.token.clone(),
            start_time: saved.start_time,
            values: saved.values.clone(),
            sim,
        };
        postcard::to_allocvec(&bytes).expect("a state always serialises")
    }

    /// A saved state from [`Instance::serialize`] of an instance of the same FMU.
    pub fn deserialize(&self, bytes: &[u8]) -> Result<Saved, FmiError> {
        let b: SavedBytes = postcard::from_bytes(bytes)
            .map_err(|e| error(format!("cannot decode the FMU state: {e}")))?;
        if b.format != SAVED_FORMAT || b.token != self.token {
            return Err(error("the serialised FMU state is not one of this FMU's"));
        }
        if b.values.len() != self.values.len() {
            return Err(error(
                "the serialised FMU state has the wrong number of values",
            ));
        }
        let sim = match b.sim {
            None => None,
            Some(s) => Some(match self.vars.dimension {
                2 => SavedSim::Two(SimState::from_bytes(&s).map_err(|e| error(e.to_string()))?),
                _ => SavedSim::Three(SimState::from_bytes(&s).map_err(|e| error(e.to_string()))?),
            }),
        };
        Ok(Saved {
            start_time: b.start_time,
            values: b.values,
            sim,
        })
    }
}

/// The scene with wall parameters changed in the case text itself (`--set` keys), so
/// the run and its precomputation start from them.
fn with_wall_params(scene: Scene, changed: &[(String, f64)]) -> Result<Scene, FmiError> {
    if changed.is_empty() {
        return Ok(scene);
    }
    let doc: toml_edit::DocumentMut = scene
        .text
        .parse()
        .map_err(|e: toml_edit::TomlError| error(e.to_string()))?;
    let mut overrides = Vec::new();
    for (name, v) in changed {
        let entry = doc
            .get("wall")
            .and_then(|w| w.get("params"))
            .and_then(|p| p.get(name));
        let key = match entry {
            Some(e) if e.is_inline_table() || e.is_table() => format!("wall.params.{name}.value"),
            _ => format!("wall.params.{name}"),
        };
        overrides.push((key, format!("{v:?}")));
    }
    Scene::parse(&scene.text, &scene.origin, &scene.name, &overrides)
        .map_err(|e| error(e.to_string()))
}
