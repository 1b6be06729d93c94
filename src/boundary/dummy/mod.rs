//! Dummy-particle placement for the corrected wall model (precomputation only).
