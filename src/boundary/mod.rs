//! Wall-weight models and the dummy-particle precomputation.

pub mod dummy;
pub mod flat_wall;

pub use flat_wall::{FlatWallTable, FlatWallValues};
