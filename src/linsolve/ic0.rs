//! Incomplete Cholesky factorisation with zero fill-in, IC(0): `A ~ L L^T` where `L` has
//! the sparsity pattern of the lower triangle of `A`.
//!
//! Row-oriented ("left-looking by rows"): for row `i` the lower entries of `A` are
//! scattered into a dense work row, then for each `k < i` in the pattern (ascending)
//! `L_ik = (A_ik - sum_{m < k} L_im L_km) / L_kk`, and finally
//! `L_ii = sqrt(A_ii - sum_k L_ik^2)`. Entries outside the pattern are dropped (zero in
//! the dense work row), which is exactly IC(0).
//!
//! For an M-matrix (positive diagonal, non-positive off-diagonal, diagonally dominant,
//! as the MPS pressure matrix is) IC(0) exists. If a pivot still breaks down
//! (`<= tiny * A_ii`), it is replaced by `A_ii` (Kershaw's fix) and counted in
//! [`Ic0::pivot_fixes`]; the preconditioner stays SPD, only somewhat weaker.

use super::csr::CsrMatrix;

/// IC(0) factor, storage reused across factorisations.
#[derive(Clone, Debug, Default)]
pub struct Ic0 {
    n: usize,
    /// Row pointers of the strictly lower part of `L`.
    ptr: Vec<u32>,
    /// Column indices (ascending within a row) of the strictly lower part of `L`.
    col: Vec<u32>,
    /// Values of the strictly lower part of `L`.
    val: Vec<f64>,
    /// `1 / L_ii`.
    inv_diag: Vec<f64>,
    /// Dense work row (all zeros between rows).
    work: Vec<f64>,
    /// Number of pivots replaced during the last factorisation.
    pub pivot_fixes: usize,
}

impl Ic0 {
    /// An empty factor.
    pub fn new() -> Self {
        Self::default()
    }

    /// Computes the IC(0) factor of `a` (only the lower triangle incl. diagonal is read).
    /// Returns `false` if a diagonal entry is missing or not positive, or the dimension
    /// does not fit in `u32`.
    pub fn factor(&mut self, a: &CsrMatrix) -> bool {
        let n = a.n;
        if n > u32::MAX as usize || a.nnz() > u32::MAX as usize {
            return false;
        }
        self.n = n;
        self.pivot_fixes = 0;
        self.ptr.clear();
        self.col.clear();
        self.val.clear();
        self.inv_diag.clear();
        self.inv_diag.resize(n, 0.0);
        self.work.clear();
        self.work.resize(n, 0.0);
        self.ptr.push(0);

        // 1. Extract the strictly lower pattern, sorted by column within each row.
        let mut diag = 0.0;
        let mut diag_vals = Vec::with_capacity(n);
        for i in 0..n {
            let start = self.col.len();
            let mut has_diag = false;
            for k in a.row_ptr[i]..a.row_ptr[i + 1] {
                let c = a.col[k];
                if c < i {
                    self.col.push(c as u32);
                    self.val.push(a.val[k]);
                } else if c == i {
                    diag = a.val[k];
                    has_diag = true;
                }
            }
            if !has_diag || diag.is_nan() || diag <= 0.0 {
                return false;
            }
            diag_vals.push(diag);
            // insertion sort (rows are short) of (col, val) pairs
            let (cs, vs) = (&mut self.col[start..], &mut self.val[start..]);
            for j in 1..cs.len() {
                let (c, v) = (cs[j], vs[j]);
                let mut m = j;
                while m > 0 && cs[m - 1] > c {
                    cs[m] = cs[m - 1];
                    vs[m] = vs[m - 1];
                    m -= 1;
                }
                cs[m] = c;
                vs[m] = v;
            }
            self.ptr.push(self.col.len() as u32);
        }

        // 2. Numeric factorisation, row by row.
        let (ptr, col, val, work, inv_diag) = (
            &self.ptr,
            &self.col,
            &mut self.val,
            &mut self.work,
            &mut self.inv_diag,
        );
        for i in 0..n {
            let (s, e) = (ptr[i] as usize, ptr[i + 1] as usize);
            for k in s..e {
                work[col[k] as usize] = val[k];
            }
            let mut sq = 0.0;
            for k in s..e {
                let j = col[k] as usize;
                // L_ij = (A_ij - sum_{m<j} L_im L_jm) / L_jj; row j of L has columns < j,
                // so every work[m] it touches is already final.
                let (sj, ej) = (ptr[j] as usize, ptr[j + 1] as usize);
                let (cj, vj) = (&col[sj..ej], &val[sj..ej]);
                let mut a4 = [0.0f64; 4];
                let mut cc = cj.chunks_exact(4);
                let mut vc = vj.chunks_exact(4);
                for (c, v) in (&mut cc).zip(&mut vc) {
                    a4[0] += v[0] * work[c[0] as usize];
                    a4[1] += v[1] * work[c[1] as usize];
                    a4[2] += v[2] * work[c[2] as usize];
                    a4[3] += v[3] * work[c[3] as usize];
                }
                for (&c, &v) in cc.remainder().iter().zip(vc.remainder()) {
                    a4[0] += v * work[c as usize];
                }
                let acc = (a4[0] + a4[1]) + (a4[2] + a4[3]);
                let lij = (work[j] - acc) * inv_diag[j];
                work[j] = lij;
                sq += lij * lij;
            }
            for k in s..e {
                let j = col[k] as usize;
                val[k] = work[j];
                work[j] = 0.0;
            }
            let aii = diag_vals[i];
            let mut piv = aii - sq;
            if piv.is_nan() || piv <= 1e-12 * aii {
                piv = aii;
                self.pivot_fixes += 1;
            }
            inv_diag[i] = 1.0 / piv.sqrt();
        }
        true
    }

    /// Dimension of the factor.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Number of stored strictly-lower entries of `L`.
    pub fn nnz_lower(&self) -> usize {
        self.col.len()
    }

    /// `z = (L L^T)^{-1} r`.
    pub fn apply(&self, r: &[f64], z: &mut [f64]) {
        let n = self.n;
        assert_eq!(r.len(), n);
        assert_eq!(z.len(), n);
        let (ptr, col, val, inv_diag) = (&self.ptr, &self.col, &self.val, &self.inv_diag);
        // forward: L y = r  (y stored in z)
        for i in 0..n {
            let (s, e) = (ptr[i] as usize, ptr[i + 1] as usize);
            let mut acc = [0.0f64; 2];
            let cs = &col[s..e];
            let vs = &val[s..e];
            let mut cc = cs.chunks_exact(2);
            let mut vc = vs.chunks_exact(2);
            for (c, v) in (&mut cc).zip(&mut vc) {
                acc[0] += v[0] * z[c[0] as usize];
                acc[1] += v[1] * z[c[1] as usize];
            }
            for (&c, &v) in cc.remainder().iter().zip(vc.remainder()) {
                acc[0] += v * z[c as usize];
            }
            z[i] = (r[i] - (acc[0] + acc[1])) * inv_diag[i];
        }
        // backward: L^T z = y, column-oriented over the rows of L
        for i in (0..n).rev() {
            let zi = z[i] * inv_diag[i];
            z[i] = zi;
            let (s, e) = (ptr[i] as usize, ptr[i + 1] as usize);
            for k in s..e {
                z[col[k] as usize] -= val[k] * zi;
            }
        }
    }
}
