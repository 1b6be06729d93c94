//! Compressed-sparse-row matrix with reusable storage, plus the vector kernels used by PCG.
//!
//! All reductions (dot products, norms) are computed over fixed-size chunks of
//! [`CHUNK`] entries whose partial sums are added in chunk order, so the result is
//! bit-identical whether the kernel runs sequentially or on any number of rayon threads.

use rayon::prelude::*;

/// Number of vector entries per reduction chunk (also the rayon work unit of the vector
/// kernels).
pub(crate) const CHUNK: usize = 2048;

/// Rows per rayon work unit of the parallel SpMV: finer than [`CHUNK`], so that two
/// threads share a few thousand rows evenly (the paper case's 2,355 rows are 10 pieces,
/// not a chunk of 2048 and one of 307). The SpMV has no reduction, so this does not
/// change the result.
const SPMV_ROWS: usize = 256;

/// Column index type of a CSR view (`u32` halves the index traffic of the SpMV).
pub(crate) trait ColIdx: Copy + Send + Sync {
    fn ix(self) -> usize;
    /// The columns as `u32`, when they are (for the AVX2 SpMV kernel).
    fn as_u32(cols: &[Self]) -> Option<&[u32]>;
}
impl ColIdx for usize {
    #[inline(always)]
    fn ix(self) -> usize {
        self
    }
    #[inline(always)]
    fn as_u32(_: &[Self]) -> Option<&[u32]> {
        None
    }
}
impl ColIdx for u32 {
    #[inline(always)]
    fn ix(self) -> usize {
        self as usize
    }
    #[inline(always)]
    fn as_u32(cols: &[Self]) -> Option<&[u32]> {
        Some(cols)
    }
}

/// Borrowed CSR arrays used by the kernels.
///
/// `cols_checked` records that every column is below the row count (`row_ptr.len() - 1`),
/// which the AVX2 SpMV kernel's unchecked loads rely on; only
/// [`CsrView::with_u32_cols`] establishes it.
#[derive(Clone, Copy)]
pub(crate) struct CsrView<'a, C: ColIdx> {
    row_ptr: &'a [usize],
    col: &'a [C],
    val: &'a [f64],
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    cols_checked: bool,
}

impl<'a> CsrView<'a, usize> {
    pub(crate) fn of(a: &'a CsrMatrix) -> Self {
        Self {
            row_ptr: &a.row_ptr,
            col: &a.col,
            val: &a.val,
            cols_checked: false,
        }
    }
}

impl<'a, C: ColIdx> CsrView<'a, C> {
    /// The row pointers, columns and values.
    pub(crate) fn parts(&self) -> (&'a [usize], &'a [C], &'a [f64]) {
        (self.row_ptr, self.col, self.val)
    }
}

impl<'a> CsrView<'a, u32> {
    /// A view of `a` with the `u32` columns that [`check_rows`] wrote into `col32`.
    fn checked(a: &'a CsrMatrix, col32: &'a [u32]) -> Self {
        Self {
            row_ptr: &a.row_ptr,
            col: col32,
            val: &a.val,
            cols_checked: true,
        }
    }
}

/// What [`check_rows`] found in a block of rows.
#[derive(Clone, Copy, Debug, PartialEq)]
struct RowCheck {
    /// Row pointers ascending and every column below `n`.
    structure: bool,
    /// Every value finite.
    finite: bool,
    /// The first row without a positive diagonal entry.
    bad_diagonal: Option<usize>,
}

impl RowCheck {
    const OK: Self = Self {
        structure: true,
        finite: true,
        bad_diagonal: None,
    };

    /// Blocks combined in row order.
    fn and(self, later: Self) -> Self {
        Self {
            structure: self.structure & later.structure,
            finite: self.finite & later.finite,
            bad_diagonal: self.bad_diagonal.or(later.bad_diagonal),
        }
    }
}

/// The check of [`check_rows`] for rows `first .. first + inv_diag.len()`; `col32` (when
/// given) receives the block's columns, from entry `row_ptr[first]` on.
fn check_block(
    a: &CsrMatrix,
    first: usize,
    inv_diag: &mut [f64],
    col32: Option<&mut [u32]>,
) -> RowCheck {
    let n = a.n;
    let rp = &a.row_ptr[first..=first + inv_diag.len()];
    let (base, end) = (rp[0], rp[rp.len() - 1]);
    // (Each check is a branch-free pass over the block's entries, which the compiler
    // vectorises; only the diagonal is looked up row by row.)
    let ascending = rp.windows(2).fold(true, |ok, w| ok & (w[0] <= w[1]));
    if !ascending || base > end || end > a.col.len() {
        return RowCheck {
            structure: false,
            ..RowCheck::OK
        };
    }
    let (cs, vs) = (&a.col[base..end], &a.val[base..end]);
    let mut out = RowCheck {
        structure: cs.iter().fold(true, |ok, &c| ok & (c < n)),
        finite: super::all_finite(vs),
        bad_diagonal: None,
    };
    if let Some(c32) = col32 {
        for (o, &c) in c32.iter_mut().zip(cs) {
            *o = c as u32;
        }
    }
    for (k, inv) in inv_diag.iter_mut().enumerate() {
        let i = first + k;
        let d = a.diagonal_entry(i);
        if (d.is_nan() || d <= 0.0) && out.bad_diagonal.is_none() {
            out.bad_diagonal = Some(i);
        }
        *inv = 1.0 / d;
    }
    out
}

/// One pass over the rows of `a` (in blocks of [`SPMV_ROWS`] rows on rayon when
/// `parallel`) that checks what the PCG relies on and prepares what it reads: the
/// structure (ascending row pointers, every column below `n`; `DimensionMismatch`), finite
/// values (`NonFinite`) and a positive diagonal entry in every row (`BadDiagonal`, the
/// first such row), reported in that order. Fills `inv_diag` with the inverse diagonal
/// and, with `col32`, returns a view of `a` with its columns as `u32` there (12 instead of
/// 16 bytes per entry in the SpMV; `None` when `n` does not fit in `u32`).
///
/// The checks and conversions of one row do not depend on the others, so the result is
/// the same for any number of threads.
pub(crate) fn check_rows<'a>(
    a: &'a CsrMatrix,
    inv_diag: &mut Vec<f64>,
    col32: Option<&'a mut Vec<u32>>,
    parallel: bool,
) -> Result<Option<CsrView<'a, u32>>, super::SolveError> {
    use super::SolveError;
    let n = a.n;
    let rp = &a.row_ptr;
    let nnz = a.col.len();
    if rp.len() != n + 1 || rp[0] != 0 || rp[n] != nnz || a.val.len() != nnz {
        return Err(SolveError::DimensionMismatch(format!(
            "CSR structure incomplete or inconsistent (n = {n}, rows pushed = {})",
            a.rows_pushed()
        )));
    }
    // the blocks' first entries must ascend for the columns to be split between them
    let starts_ascend = rp.iter().step_by(SPMV_ROWS).chain([&nnz]).is_sorted();
    let mut col32 = col32.filter(|_| n <= u32::MAX as usize && starts_ascend);
    if let Some(c) = col32.as_deref_mut() {
        // every slot is written below: only new ones need initialising
        c.resize(nnz, 0);
    }
    inv_diag.resize(n, 0.0);
    let check = if parallel && starts_ascend {
        // the column buffer cut at the blocks' first entries
        let mut pieces: Vec<Option<&mut [u32]>> = Vec::with_capacity(n / SPMV_ROWS + 1);
        let mut rest = col32.as_deref_mut().map(|c| &mut c[..]);
        for b in 0..n.div_ceil(SPMV_ROWS) {
            let len = rp[((b + 1) * SPMV_ROWS).min(n)] - rp[b * SPMV_ROWS];
            pieces.push(rest.take().map(|r| {
                let (head, tail) = r.split_at_mut(len);
                rest = Some(tail);
                head
            }));
        }
        let checks: Vec<RowCheck> = inv_diag
            .par_chunks_mut(SPMV_ROWS)
            .zip(pieces)
            .enumerate()
            .map(|(b, (inv, c32))| check_block(a, b * SPMV_ROWS, inv, c32))
            .collect();
        checks.into_iter().fold(RowCheck::OK, RowCheck::and)
    } else {
        check_block(a, 0, inv_diag, col32.as_deref_mut().map(|c| &mut c[..]))
    };
    if !check.structure {
        return Err(SolveError::DimensionMismatch(format!(
            "CSR structure inconsistent (n = {n}): row pointers not ascending or a column out of range"
        )));
    }
    if !check.finite {
        return Err(SolveError::NonFinite);
    }
    if let Some(row) = check.bad_diagonal {
        return Err(SolveError::BadDiagonal { row });
    }
    Ok(col32.map(|c| CsrView::checked(a, c)))
}

/// Compressed sparse rows, full symmetric pattern, diagonal entry present in every row.
///
/// Entries within a row may be in any order; a column must not appear twice in a row.
/// The storage is meant to be reused across time steps: call [`CsrMatrix::clear`] and
/// push the new rows; the vectors keep their capacity.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CsrMatrix {
    /// Number of rows (and columns).
    pub n: usize,
    /// `row_ptr[i]..row_ptr[i + 1]` is the range of row `i` in `col`/`val`; length `n + 1`
    /// once all rows are pushed.
    pub row_ptr: Vec<usize>,
    /// Column index of each stored entry.
    pub col: Vec<usize>,
    /// Value of each stored entry.
    pub val: Vec<f64>,
}

impl CsrMatrix {
    /// An empty matrix of dimension `n` (rows are added with [`CsrMatrix::push_row`]).
    pub fn new(n: usize) -> Self {
        let mut row_ptr = Vec::with_capacity(n + 1);
        row_ptr.push(0);
        Self {
            n,
            row_ptr,
            col: Vec::new(),
            val: Vec::new(),
        }
    }

    /// An empty matrix of dimension `n` with room for `nnz` entries.
    pub fn with_capacity(n: usize, nnz: usize) -> Self {
        let mut m = Self::new(n);
        m.col.reserve(nnz);
        m.val.reserve(nnz);
        m
    }

    /// Removes all rows, keeping the allocations (the dimension `n` is unchanged).
    pub fn clear(&mut self) {
        self.row_ptr.clear();
        self.row_ptr.push(0);
        self.col.clear();
        self.val.clear();
    }

    /// Removes all rows and sets a new dimension, keeping the allocations.
    pub fn reset(&mut self, n: usize) {
        self.clear();
        self.n = n;
    }

    /// Number of rows pushed so far.
    pub fn rows_pushed(&self) -> usize {
        self.row_ptr.len().saturating_sub(1)
    }

    /// Number of stored entries.
    pub fn nnz(&self) -> usize {
        self.col.len()
    }

    /// Appends the next row, given as `(column, value)` pairs in any order.
    pub fn push_row(&mut self, cols_vals: impl Iterator<Item = (usize, f64)>) {
        if self.row_ptr.is_empty() {
            self.row_ptr.push(0);
        }
        for (c, v) in cols_vals {
            debug_assert!(c < self.n, "column {c} out of range (n = {})", self.n);
            self.col.push(c);
            self.val.push(v);
        }
        self.row_ptr.push(self.col.len());
    }

    /// Checks the structural invariants: `n` rows pushed, columns in range.
    pub fn is_complete(&self) -> bool {
        self.row_ptr.len() == self.n + 1
            && self.row_ptr.first() == Some(&0)
            && self.row_ptr.last() == Some(&self.col.len())
            && self.col.len() == self.val.len()
            && self.col.iter().all(|&c| c < self.n)
    }

    /// `y = A x` (sequential).
    pub fn mul_vec(&self, x: &[f64], y: &mut [f64]) {
        assert_eq!(x.len(), self.n);
        assert_eq!(y.len(), self.n);
        spmv_rows(CsrView::of(self), 0, x, y);
    }

    /// `y = A x`, split over rayon threads when `parallel` (identical result either way).
    pub fn mul_vec_par(&self, x: &[f64], y: &mut [f64], parallel: bool) {
        assert_eq!(x.len(), self.n);
        assert_eq!(y.len(), self.n);
        spmv(CsrView::of(self), x, y, parallel);
    }

    /// The diagonal entries (0 where a row has no diagonal entry).
    pub fn diagonal(&self) -> Vec<f64> {
        let mut d = vec![0.0; self.n];
        for (i, di) in d.iter_mut().enumerate() {
            let (s, e) = (self.row_ptr[i], self.row_ptr[i + 1]);
            if let Some(k) = self.col[s..e].iter().position(|&c| c == i) {
                *di = self.val[s + k];
            }
        }
        d
    }

    /// The diagonal entry of row `i` (0 if absent).
    pub fn diagonal_entry(&self, i: usize) -> f64 {
        let (s, e) = (self.row_ptr[i], self.row_ptr[i + 1]);
        self.col[s..e]
            .iter()
            .position(|&c| c == i)
            .map_or(0.0, |k| self.val[s + k])
    }

    /// Dense copy (row-major `n * n`), for tests and tiny systems.
    pub fn to_dense(&self) -> Vec<f64> {
        let n = self.n;
        let mut d = vec![0.0; n * n];
        for i in 0..n {
            for k in self.row_ptr[i]..self.row_ptr[i + 1] {
                d[i * n + self.col[k]] += self.val[k];
            }
        }
        d
    }
}

/// Sparse row dot product `sum_k val[k] * x[col[k]]` over one row, 4 accumulators.
#[inline(always)]
pub(crate) fn row_dot<C: ColIdx>(cols: &[C], vals: &[f64], x: &[f64]) -> f64 {
    let mut acc = [0.0f64; 4];
    let mut cc = cols.chunks_exact(4);
    let mut vc = vals.chunks_exact(4);
    for (c, v) in (&mut cc).zip(&mut vc) {
        acc[0] += v[0] * x[c[0].ix()];
        acc[1] += v[1] * x[c[1].ix()];
        acc[2] += v[2] * x[c[2].ix()];
        acc[3] += v[3] * x[c[3].ix()];
    }
    for (&c, &v) in cc.remainder().iter().zip(vc.remainder()) {
        acc[0] += v * x[c.ix()];
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3])
}

/// `y[i - first] = (A x)_i` for rows `first .. first + y.len()`.
#[inline]
fn spmv_rows<C: ColIdx>(a: CsrView<'_, C>, first: usize, x: &[f64], y: &mut [f64]) {
    // Every column is below `row_ptr.len() - 1` (`cols_checked`), which is `x.len()`.
    let below = a.cols_checked && x.len() + 1 == a.row_ptr.len();
    rows_dot((a.row_ptr, a.col, a.val), first, x, y, below);
}

/// `y[g - first] = sum_k val[k] x[col[k]]` over the rows `first .. first + y.len()` of
/// `ptr` (each row as [`row_dot`] gives it, bit for bit). `cols_below_x`: the caller has
/// checked that every column of `col` is below `x.len()`; the AVX2 kernel then runs where
/// the CPU has it and the columns are `u32`.
pub(crate) fn rows_dot<C: ColIdx>(
    (ptr, col, val): (&[usize], &[C], &[f64]),
    first: usize,
    x: &[f64],
    y: &mut [f64],
    cols_below_x: bool,
) {
    #[cfg(target_arch = "x86_64")]
    if let Some(col32) = C::as_u32(col) {
        if cols_below_x && std::is_x86_feature_detected!("avx2") {
            // SAFETY: AVX2 is available, and every column is below `x.len()` (the
            // caller's check).
            unsafe { avx2::spmv_rows(ptr, col32, val, first, x, y) };
            return;
        }
    }
    let rp = &ptr[first..first + y.len() + 1];
    for (i, yi) in y.iter_mut().enumerate() {
        let (s, e) = (rp[i], rp[i + 1]);
        *yi = row_dot(&col[s..e], &val[s..e], x);
    }
}

/// The SpMV in AVX2: the 4-wide accumulator holds `row_dot`'s four partial sums (lane `k`
/// takes the entries `k, k + 4, ...`; products and sums rounded separately, no FMA), the
/// remainder goes to lane 0 and the lanes are added as `(0 + 1) + (2 + 3)`, so the result
/// is bit-identical to the portable kernel, only without the bounds checks on `x` and with
/// one vector multiply and add per 4 entries.
///
/// The 4 entries of `x` are loaded one by one and assembled into a vector, not gathered
/// (`vgatherdpd`): on AMD Zen 4 the gather made this SpMV 1.65x slower (median 81 against
/// 48 us on the paper case's PPE matrix, 2,355 rows of 29 entries; the portable kernel
/// took 63 us; `docs/performance.md`, "The SpMV without gathers").
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    /// `y[i - first] = (A x)_i` for rows `first .. first + y.len()`.
    ///
    /// # Safety
    /// The CPU supports AVX2, and every `col[k] < x.len()`.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn spmv_rows(
        row_ptr: &[usize],
        col: &[u32],
        val: &[f64],
        first: usize,
        x: &[f64],
        y: &mut [f64],
    ) {
        let rp = &row_ptr[first..first + y.len() + 1];
        for (i, yi) in y.iter_mut().enumerate() {
            let (s, e) = (rp[i], rp[i + 1]);
            let mut cc = col[s..e].chunks_exact(4);
            let mut vc = val[s..e].chunks_exact(4);
            let mut acc = _mm256_setzero_pd();
            for (c, v) in (&mut cc).zip(&mut vc) {
                // SAFETY: `c` and `v` hold 4 entries each; the indices are in bounds of
                // `x` by the caller's contract.
                unsafe {
                    let xv = _mm256_set_pd(
                        *x.get_unchecked(c[3] as usize),
                        *x.get_unchecked(c[2] as usize),
                        *x.get_unchecked(c[1] as usize),
                        *x.get_unchecked(c[0] as usize),
                    );
                    acc = _mm256_add_pd(acc, _mm256_mul_pd(_mm256_loadu_pd(v.as_ptr()), xv));
                }
            }
            let mut lanes = [0.0f64; 4];
            // SAFETY: `lanes` holds 4 doubles.
            unsafe { _mm256_storeu_pd(lanes.as_mut_ptr(), acc) };
            for (&c, &v) in cc.remainder().iter().zip(vc.remainder()) {
                lanes[0] += v * x[c as usize];
            }
            *yi = (lanes[0] + lanes[1]) + (lanes[2] + lanes[3]);
        }
    }
}

/// `y = A x`, in pieces of [`SPMV_ROWS`] rows on rayon when `parallel`.
fn spmv<C: ColIdx>(a: CsrView<'_, C>, x: &[f64], y: &mut [f64], parallel: bool) {
    if parallel {
        y.par_chunks_mut(SPMV_ROWS)
            .enumerate()
            .for_each(|(k, yk)| spmv_rows(a, k * SPMV_ROWS, x, yk));
    } else {
        spmv_rows(a, 0, x, y);
    }
}

/// `q = A p` and returns `p . q`, deterministic for any thread count. In parallel the
/// SpMV runs first (in [`SPMV_ROWS`] pieces) and the dot product after it, on the calling
/// thread (its chunks in order, the same sum as the fused sequential pass; a few
/// microseconds, less than handing it to the pool).
pub(crate) fn spmv_dot<C: ColIdx>(
    a: CsrView<'_, C>,
    p: &[f64],
    q: &mut [f64],
    parallel: bool,
) -> f64 {
    if parallel {
        spmv(a, p, q, true);
        return dot(p, q, false);
    }
    let chunk = |c: usize, qc: &mut [f64]| -> f64 {
        let first = c * CHUNK;
        spmv_rows(a, first, p, qc);
        dot_seq(&p[first..first + qc.len()], qc)
    };
    chunked_sum(q, parallel, chunk)
}

/// Apply `chunk(c, slice)` to the `CHUNK`-sized slices of `buf` (in parallel or not) and
/// sum the returned values in chunk order, so the result does not depend on threads.
fn chunked_sum(
    buf: &mut [f64],
    parallel: bool,
    chunk: impl Fn(usize, &mut [f64]) -> f64 + Sync,
) -> f64 {
    if parallel {
        let partial: Vec<f64> = buf
            .par_chunks_mut(CHUNK)
            .enumerate()
            .map(|(c, b)| chunk(c, b))
            .collect();
        partial.iter().sum()
    } else {
        buf.chunks_mut(CHUNK)
            .enumerate()
            .map(|(c, b)| chunk(c, b))
            .fold(0.0, |s, v| s + v)
    }
}

/// Plain dot product over one chunk, 4 accumulators (fixed association order).
#[inline(always)]
pub(crate) fn dot_seq(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0f64; 4];
    let mut ac = a.chunks_exact(4);
    let mut bc = b.chunks_exact(4);
    for (x, y) in (&mut ac).zip(&mut bc) {
        acc[0] += x[0] * y[0];
        acc[1] += x[1] * y[1];
        acc[2] += x[2] * y[2];
        acc[3] += x[3] * y[3];
    }
    for (x, y) in ac.remainder().iter().zip(bc.remainder()) {
        acc[0] += x * y;
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3])
}

/// Chunked dot product, deterministic for any thread count.
pub(crate) fn dot(a: &[f64], b: &[f64], parallel: bool) -> f64 {
    debug_assert_eq!(a.len(), b.len());
    if parallel {
        let partial: Vec<f64> = a
            .par_chunks(CHUNK)
            .zip(b.par_chunks(CHUNK))
            .map(|(x, y)| dot_seq(x, y))
            .collect();
        partial.iter().sum()
    } else {
        a.chunks(CHUNK)
            .zip(b.chunks(CHUNK))
            .map(|(x, y)| dot_seq(x, y))
            .fold(0.0, |s, v| s + v)
    }
}

/// `r = b - A x`, returns `r . r`.
pub(crate) fn residual<C: ColIdx>(
    a: CsrView<'_, C>,
    b: &[f64],
    x: &[f64],
    r: &mut [f64],
    parallel: bool,
) -> f64 {
    let chunk = |c: usize, rc: &mut [f64]| -> f64 {
        let first = c * CHUNK;
        spmv_rows(a, first, x, rc);
        let bc = &b[first..first + rc.len()];
        for (ri, &bi) in rc.iter_mut().zip(bc) {
            *ri = bi - *ri;
        }
        dot_seq(rc, rc)
    };
    chunked_sum(r, parallel, chunk)
}

/// `x += alpha p; r -= alpha q`; if `dinv` is given also `z = dinv .* r`.
/// Returns `(r . r, r . z)` (with `z = r` when `dinv` is `None`).
#[allow(clippy::too_many_arguments)]
pub(crate) fn update_xr(
    alpha: f64,
    x: &mut [f64],
    r: &mut [f64],
    p: &[f64],
    q: &[f64],
    jacobi: Option<(&[f64], &mut [f64])>,
    parallel: bool,
) -> (f64, f64) {
    #[inline(always)]
    fn plain(alpha: f64, x: &mut [f64], r: &mut [f64], p: &[f64], q: &[f64]) -> (f64, f64) {
        let mut rr = 0.0;
        for (((xi, ri), &pi), &qi) in x.iter_mut().zip(r.iter_mut()).zip(p).zip(q) {
            *xi += alpha * pi;
            *ri -= alpha * qi;
            rr += *ri * *ri;
        }
        (rr, rr)
    }
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn jac(
        alpha: f64,
        x: &mut [f64],
        r: &mut [f64],
        p: &[f64],
        q: &[f64],
        d: &[f64],
        z: &mut [f64],
    ) -> (f64, f64) {
        let (mut rr, mut rz) = (0.0, 0.0);
        for (((((xi, ri), &pi), &qi), &di), zi) in x
            .iter_mut()
            .zip(r.iter_mut())
            .zip(p)
            .zip(q)
            .zip(d)
            .zip(z.iter_mut())
        {
            *xi += alpha * pi;
            let rn = *ri - alpha * qi;
            *ri = rn;
            let zn = di * rn;
            *zi = zn;
            rr += rn * rn;
            rz += rn * zn;
        }
        (rr, rz)
    }
    let add = |a: (f64, f64), b: (f64, f64)| (a.0 + b.0, a.1 + b.1);
    match jacobi {
        None => {
            if parallel {
                let partial: Vec<(f64, f64)> = x
                    .par_chunks_mut(CHUNK)
                    .zip(r.par_chunks_mut(CHUNK))
                    .zip(p.par_chunks(CHUNK).zip(q.par_chunks(CHUNK)))
                    .map(|((xc, rc), (pc, qc))| plain(alpha, xc, rc, pc, qc))
                    .collect();
                partial.into_iter().fold((0.0, 0.0), add)
            } else {
                x.chunks_mut(CHUNK)
                    .zip(r.chunks_mut(CHUNK))
                    .zip(p.chunks(CHUNK).zip(q.chunks(CHUNK)))
                    .map(|((xc, rc), (pc, qc))| plain(alpha, xc, rc, pc, qc))
                    .fold((0.0, 0.0), add)
            }
        }
        Some((d, z)) => {
            if parallel {
                let partial: Vec<(f64, f64)> = x
                    .par_chunks_mut(CHUNK)
                    .zip(r.par_chunks_mut(CHUNK))
                    .zip(p.par_chunks(CHUNK).zip(q.par_chunks(CHUNK)))
                    .zip(d.par_chunks(CHUNK).zip(z.par_chunks_mut(CHUNK)))
                    .map(|(((xc, rc), (pc, qc)), (dc, zc))| jac(alpha, xc, rc, pc, qc, dc, zc))
                    .collect();
                partial.into_iter().fold((0.0, 0.0), add)
            } else {
                x.chunks_mut(CHUNK)
                    .zip(r.chunks_mut(CHUNK))
                    .zip(p.chunks(CHUNK).zip(q.chunks(CHUNK)))
                    .zip(d.chunks(CHUNK).zip(z.chunks_mut(CHUNK)))
                    .map(|(((xc, rc), (pc, qc)), (dc, zc))| jac(alpha, xc, rc, pc, qc, dc, zc))
                    .fold((0.0, 0.0), add)
            }
        }
    }
}

/// `p = z + beta p`.
pub(crate) fn update_p(beta: f64, p: &mut [f64], z: &[f64], parallel: bool) {
    let f = |pc: &mut [f64], zc: &[f64]| {
        for (pi, &zi) in pc.iter_mut().zip(zc) {
            *pi = zi + beta * *pi;
        }
    };
    if parallel {
        p.par_chunks_mut(CHUNK)
            .zip(z.par_chunks(CHUNK))
            .for_each(|(pc, zc)| f(pc, zc));
    } else {
        f(p, z);
    }
}
