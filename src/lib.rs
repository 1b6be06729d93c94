//! `imps`: a Moving Particle Semi-implicit (MPS) fluid solver whose walls are implicit
//! functions `f(x) = 0`, with the flat-wall weight model (Nakata & Sakamoto 2015) and the
//! corrected curved-wall model of Kanetsuki & Nakata (`C_m = Z_m / W(d_m)`).
//!
//! The crate is a library first: [`scene`] parses a case file into a validated scene,
//! [`runner::Runner`] (the one stepping core) steps its [`mps::Simulation`] and feeds
//! [`io`] sinks. The front ends (`imps run`, `imps serve`, `imps figures`, the analyses)
//! are thin adapters over it; `docs/architecture.md` maps the parts.

pub mod analysis;
pub mod bench;
pub mod boundary;
#[cfg(feature = "figures")]
pub mod figures;
#[cfg(feature = "fmi")]
pub mod fmi;
pub mod geometry;
pub mod io;
pub mod kernel;
pub mod linsolve;
pub mod mps;
pub mod neighbors;
pub mod observables;
#[cfg(feature = "mcap")]
pub mod replay;
pub mod rng;
pub mod run;
pub mod runner;
pub mod scene;
pub mod schedule;
#[cfg(feature = "serve")]
pub mod serve;
pub mod study;
pub mod wall_driver;

/// Run `$body` with the const `$D` set to a case's dimension `$dim` (2, else 3): the one
/// place where the dimension is dispatched to the generic code.
///
/// ```ignore
/// let summary = imps::with_dimension!(scene.case.dimension, D => run_dim::<D>(&scene, opts));
/// ```
#[macro_export]
macro_rules! with_dimension {
    ($dim:expr, $D:ident => $body:expr) => {
        match $dim {
            2 => {
                const $D: usize = 2;
                $body
            }
            _ => {
                const $D: usize = 3;
                $body
            }
        }
    };
}
