//! Sparse linear solvers for the pressure Poisson equation.
