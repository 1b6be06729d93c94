//! The shared library of an `imps` FMU: the C functions of FMI 3.0 (`fmi3*`) and FMI 2.0
//! (`fmi2*`) Co-Simulation over [`imps::fmi::Instance`] (one library serves both; the
//! FMU's `modelDescription.xml` says which a master uses). `imps fmu` packages it with a
//! case (`docs/fmu.md`).
//!
//! Every exported function catches panics at the C boundary and reports them as
//! `Error` through the logger; an instance owns all it uses (no global state), so several
//! instances live in one process.

mod common;
pub mod fmi2;
pub mod fmi3;

pub use common::Status;
