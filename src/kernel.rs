//! MPS weight function and lattice constants.
