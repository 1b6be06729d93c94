//! Analyses of runs against reference solutions: the hydrostatic test of the paper
//! ([`hydrostatic`]) and the collapse of a water column against experiments
//! ([`dam_break`]).

pub mod dam_break;
pub mod hydrostatic;

pub use hydrostatic::{
    hydrostatic_report, run_hydrostatic, Averages, HydrostaticReport, SurfaceFit,
};
