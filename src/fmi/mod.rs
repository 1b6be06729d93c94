//! The FMI front end's core (FMI 3.0 and 2.0 Co-Simulation): the variables of a case,
//! one FMU instance over the stepping core, `modelDescription.xml`, and (with the
//! `fmu-package` feature) the packaging of `imps fmu`. The C functions the standard
//! names are in the shared library `fmu/` (`docs/fmu.md`, `docs/architecture.md`).

pub mod instance;
pub mod model_description;
#[cfg(feature = "fmu-package")]
pub mod package;
pub mod variables;

pub use instance::{FmiError, Instance, Phase, Saved, Severity, Stepped};
pub use model_description::FmiVersion;
pub use variables::{Type, Variables};

#[cfg(test)]
mod tests;
