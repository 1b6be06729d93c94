//! The stepping core (`imps::runner::Runner`): a saved state restored into a new runner
//! continues bit for bit as the run it was saved from (in memory and through its bytes),
//! and two runners of different cases step at once in one process without touching each
//! other.

use imps::io::csv::FinalCsv;
use imps::io::summary::Summary;
use imps::io::{Frame, Sink, SinkResult, StepView};
use imps::mps::SimState;
use imps::runner::Runner;
use imps::scene::Scene;
use std::path::{Path, PathBuf};

fn scene(case: &str, overrides: &[(&str, &str)]) -> Scene {
    let o: Vec<(String, String)> = overrides
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    Scene::load(Path::new(case), &o).unwrap()
}

fn out_dir(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Every step's fields as bits: position, velocity, pressure, number density, id.
#[derive(Default)]
struct Trace {
    steps: Vec<(usize, Vec<u64>)>,
}

impl<const D: usize> Sink<D> for Trace {
    fn name(&self) -> String {
        "trace".into()
    }
    fn step(&mut self, v: &StepView<D>) -> SinkResult {
        let p = v.particles;
        let mut bits = Vec::with_capacity(p.len() * (2 * D + 3));
        for i in 0..p.len() {
            bits.extend(p.position[i].iter().map(|x| x.to_bits()));
            bits.extend(p.velocity[i].iter().map(|x| x.to_bits()));
            bits.push(p.pressure[i].to_bits());
            bits.push(p.number_density[i].to_bits());
            bits.push(u64::from(p.id[i]));
        }
        self.steps.push((v.stats.step, bits));
        Ok(())
    }
    fn finish(&mut self, _f: &Frame<D>, _s: &Summary) -> SinkResult {
        Ok(())
    }
}

/// Run `runner` `steps` steps with a trace and a `final.csv` averaged after `avg_from`;
/// returns the trace and the CSV's bytes.
fn finish_run<const D: usize>(
    mut runner: Runner<D>,
    steps: usize,
    avg_from: usize,
    dir: &Path,
) -> (Vec<(usize, Vec<u64>)>, Vec<u8>) {
    let csv = dir.join("final.csv");
    runner.add_sink(Box::new(Trace::default()));
    runner.add_sink(Box::new(
        FinalCsv::<D>::new(csv.clone()).with_average(avg_from),
    ));
    runner.run_steps(steps).unwrap();
    let mut done = runner.finish().unwrap();
    let trace = done.take_sink::<Trace>().unwrap().steps;
    (trace, std::fs::read(csv).unwrap())
}

/// Save after `save_at` steps, continue `more` steps in the original runner, in one restored
/// from the state in memory, and in one restored from its bytes: the three agree bit for
/// bit at every step and in `final.csv`.
fn check_restore(sc: &Scene, save_at: usize, more: usize, tag: &str) {
    let mut a = Runner::<2>::new(sc).unwrap();
    a.run_steps(save_at).unwrap();
    let saved: SimState<2> = a.state();
    let bytes = saved.to_bytes();
    let grid = saved.grid_identity();
    let avg_from = save_at + more / 2;
    let (trace_a, csv_a) = finish_run(a, more, avg_from, &out_dir(&format!("{tag}_a")));

    // In memory: the state shares the grid (if any) the original run has since refreshed.
    let b = Runner::<2>::restore(sc, saved).unwrap();
    assert_eq!(b.simulation().step_count(), save_at);
    let (trace_b, csv_b) = finish_run(b, more, avg_from, &out_dir(&format!("{tag}_b")));

    // Through bytes, from a file.
    let file = out_dir(&format!("{tag}_c")).join("state.bin");
    std::fs::write(&file, &bytes).unwrap();
    let c = Runner::<2>::restore_file(sc, &file).unwrap();
    assert_eq!(c.state().grid_identity(), grid);
    let (trace_c, csv_c) = finish_run(c, more, avg_from, &out_dir(&format!("{tag}_c")));

    assert_eq!(trace_a.len(), more);
    assert_eq!(trace_a.first().map(|t| t.0), Some(save_at + 1));
    for (k, ((a, b), c)) in trace_a.iter().zip(&trace_b).zip(&trace_c).enumerate() {
        assert!(
            a == b,
            "{tag}: in-memory restore differs at step {} ({k})",
            a.0
        );
        assert!(
            a == c,
            "{tag}: restore from bytes differs at step {} ({k})",
            a.0
        );
    }
    assert_eq!(
        csv_a, csv_b,
        "{tag}: final.csv differs after an in-memory restore"
    );
    assert_eq!(
        csv_a, csv_c,
        "{tag}: final.csv differs after a restore from bytes"
    );
    let text = String::from_utf8(csv_a).unwrap();
    assert!(text.starts_with("x,y,vx,vy,p,n,p_avg,x_avg,y_avg,id\n"));
}

/// The piston tank while the piston moves (it starts at step 400): the corrected model's
/// grid is refreshed after the save, in the original run and in the restored one.
#[test]
fn a_restored_state_continues_bit_for_bit_while_the_wall_moves() {
    let sc = scene("cases/piston_tank.toml", &[]);
    check_restore(&sc, 410, 40, "piston");
}

/// The dam break mid-collapse, with viscosity (whose no-slip wall term reads the wall
/// samples of the last step's predicted positions, part of the saved state), collision
/// and a CFL-limited time step (the state's `dt` differs from the case's).
#[test]
fn a_restored_state_continues_bit_for_bit_in_a_viscous_surge() {
    let sc = scene("cases/dam_break_2d.toml", &[("numerics.cfl", "0.2")]);
    check_restore(&sc, 120, 40, "dam");
}

/// A state of one dimension or case is refused with a message, not a panic.
#[test]
fn a_state_of_another_case_is_refused() {
    let sphere = scene("cases/hydrostatic_sphere.toml", &[("wall.model", "flat")]);
    let circle = scene("cases/hydrostatic_circle.toml", &[("wall.model", "flat")]);
    let s3 = Runner::<3>::new(&sphere).unwrap().state();
    let e = SimState::<2>::from_bytes(&s3.to_bytes()).unwrap_err();
    assert!(e.to_string().contains("3D state"), "{e}");
    let e = SimState::<2>::from_bytes(b"not a state").unwrap_err();
    assert!(e.to_string().contains("decode"), "{e}");
    // Another case's particles: the counts differ from the case's field lengths only if
    // corrupted, so a state of another 2D case restores (it is a state, not a case), but a
    // corrected case needs its grid.
    let flat_state = Runner::<2>::new(&circle).unwrap().state();
    let corrected = scene("cases/hydrostatic_circle.toml", &[]);
    let e = Runner::<2>::restore(&corrected, flat_state).err().unwrap();
    assert!(e.to_string().contains("C_m grid"), "{e}");
}

/// Building a case in the other dimension is an error naming both, not a panic.
#[test]
fn a_case_built_in_the_wrong_dimension_is_an_error() {
    let circle = scene("cases/hydrostatic_circle.toml", &[("wall.model", "flat")]);
    let e = Runner::<3>::new(&circle)
        .err()
        .expect("a 2D case is not 3D");
    let msg = e.to_string();
    assert!(msg.contains("2D") && msg.contains("3D"), "{msg}");
}

/// Two runners of different cases (2D and 3D) stepped at once on two threads give the
/// same bits as each run alone.
#[test]
fn two_runners_step_at_once_in_one_process() {
    let dam = scene("cases/dam_break_2d.toml", &[]);
    let sphere = scene("cases/hydrostatic_sphere.toml", &[("wall.model", "flat")]);
    let run2 = |dir: &str| finish_run(Runner::<2>::new(&dam).unwrap(), 60, 40, &out_dir(dir));
    let run3 = |dir: &str| finish_run(Runner::<3>::new(&sphere).unwrap(), 30, 20, &out_dir(dir));
    let (alone2, alone3) = (run2("alone2"), run3("alone3"));
    let (both2, both3) = std::thread::scope(|s| {
        let h2 = s.spawn(|| run2("both2"));
        let h3 = s.spawn(|| run3("both3"));
        (h2.join().unwrap(), h3.join().unwrap())
    });
    assert!(
        alone2 == both2,
        "the 2D run changed when run beside the 3D one"
    );
    assert!(
        alone3 == both3,
        "the 3D run changed when run beside the 2D one"
    );
    assert_eq!(alone2.0.len(), 60);
    assert_eq!(alone3.0.len(), 30);
}

/// `advance_to` takes whole steps of the case's `dt` and ends within half a step of the
/// target, without drifting over many calls (a communication step of 1.5 `dt` alternates
/// one and two steps); the result is the same bits as stepping straight through.
#[test]
fn advance_to_takes_whole_steps_and_never_drifts() {
    let sc = scene("cases/hydrostatic_circle.toml", &[("wall.model", "flat")]);
    let dt = sc.case.numerics.dt;
    let mut a = Runner::<2>::new(&sc).unwrap();
    let mut taken = Vec::new();
    for k in 1..=20 {
        let t = k as f64 * 1.5 * dt;
        taken.push(a.advance_to(t).unwrap());
        let err = a.simulation().time() - t;
        assert!(
            err.abs() <= 0.5 * dt + 1e-12,
            "at t = {t}: time {}",
            a.simulation().time()
        );
    }
    assert_eq!(taken.iter().sum::<usize>(), 30);
    assert!(taken.contains(&1) && taken.contains(&2), "{taken:?}");
    let mut b = Runner::<2>::new(&sc).unwrap();
    b.run_steps(30).unwrap();
    let bits = |r: &Runner<2>| -> Vec<u64> {
        let p = r.simulation().particles();
        p.position
            .iter()
            .flat_map(|x| x.iter().map(|v| v.to_bits()))
            .collect()
    };
    assert!(bits(&a) == bits(&b), "advance_to differs from stepping");
    assert_eq!(a.simulation().step_count(), 30);
}

/// Records what `finish` received.
#[derive(Default)]
struct Ending {
    finished: Option<(usize, Option<String>)>,
}

impl<const D: usize> Sink<D> for Ending {
    fn name(&self) -> String {
        "ending".into()
    }
    fn finish(&mut self, f: &Frame<D>, s: &Summary) -> SinkResult {
        self.finished = Some((f.step, s.error.clone()));
        Ok(())
    }
}

/// A failing step finishes every sink at once, with the error in the summary and the last
/// state in the frame; the runner then refuses more steps and `finish` hands the sinks back.
#[test]
fn a_failing_step_finishes_every_sink() {
    let sc = scene("cases/hydrostatic_circle.toml", &[("wall.model", "flat")]);
    let mut r = Runner::<2>::new(&sc).unwrap();
    r.add_sink(Box::new(Ending::default()));
    r.run_steps(3).unwrap();
    // A particle faster than re/dt: the next step diverges.
    r.simulation_mut().particles_mut().velocity[0][0] = 1e3;
    let e = r.step().unwrap_err();
    assert!(e.to_string().contains("diverged"), "{e}");
    assert!(r.step().unwrap_err().to_string().contains("ended"));
    let mut done = r.finish().unwrap();
    assert!(done.summary.error.as_deref().unwrap().contains("diverged"));
    let (step, error) = done.take_sink::<Ending>().unwrap().finished.unwrap();
    assert!(step >= 3 && error.unwrap().contains("diverged"));
}
