//! `imps run` as a library call: a [`Runner`] of the scene with the sinks the options and
//! the case's `[output]` ask for (`final.csv`, `summary.json`, the time average), stepped
//! for the case's steps. The CLI, the analyses and the tests call [`run_dim`] or
//! [`run_case`].

pub use crate::runner::{build_simulation, Finished, Precomputation, RunError, Runner};

use crate::analysis::Averages;
use crate::geometry::Wall;
use crate::io::average::TimeAverage;
use crate::io::csv::FinalCsv;
use crate::io::summary::{Summary, SummaryJson};
use crate::io::{AnyDimSink, Sink};
use crate::mps::Simulation;
use crate::runner::checkpoint::{Checkpoint, Checkpointing};
use crate::scene::plan::OutputPlan;
use crate::scene::Scene;
use std::path::{Path, PathBuf};

/// Options of one run; each overrides the case's `[output]` when given.
#[derive(Default)]
pub struct RunOptions {
    /// Steps to run (default: the case's `numerics.steps`).
    pub steps: Option<usize>,
    /// Average each particle's pressure and position over the last K steps (`p_avg`,
    /// `x_avg`, ...), 0 for the case's `output.average_last`.
    pub average_last: usize,
    /// Directory for `final.csv`, `summary.json` and `case.toml` (default: the case's
    /// `output.dir`, else none).
    pub out: Option<PathBuf>,
    /// Steps between frames (default: the case's `output.interval`; 0: only the final
    /// state).
    pub interval: Option<usize>,
    /// Further sinks (a progress bar, a log): they work in either dimension.
    pub sinks: Vec<Box<dyn AnyDimSink>>,
    /// Stop at the next step boundary once set ([`crate::runner::Runner::set_interrupt`]).
    pub interrupt: Option<crate::runner::Interrupt>,
    /// Write a checkpoint every `N` steps to the file (`imps run --checkpoint-every`).
    pub checkpoint: Option<(usize, PathBuf)>,
}

/// The result of a run: its summary, the final state, and the time averages when asked.
pub struct RunResult<const D: usize> {
    pub summary: Summary,
    pub simulation: Simulation<D, Wall<D>>,
    /// Each particle's averaged pressure, and its averaged height (the last coordinate):
    /// the analytic hydrostatic pressure `rho g (y_s - y)` is linear in `y`, so its time
    /// average along a particle's path is taken at this height.
    pub pressure_average: Option<Vec<f64>>,
    pub height_average: Option<Vec<f64>>,
    /// The run's sinks, to take results from ([`Finished::take_sink`]).
    pub outputs: Finished<D>,
}

impl<const D: usize> RunResult<D> {
    /// The time averages, when the run kept them.
    pub fn averages(&self) -> Option<Averages<'_>> {
        match (&self.pressure_average, &self.height_average) {
            (Some(p), Some(y)) => Some(Averages {
                pressure: p,
                height: y,
            }),
            _ => None,
        }
    }
}

/// What a run of `scene` with `opts` steps and averages, and where it writes.
pub struct Resolved {
    pub steps: usize,
    pub average_last: usize,
    pub out: Option<PathBuf>,
}

/// The options in effect: flags first, then the case's `[output]`.
pub fn resolve(scene: &Scene, opts: &RunOptions) -> Resolved {
    let o = OutputPlan::of(scene);
    let steps = opts.steps.unwrap_or(o.steps);
    let average_last = if opts.average_last > 0 {
        opts.average_last
    } else {
        o.average_last
    };
    Resolved {
        steps,
        average_last: average_last.min(steps),
        out: opts.out.clone().or(o.dir),
    }
}

/// The sinks of `--out DIR` (`final.csv` with the averaged columns when averaging,
/// `summary.json`), after saving the case as `DIR/case.toml`; none without a directory.
/// `from_step` is the last step not averaged.
pub fn out_sinks<const D: usize>(
    scene: &Scene,
    out: Option<&PathBuf>,
    average_from: Option<usize>,
) -> std::io::Result<Vec<Box<dyn Sink<D>>>> {
    let mut sinks: Vec<Box<dyn Sink<D>>> = Vec::new();
    if let Some(dir) = out {
        std::fs::create_dir_all(dir)?;
        std::fs::write(dir.join("case.toml"), &scene.text)?;
        let mut csv = FinalCsv::new(dir.join("final.csv"));
        if let Some(from) = average_from {
            csv = csv.with_average(from);
        }
        sinks.push(Box::new(csv));
        sinks.push(Box::new(SummaryJson {
            path: dir.join("summary.json"),
        }));
    }
    Ok(sinks)
}

/// Run `runner` for the resolved steps with the option's sinks and `extra` sinks; the
/// result keeps the simulation and the averages.
pub fn run_runner<const D: usize>(
    scene: &Scene,
    mut runner: Runner<D>,
    opts: RunOptions,
    extra: Vec<Box<dyn Sink<D>>>,
) -> Result<RunResult<D>, RunError> {
    let r = resolve(scene, &opts);
    let start = runner.simulation().step_count();
    if let Some((every, path)) = &opts.checkpoint {
        runner.set_checkpoint(Checkpointing {
            every: *every,
            path: path.clone(),
            origin: scene.origin.clone(),
            name: scene.name.clone(),
            case_text: scene.text.clone(),
            total_steps: start + r.steps,
        });
    }
    let average_from = (r.average_last > 0).then(|| start + r.steps - r.average_last);
    for s in extra {
        runner.add_sink(s);
    }
    for s in out_sinks::<D>(scene, r.out.as_ref(), average_from)? {
        runner.add_sink(s);
    }
    if let Some(from) = average_from {
        runner.add_sink(Box::new(TimeAverage::<D>::after(from)));
    }
    for s in opts.sinks {
        runner.add_any_sink(s);
    }
    if let Some(n) = opts.interval {
        runner.set_interval(n);
    }
    if let Some(flag) = opts.interrupt {
        runner.set_interrupt(flag);
    }
    let stepped = runner.run_steps(r.steps);
    let finished = runner.finish();
    stepped?;
    let mut finished = finished?;
    let (height_average, pressure_average) = finished
        .take_sink::<TimeAverage<D>>()
        .and_then(TimeAverage::into_result)
        .map(|a| (a.height(), a.pressure))
        .unzip();
    Ok(RunResult {
        summary: finished.summary.clone(),
        outputs: finished,
        pressure_average,
        height_average,
        simulation: runner.into_simulation(),
    })
}

/// Build and run a scene of dimension `D` with the sinks the options ask for.
pub fn run_dim<const D: usize>(scene: &Scene, opts: RunOptions) -> Result<RunResult<D>, RunError> {
    run_with::<D>(scene, opts, Vec::new())
}

/// [`run_dim`] with further sinks of dimension `D`.
pub fn run_with<const D: usize>(
    scene: &Scene,
    opts: RunOptions,
    extra: Vec<Box<dyn Sink<D>>>,
) -> Result<RunResult<D>, RunError> {
    run_runner(scene, Runner::<D>::new(scene)?, opts, extra)
}

/// Continue the run of a checkpoint ([`crate::runner::checkpoint`]) to its total step
/// count, or to `opts.steps` steps from the run's start when given; returns its summary.
pub fn resume_case(path: &Path, mut opts: RunOptions) -> Result<Summary, RunError> {
    let bad = RunError::Checkpoint;
    let c = Checkpoint::read(path).map_err(bad)?;
    let scene = Scene::parse(&c.case_text, &c.origin, &c.name, &[])?;
    crate::with_dimension!(scene.case.dimension, D => {
        let state = crate::mps::SimState::<D>::from_bytes(&c.state)?;
        let done = state.step;
        let total = opts.steps.unwrap_or(c.total_steps);
        if total <= done {
            return Err(bad(format!(
                "{} is at step {done}: nothing left to run to step {total}",
                path.display()
            )));
        }
        opts.steps = Some(total - done);
        let mut runner = Runner::<D>::new(&scene)?;
        runner.set_state(state)?;
        Ok(run_runner(&scene, runner, opts, Vec::new())?.summary)
    })
}

/// Build and run a scene of either dimension; returns its summary.
pub fn run_case(scene: &Scene, opts: RunOptions) -> Result<Summary, RunError> {
    crate::with_dimension!(scene.case.dimension, D => Ok(run_dim::<D>(scene, opts)?.summary))
}
