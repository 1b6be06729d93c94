//! Wall-weight models and the dummy-particle precomputation.

pub mod dummy;
