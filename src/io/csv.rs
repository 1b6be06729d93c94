//! `final.csv`: a header row and one row per fluid particle, columns `x,y,vx,vy,p,n`
//! (2D) or `x,y,z,vx,vy,vz,p,n` (3D); with `--average-last K` then `p_avg` and the
//! averaged position `x_avg,y_avg` (3D: `x_avg,y_avg,z_avg`); last the particle's stable
//! `id`. Existing columns keep their names and order; new ones are appended.

use super::average::TimeAverage;
use super::{summary::Summary, Frame, Sink, SinkResult, StepView};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;

/// Writes `final.csv` at the end of a run (through a `.partial` file, renamed when whole).
pub struct FinalCsv<const D: usize> {
    pub path: PathBuf,
    average: Option<TimeAverage<D>>,
}

impl<const D: usize> FinalCsv<D> {
    pub fn new(path: PathBuf) -> Self {
        Self {
            path,
            average: None,
        }
    }

    /// Add the averaged columns, averaged over the steps after `from_step`.
    pub fn with_average(mut self, from_step: usize) -> Self {
        self.average = Some(TimeAverage::after(from_step));
        self
    }
}

/// The header of `final.csv`.
pub fn header(dimension: usize, with_average: bool) -> String {
    let axes = ["x", "y", "z"];
    let mut cols: Vec<String> = axes[..dimension].iter().map(|a| a.to_string()).collect();
    cols.extend(axes[..dimension].iter().map(|a| format!("v{a}")));
    cols.push("p".into());
    cols.push("n".into());
    if with_average {
        cols.push("p_avg".into());
        cols.extend(axes[..dimension].iter().map(|a| format!("{a}_avg")));
    }
    cols.push("id".into());
    cols.join(",")
}

impl<const D: usize> Sink<D> for FinalCsv<D> {
    fn name(&self) -> String {
        self.path.display().to_string()
    }

    fn step(&mut self, view: &StepView<D>) -> SinkResult {
        match &mut self.average {
            Some(a) => a.step(view),
            None => Ok(()),
        }
    }

    fn finish(&mut self, frame: &Frame<D>, summary: &Summary) -> SinkResult {
        if let Some(a) = &mut self.average {
            a.finish(frame, summary)?;
        }
        let avg = self.average.as_ref().and_then(|a| a.result());
        let tmp = self.path.with_extension("csv.partial");
        let mut w = BufWriter::new(File::create(&tmp)?);
        writeln!(w, "{}", header(D, avg.is_some()))?;
        let p = frame.particles;
        for i in 0..p.len() {
            for k in 0..D {
                write!(w, "{},", p.position[i][k])?;
            }
            for k in 0..D {
                write!(w, "{},", p.velocity[i][k])?;
            }
            write!(w, "{},{}", p.pressure[i], p.number_density[i])?;
            if let Some(a) = avg {
                write!(w, ",{}", a.pressure[i])?;
                for k in 0..D {
                    write!(w, ",{}", a.position[i][k])?;
                }
            }
            writeln!(w, ",{}", p.id[i])?;
        }
        w.flush()?;
        drop(w);
        std::fs::rename(tmp, &self.path)?;
        Ok(())
    }
}
