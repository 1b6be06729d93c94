//! Wall-weight models and the dummy-particle precomputation.

pub mod continuum;
pub mod dummy;
pub mod flat_wall;

pub use flat_wall::{FlatWallTable, FlatWallValues};
pub mod corrected;

pub use continuum::CornerValues;
pub use corrected::{CorrectionBand, CorrectionGrid, FlatCalibration};
pub mod precompute;

pub use precompute::{calibration, precompute, PrecomputeSettings, Precomputed};
