//! The `imps` command line: a thin `clap` front end over the library.

use clap::{Parser, Subcommand};
use imps::io::background::Background;
use imps::io::mcap::McapSink;
use imps::io::summary::Summary;
use imps::io::vtu::VtuSink;
use imps::io::{AnyDimSink, Frame, RunInfo, Sink, SinkResult, StepView};
use imps::run::{run_case, RunError, RunOptions};
use imps::scene::Scene;
use std::path::PathBuf;
use std::process::ExitCode;

/// The progress bar of a run: a sink fed every step (it hides itself when stderr is not a
/// terminal).
struct Progress {
    bar: indicatif::ProgressBar,
}

impl Progress {
    /// One bar of `steps` steps.
    fn new(steps: usize) -> Self {
        let bar = indicatif::ProgressBar::new(steps as u64);
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{elapsed_precise} [{bar:40}] {pos}/{len} steps ({per_sec}, eta {eta}) {msg}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        Self { bar }
    }

    /// A bar for a run of `scene` with `steps` (default: the case's).
    fn of(scene: &Scene, steps: Option<usize>) -> Vec<Box<dyn AnyDimSink>> {
        vec![Box::new(Self::new(
            steps.unwrap_or(imps::scene::plan::OutputPlan::of(scene).steps),
        ))]
    }
}

impl<const D: usize> Sink<D> for Progress {
    fn name(&self) -> String {
        "progress bar".into()
    }

    fn begin(&mut self, _info: &RunInfo) -> SinkResult {
        self.bar.reset();
        Ok(())
    }

    fn step(&mut self, view: &StepView<D>) -> SinkResult {
        self.bar.inc(1);
        let st = view.stats;
        if st.step % 50 == 1 {
            self.bar.set_message(format!(
                "max |v| {:.3} m/s, PPE {} it",
                st.max_speed, st.ppe_iterations
            ));
        }
        Ok(())
    }

    fn finish(&mut self, _frame: &Frame<D>, _summary: &Summary) -> SinkResult {
        self.bar.finish_and_clear();
        Ok(())
    }
}

/// Exit status of a failed run: 2 for an invalid case (as `imps check`), 1 otherwise.
fn failure(e: &RunError) -> ExitCode {
    eprintln!("error: {e}");
    match e {
        RunError::Scene(_) | RunError::Checkpoint(_) => ExitCode::from(2),
        // The shell's status of a process a signal ended: 130 (SIGINT), 143 (SIGTERM).
        RunError::Interrupted { signal, .. } => ExitCode::from((128 + signal.min(&127)) as u8),
        _ => ExitCode::FAILURE,
    }
}

/// SIGINT and SIGTERM set the returned flag to their number: the run stops at the next step
/// boundary with every output finished and exits with 128 + the signal. A second signal
/// ends the process at once.
fn interrupt_on_signals() -> imps::runner::Interrupt {
    use signal_hook::consts::{SIGINT, SIGTERM};
    let flag = imps::runner::Interrupt::default();
    let again = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    for sig in [SIGINT, SIGTERM] {
        let registered =
            signal_hook::flag::register_conditional_shutdown(sig, 128 + sig, again.clone())
                .and_then(|_| signal_hook::flag::register(sig, again.clone()))
                .and_then(|_| signal_hook::flag::register_usize(sig, flag.clone(), sig as usize));
        if let Err(e) = registered {
            eprintln!("warning: signal {sig} will not stop the run cleanly: {e}");
        }
    }
    flag
}

#[derive(Parser)]
#[command(
    name = "imps",
    version,
    about = "MPS fluid solver with implicitly defined walls"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// `KEY=VALUE` of `--set`.
fn parse_set(s: &str) -> Result<(String, String), String> {
    let (k, v) = s
        .split_once('=')
        .ok_or_else(|| format!("`{s}` is not KEY=VALUE"))?;
    if k.trim().is_empty() {
        return Err(format!("`{s}` has an empty key"));
    }
    Ok((k.trim().to_string(), v.trim().to_string()))
}

/// The log files of `imps run` and `imps serve` (each written on a writer thread of its
/// own: `imps::io::background`).
#[derive(clap::Args, Debug, Default)]
struct LogArgs {
    /// Write an MCAP log (Foxglove point clouds, the wall, stats, wall changes, the case
    /// file and the run's facts; see docs/logs.md).
    #[arg(long, value_name = "FILE")]
    mcap: Option<PathBuf>,
    /// Write ParaView files into DIR: a `.vtu` per frame and the time index `<case>.pvd`
    /// (`docs/logs.md`).
    #[arg(long, value_name = "DIR")]
    vtu: Option<PathBuf>,
    /// Write a Rerun recording (open it with `rerun FILE`; docs/logs.md).
    #[arg(long, value_name = "FILE")]
    rrd: Option<PathBuf>,
}

/// Steps between frames of `imps run` when it writes a log and neither `--interval` nor
/// the case's `output.interval` gives one (as `imps serve`).
const LOG_INTERVAL: usize = 10;

impl LogArgs {
    /// The MCAP log's path: the flag, else the case's `output.mcap`.
    fn mcap_path(&self, scene: &Scene) -> Option<PathBuf> {
        let case = scene.case.output.mcap.as_ref().map(PathBuf::from);
        self.mcap.clone().or(case)
    }

    /// Whether any log is asked for.
    fn any(&self, scene: &Scene) -> bool {
        self.mcap_path(scene).is_some() || self.vtu.is_some() || self.rrd.is_some()
    }

    /// The sinks of the logs asked for, topics under `imps/<name>/` (default: the case
    /// name); an error names the file that cannot be created.
    fn sinks(&self, scene: &Scene, name: Option<&str>) -> Result<Vec<Box<dyn AnyDimSink>>, String> {
        let mut sinks: Vec<Box<dyn AnyDimSink>> = Vec::new();
        if let Some(path) = &self.mcap_path(scene) {
            let sink = McapSink::create(path, name.map(str::to_string))?;
            sinks.push(Box::new(Background::new(sink)));
        }
        if let Some(dir) = &self.vtu {
            sinks.push(Box::new(Background::new(VtuSink::new(dir.clone()))));
        }
        if let Some(path) = &self.rrd {
            let rrd = imps::io::rerun::RerunSink::new(path, scene).map_err(|e| e.to_string())?;
            sinks.push(Box::new(Background::new(rrd)));
        }
        Ok(sinks)
    }
}

/// `imps replay LOG --rrd OUT`: the log fed to a Rerun recording.
fn to_rrd(
    rec: &imps::replay::Recording,
    out: &std::path::Path,
) -> Result<serde_json::Value, String> {
    let scene = Scene::parse(&rec.case_text, "the log's case.toml", "recorded", &[])
        .map_err(|e| e.to_string())?;
    let mut sink = imps::io::rerun::RerunSink::new(out, &scene).map_err(|e| e.to_string())?;
    let fed = match rec.dimension {
        2 => imps::replay::feed::feed::<2>(rec, &mut sink),
        3 => imps::replay::feed::feed::<3>(rec, &mut sink),
        d => return Err(format!("the log is of a {d}D run")),
    };
    fed.map_err(|e| format!("converting to {}: {e}", out.display()))?;
    Ok(serde_json::json!({
        "rrd": out.display().to_string(),
        "frames": rec.frames.len(),
        "steps": rec.stats.len(),
        "wall_updates": rec.wall_updates.len(),
    }))
}

/// `--speed X`: a positive, finite factor.
fn parse_speed(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(x) if x > 0.0 && x.is_finite() => Ok(x),
        _ => Err(format!("`{s}` is not a positive number")),
    }
}

#[derive(Subcommand)]
enum Command {
    /// Run a case file.
    Run {
        /// The case file (TOML).
        case: PathBuf,
        /// Number of steps (default: the case's `numerics.steps`).
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
        steps: Option<u64>,
        /// Override a case-file value by its dotted key, e.g. `--set wall.model=flat`.
        #[arg(long = "set", value_name = "KEY=VALUE", value_parser = parse_set)]
        set: Vec<(String, String)>,
        /// Write `final.csv`, `summary.json` and `case.toml` into DIR.
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
        /// Add a column `p_avg`: each particle's pressure averaged over the last K steps.
        #[arg(long, value_name = "K", default_value_t = 0)]
        average_last: usize,
        /// No progress bar and no start banner.
        #[arg(long, short)]
        quiet: bool,
        /// Steps between frames of the logs (default: the case's `output.interval`, else
        /// 10 when a log is written; without a log only the final state is written).
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
        interval: Option<u64>,
        #[command(flatten)]
        logs: LogArgs,
        #[command(flatten)]
        checkpoint: CheckpointArgs,
    },
    /// Continue a run from a checkpoint written by `imps run --checkpoint-every N`, bit
    /// for bit as the run would have gone on, to the run's step count (or `--steps`).
    Resume {
        /// The checkpoint file.
        checkpoint_file: PathBuf,
        /// The run's total number of steps, counted from its start (default: the count
        /// the checkpointed run was asked for).
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
        steps: Option<u64>,
        /// Write `final.csv`, `summary.json` and `case.toml` into DIR.
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
        /// No start banner.
        #[arg(long, short)]
        quiet: bool,
        #[command(flatten)]
        checkpoint: CheckpointArgs,
    },
    /// Draw a 2D case's figures: for a hydrostatic case the paper's Figures 1-3 with both
    /// wall models; for a case with a `[[schedule]]` the moving wall's snapshots (pressure
    /// and `C_m`) and the timeline of its parameters and `C_m` recomputes.
    Figures {
        case: PathBuf,
        #[arg(long = "set", value_name = "KEY=VALUE", value_parser = parse_set)]
        set: Vec<(String, String)>,
        /// Output directory for the PNG files and `report.json`.
        #[arg(long, value_name = "DIR", default_value = "figures")]
        out: PathBuf,
        /// Steps over which pressure is time-averaged.
        #[arg(long, value_name = "K", default_value_t = 100)]
        average_last: usize,
    },
    /// Run a hydrostatic case and print its near-wall pressure figures (JSON): pressure
    /// against `rho g (y_s - y)` within `re` of the wall, and the nearest-neighbour spacing.
    Hydrostatic {
        case: PathBuf,
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
        steps: Option<u64>,
        #[arg(long = "set", value_name = "KEY=VALUE", value_parser = parse_set)]
        set: Vec<(String, String)>,
        /// Steps over which pressure is time-averaged.
        #[arg(long, value_name = "K", default_value_t = 100)]
        average_last: usize,
        /// Also write `final.csv` and `summary.json` (as `imps run --out`) and
        /// `near_wall.csv`, one row per near-wall particle with its error.
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
    },
    /// Run a dam-break case and compare its surge front with the experiments (JSON):
    /// writes `front.csv` (`t,T,front,Z_over_L`), `report.json` and `front.png` into DIR.
    DamBreak {
        case: PathBuf,
        #[arg(long = "set", value_name = "KEY=VALUE", value_parser = parse_set)]
        set: Vec<(String, String)>,
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
        steps: Option<u64>,
        /// Output directory (also gets `final.csv`, `summary.json`, `case.toml`).
        #[arg(long, value_name = "DIR", default_value = "out/dam_break")]
        out: PathBuf,
        /// Directory of the reference CSV files (default: `data/dambreak/` of the source
        /// tree imps was built from).
        #[arg(long, value_name = "DIR")]
        data: Option<PathBuf>,
    },
    /// Run a case as a long-lived stepping process on a Zenoh session (a co-simulation
    /// unit): frames, stats and errors out, wall parameters and step requests in, all
    /// under `imps/NAME/` (see docs/zenoh.md).
    Serve {
        case: PathBuf,
        /// The process name in the key space `imps/NAME/...` (default: the case name).
        #[arg(long)]
        name: Option<String>,
        /// Listen on this Zenoh endpoint, e.g. `tcp/127.0.0.1:7447` (repeatable; default
        /// `tcp/127.0.0.1:7447` when neither --listen nor --connect is given).
        #[arg(long, value_name = "ENDPOINT")]
        listen: Vec<String>,
        /// Connect to this Zenoh endpoint (repeatable).
        #[arg(long, value_name = "ENDPOINT")]
        connect: Vec<String>,
        /// Advance only on step requests (`imps/NAME/step`).
        #[arg(long)]
        lockstep: bool,
        /// End after this many steps (default: run until stopped).
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
        steps: Option<u64>,
        /// Steps between frames (default: the case's `output.interval`, else 10).
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
        interval: Option<u64>,
        #[arg(long = "set", value_name = "KEY=VALUE", value_parser = parse_set)]
        set: Vec<(String, String)>,
        #[command(flatten)]
        logs: LogArgs,
    },
    /// Replay an MCAP log of `imps run` or `imps serve` on the key space of `imps serve`
    /// (same frames, attachments and stats): at the recorded pace, faster or slower, as fast
    /// as possible, or in lock-step (see docs/logs.md).
    Replay {
        /// The MCAP log (`--mcap` of `imps run` / `imps serve`).
        log: PathBuf,
        /// The name in the key space `imps/NAME/...` (default: the recorded one).
        #[arg(long)]
        name: Option<String>,
        /// Replay at X times the recorded pace (default 1).
        #[arg(long, value_name = "X", value_parser = parse_speed, conflicts_with_all = ["as_fast_as_possible", "lockstep"])]
        speed: Option<f64>,
        /// Publish every frame as soon as the previous one is out.
        #[arg(long, conflicts_with = "lockstep")]
        as_fast_as_possible: bool,
        /// Advance only on step requests (`imps/NAME/step`).
        #[arg(long)]
        lockstep: bool,
        /// Listen on this Zenoh endpoint (repeatable; default `tcp/127.0.0.1:7447` when
        /// neither --listen nor --connect is given).
        #[arg(long, value_name = "ENDPOINT")]
        listen: Vec<String>,
        /// Connect to this Zenoh endpoint (repeatable).
        #[arg(long, value_name = "ENDPOINT")]
        connect: Vec<String>,
        /// Convert the log to a Rerun recording instead of publishing it (docs/logs.md).
        #[arg(long, value_name = "OUT.rrd", conflicts_with_all = ["speed", "as_fast_as_possible", "lockstep", "listen", "connect"])]
        rrd: Option<PathBuf>,
    },
    /// Package a case as an FMI Co-Simulation FMU (docs/fmu.md): modelDescription.xml,
    /// the shared library (build it with `cargo build --release -p imps-fmu`), the case
    /// under resources/ and documentation/index.html.
    Fmu {
        /// The case file (TOML).
        case: PathBuf,
        /// The FMU to write.
        #[arg(short = 'o', long = "output", value_name = "OUT.fmu")]
        output: PathBuf,
        /// FMI version of the FMU.
        #[arg(long, value_name = "3|2", default_value_t = 3, value_parser = clap::value_parser!(u8).range(2..=3))]
        fmi_version: u8,
        /// Override a case-file value by its dotted key (the FMU runs the case after them).
        #[arg(long = "set", value_name = "KEY=VALUE", value_parser = parse_set)]
        set: Vec<(String, String)>,
        /// The shared library to package (default: $IMPS_FMU_LIBRARY, else libimps_fmu.so
        /// next to this executable).
        #[arg(long, value_name = "FILE")]
        library: Option<PathBuf>,
    },
    /// Show what accuracy costs in time (docs/study.md): run every combination of the
    /// swept case keys over initial lattices (--starts) and repeats (--repeat), each run a
    /// process of its own, and write study.csv, study.json and plots into --out; or merge
    /// the results of emitted jobs (--collect), or write a report of studies (--report).
    #[command(group(clap::ArgGroup::new("mode").args(["case", "point", "collect", "report"]).required(true)))]
    Study {
        /// The case file (TOML) to study.
        case: Option<PathBuf>,
        /// Sweep a case key over values, `KEY=V1,V2,...` (any `--set` key; repeatable: every
        /// combination runs). Keys that change together share one sweep:
        /// `numerics.spacing:numerics.dt=0.02:0.004,0.01:0.002`.
        #[arg(long = "sweep", value_name = "KEY=V1,V2,...", value_parser = imps::study::Sweep::parse, requires = "case")]
        sweep: Vec<imps::study::Sweep>,
        /// Override a case-file value in every run.
        #[arg(long = "set", value_name = "KEY=VALUE", value_parser = parse_set, requires = "case")]
        set: Vec<(String, String)>,
        /// Runs of each setting (the timing is their median).
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
        repeat: u64,
        /// Initial lattice offsets per setting (the spread of the accuracy figures; the
        /// first is the case's own).
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
        starts: u64,
        /// Runs at once on this machine (timings of concurrent runs share its cores).
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
        jobs: u64,
        /// Worker threads of each run.
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
        threads: u64,
        /// Steps of each run (default: the case's `numerics.steps`).
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
        steps: Option<u64>,
        /// Steps over which the hydrostatic analysis averages pressure (default: the case's
        /// `output.average_last`, else 100; sweep `output.average_last` with `numerics.dt`
        /// to average over equal times).
        #[arg(long, value_name = "K", default_value_t = 0)]
        average_last: usize,
        /// Reference data of the dam-break analysis (default: `data/dambreak/` of the
        /// source tree imps was built from).
        #[arg(long, value_name = "DIR")]
        data: Option<PathBuf>,
        /// The study directory: plan.json, points/, study.csv, study.json, the plots.
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
        /// Write one self-contained command per run to FILE (for GNU parallel, a Slurm job
        /// array, any batch engine) instead of running them; then `--collect DIR`.
        #[arg(long, value_name = "FILE", requires = "case")]
        emit_jobs: Option<PathBuf>,
        /// Run one point K of the study in --out DIR (what --jobs and --emit-jobs run).
        #[arg(long, value_name = "K", requires = "out")]
        point: Option<usize>,
        /// Merge the results in DIR into study.csv, study.json and the plots.
        #[arg(long, value_name = "DIR")]
        collect: Option<PathBuf>,
        /// Write a Markdown report (-o FILE) of these study directories.
        #[arg(long, value_name = "DIR", num_args = 1.., requires = "output")]
        report: Vec<PathBuf>,
        /// The report's file.
        #[arg(short = 'o', long = "output", value_name = "FILE", requires = "report")]
        output: Option<PathBuf>,
        /// Where the report's plots are copied (default: `figures/study/` next to it).
        #[arg(long, value_name = "DIR", requires = "report")]
        figures: Option<PathBuf>,
        /// Markdown put at the head of the report (a hand-written reading).
        #[arg(long, value_name = "FILE", requires = "report")]
        preface: Option<PathBuf>,
        /// No progress bar.
        #[arg(long, short)]
        quiet: bool,
    },
    /// Measure the speed of the step (docs/performance.md): run each case --repeat times
    /// at each --threads count, each run a process of its own, and print the medians
    /// (seconds per step, us per particle-step, PPE iterations, peak memory, the
    /// precomputation and the cost of wall changes) as a Markdown table; --json writes
    /// every figure, the split by phase included.
    Bench {
        /// Case files (default: the benchmark suite of docs/performance.md).
        cases: Vec<PathBuf>,
        /// Worker-thread counts, e.g. `1,2`.
        #[arg(long, value_delimiter = ',', default_value = "1,2", value_parser = clap::value_parser!(u64).range(1..))]
        threads: Vec<u64>,
        /// Runs of each case at each thread count.
        #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u64).range(1..))]
        repeat: u64,
        /// Steps of each run (default: the case's `numerics.steps`).
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
        steps: Option<u64>,
        /// Override a case-file value in every run.
        #[arg(long = "set", value_name = "KEY=VALUE", value_parser = parse_set)]
        set: Vec<(String, String)>,
        /// Write the figures as JSON (with the machine they ran on) to FILE.
        #[arg(long, value_name = "FILE")]
        json: Option<PathBuf>,
        /// No progress bar.
        #[arg(long, short)]
        quiet: bool,
    },
    /// Validate a case file without running it.
    Check {
        case: PathBuf,
        #[arg(long = "set", value_name = "KEY=VALUE", value_parser = parse_set)]
        set: Vec<(String, String)>,
    },
}

/// This process's command line as a shell command, the program named `imps`.
fn command_line() -> String {
    let args: Vec<String> = std::env::args().skip(1).collect();
    std::iter::once("imps".to_string())
        .chain(args.iter().map(|a| imps::study::shell_quote(a)))
        .collect::<Vec<_>>()
        .join(" ")
}

/// `imps study --point K --out DIR`: run one point of the plan in DIR, write its result.
fn study_point(dir: &std::path::Path, k: usize) -> Result<serde_json::Value, String> {
    let plan = imps::study::Plan::read(dir)?;
    let r = imps::study::run_point(&plan, k)?;
    imps::study::point::write_result(dir, &r)?;
    Ok(serde_json::json!({"point": k, "status": r.status, "error": r.error}))
}

/// `imps bench`: run the plan, write `json` (rows and machine), return the table.
fn run_bench(
    plan: &imps::bench::BenchPlan,
    json: Option<&std::path::Path>,
    quiet: bool,
) -> Result<String, String> {
    let exe = std::env::current_exe().map_err(|e| format!("cannot find this program: {e}"))?;
    let scratch = std::env::temp_dir().join(format!("imps-bench-{}", std::process::id()));
    std::fs::create_dir_all(&scratch).map_err(|e| format!("{}: {e}", scratch.display()))?;
    let bar = indicatif::ProgressBar::new(0);
    if quiet {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let rows = imps::bench::run(plan, &exe, &scratch, &|done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    });
    bar.finish_and_clear();
    let _ = std::fs::remove_dir_all(&scratch);
    let rows = rows?;
    if let Some(path) = json {
        let doc = serde_json::json!({
            "machine": imps::study::machine::Machine::here(),
            "command": command_line(),
            "rows": rows,
        });
        let text = serde_json::to_string_pretty(&doc).map_err(|e| e.to_string())?;
        std::fs::write(path, text + "\n").map_err(|e| format!("{}: {e}", path.display()))?;
    }
    Ok(imps::bench::table(&rows))
}

/// A study: write its plan into `dir` (or resume the same plan found there), then emit
/// its jobs, or run them `jobs` at a time and collect the results.
fn run_study(
    plan: &imps::study::Plan,
    dir: &std::path::Path,
    emit: Option<&std::path::Path>,
    jobs: usize,
    quiet: bool,
) -> Result<serde_json::Value, String> {
    plan.validate()?;
    if let Ok(old) = imps::study::Plan::read(dir) {
        let same = |p: &imps::study::Plan| {
            let mut p = p.clone();
            p.command.clear();
            serde_json::to_string(&p).unwrap_or_default()
        };
        if same(&old) != same(plan) {
            return Err(format!(
                "{} holds another study (its plan.json differs): choose another --out",
                dir.display()
            ));
        }
    }
    plan.write(dir)?;
    let exe = std::env::current_exe().map_err(|e| format!("cannot find this program: {e}"))?;
    if let Some(file) = emit {
        let n = imps::study::emit_jobs(plan, &exe, dir, file)?;
        return Ok(serde_json::json!({
            "plan": dir.join("plan.json"),
            "jobs": file,
            "runs": n,
            "then": format!("imps study --collect {}", imps::study::shell_quote(&dir.display().to_string())),
        }));
    }
    let bar = indicatif::ProgressBar::new(plan.runs() as u64);
    if quiet {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {pos}/{len} runs (eta {eta})",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let ran = imps::study::run_local(plan, &exe, dir, jobs, &|n, _| bar.set_position(n as u64));
    bar.finish_and_clear();
    let collected = imps::study::collect(dir)?;
    ran?;
    serde_json::to_value(collected).map_err(|e| e.to_string())
}

/// Load a case, printing its one-line error and giving exit status 2 when it is invalid.
fn load(case: &std::path::Path, set: &[(String, String)]) -> Result<Scene, ExitCode> {
    Scene::load(case, set).map_err(|e| {
        eprintln!("error: {e}");
        ExitCode::from(2)
    })
}

/// Print a result as pretty JSON, or its error.
fn print_json<T: serde::Serialize, E: std::fmt::Display>(r: Result<T, E>) -> ExitCode {
    match r {
        Ok(v) => {
            println!("{}", serde_json::to_string_pretty(&v).unwrap_or_default());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// `--checkpoint-every N [--checkpoint FILE]` (`imps run`, `imps resume`).
#[derive(clap::Args, Debug)]
struct CheckpointArgs {
    /// Write restartable state every N steps (`imps resume` continues from it).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    checkpoint_every: Option<u64>,
    /// The checkpoint file (default: `checkpoint.imps` in `--out`).
    #[arg(long, value_name = "FILE", requires = "checkpoint_every")]
    checkpoint: Option<PathBuf>,
}

impl CheckpointArgs {
    /// The plan, or the exit status (2, the error printed) when there is no file to write
    /// to.
    fn plan(&self, out: Option<&PathBuf>) -> Result<Option<(usize, PathBuf)>, ExitCode> {
        let Some(every) = self.checkpoint_every else {
            return Ok(None);
        };
        let path = match (&self.checkpoint, out) {
            (Some(p), _) => p.clone(),
            (None, Some(dir)) => dir.join("checkpoint.imps"),
            (None, None) => {
                eprintln!("error: --checkpoint-every needs --checkpoint FILE or --out DIR");
                return Err(ExitCode::from(2));
            }
        };
        Ok(Some((every as usize, path)))
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Run {
            case,
            steps,
            set,
            out,
            average_last,
            quiet,
            interval,
            logs,
            checkpoint,
        } => {
            let checkpoint = match checkpoint.plan(out.as_ref()) {
                Ok(c) => c,
                Err(code) => return code,
            };
            let scene = match load(&case, &set) {
                Ok(s) => s,
                Err(code) => return code,
            };
            if !quiet {
                let effects = scene.effects().names();
                let scheduled: Vec<&str> = scene
                    .case
                    .schedule
                    .iter()
                    .map(|s| s.param.as_str())
                    .collect();
                eprintln!(
                    "imps: case `{}` ({}D), wall model `{}`, effects: {}, free surface: {}{}",
                    scene.name,
                    scene.case.dimension,
                    scene.case.wall.model.name(),
                    if effects.is_empty() {
                        "none".into()
                    } else {
                        effects.join(", ")
                    },
                    serde_json::to_value(scene.case.numerics.free_surface.method)
                        .ok()
                        .and_then(|v| v.as_str().map(str::to_string))
                        .unwrap_or_default(),
                    if scheduled.is_empty() {
                        String::new()
                    } else {
                        format!(", scheduled parameters: {}", scheduled.join(", "))
                    }
                );
            }
            let steps = steps.map(|s| s as usize);
            let interval = interval.map(|n| n as usize).or_else(|| {
                (logs.any(&scene) && scene.case.output.interval == 0).then_some(LOG_INTERVAL)
            });
            let mut sinks = match logs.sinks(&scene, None) {
                Ok(s) => s,
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::from(2);
                }
            };
            if !quiet {
                sinks.extend(Progress::of(&scene, steps));
            }
            let opts = RunOptions {
                steps,
                average_last,
                out,
                interval,
                sinks,
                interrupt: Some(interrupt_on_signals()),
                checkpoint,
            };
            match run_case(&scene, opts) {
                Ok(summary) => {
                    if !quiet {
                        eprintln!(
                            "imps: {} particles, {} steps in {:.2} s ({:.3} us/particle-step), PPE {:.1} it/step, max |v| {:.4} m/s, median |v| {:.4} m/s, escaped {}, non-finite {}",
                            summary.particles,
                            summary.steps,
                            summary.wall_seconds,
                            summary.us_per_particle_step,
                            summary.ppe_iterations_mean,
                            summary.max_speed,
                            summary.median_speed,
                            summary.escaped,
                            summary.non_finite
                        );
                    }
                    ExitCode::SUCCESS
                }
                Err(e) => failure(&e),
            }
        }
        Command::Resume {
            checkpoint_file,
            steps,
            out,
            quiet,
            checkpoint,
        } => {
            let checkpoint = match checkpoint.plan(out.as_ref()) {
                Ok(c) => c,
                Err(code) => return code,
            };
            let opts = RunOptions {
                steps: steps.map(|s| s as usize),
                out,
                interrupt: Some(interrupt_on_signals()),
                checkpoint,
                ..RunOptions::default()
            };
            match imps::run::resume_case(&checkpoint_file, opts) {
                Ok(summary) => {
                    if !quiet {
                        eprintln!(
                            "imps: resumed {}: {} particles, {} steps in {:.2} s, escaped {}, non-finite {}",
                            checkpoint_file.display(),
                            summary.particles,
                            summary.steps,
                            summary.wall_seconds,
                            summary.escaped,
                            summary.non_finite
                        );
                    }
                    ExitCode::SUCCESS
                }
                Err(e) => failure(&e),
            }
        }
        Command::Figures {
            case,
            set,
            out,
            average_last,
        } => {
            let scene = match load(&case, &set) {
                Ok(s) => s,
                Err(code) => return code,
            };
            if scene.case.schedule.is_empty() {
                print_json(imps::figures::hydrostatic_figures(
                    &scene,
                    &out,
                    average_last,
                    &|| Progress::of(&scene, None),
                ))
            } else {
                print_json(imps::figures::moving_wall::moving_wall_figures(
                    &scene,
                    &out,
                    &|| Progress::of(&scene, None),
                ))
            }
        }
        Command::Hydrostatic {
            case,
            steps,
            set,
            average_last,
            out,
        } => {
            let scene = match load(&case, &set) {
                Ok(s) => s,
                Err(code) => return code,
            };
            let steps = steps.map(|s| s as usize);
            let opts = RunOptions {
                steps,
                average_last,
                out,
                interval: None,
                sinks: Progress::of(&scene, steps),
                interrupt: Some(interrupt_on_signals()),
                checkpoint: None,
            };
            print_json(imps::analysis::run_hydrostatic(&scene, opts))
        }
        Command::DamBreak {
            case,
            set,
            steps,
            out,
            data,
        } => {
            let scene = match load(&case, &set) {
                Ok(s) => s,
                Err(code) => return code,
            };
            let data = data.unwrap_or_else(imps::analysis::dam_break::default_data_dir);
            let datasets = match imps::analysis::dam_break::load_datasets(&data) {
                Ok(d) => d,
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::from(2);
                }
            };
            let steps = steps.map(|s| s as usize);
            let opts = RunOptions {
                steps,
                average_last: 0,
                out: Some(out.clone()),
                interval: None,
                sinks: Progress::of(&scene, steps),
                interrupt: Some(interrupt_on_signals()),
                checkpoint: None,
            };
            print_json(
                imps::analysis::dam_break::run_dam_break(&scene, opts, &datasets)
                    .map_err(|e| e.to_string())
                    .and_then(|run| {
                        imps::analysis::dam_break::write_outputs(&run, &datasets, &out)
                            .map_err(|e| e.to_string())?;
                        Ok(run.report)
                    }),
            )
        }
        Command::Serve {
            case,
            name,
            listen,
            connect,
            lockstep,
            steps,
            interval,
            set,
            logs,
        } => {
            let scene = match load(&case, &set) {
                Ok(s) => s,
                Err(code) => return code,
            };
            let opts = imps::serve::ServeOptions {
                name: name.unwrap_or_else(|| scene.name.clone()),
                session: imps::serve::SessionOptions { listen, connect },
                lockstep,
                steps: steps.map(|s| s as usize),
                interval: interval.map(|s| s as usize),
                interrupt: Some(interrupt_on_signals()),
            };
            let sinks = match logs.sinks(&scene, Some(&opts.name)) {
                Ok(s) => s,
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::from(2);
                }
            };
            let served = imps::serve::serve(&scene, &opts, sinks, |r| {
                eprintln!(
                    "imps serve: ready: {} on {} ({} particles, {}, frames every {} steps)",
                    r.prefix,
                    if r.listen.is_empty() {
                        format!("connect {}", r.connect.join(", "))
                    } else {
                        r.listen.join(", ")
                    },
                    r.particles,
                    if r.lockstep {
                        "lock-step"
                    } else {
                        "free-running"
                    },
                    r.interval
                );
            });
            match served {
                Err(imps::serve::ServeError::Run(e)) => failure(&e),
                other => print_json(other),
            }
        }
        Command::Replay {
            log,
            name,
            speed,
            as_fast_as_possible,
            lockstep,
            listen,
            connect,
            rrd,
        } => {
            let rec = match imps::replay::Recording::read(&log) {
                Ok(r) => r,
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::from(2);
                }
            };
            if let Some(out) = rrd {
                return print_json(to_rrd(&rec, &out));
            }
            use imps::replay::zenoh::{replay, Pace, ReplayOptions};
            let pace = if lockstep {
                Pace::Lockstep
            } else if as_fast_as_possible {
                Pace::AsFastAsPossible
            } else {
                Pace::Recorded(speed.unwrap_or(1.0))
            };
            let opts = ReplayOptions {
                name,
                session: imps::serve::SessionOptions { listen, connect },
                pace,
                source: log.display().to_string(),
            };
            print_json(replay(&rec, &opts, |r| {
                eprintln!(
                    "imps replay: ready: {} on {} ({} frames of {} particles, {})",
                    r.prefix,
                    if r.listen.is_empty() {
                        format!("connect {}", r.connect.join(", "))
                    } else {
                        r.listen.join(", ")
                    },
                    rec.frames.len(),
                    r.particles,
                    match pace {
                        Pace::Lockstep => "lock-step".to_string(),
                        Pace::AsFastAsPossible => "as fast as possible".to_string(),
                        Pace::Recorded(x) => format!("{x}x the recorded pace"),
                    }
                );
            }))
        }
        Command::Fmu {
            case,
            output,
            fmi_version,
            set,
            library,
        } => {
            use imps::fmi::package::{find_library, package};
            let scene = match load(&case, &set) {
                Ok(s) => s,
                Err(code) => return code,
            };
            let version = if fmi_version == 2 {
                imps::fmi::FmiVersion::V2
            } else {
                imps::fmi::FmiVersion::V3
            };
            if let Ok(vars) = imps::fmi::Variables::of(&scene) {
                for w in vars.wall_params.iter().filter(|w| w.unit.is_none()) {
                    eprintln!(
                        "warning: wall parameter `{}` has no unit; give it one in the case \
                         (`{} = {{ value = .., unit = \"m\" }}`)",
                        w.name, w.name
                    );
                }
            }
            print_json(
                find_library(library.as_deref())
                    .and_then(|lib| package(&scene, version, &lib, &output)),
            )
        }
        Command::Study {
            case,
            sweep,
            set,
            repeat,
            starts,
            jobs,
            threads,
            steps,
            average_last,
            data,
            out,
            emit_jobs,
            point,
            collect,
            report,
            output,
            figures,
            preface,
            quiet,
        } => {
            let command = command_line();
            if let Some(k) = point {
                let dir = out.unwrap_or_default();
                return print_json(study_point(&dir, k));
            }
            if let Some(dir) = collect {
                return print_json(imps::study::collect(&dir));
            }
            if let Some(output) = output {
                let figures = figures.unwrap_or_else(|| {
                    output
                        .parent()
                        .unwrap_or(std::path::Path::new("."))
                        .join("figures/study")
                });
                let preface = match preface.map(std::fs::read_to_string).transpose() {
                    Ok(p) => p,
                    Err(e) => {
                        eprintln!("error: --preface: {e}");
                        return ExitCode::from(2);
                    }
                };
                return print_json(imps::study::report::write_report(
                    &report,
                    &output,
                    &figures,
                    &command,
                    preface.as_deref(),
                ));
            }
            let (Some(case), Some(out)) = (case, out) else {
                eprintln!("error: a study needs --out DIR");
                return ExitCode::from(2);
            };
            let scene = match load(&case, &set) {
                Ok(s) => s,
                Err(code) => return code,
            };
            let plan = imps::study::Plan {
                case_origin: case.display().to_string(),
                case_name: scene.name.clone(),
                case_text: match std::fs::read_to_string(&case) {
                    Ok(t) => t,
                    Err(e) => {
                        eprintln!("error: {}: {e}", case.display());
                        return ExitCode::from(2);
                    }
                },
                set,
                sweeps: sweep,
                repeat: repeat as usize,
                starts: starts as usize,
                steps: steps.map(|s| s as usize),
                threads: threads as usize,
                average_last,
                analysis: match scene.case.analysis {
                    Some(imps::scene::schema::AnalysisName::Hydrostatic) => "hydrostatic",
                    Some(imps::scene::schema::AnalysisName::DamBreak) => "dam_break",
                    None => "stability",
                }
                .into(),
                data_dir: data.map(|d| d.display().to_string()),
                command,
            };
            print_json(run_study(
                &plan,
                &out,
                emit_jobs.as_deref(),
                jobs as usize,
                quiet,
            ))
        }
        Command::Bench {
            cases,
            threads,
            repeat,
            steps,
            set,
            json,
            quiet,
        } => {
            let cases = if cases.is_empty() {
                imps::bench::DEFAULT_CASES
                    .iter()
                    .map(PathBuf::from)
                    .collect()
            } else {
                cases
            };
            let plan = imps::bench::BenchPlan {
                cases,
                threads: threads.iter().map(|&t| t as usize).collect(),
                repeat: repeat as usize,
                steps: steps.map(|s| s as usize),
                set,
            };
            match run_bench(&plan, json.as_deref(), quiet) {
                Ok(table) => {
                    print!("{table}");
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("error: {e}");
                    ExitCode::FAILURE
                }
            }
        }
        Command::Check { case, set } => {
            let scene = match load(&case, &set) {
                Ok(s) => s,
                Err(code) => return code,
            };
            let built = imps::with_dimension!(scene.case.dimension, D => {
                scene.build::<D>().map(|s| s.particles.len())
            });
            match built {
                Ok(n) => {
                    println!(
                        "{}: ok ({}D, {} fluid particles)",
                        scene.origin, scene.case.dimension, n
                    );
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("error: {e}");
                    ExitCode::from(2)
                }
            }
        }
    }
}
