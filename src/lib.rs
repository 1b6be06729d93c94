//! `imps`: a Moving Particle Semi-implicit (MPS) fluid solver whose walls are implicit
//! functions `f(x) = 0`, with the flat-wall weight model (Nakata & Sakamoto 2015) and the
//! corrected curved-wall model of Kanetsuki & Nakata (`C_m = Z_m / W(d_m)`).
//!
//! The crate is a library first: [`scene`] parses a case file into a validated scene,
//! [`mps::Simulation`] steps it, and [`io`] sinks receive frames. The `imps` binary is a
//! thin `clap` front end over these calls.

pub mod analysis;
pub mod boundary;
pub mod figures;
pub mod geometry;
pub mod io;
pub mod kernel;
pub mod linsolve;
pub mod mps;
pub mod neighbors;
pub mod rng;
pub mod run;
pub mod scene;
pub mod schedule;
pub mod serve;
pub mod wall_driver;
