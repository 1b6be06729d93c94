//! `faer` back ends: sparse Cholesky (the direct option) and faer's matrix-free CG
//! (kept as a reference implementation for the benchmarks).

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::matrix_free::conjugate_gradient::{
    conjugate_gradient, conjugate_gradient_scratch, CgError, CgParams,
};
use faer::matrix_free::InitialGuessStatus;
use faer::sparse::linalg::cholesky::{factorize_symbolic_cholesky, LltRef, SymbolicCholesky};
use faer::sparse::{
    SparseColMatRef, SparseRowMatRef, SymbolicSparseColMatRef, SymbolicSparseRowMatRef,
};
use faer::{Col, Conj, MatMut, MatRef, Par, Side};

use super::csr::CsrMatrix;
use super::SolveError;

/// Views the symmetric CSR matrix as CSC (`A^T = A`, so the same arrays serve).
fn as_csc(a: &CsrMatrix) -> SparseColMatRef<'_, usize, f64> {
    let sym = SymbolicSparseColMatRef::new_unsorted_checked(a.n, a.n, &a.row_ptr, None, &a.col);
    SparseColMatRef::new(sym, &a.val)
}

/// Views the CSR matrix as a faer row-major sparse matrix (zero copy).
pub(crate) fn as_faer_csr(a: &CsrMatrix) -> SparseRowMatRef<'_, usize, f64> {
    let sym = SymbolicSparseRowMatRef::new_unsorted_checked(a.n, a.n, &a.row_ptr, None, &a.col);
    SparseRowMatRef::new(sym, &a.val)
}

/// Sparse `L L^T` (faer, AMD ordering) with the symbolic analysis cached while the
/// sparsity pattern is unchanged.
#[derive(Default)]
pub(crate) struct CholeskyCache {
    row_ptr: Vec<usize>,
    col: Vec<usize>,
    symbolic: Option<SymbolicCholesky<usize>>,
    l_values: Vec<f64>,
    mem: Option<MemBuffer>,
    mem_seq: bool,
    /// Number of symbolic analyses performed (for tests/diagnostics).
    pub(crate) symbolic_count: usize,
}

impl CholeskyCache {
    /// Factors `a` and overwrites `x` with `A^{-1} b`.
    pub(crate) fn solve(
        &mut self,
        a: &CsrMatrix,
        b: &[f64],
        x: &mut [f64],
        par: Par,
    ) -> Result<(), SolveError> {
        let same_pattern =
            self.symbolic.is_some() && self.row_ptr == a.row_ptr && self.col == a.col;
        let mat = as_csc(a);
        if !same_pattern {
            let sym = factorize_symbolic_cholesky(
                mat.symbolic(),
                Side::Lower,
                Default::default(),
                Default::default(),
            )
            .map_err(|e| SolveError::Factorization(format!("{e:?}")))?;
            self.row_ptr.clone_from(&a.row_ptr);
            self.col.clone_from(&a.col);
            self.symbolic = Some(sym);
            self.symbolic_count += 1;
        }
        let sym = self.symbolic.as_ref().expect("symbolic factor present");
        self.l_values.clear();
        self.l_values.resize(sym.len_val(), 0.0);
        let req = sym
            .factorize_numeric_llt_scratch::<f64>(par, Default::default())
            .or(sym.solve_in_place_scratch::<f64>(1, par));
        let seq = matches!(par, Par::Seq);
        if !same_pattern || self.mem.is_none() || self.mem_seq != seq {
            self.mem = Some(MemBuffer::try_new(req).map_err(|_| SolveError::OutOfMemory)?);
            self.mem_seq = seq;
        }
        let mem = self.mem.as_mut().expect("scratch present");
        let stack = MemStack::new(mem);
        let llt = sym
            .factorize_numeric_llt::<f64>(
                &mut self.l_values,
                mat,
                Side::Lower,
                LltRegularization::default(),
                par,
                stack,
                Default::default(),
            )
            .map_err(|_| SolveError::NotPositiveDefinite)?;
        let llt: LltRef<'_, usize, f64> = llt;
        x.copy_from_slice(b);
        let rhs = MatMut::from_column_major_slice_mut(x, a.n, 1);
        llt.solve_in_place_with_conj(Conj::No, rhs, par, MemStack::new(mem));
        Ok(())
    }
}

/// Result of [`faer_cg`]: `(iterations, relative residual as reported by faer)`.
pub type FaerCgResult = Result<(usize, f64), SolveError>;

/// Jacobi-preconditioned CG using `faer::matrix_free::conjugate_gradient` over a zero-copy
/// faer view of `a`. Reference implementation for benchmarking against the hand-written
/// PCG; `x` is the warm start on input.
pub fn faer_cg(
    a: &CsrMatrix,
    b: &[f64],
    x: &mut [f64],
    tolerance: f64,
    max_iterations: usize,
    par: Par,
) -> FaerCgResult {
    let mat = as_faer_csr(a);
    let inv_diag: Col<f64> = Col::from_fn(a.n, |i| 1.0 / a.diagonal_entry(i));
    let precond = inv_diag.as_ref().as_diagonal();
    let params = CgParams {
        initial_guess: InitialGuessStatus::MaybeNonZero,
        abs_tolerance: 0.0,
        rel_tolerance: tolerance,
        max_iters: max_iterations,
        ..Default::default()
    };
    let mut mem = MemBuffer::new(conjugate_gradient_scratch(precond, mat, 1, par));
    let rhs = MatRef::from_column_major_slice(b, a.n, 1);
    let out = MatMut::from_column_major_slice_mut(x, a.n, 1);
    match conjugate_gradient(
        out,
        precond,
        mat,
        rhs,
        params,
        |_| {},
        par,
        MemStack::new(&mut mem),
    ) {
        Ok(info) => Ok((info.iter_count, info.rel_residual)),
        Err(CgError::NoConvergence { rel_residual, .. }) => Err(SolveError::NotConverged {
            iterations: max_iterations,
            residual: rel_residual,
        }),
        Err(_) => Err(SolveError::NotPositiveDefinite),
    }
}
