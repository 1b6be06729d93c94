//! The MPS solver: particle state, settings, and the semi-implicit step.

pub mod guard;
pub mod models;
pub mod pairs;
pub mod settings;
pub mod simulation;
pub mod state;
pub mod timers;
pub mod wall_cache;
pub mod wall_terms;

pub use guard::Guard;
pub use settings::{
    CorrectionTerms, DistanceEstimate, Effects, FreeSurface, Settings, WallGradient, WallLaplacian,
    WallModelKind,
};
pub use simulation::{Particles, Simulation, StepError, StepStats};
pub use state::{SimState, StateError};
pub use timers::PhaseTimers;
