//! `final.csv`: a header row and one row per fluid particle, columns `x,y,vx,vy,p,n`
//! (2D) or `x,y,z,vx,vy,vz,p,n` (3D), plus `p_avg` with `--average-last`.

use super::{summary::Summary, Frame, Sink};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;

pub struct FinalCsv {
    pub path: PathBuf,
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
    }
    cols.join(",")
}

impl<const D: usize> Sink<D> for FinalCsv {
    fn finish(&mut self, frame: &Frame<D>, _summary: &Summary) -> std::io::Result<()> {
        let tmp = self.path.with_extension("csv.partial");
        let mut w = BufWriter::new(File::create(&tmp)?);
        writeln!(w, "{}", header(D, frame.pressure_average.is_some()))?;
        let p = frame.particles;
        for i in 0..p.len() {
            for k in 0..D {
                write!(w, "{},", p.position[i][k])?;
            }
            for k in 0..D {
                write!(w, "{},", p.velocity[i][k])?;
            }
            write!(w, "{},{}", p.pressure[i], p.number_density[i])?;
            if let Some(avg) = frame.pressure_average {
                write!(w, ",{}", avg[i])?;
            }
            writeln!(w)?;
        }
        w.flush()?;
        drop(w);
        std::fs::rename(tmp, &self.path)
    }
}
