//! Sparse linear solvers for the pressure Poisson equation.
//!
//! The PPE matrix is symmetric positive definite, assembled fresh each step in
//! [`CsrMatrix`] (full symmetric pattern) and solved by [`PpeSolver::solve`]:
//!
//! * [`Method::Cg`]: hand-written preconditioned conjugate gradient over the CSR arrays,
//!   with [`Preconditioner::Jacobi`], [`Preconditioner::Ic0`] (incomplete Cholesky with
//!   zero fill, see [`Ic0`]), [`Preconditioner::Amg`] (aggregation algebraic multigrid,
//!   see [`Amg`]), [`Preconditioner::Deflated`] (Jacobi with subdomain deflation, see
//!   [`Deflation`]) or none. Above [`SolverParams::parallel_threshold`] unknowns
//!   the SpMV and vector kernels run on rayon; every reduction uses fixed chunks added in
//!   order, so the result is bit-identical for any number of threads.
//! * [`Method::Cholesky`]: faer's sparse `L L^T` (AMD ordering), the symbolic analysis
//!   cached while the pattern does not change.
//!
//! faer's own `matrix_free::conjugate_gradient` is available as [`faer_cg`] for
//! comparison (see `benches/linsolve.rs`); with the same Jacobi preconditioner and the
//! same iteration count it was 1.2x (3D) to 3x (2D) slower single-threaded (block-CG
//! bookkeeping with a small pivoted Cholesky per iteration, no fused kernels, 64-bit
//! indices), so the hand-written PCG is the production path. The sparse Cholesky is
//! 5-60x slower than PCG at these sizes (symbolic analysis + fill every step, since the
//! pattern changes) and is meant as a reference / fallback for small or very
//! ill-conditioned systems.
//!
//! Default: CG + Jacobi, tolerance 1e-8 (relative), 2000 iterations (a case file's default
//! is [`Preconditioner::Auto`]).

mod amg;
mod auto;
mod csr;
mod deflation;
mod faer_backend;
mod ic0;
#[doc(hidden)]
pub mod testgen;

pub use amg::{Amg, AmgParams};
pub use auto::{AutoChoice, PROBE_EVERY, SWITCH_AT};
pub use csr::CsrMatrix;
pub use deflation::{Deflation, DeflationParams};
pub use faer_backend::{faer_cg, FaerCgResult};
pub use ic0::Ic0;

use csr::{dot, residual, spmv_dot, update_p, update_xr, ColIdx, CsrView};

/// Preconditioner for [`Method::Cg`].
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "snake_case")]
pub enum Preconditioner {
    /// Diagonal scaling (default: no setup cost, fully parallel; see `benches/linsolve.rs`).
    #[default]
    Jacobi,
    /// Incomplete Cholesky with zero fill-in: ~4x fewer iterations than Jacobi, but the
    /// factorisation costs ~10 (2D) to ~35 (3D) SpMVs and its triangular solves are
    /// sequential, so it only wins on ill-conditioned 2D systems from a cold start.
    Ic0,
    /// Unsmoothed aggregation algebraic multigrid (see [`Amg`]): one symmetric
    /// Gauss-Seidel W-cycle per iteration, the hierarchy rebuilt every solve (6-10x fewer
    /// iterations than Jacobi; the setup costs ~10-20 SpMVs and the cycle ~2-3, so it
    /// pays off only when Jacobi needs many iterations; sequential).
    Amg,
    /// Jacobi with subdomain deflation (see [`Deflation`]): the smooth pressure modes
    /// across the fluid are solved exactly on aggregates of about 10 rows, so the
    /// iterations no longer grow with the region's size (paper case 57 -> 14, MPS-Basic's
    /// physics 29-146 -> 15-17); the setup costs about twelve SpMVs, a direction a third of
    /// one more, so it pays above about 35 Jacobi iterations (2D). Plain Jacobi where the
    /// aggregation stalls.
    Deflated,
    /// `Jacobi` or `Deflated`, chosen from the last Jacobi solve's iterations (see
    /// [`AutoChoice`]; the choice is [`PpeSolver::auto_choice`]).
    Auto,
    /// Plain CG.
    None,
}

/// Linear solver method.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// Preconditioned conjugate gradient.
    #[default]
    Cg,
    /// Sparse direct `L L^T` (faer).
    Cholesky,
}

/// Solver settings.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct SolverParams {
    pub method: Method,
    pub preconditioner: Preconditioner,
    /// Relative residual target `||b - A x|| / ||b||`.
    pub tolerance: f64,
    pub max_iterations: usize,
    /// Use rayon for the CG kernels when `n > parallel_threshold` (`usize::MAX` disables
    /// threading; the sparse Cholesky uses faer's parallelism above 20,000 unknowns and
    /// only where this allows it).
    pub parallel_threshold: usize,
}

impl Default for SolverParams {
    fn default() -> Self {
        Self {
            method: Method::Cg,
            preconditioner: Preconditioner::Jacobi,
            tolerance: 1e-8,
            max_iterations: 2000,
            // Two threads gain from about 2,000 unknowns on (the paper case's 2,355: PPE
            // 2.0-2.2 -> 1.44-1.46 s over 1000 steps; docs/performance.md, "Two threads
            // in the PCG").
            parallel_threshold: 2_000,
        }
    }
}

/// Outcome of a successful solve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SolveInfo {
    /// CG iterations (0 for Cholesky or when the start already satisfies the tolerance).
    pub iterations: usize,
    /// Final relative residual `||b - A x|| / ||b||` (recomputed from `x`, not the
    /// recursive CG residual).
    pub residual: f64,
    pub converged: bool,
}

/// Solver failure.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SolveError {
    /// Iteration limit reached; `x` holds the last iterate (the CG iterate with the
    /// smallest A-norm error so far), whose relative residual is `residual`.
    #[error(
        "PPE solver did not converge: {iterations} iterations, relative residual {residual:e}"
    )]
    NotConverged { iterations: usize, residual: f64 },
    /// NaN or infinity in the matrix, right-hand side or warm start (`x` untouched).
    #[error("non-finite value in PPE matrix, right-hand side or initial guess")]
    NonFinite,
    /// Non-positive curvature or pivot detected.
    #[error("PPE matrix is not positive definite")]
    NotPositiveDefinite,
    /// Row `row` has no (or a non-positive) diagonal entry.
    #[error("PPE matrix row {row} has no positive diagonal entry")]
    BadDiagonal { row: usize },
    /// Matrix structure or vector lengths inconsistent.
    #[error("dimension mismatch: {0}")]
    DimensionMismatch(String),
    /// Error reported by the sparse factorisation.
    #[error("sparse factorization failed: {0}")]
    Factorization(String),
    #[error("out of memory")]
    OutOfMemory,
}

/// PPE solver with scratch buffers reused across calls.
#[derive(Default)]
pub struct PpeSolver {
    r: Vec<f64>,
    z: Vec<f64>,
    p: Vec<f64>,
    q: Vec<f64>,
    inv_diag: Vec<f64>,
    col32: Vec<u32>,
    ic0: Ic0,
    amg: Amg,
    deflation: Deflation,
    auto: AutoChoice,
    cholesky: faer_backend::CholeskyCache,
}

impl PpeSolver {
    pub fn new() -> Self {
        Self::default()
    }

    /// The AMG preconditioner (its hierarchy from the last [`Preconditioner::Amg`] solve).
    pub fn amg(&self) -> &Amg {
        &self.amg
    }

    /// The state of [`Preconditioner::Auto`]'s choice (saved with a simulation's state).
    pub fn auto_choice(&self) -> AutoChoice {
        self.auto
    }

    /// Sets the state of [`Preconditioner::Auto`]'s choice (a restored simulation's).
    pub fn set_auto_choice(&mut self, choice: AutoChoice) {
        self.auto = choice;
    }

    /// The AMG preconditioner, e.g. to change its [`AmgParams`].
    pub fn amg_mut(&mut self) -> &mut Amg {
        &mut self.amg
    }

    /// Solves `A x = b`; `x` is the warm start on input and the solution on output.
    pub fn solve(
        &mut self,
        a: &CsrMatrix,
        b: &[f64],
        x: &mut [f64],
        params: &SolverParams,
    ) -> Result<SolveInfo, SolveError> {
        if params.method != Method::Cg || params.preconditioner != Preconditioner::Auto {
            return self.solve_with(a, b, x, params);
        }
        let used = self.auto.pick();
        let res = self.solve_with(
            a,
            b,
            x,
            &SolverParams {
                preconditioner: used,
                ..*params
            },
        );
        let iterations = match &res {
            Ok(info) => Some(info.iterations),
            Err(SolveError::NotConverged { iterations, .. }) => Some(*iterations),
            Err(_) => None,
        };
        if let Some(it) = iterations {
            self.auto.record(used, it);
        }
        res
    }

    /// [`PpeSolver::solve`] with the preconditioner as given.
    fn solve_with(
        &mut self,
        a: &CsrMatrix,
        b: &[f64],
        x: &mut [f64],
        params: &SolverParams,
    ) -> Result<SolveInfo, SolveError> {
        let n = a.n;
        if b.len() != n || x.len() != n {
            return Err(SolveError::DimensionMismatch(format!(
                "n = {n}, b.len() = {}, x.len() = {}",
                b.len(),
                x.len()
            )));
        }
        let parallel = n > params.parallel_threshold && rayon::current_num_threads() > 1;
        // The matrix's structure, values and diagonal (validated for every method; Jacobi
        // uses the inverse diagonal, the PCG the `u32` columns), in one pass.
        let mut col32 = std::mem::take(&mut self.col32);
        let checked = csr::check_rows(
            a,
            &mut self.inv_diag,
            (params.method == Method::Cg).then_some(&mut col32),
            parallel,
        );
        let res = match checked {
            Err(e) => Err(e),
            Ok(_) if !all_finite(b) || !all_finite(x) => Err(SolveError::NonFinite),
            Ok(view) => self.solve_checked(a, view, b, x, params, parallel),
        };
        self.col32 = col32;
        res
    }

    /// [`PpeSolver::solve`] once [`csr::check_rows`] has passed (`view`: `a` with `u32`
    /// columns, for the PCG).
    fn solve_checked(
        &mut self,
        a: &CsrMatrix,
        view: Option<CsrView<'_, u32>>,
        b: &[f64],
        x: &mut [f64],
        params: &SolverParams,
        parallel: bool,
    ) -> Result<SolveInfo, SolveError> {
        let n = a.n;
        let bnorm = dot(b, b, parallel).sqrt();
        if bnorm == 0.0 {
            x.fill(0.0);
            return Ok(SolveInfo {
                iterations: 0,
                residual: 0.0,
                converged: true,
            });
        }
        match params.method {
            Method::Cholesky => {
                // (faer's parallel factorisation from 20,000 unknowns, as before the CG's
                // threshold came down to 2,000: not measured below.)
                let par = if parallel && n > CHOLESKY_PARALLEL_FROM {
                    faer::Par::rayon(0)
                } else {
                    faer::Par::Seq
                };
                let mut sol = std::mem::take(&mut self.q);
                sol.resize(n, 0.0);
                let res = self.cholesky.solve(a, b, &mut sol, par);
                if res.is_ok() {
                    x.copy_from_slice(&sol);
                }
                self.q = sol;
                res?;
                self.r.resize(n, 0.0);
                let rel = residual(CsrView::of(a), b, x, &mut self.r, parallel).sqrt() / bnorm;
                if !rel.is_finite() {
                    return Err(SolveError::NonFinite);
                }
                Ok(SolveInfo {
                    iterations: 0,
                    residual: rel,
                    converged: true,
                })
            }
            // 32-bit column indices where they fit: 12 instead of 16 bytes per entry
            Method::Cg => match view {
                Some(view) => self.pcg(a, view, b, x, params, bnorm, parallel),
                None => self.pcg(a, CsrView::of(a), b, x, params, bnorm, parallel),
            },
        }
    }

    /// Preconditioned CG. The loop tests the recursive residual; on apparent convergence
    /// the true residual is recomputed and, if it is still above the tolerance, CG
    /// restarts from it.
    #[allow(clippy::too_many_arguments)]
    fn pcg<C: ColIdx>(
        &mut self,
        a: &CsrMatrix,
        view: CsrView<'_, C>,
        b: &[f64],
        x: &mut [f64],
        params: &SolverParams,
        bnorm: f64,
        parallel: bool,
    ) -> Result<SolveInfo, SolveError> {
        let n = a.n;
        let tol_abs = params.tolerance * bnorm;
        for v in [&mut self.r, &mut self.z, &mut self.p, &mut self.q] {
            v.resize(n, 0.0);
        }
        let pre = params.preconditioner;
        if pre == Preconditioner::Ic0 && !self.ic0.factor(a) {
            return Err(SolveError::NotPositiveDefinite);
        }
        if pre == Preconditioner::Amg && !self.amg.setup(a) {
            return Err(SolveError::NotPositiveDefinite);
        }
        let deflate = pre == Preconditioner::Deflated && {
            let (ptr, col, val) = view.parts();
            match C::as_u32(col) {
                Some(col) => self
                    .deflation
                    .setup(ptr, col, val, &self.inv_diag, parallel),
                None => false,
            }
        };
        let Self {
            r,
            z,
            p,
            q,
            inv_diag,
            ic0,
            amg,
            deflation,
            ..
        } = self;

        // z = M^{-1} r, returns r . z
        let mut precondition = |r: &[f64], z: &mut [f64]| -> f64 {
            match pre {
                Preconditioner::Jacobi | Preconditioner::Deflated | Preconditioner::Auto => {
                    for ((zi, &ri), &di) in z.iter_mut().zip(r).zip(inv_diag.iter()) {
                        *zi = ri * di;
                    }
                    dot(r, z, parallel)
                }
                Preconditioner::Ic0 => {
                    ic0.apply(r, z);
                    dot(r, z, parallel)
                }
                Preconditioner::Amg => {
                    amg.apply(r, z);
                    dot(r, z, parallel)
                }
                Preconditioner::None => {
                    z.copy_from_slice(r);
                    dot(r, r, parallel)
                }
            }
        };

        let mut rr = residual(view, b, x, r, parallel);
        let mut rr_is_true = true;
        let mut iterations = 0usize;
        'outer: loop {
            if rr.sqrt() <= tol_abs {
                break 'outer;
            }
            if iterations >= params.max_iterations {
                break 'outer;
            }
            // (re)start
            if deflate {
                deflation.correct(x, r);
            }
            let mut rz = precondition(r, z);
            p.copy_from_slice(z);
            if deflate {
                deflation.direction(0.0, p, z, parallel);
            }
            loop {
                let pq = spmv_dot(view, p, q, parallel);
                if !pq.is_finite() {
                    return Err(SolveError::NonFinite);
                }
                if pq <= 0.0 || rz <= 0.0 {
                    return Err(SolveError::NotPositiveDefinite);
                }
                let alpha = rz / pq;
                let (rr_new, rz_jac) = match pre {
                    Preconditioner::Jacobi | Preconditioner::Deflated => update_xr(
                        alpha,
                        x,
                        r,
                        p,
                        q,
                        Some((&inv_diag[..], &mut z[..])),
                        parallel,
                    ),
                    _ => update_xr(alpha, x, r, p, q, None, parallel),
                };
                iterations += 1;
                rr = rr_new;
                rr_is_true = false;
                if rr.sqrt() <= tol_abs {
                    // verify with the true residual
                    rr = residual(view, b, x, r, parallel);
                    rr_is_true = true;
                    continue 'outer;
                }
                if iterations >= params.max_iterations {
                    break 'outer;
                }
                let rz_new = match pre {
                    Preconditioner::Jacobi | Preconditioner::Deflated => rz_jac,
                    Preconditioner::None => rr,
                    // (`Auto` is resolved in `solve`; here it would be Jacobi, unfused)
                    Preconditioner::Ic0 | Preconditioner::Amg | Preconditioner::Auto => {
                        precondition(r, z)
                    }
                };
                let beta = rz_new / rz;
                rz = rz_new;
                if deflate {
                    deflation.direction(beta, p, z, parallel);
                } else {
                    let zsrc: &[f64] = if pre == Preconditioner::None { r } else { z };
                    update_p(beta, p, zsrc, parallel);
                }
            }
        }
        // final, true residual
        if !rr_is_true {
            rr = residual(view, b, x, r, parallel);
        }
        let rel = rr.sqrt() / bnorm;
        if !rel.is_finite() {
            return Err(SolveError::NonFinite);
        }
        if rel <= params.tolerance {
            Ok(SolveInfo {
                iterations,
                residual: rel,
                converged: true,
            })
        } else {
            Err(SolveError::NotConverged {
                iterations,
                residual: rel,
            })
        }
    }
}

/// Unknowns above which the sparse Cholesky uses faer's parallelism.
const CHOLESKY_PARALLEL_FROM: usize = 20_000;

fn all_finite(v: &[f64]) -> bool {
    // sum-of-products trick is not NaN-safe for overflow; a plain scan is cheap enough.
    // Blocks without an early exit inside, which the compiler vectorizes.
    v.chunks(256)
        .all(|c| c.iter().fold(true, |ok, x| ok & x.is_finite()))
}

#[cfg(test)]
mod tests;
