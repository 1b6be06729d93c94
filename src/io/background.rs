//! A sink on its own writer thread: the stepping thread hands each call over a bounded
//! queue and goes on, the writer thread encodes, compresses and writes. A slow disk slows
//! the run (the queue fills and the stepping thread waits) rather than losing anything.
//!
//! What crosses the queue is owned: a frame's particles are copied (the only cost left on
//! the stepping thread), the other views are small. A sink behind a [`Background`] sees
//! [`StepView::particles`] empty (the count is in [`StepView::particle_count`]); it gets
//! the particles with every frame. An error of the writer thread is returned by the next
//! call after it (at the latest by [`Sink::finish`]); the writer drops every call after
//! it, and every later call returns an error too.

use super::summary::Summary;
use super::{Frame, RunInfo, SceneView, Sink, SinkResult, StepView};
use crate::mps::Particles;
use std::sync::mpsc::{sync_channel, SyncSender};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

/// Calls waiting for the writer thread at most (then the stepping thread waits).
pub const DEFAULT_CAPACITY: usize = 64;

type Job<S> = Box<dyn FnOnce(&mut S) -> SinkResult + Send>;
type Error = Box<dyn std::error::Error + Send + Sync + 'static>;

enum State<S> {
    /// Not begun yet, or finished: the sink is here.
    Idle(S),
    Running {
        jobs: SyncSender<Job<S>>,
        thread: JoinHandle<S>,
    },
    /// The writer thread panicked.
    Lost,
}

/// A sink `S` run on a writer thread of its own (see the module documentation).
pub struct Background<S> {
    name: String,
    capacity: usize,
    state: State<S>,
    /// The writer thread's first error.
    error: Arc<Mutex<Failure>>,
}

/// The writer thread's first error: `Some` once it failed, with the error until a call
/// has returned it.
type Failure = Option<(String, Option<Error>)>;

fn lock(m: &Mutex<Failure>) -> std::sync::MutexGuard<'_, Failure> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl<S> Background<S> {
    /// `sink` behind a queue of [`DEFAULT_CAPACITY`] calls.
    pub fn new(sink: S) -> Self {
        Self::with_capacity(sink, DEFAULT_CAPACITY)
    }

    /// `sink` behind a queue of `capacity` calls (at least 1).
    pub fn with_capacity(sink: S, capacity: usize) -> Self {
        Self {
            name: String::new(),
            capacity: capacity.max(1),
            state: State::Idle(sink),
            error: Arc::new(Mutex::new(None)),
        }
    }

    /// The wrapped sink, once finished (or before it began).
    pub fn into_inner(self) -> Option<S> {
        match self.state {
            State::Idle(s) => Some(s),
            _ => None,
        }
    }

    /// The writer's error, the first time as it was, then as a note.
    fn take_error(&self) -> Option<Error> {
        let mut slot = lock(&self.error);
        let (msg, first) = slot.as_mut()?;
        Some(
            first.take().unwrap_or_else(|| {
                format!("the writer stopped after an earlier error: {msg}").into()
            }),
        )
    }

    /// Queue a call (or, before the thread runs, make it here).
    fn send(&mut self, job: Job<S>) -> SinkResult {
        if let Some(e) = self.take_error() {
            return Err(e);
        }
        match &mut self.state {
            State::Idle(s) => job(s),
            State::Running { jobs, .. } => jobs
                .send(job)
                .map_err(|_| "the writer thread has stopped".into()),
            State::Lost => Err("the writer thread panicked".into()),
        }
    }

    /// Wait for the writer thread to finish every queued call and take the sink back.
    fn join(&mut self) -> SinkResult {
        if let State::Running { jobs, thread } = std::mem::replace(&mut self.state, State::Lost) {
            drop(jobs);
            match thread.join() {
                Ok(s) => self.state = State::Idle(s),
                Err(_) => return Err("the writer thread panicked".into()),
            }
        }
        self.take_error().map_or(Ok(()), Err)
    }
}

impl<const D: usize, S: Sink<D>> Sink<D> for Background<S> {
    fn name(&self) -> String {
        match &self.state {
            State::Idle(s) => s.name(),
            _ => self.name.clone(),
        }
    }

    fn begin(&mut self, info: &RunInfo) -> SinkResult {
        let State::Idle(mut sink) = std::mem::replace(&mut self.state, State::Lost) else {
            return Err("the writer thread is already running".into());
        };
        self.name = sink.name();
        // `begin` runs here, so that a file that cannot be opened fails the run at once.
        let begun = sink.begin(info);
        let (jobs, rx) = sync_channel::<Job<S>>(self.capacity);
        let error = Arc::clone(&self.error);
        let thread = std::thread::Builder::new()
            .name(format!("writer {}", self.name))
            .spawn(move || {
                for job in rx {
                    if lock(&error).is_some() {
                        continue;
                    }
                    if let Err(e) = job(&mut sink) {
                        *lock(&error) = Some((e.to_string(), Some(e)));
                    }
                }
                sink
            })?;
        self.state = State::Running { jobs, thread };
        begun
    }

    fn scene(&mut self, scene: &SceneView<D>) -> SinkResult {
        let wall = scene.wall.clone();
        let bounds = scene.bounds;
        let raw = scene.dummies_raw.to_vec();
        let dummies = scene.dummies.to_vec();
        let correction = scene.correction.cloned();
        self.send(Box::new(move |s: &mut S| {
            s.scene(&SceneView {
                wall: &wall,
                bounds,
                dummies_raw: &raw,
                dummies: &dummies,
                correction: correction.as_ref(),
            })
        }))
    }

    fn step(&mut self, view: &StepView<D>) -> SinkResult {
        let stats = *view.stats;
        let params = view.params.clone();
        let wall_updates = view.wall_updates.clone();
        let (step_seconds, particle_count) = (view.step_seconds, view.particle_count);
        self.send(Box::new(move |s: &mut S| {
            s.step(&StepView {
                stats: &stats,
                particles: &Particles::at_rest(Vec::new()),
                particle_count,
                params: &params,
                step_seconds,
                wall_updates: &wall_updates,
            })
        }))
    }

    fn frame(&mut self, frame: &Frame<D>) -> SinkResult {
        let (step, time, particles) = (frame.step, frame.time, frame.particles.clone());
        self.send(Box::new(move |s: &mut S| {
            s.frame(&Frame {
                step,
                time,
                particles: &particles,
            })
        }))
    }

    fn wall_update(&mut self, update: &crate::wall_driver::WallUpdate) -> SinkResult {
        let update = update.clone();
        self.send(Box::new(move |s: &mut S| s.wall_update(&update)))
    }

    fn finish(&mut self, frame: &Frame<D>, summary: &Summary) -> SinkResult {
        let (step, time, particles) = (frame.step, frame.time, frame.particles.clone());
        let summary = summary.clone();
        let queued = self.send(Box::new(move |s: &mut S| {
            let frame = Frame {
                step,
                time,
                particles: &particles,
            };
            s.finish(&frame, &summary)
        }));
        let joined = self.join();
        queued.and(joined)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Vector;

    /// Records what it was called with, and fails at a given frame.
    #[derive(Default)]
    struct Recorder {
        calls: Vec<String>,
        fail_at: Option<usize>,
        thread: Option<std::thread::ThreadId>,
    }

    impl Sink<2> for Recorder {
        fn name(&self) -> String {
            "recorder".into()
        }
        fn step(&mut self, view: &StepView<2>) -> SinkResult {
            self.calls.push(format!(
                "step {} of {}",
                view.stats.step, view.particle_count
            ));
            Ok(())
        }
        fn frame(&mut self, frame: &Frame<2>) -> SinkResult {
            self.thread = Some(std::thread::current().id());
            if self.fail_at == Some(frame.step) {
                return Err(format!("disk full at {}", frame.step).into());
            }
            let x = frame.particles.position[0][0];
            self.calls.push(format!("frame {} x {x}", frame.step));
            Ok(())
        }
        fn finish(&mut self, frame: &Frame<2>, summary: &Summary) -> SinkResult {
            self.calls
                .push(format!("finish {} {:?}", frame.step, summary.error));
            Ok(())
        }
    }

    fn info() -> RunInfo {
        RunInfo {
            case: "t".into(),
            dimension: 2,
            spacing: 0.1,
            re: 0.31,
            n0: 6.0,
            lambda: 0.01,
            dt: 0.001,
            wall_model: "flat".into(),
            effects: vec![],
            params: Default::default(),
            scheduled: vec![],
            fields: super::super::field_names(2),
            case_text: String::new(),
            start_step: 0,
            start_time: 0.0,
            particles: 1,
        }
    }

    /// Drive a background recorder through 5 steps with a frame each.
    fn drive(rec: Recorder, capacity: usize) -> (Background<Recorder>, Vec<SinkResult>) {
        let mut bg = Background::with_capacity(rec, capacity);
        let mut out = vec![Sink::<2>::begin(&mut bg, &info())];
        let mut p = Particles::<2>::at_rest(vec![Vector::<2>::new(0.0, 0.0)]);
        let stats = crate::mps::StepStats::default();
        let wall_updates = Default::default();
        let params = Default::default();
        for step in 1..=5 {
            p.position[0][0] = step as f64;
            let st = crate::mps::StepStats { step, ..stats };
            out.push(bg.step(&StepView {
                stats: &st,
                particles: &p,
                particle_count: 1,
                params: &params,
                step_seconds: 0.0,
                wall_updates: &wall_updates,
            }));
            out.push(bg.frame(&Frame {
                step,
                time: 0.0,
                particles: &p,
            }));
        }
        let summary = Summary::default();
        out.push(bg.finish(
            &Frame {
                step: 5,
                time: 0.0,
                particles: &p,
            },
            &summary,
        ));
        (bg, out)
    }

    #[test]
    fn every_call_arrives_in_order_on_another_thread() {
        let (bg, out) = drive(Recorder::default(), 1);
        assert!(out.iter().all(|r| r.is_ok()));
        let rec = bg.into_inner().expect("finished");
        assert_ne!(rec.thread, Some(std::thread::current().id()));
        let mut want = Vec::new();
        for s in 1..=5 {
            want.push(format!("step {s} of 1"));
            want.push(format!("frame {s} x {s}"));
        }
        want.push("finish 5 None".into());
        assert_eq!(rec.calls, want);
    }

    #[test]
    fn a_writer_error_reaches_the_run() {
        let rec = Recorder {
            fail_at: Some(2),
            ..Default::default()
        };
        let (bg, out) = drive(rec, 64);
        // The error comes back from a later call or, at the latest, from finish; every
        // call after it fails too, and the writer drops them.
        let first = out.iter().position(|r| r.is_err()).expect("an error");
        assert_eq!(
            out[first].as_ref().unwrap_err().to_string(),
            "disk full at 2"
        );
        assert!(out[first + 1..].iter().all(|r| r.is_err()));
        let rec = bg.into_inner().expect("joined");
        assert_eq!(rec.calls, ["step 1 of 1", "frame 1 x 1", "step 2 of 1"]);
    }
}
