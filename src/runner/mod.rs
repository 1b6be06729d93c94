//! The stepping core: one [`Runner`] drives every front end (`imps run`, `imps serve`,
//! `imps figures`, the analyses, later the FMU and the study). It owns the
//! [`Simulation`], its [`WallDriver`], the sinks and the step tally; a front end builds a
//! runner from a [`Scene`], adds its sinks, and calls [`Runner::step`] or
//! [`Runner::advance_to`], then [`Runner::finish`]. See `docs/architecture.md`.
//!
//! At every step boundary the runner applies the parameter changes queued by
//! [`Runner::set_params`] (a controller's, validated when queued) and then the case's
//! schedule, both through [`WallDriver::set_params`] (which recomputes `C_m` where the
//! wall moved), then steps, then feeds the sinks: [`Sink::step`] every step,
//! [`Sink::frame`] every output interval. A failing step finishes every sink at once, with
//! the error in the summary, so a diverged run leaves its evidence behind.

mod build;
pub mod checkpoint;

pub use build::{build_simulation, Precomputation};

use crate::boundary::dummy::DummyParticles;
use crate::geometry::{Aabb, ParamError, Vector, Wall};
use crate::io::summary::{PrecomputeSummary, RunFacts, StepTally, Summary};
use crate::io::{field_names, AnyDimSink, Frame, RunInfo, SceneView, Sink, StepView};
use crate::mps::{SimState, Simulation, StateError, StepError, StepStats};
use crate::scene::{Scene, SceneError};
use crate::wall_driver::{WallDriver, WallUpdate, WallUpdateStats};
use std::any::Any;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Instant;

#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("{0}")]
    Scene(#[from] SceneError),
    #[error("{0}")]
    Step(#[from] StepError),
    #[error("output: {0}")]
    Io(#[from] std::io::Error),
    #[error("wall parameters: {0}")]
    Wall(ParamError),
    #[error("output `{sink}`: {source}")]
    Sink {
        sink: String,
        #[source]
        source: Box<dyn std::error::Error + Send + Sync + 'static>,
    },
    #[error("{0}")]
    State(#[from] StateError),
    #[error("checkpoint: {0}")]
    Checkpoint(String),
    #[error("the run has ended ({0}); no more steps")]
    Ended(String),
    #[error("cannot advance to t = {0} s: not a finite time")]
    Time(f64),
    #[error("interrupted by {} at step {step}", signal_name(*.signal))]
    Interrupted { signal: usize, step: usize },
}

/// A request to stop at the next step boundary: the number of the signal that asked
/// (0: none), set from a signal handler (`imps run`, `imps serve`).
pub type Interrupt = Arc<AtomicUsize>;

/// `SIGINT`, `SIGTERM` or `signal N`.
pub fn signal_name(signal: usize) -> String {
    match signal {
        2 => "SIGINT".into(),
        15 => "SIGTERM".into(),
        n => format!("signal {n}"),
    }
}

/// What a finished run hands back: its summary and its sinks, whose results a front end
/// reads with [`Finished::take_sink`].
pub struct Finished<const D: usize> {
    pub summary: Summary,
    sinks: Vec<Box<dyn Sink<D>>>,
}

impl<const D: usize> Finished<D> {
    /// The first sink of type `T`, taken out.
    pub fn take_sink<T: Sink<D>>(&mut self) -> Option<T> {
        let k = self
            .sinks
            .iter()
            .position(|s| (&**s as &dyn Any).is::<T>())?;
        let any: Box<dyn Any> = self.sinks.remove(k);
        any.downcast::<T>().ok().map(|b| *b)
    }
}

/// A box of a sink for either dimension as a sink of dimension `D` (2 or 3).
fn sink_of_dimension<const D: usize>(s: Box<dyn AnyDimSink>) -> Box<dyn Sink<D>> {
    let any: Box<dyn Any> = match D {
        2 => Box::new(s as Box<dyn Sink<2>>),
        _ => Box::new(s as Box<dyn Sink<3>>),
    };
    *any.downcast::<Box<dyn Sink<D>>>()
        .expect("runners exist for 2D and 3D only")
}

/// Steps a simulation and feeds its sinks.
pub struct Runner<const D: usize> {
    sim: Simulation<D, Wall<D>>,
    driver: WallDriver<D>,
    sinks: Vec<Box<dyn Sink<D>>>,
    tally: StepTally,
    info: RunInfo,
    /// Steps between frames (0: none).
    interval: usize,
    precompute: Option<PrecomputeSummary>,
    /// Validated changes waiting for the next step boundary.
    pending: Vec<(String, f64)>,
    /// [`Runner::apply_pending`] ran at this step boundary already (a front end that
    /// applies the changes before stepping, to reject what the wall refuses): the step
    /// does not apply them again, which would move the wall twice its step limit.
    boundary_applied: bool,
    params_applied: usize,
    last_update: Option<WallUpdate>,
    last_frame_step: Option<usize>,
    begun: bool,
    /// The summary, once the sinks are finished.
    ended: Option<Summary>,
    failure: Option<String>,
    step_seconds: f64,
    started: Option<Instant>,
    /// What [`Sink::scene`] shows besides the simulation's wall and grid.
    geometry: Geometry<D>,
    interrupt: Option<Interrupt>,
    /// The signal that stopped the run.
    interrupted: Option<usize>,
    /// Where and how often to write restartable state.
    checkpoint: Option<checkpoint::Checkpointing>,
}

/// The region to draw the wall in and the corrected model's dummies.
struct Geometry<const D: usize> {
    bounds: Aabb<D>,
    dummies_raw: Vec<Vector<D>>,
    dummies: Vec<Vector<D>>,
}

impl<const D: usize> Runner<D> {
    /// A runner of `scene` from its initial state (with the corrected model's
    /// precomputation).
    pub fn new(scene: &Scene) -> Result<Self, RunError> {
        let (setup, sim, pre, (raw, all, on_wall)) = build::build(scene)?;
        // The dummies a refresh of a changed wall starts from.
        let placed = (!all.is_empty()).then(|| DummyParticles {
            surface: all[..on_wall].to_vec(),
            volume: all[on_wall..].to_vec(),
        });
        let driver = build::driver(&setup, &sim, pre.as_ref(), placed);
        let mut runner = Self::assemble(scene, setup, sim, driver, pre.map(|p| p.summary));
        (runner.geometry.dummies_raw, runner.geometry.dummies) = (raw, all);
        Ok(runner)
    }

    /// A runner of `scene` continuing from a saved `state` (of a run of the same case):
    /// its steps give the same bits as the run the state was saved from.
    pub fn restore(scene: &Scene, mut state: SimState<D>) -> Result<Self, RunError> {
        let setup = scene.build::<D>()?;
        let refresh = std::mem::take(&mut state.refresh);
        let sim = Simulation::restore(setup.settings.clone(), setup.wall.clone(), state)?;
        let pre = build::recompute_plan(&setup, &sim);
        let mut driver = build::driver(&setup, &sim, pre.as_ref(), None);
        driver
            .restore_refresh(refresh, &sim)
            .map_err(RunError::Wall)?;
        Ok(Self::assemble(scene, setup, sim, driver, None))
    }

    /// A runner continuing from a state file of [`Runner::save_state`].
    pub fn restore_file(scene: &Scene, path: &Path) -> Result<Self, RunError> {
        let bytes = std::fs::read(path)?;
        Self::restore(scene, SimState::from_bytes(&bytes)?)
    }

    fn assemble(
        scene: &Scene,
        setup: crate::scene::Setup<D>,
        sim: Simulation<D, Wall<D>>,
        driver: WallDriver<D>,
        precompute: Option<PrecomputeSummary>,
    ) -> Self {
        let s = sim.settings();
        let c = sim.constants();
        let info = RunInfo {
            case: scene.name.clone(),
            dimension: D,
            spacing: s.spacing,
            re: s.re,
            n0: c.n0,
            lambda: c.lambda,
            dt: s.dt,
            wall_model: s.wall_model.name().to_string(),
            effects: s.effects.names().iter().map(|e| e.to_string()).collect(),
            params: sim.wall().params().clone(),
            scheduled: setup.schedule.iter().map(|s| s.0.clone()).collect(),
            fields: field_names(D),
            case_text: scene.text.clone(),
            start_step: sim.step_count(),
            start_time: sim.time(),
            particles: sim.particles().len(),
        };
        let bounds =
            crate::scene::plan::correction_region(scene, &setup.wall, sim.particles(), s.re);
        Self {
            geometry: Geometry {
                bounds,
                dummies_raw: Vec::new(),
                dummies: Vec::new(),
            },
            sim,
            driver,
            sinks: Vec::new(),
            tally: StepTally::default(),
            info,
            interval: setup.output.interval,
            precompute,
            pending: Vec::new(),
            boundary_applied: false,
            params_applied: 0,
            last_update: None,
            last_frame_step: None,
            begun: false,
            ended: None,
            failure: None,
            step_seconds: 0.0,
            started: None,
            interrupt: None,
            interrupted: None,
            checkpoint: None,
        }
    }

    /// Write a checkpoint ([`checkpoint::Checkpoint`]) after every `plan.every` steps.
    pub fn set_checkpoint(&mut self, plan: checkpoint::Checkpointing) {
        self.checkpoint = Some(plan);
    }

    /// The checkpoint of the current state under `plan`.
    fn write_checkpoint(&self, plan: &checkpoint::Checkpointing) -> std::io::Result<()> {
        checkpoint::Checkpoint {
            format: checkpoint::FORMAT,
            origin: plan.origin.clone(),
            name: plan.name.clone(),
            case_text: plan.case_text.clone(),
            total_steps: plan.total_steps,
            state: self.state().to_bytes(),
        }
        .write(&plan.path)
    }

    /// Stop at the next step boundary once `flag` is set: [`Runner::step`] (and
    /// [`Runner::check_interrupt`]) then finish every sink, the summary saying so, and
    /// return [`RunError::Interrupted`].
    pub fn set_interrupt(&mut self, flag: Interrupt) {
        self.interrupt = Some(flag);
    }

    /// If the interrupt is set: finish every sink (once) and return the error.
    pub fn check_interrupt(&mut self) -> Result<(), RunError> {
        let signal = match &self.interrupt {
            Some(f) => f.load(Ordering::SeqCst),
            None => 0,
        };
        if signal == 0 {
            return Ok(());
        }
        let e = RunError::Interrupted {
            signal,
            step: self.sim.step_count(),
        };
        if self.ended.is_none() {
            self.interrupted = Some(signal);
            self.fail(&e);
        }
        Err(e)
    }

    /// Add a sink (before the first step).
    pub fn add_sink(&mut self, sink: Box<dyn Sink<D>>) {
        self.sinks.push(sink);
    }

    /// Add a sink written for either dimension.
    pub fn add_any_sink(&mut self, sink: Box<dyn AnyDimSink>) {
        self.sinks.push(sink_of_dimension::<D>(sink));
    }

    /// Steps between frames (0: none); the case's `output.interval` by default.
    pub fn set_interval(&mut self, steps: usize) {
        self.interval = steps;
    }

    pub fn interval(&self) -> usize {
        self.interval
    }

    pub fn info(&self) -> &RunInfo {
        &self.info
    }

    pub fn simulation(&self) -> &Simulation<D, Wall<D>> {
        &self.sim
    }

    /// The simulation, for initial conditions set by hand (tests, restarts): call before
    /// the first step.
    pub fn simulation_mut(&mut self) -> &mut Simulation<D, Wall<D>> {
        &mut self.sim
    }

    pub fn into_simulation(self) -> Simulation<D, Wall<D>> {
        self.sim
    }

    pub fn wall_stats(&self) -> &WallUpdateStats {
        &self.driver.stats
    }

    /// The last wall update (scheduled or from [`Runner::set_params`]).
    pub fn last_update(&self) -> Option<&WallUpdate> {
        self.last_update.as_ref()
    }

    /// Parameter values applied so far through [`Runner::set_params`].
    pub fn params_applied(&self) -> usize {
        self.params_applied
    }

    /// Seconds spent in steps (wall driver and solver).
    pub fn step_seconds(&self) -> f64 {
        self.step_seconds
    }

    /// The state at this step boundary (queued parameter changes are not part of it).
    pub fn state(&self) -> SimState<D> {
        let mut s = self.sim.state();
        s.refresh = self.driver.refresh_state();
        s
    }

    /// Continue from `state`, a state of this run saved earlier or later (an FMU master's
    /// rollback, `fmi3SetFMUState`): the simulation is rebuilt from it in place, keeping the
    /// wall driver and its recompute plan, and queued changes are dropped. A run ended by a
    /// failed step steps again, unless its sinks were finished (they would not take more).
    pub fn set_state(&mut self, mut state: SimState<D>) -> Result<(), RunError> {
        if self.ended.is_some() && !self.sinks.is_empty() {
            let why = self.failure.clone().unwrap_or_else(|| "finished".into());
            return Err(RunError::Ended(why));
        }
        // (The case's dt: the dt the step guard regrows to is the case's, not the one the
        // run had when it rolled back.)
        let settings = self.sim.case_settings();
        let refresh = std::mem::take(&mut state.refresh);
        self.sim = Simulation::restore(settings, self.sim.wall().clone(), state)?;
        self.driver
            .restore_refresh(refresh, &self.sim)
            .map_err(RunError::Wall)?;
        self.pending.clear();
        self.boundary_applied = false;
        self.ended = None;
        self.failure = None;
        self.last_frame_step = None;
        Ok(())
    }

    /// The box the wall is drawn and measured in (the corrected model's grid region).
    pub fn wall_bounds(&self) -> Aabb<D> {
        self.geometry.bounds
    }

    /// Write the state to `path` (through a `.partial` file, renamed when whole).
    pub fn save_state(&self, path: &Path) -> Result<(), RunError> {
        checkpoint::write_atomically(path, &self.state().to_bytes())?;
        Ok(())
    }

    /// Check a parameter value without queuing it: a known parameter, not driven by the
    /// case's schedule, finite and within its range.
    pub fn check_param(&self, name: &str, value: f64) -> Result<(), ParamError> {
        let mut params = self.sim.wall().params().clone();
        params.set(name, value)?;
        if self.info.scheduled.iter().any(|p| p == name) {
            return Err(ParamError::Scheduled {
                name: name.to_string(),
            });
        }
        Ok(())
    }

    /// Queue parameter changes for the next step boundary, all or none (every value is
    /// checked first); a later value of the same parameter replaces a queued one.
    pub fn set_params(&mut self, changes: &[(String, f64)]) -> Result<(), ParamError> {
        for (name, v) in changes {
            self.check_param(name, *v)?;
        }
        for (name, v) in changes {
            self.pending.retain(|(n, _)| n != name);
            self.pending.push((name.clone(), *v));
        }
        Ok(())
    }

    /// Tell the sinks the run begins (done by the first step; call it to have them begin
    /// earlier, e.g. a log that records the initial frame).
    pub fn begin(&mut self) -> Result<(), RunError> {
        if self.begun {
            return Ok(());
        }
        self.begun = true;
        self.started = Some(Instant::now());
        let info = &self.info;
        let g = &self.geometry;
        let scene = SceneView {
            wall: self.sim.wall(),
            bounds: g.bounds,
            dummies_raw: &g.dummies_raw,
            dummies: &g.dummies,
            correction: self.sim.correction(),
        };
        for s in &mut self.sinks {
            let begun = s.begin(info).and_then(|()| s.scene(&scene));
            begun.map_err(|e| RunError::Sink {
                sink: s.name(),
                source: e,
            })?;
        }
        Ok(())
    }

    /// Apply the queued changes and then the schedule now, at this step boundary (the
    /// first thing [`Runner::step`] does). Returns the last update made, if any. Once per
    /// boundary: changes queued after it wait for the next one.
    pub fn apply_pending(&mut self) -> Result<Option<WallUpdate>, RunError> {
        self.begin()?;
        if self.boundary_applied {
            return Ok(None);
        }
        let mut made = None;
        if !self.pending.is_empty() {
            // A change larger than the wall's step limit is applied in parts: the targets
            // stay queued until the wall reaches them (WallDriver::limit).
            let (changes, complete) = self
                .driver
                .limit(&self.sim, &self.pending)
                .map_err(RunError::Wall)?;
            if complete {
                self.pending.clear();
            }
            // With the `moving_wall` effect the change is a motion over the next step (its
            // normal velocity enters the wall terms); without it, a jump.
            let interval = if self.sim.settings().effects.moving_wall {
                self.sim.settings().dt
            } else {
                0.0
            };
            let u = self
                .driver
                .set_params(&mut self.sim, &changes, interval)
                .map_err(RunError::Wall)?;
            if complete {
                self.params_applied += changes.len();
            }
            self.wall_update(&u)?;
            made = Some(u);
        }
        if let Some(u) = self
            .driver
            .before_step(&mut self.sim)
            .map_err(RunError::Wall)?
        {
            self.wall_update(&u)?;
            made = Some(u);
        }
        self.boundary_applied = true;
        Ok(made)
    }

    fn wall_update(&mut self, u: &WallUpdate) -> Result<(), RunError> {
        for s in &mut self.sinks {
            s.wall_update(u).map_err(|e| RunError::Sink {
                sink: s.name(),
                source: e,
            })?;
        }
        self.last_update = Some(u.clone());
        Ok(())
    }

    /// One step: queued changes and the schedule, the step, then the sinks.
    pub fn step(&mut self) -> Result<StepStats, RunError> {
        self.check_interrupt()?;
        if let Some(summary) = &self.ended {
            let why = summary.error.clone().unwrap_or_else(|| "finished".into());
            return Err(RunError::Ended(why));
        }
        match self.step_unchecked() {
            Ok(st) => Ok(st),
            Err(e) => {
                self.fail(&e);
                Err(e)
            }
        }
    }

    fn step_unchecked(&mut self) -> Result<StepStats, RunError> {
        let t0 = Instant::now();
        self.apply_pending()?;
        self.boundary_applied = false;
        self.driver.count_step();
        let st = self.sim.step()?;
        let secs = t0.elapsed().as_secs_f64();
        self.step_seconds += secs;
        self.tally.add(&st);
        let view = StepView {
            stats: &st,
            particles: self.sim.particles(),
            particle_count: self.sim.particles().len(),
            params: self.sim.wall().params(),
            step_seconds: secs,
            wall_updates: &self.driver.stats,
        };
        for s in &mut self.sinks {
            s.step(&view).map_err(|e| RunError::Sink {
                sink: s.name(),
                source: e,
            })?;
        }
        if self.interval > 0 && st.step % self.interval == 0 {
            self.frame()?;
        }
        if let Some(plan) = &self.checkpoint {
            if plan.every > 0 && st.step % plan.every == 0 {
                self.write_checkpoint(plan)?;
            }
        }
        Ok(st)
    }

    /// `n` steps; stops at the first error.
    ///
    /// The loop runs on a rayon worker thread, so each step's parallel loops start there
    /// in place: stepped from another thread, every step would hand itself to the pool
    /// and wait for it, two thread wake-ups per step (about 90 us on a 200-particle case
    /// at one thread, half its step; docs/performance.md).
    pub fn run_steps(&mut self, n: usize) -> Result<(), RunError> {
        rayon::scope(|_| {
            for _ in 0..n {
                self.step()?;
            }
            Ok(())
        })
    }

    /// Step until the simulation time is within half a step of `t`: whole steps of the
    /// case's `dt`, the last one never shortened (a shortened step would change the PPE's
    /// compressibility term and the collision distances it was tuned for, and a run
    /// advanced in pieces would differ from one advanced at once). Each call aims at the
    /// absolute time `t`, so the difference never grows beyond half a step over many calls.
    /// Returns the steps taken. (An FMU's `doStep` is this call.)
    pub fn advance_to(&mut self, t: f64) -> Result<usize, RunError> {
        if !t.is_finite() {
            return Err(RunError::Time(t));
        }
        // On a rayon worker, as in `run_steps`.
        rayon::scope(|_| {
            let mut steps = 0;
            while t - self.sim.time() > 0.5 * self.sim.settings().dt {
                self.step()?;
                steps += 1;
            }
            Ok(steps)
        })
    }

    /// A frame of the current state to every sink (once per step: a second call at the
    /// same step does nothing).
    pub fn frame(&mut self) -> Result<(), RunError> {
        self.begin()?;
        let step = self.sim.step_count();
        if self.last_frame_step == Some(step) {
            return Ok(());
        }
        self.last_frame_step = Some(step);
        let frame = Frame::of(&self.sim);
        for s in &mut self.sinks {
            s.frame(&frame).map_err(|e| RunError::Sink {
                sink: s.name(),
                source: e,
            })?;
        }
        Ok(())
    }

    /// The run summary so far.
    pub fn summary(&self) -> Summary {
        Summary::of(
            &self.sim,
            &self.tally,
            RunFacts {
                case: self.info.case.clone(),
                wall_seconds: self.started.map_or(0.0, |t| t.elapsed().as_secs_f64()),
                step_seconds: self.step_seconds,
                precompute: self.precompute.clone(),
                wall_updates: (self.driver.is_scheduled() || self.driver.stats.updates > 0)
                    .then(|| self.driver.stats.clone()),
                error: self.failure.clone(),
                interrupted: self.interrupted.map(signal_name),
            },
        )
    }

    /// Finish every sink after a failure (their own errors are reported on stderr: the
    /// step's error is the one returned).
    fn fail(&mut self, e: &RunError) {
        self.failure = Some(e.to_string());
        if let Err(sink_err) = self.end() {
            eprintln!("imps: after `{e}`: {sink_err}");
        }
    }

    /// Finish every sink with the summary; the first sink error is returned after all
    /// have been finished.
    fn end(&mut self) -> Result<(), RunError> {
        if self.ended.is_some() {
            return Ok(());
        }
        let summary = self.summary();
        let frame = Frame::of(&self.sim);
        let mut first = None;
        for s in &mut self.sinks {
            if let Err(e) = s.finish(&frame, &summary) {
                first.get_or_insert(RunError::Sink {
                    sink: s.name(),
                    source: e,
                });
            }
        }
        self.ended = Some(summary);
        first.map_or(Ok(()), Err)
    }

    /// End the run: finish every sink (unless a failed step already did) and hand back the
    /// summary and the sinks.
    pub fn finish(&mut self) -> Result<Finished<D>, RunError> {
        self.end()?;
        Ok(Finished {
            summary: self.ended.clone().expect("ended"),
            sinks: std::mem::take(&mut self.sinks),
        })
    }
}
