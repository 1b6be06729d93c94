//! Aggregation-based algebraic multigrid (AMG) preconditioner for the PPE.
//!
//! Unsmoothed ("plain") aggregation AMG in the spirit of Notay's aggregation AMG
//! (Y. Notay, "An aggregation-based algebraic multigrid method", ETNA 37, 2010; A. Napov
//! and Y. Notay, SIAM J. Sci. Comput. 34, 2012), with the aggregates of Vanek, Mandel and
//! Brezina's greedy scheme (Computing 56, 1996) but no prolongation smoothing. The
//! hierarchy is built from the matrix alone, every solve (the MPS pattern changes every
//! step), so the setup is kept to a few passes over the entries:
//!
//! * **Aggregation** (default, [`AmgParams::passes`] = 0): one greedy pass in index
//!   order; each node not yet aggregated forms an aggregate with its up to
//!   [`AmgParams::agg_size`]` - 1` (default 3) strongest not yet aggregated neighbours
//!   among the strong ones, `-a_ij >= theta max_k (-a_ik)`. On the fine level it runs in
//!   the same pass as the copy of the matrix. Alternatively ([`AmgParams::passes`] >= 1)
//!   Notay's pairwise matching applied `passes` times (each node paired with its
//!   strongest free strong neighbour, the coarse matrix formed in between): the same
//!   iteration counts for 2 passes, but about twice the setup. Rows that are strongly
//!   diagonally dominant (`a_ii >= dd sum_j |a_ij|`, e.g. next to the free surface when
//!   the compressibility term is large) are left out of the coarse grid, as in Notay's
//!   method: the smoother handles them.
//! * **Prolongation**: piecewise constant, so the Galerkin coarse matrix `P^T A P` is
//!   simply `A_c[I][J] = sum_{i in I, j in J} a_ij`, one pass over the fine entries.
//! * **Levels** until at most [`AmgParams::max_coarse`] (50) unknowns, then a dense
//!   Cholesky factor on the coarsest level.
//! * **Cycle**: one forward Gauss-Seidel sweep before and one backward sweep after the
//!   coarse correction, so the preconditioner is symmetric positive definite and plain
//!   CG applies; a W-cycle by default ([`AmgParams::cycle`] = 2: the coarse problem is
//!   solved by two cycles, `x = B b; x += B (b - A x)`, still symmetric), which costs
//!   little with a coarsening ratio of ~4 and needs ~30 % fewer iterations than the
//!   V-cycle. The first forward sweep starts from zero, so it reads only the strictly
//!   lower part of a row, and the residual after it, `r = -U x`, is accumulated in the
//!   same pass by symmetry (`r_k -= a_ik x_i` for `k < i`): pre-smoothing plus residual
//!   cost half a matrix-vector product, the backward sweep one.
//!
//! The matrix is assumed symmetric (as the PCG does). Setup and cycle run sequentially,
//! with sums in a fixed order, so the preconditioner (and the PCG result) is bit-identical
//! for any number of rayon threads; the PCG's own kernels stay parallel.

use super::csr::{dot_seq, row_dot, CsrMatrix};

/// Not in any aggregate (excluded from the coarse grid).
pub(super) const NONE: u32 = u32::MAX;
/// Not yet aggregated (during the matching).
const UNSET: u32 = u32::MAX - 1;

/// Tuning of [`Amg`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AmgParams {
    /// Strength threshold of the matching: `-a_ij >= theta max_k (-a_ik)`.
    pub theta: f64,
    /// Rows with `a_ii >= dd sum_j |a_ij|` are not aggregated.
    pub dd: f64,
    /// Pairwise matching passes per level (2: aggregates of up to 4); 0: one greedy pass
    /// instead, see [`AmgParams::agg_size`].
    pub passes: usize,
    /// With `passes == 0`: aggregates of a node and its `agg_size - 1` strongest not yet
    /// aggregated strong neighbours, in one pass.
    pub agg_size: usize,
    /// Coarsen until at most this many unknowns (dense Cholesky there).
    pub max_coarse: usize,
    /// 1: V-cycle, 2: W-cycle.
    pub cycle: usize,
    /// Gauss-Seidel sweeps before (forward) and after (backward) the coarse correction.
    pub sweeps: usize,
}

impl Default for AmgParams {
    fn default() -> Self {
        Self {
            theta: 0.25,
            dd: 5.0,
            passes: 0,
            agg_size: 4,
            max_coarse: 50,
            cycle: 2,
            sweeps: 1,
        }
    }
}

/// One level's matrix in compressed rows, each row ordered: its strictly lower entries, the
/// diagonal entry, its strictly upper entries (the order the MPS assembly produces, so
/// that the fine level is a plain copy).
#[derive(Clone, Debug, Default)]
pub(super) struct LevelMat {
    pub(super) n: usize,
    /// Row `i` is `ptr[i]..ptr[i + 1]`; its diagonal entry is at `dpos[i]`.
    ptr: Vec<usize>,
    dpos: Vec<usize>,
    col: Vec<u32>,
    val: Vec<f64>,
    inv_diag: Vec<f64>,
}

impl LevelMat {
    fn clear(&mut self, n: usize) {
        self.n = n;
        self.ptr.clear();
        self.ptr.push(0);
        self.dpos.clear();
        self.col.clear();
        self.val.clear();
        self.inv_diag.clear();
    }

    /// The diagonal entry of row `i`.
    fn diag(&self, i: usize) -> f64 {
        self.val[self.dpos[i]]
    }

    /// Copies `a`; `false` if a row has no (or more than one) diagonal entry, a
    /// non-positive one, or a column out of range.
    #[cfg(test)]
    fn copy_from(&mut self, a: &CsrMatrix) -> bool {
        self.copy_and_aggregate(a, None).is_some()
    }

    /// [`LevelMat::copy_from`], and with `greedy = Some((theta, dd, size, agg))` the
    /// [`greedy`] aggregation of `a` in the same pass (each row right after its copy);
    /// returns the number of aggregates (0 without `greedy`). A row already in the
    /// level's order (lower, diagonal, upper: any row with ascending columns) is copied as
    /// a block; any other is reordered.
    fn copy_and_aggregate(
        &mut self,
        a: &CsrMatrix,
        mut greedy: Option<(f64, f64, usize, &mut Vec<u32>)>,
    ) -> Option<usize> {
        let n = a.n;
        let nnz = a.nnz();
        let rp = &a.row_ptr;
        if rp.len() != n + 1 || rp[0] != 0 || rp[n] != nnz || a.val.len() != nnz {
            return None;
        }
        let mut nc = 0u32;
        if let Some((_, _, _, agg)) = greedy.as_mut() {
            agg.clear();
            agg.resize(n, UNSET);
        }
        self.n = n;
        // every slot is written below: only new slots need initialising (no memset)
        self.col.resize(nnz, 0);
        self.val.resize(nnz, 0.0);
        self.ptr.clear();
        self.ptr.extend_from_slice(rp);
        self.dpos.clear();
        self.dpos.resize(n, 0);
        self.inv_diag.clear();
        self.inv_diag.resize(n, 0.0);
        let (col, val) = (&mut self.col, &mut self.val);
        for i in 0..n {
            let (s, e) = (rp[i], rp[i + 1]);
            if e <= s || e > nnz {
                return None;
            }
            let (cs, vs) = (&a.col[s..e], &a.val[s..e]);
            let nlow: usize = cs.iter().map(|&c| (c < i) as usize).sum();
            let ordered = cs[..nlow].iter().fold(true, |ok, &c| ok & (c < i))
                && cs.get(nlow) == Some(&i)
                && cs[nlow + 1..]
                    .iter()
                    .fold(true, |ok, &c| ok & (c > i) & (c < n));
            if ordered {
                for (d, &c) in col[s..e].iter_mut().zip(cs) {
                    *d = c as u32;
                }
                val[s..e].copy_from_slice(vs);
            } else {
                let (mut lo, mut hi, mut nd) = (s, s + nlow + 1, 0usize);
                for (&c, &v) in cs.iter().zip(vs) {
                    if c >= n {
                        return None;
                    }
                    let pos = if c < i {
                        lo += 1;
                        lo - 1
                    } else if c == i {
                        nd += 1;
                        s + nlow
                    } else {
                        hi += 1;
                        hi - 1
                    };
                    if pos >= e {
                        return None;
                    }
                    col[pos] = c as u32;
                    val[pos] = v;
                }
                if nd != 1 {
                    return None;
                }
            }
            let d = val[s + nlow];
            if !(d > 0.0 && d.is_finite()) {
                return None;
            }
            self.dpos[i] = s + nlow;
            self.inv_diag[i] = 1.0 / d;
            if let Some((theta, dd, size, agg)) = greedy.as_mut() {
                greedy_row(
                    i,
                    &col[s..e],
                    &val[s..e],
                    d,
                    *theta,
                    *dd,
                    *size,
                    agg,
                    &mut nc,
                );
            }
        }
        Some(nc as usize)
    }

    fn nnz(&self) -> usize {
        self.col.len()
    }

    /// `x = ` one forward Gauss-Seidel sweep from `x = 0`, and `r = b - A x`.
    fn forward_from_zero(&self, b: &[f64], x: &mut [f64], r: &mut [f64]) {
        assert!(x.len() == self.n && b.len() == self.n && r.len() == self.n);
        r.fill(0.0);
        for i in 0..self.n {
            let (s, m) = (self.ptr[i], self.dpos[i]);
            let (cs, vs) = (&self.col[s..m], &self.val[s..m]);
            let xi = (b[i] - row_dot(cs, vs, x)) * self.inv_diag[i];
            x[i] = xi;
            // r_k = -sum_{j > k} a_kj x_j, accumulated from row i's lower part by symmetry
            for (&c, &v) in cs.iter().zip(vs) {
                r[c as usize] -= v * xi;
            }
        }
    }

    /// One forward Gauss-Seidel sweep on `x`.
    fn forward(&self, b: &[f64], x: &mut [f64]) {
        assert!(x.len() == self.n && b.len() == self.n);
        for i in 0..self.n {
            let (s, e) = (self.ptr[i], self.ptr[i + 1]);
            x[i] += (b[i] - row_dot(&self.col[s..e], &self.val[s..e], x)) * self.inv_diag[i];
        }
    }

    /// One backward Gauss-Seidel sweep on `x`. Each row is read from its end, so the
    /// whole sweep streams through memory downwards (rows downwards but entries upwards
    /// defeated the hardware prefetcher: 5x slower).
    fn backward(&self, b: &[f64], x: &mut [f64]) {
        assert!(x.len() == self.n && b.len() == self.n);
        for i in (0..self.n).rev() {
            let (s, e) = (self.ptr[i], self.ptr[i + 1]);
            x[i] += (b[i] - sparse_dot_rev(&self.col[s..e], &self.val[s..e], x)) * self.inv_diag[i];
        }
    }

    /// `r = b - A x`.
    fn residual(&self, b: &[f64], x: &[f64], r: &mut [f64]) {
        assert!(x.len() == self.n && b.len() == self.n && r.len() == self.n);
        for i in 0..self.n {
            let (s, e) = (self.ptr[i], self.ptr[i + 1]);
            r[i] = b[i] - row_dot(&self.col[s..e], &self.val[s..e], x);
        }
    }
}

/// `sum_k vals[k] x[cols[k]]` (as `csr::row_dot`, 4 accumulators) reading the entries from
/// the last one down.
///
/// Every level's columns are below its dimension (checked in [`LevelMat::copy_from`],
/// by construction in [`galerkin`]), and the sweeps assert `x.len() == n`, so the
/// gathers skip the bounds checks.
#[inline(always)]
fn sparse_dot_rev(cols: &[u32], vals: &[f64], x: &[f64]) -> f64 {
    let mut acc = [0.0f64; 4];
    let mut cc = cols.rchunks_exact(4);
    let mut vc = vals.rchunks_exact(4);
    let g = |c: u32| -> f64 {
        debug_assert!((c as usize) < x.len());
        // SAFETY: see above: `c < n == x.len()`.
        unsafe { *x.get_unchecked(c as usize) }
    };
    for (c, v) in (&mut cc).zip(&mut vc) {
        acc[3] += v[3] * g(c[3]);
        acc[2] += v[2] * g(c[2]);
        acc[1] += v[1] * g(c[1]);
        acc[0] += v[0] * g(c[0]);
    }
    for (&c, &v) in cc.remainder().iter().zip(vc.remainder()).rev() {
        acc[0] += v * g(c);
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3])
}

/// One pairwise matching pass: `agg[i]` = pair index or [`NONE`]; returns the number of
/// pairs (and singletons).
fn pair(m: &LevelMat, theta: f64, dd: f64, agg: &mut Vec<u32>) -> usize {
    let n = m.n;
    agg.clear();
    agg.resize(n, UNSET);
    for (i, g) in agg.iter_mut().enumerate() {
        let (s, e) = (m.ptr[i], m.ptr[i + 1]);
        if m.diag(i) >= dd * off_diagonal_sum(i, &m.col[s..e], &m.val[s..e]) {
            *g = NONE;
        }
    }
    let mut nc = 0u32;
    for i in 0..n {
        if agg[i] != UNSET {
            continue;
        }
        let (s, e) = (m.ptr[i], m.ptr[i + 1]);
        let (cs, vs) = (&m.col[s..e], &m.val[s..e]);
        let maxneg = vs.iter().fold(0.0f64, |a, &v| a.max(-v));
        let mut best = NONE;
        if maxneg > 0.0 {
            // the first strongest (in row order) not yet matched neighbour with
            // -a_ij >= theta max: a max over independent lanes, then a search
            let key = |c: u32, v: f64| {
                if agg[c as usize] == UNSET {
                    -v
                } else {
                    f64::NEG_INFINITY
                }
            };
            let mut mx = [f64::NEG_INFINITY; 4];
            let mut cc = cs.chunks_exact(4);
            let mut vc = vs.chunks_exact(4);
            for (c, v) in (&mut cc).zip(&mut vc) {
                for k in 0..4 {
                    mx[k] = mx[k].max(key(c[k], v[k]));
                }
            }
            for (&c, &v) in cc.remainder().iter().zip(vc.remainder()) {
                mx[0] = mx[0].max(key(c, v));
            }
            let m = mx[0].max(mx[1]).max(mx[2].max(mx[3]));
            if m >= theta * maxneg {
                if let Some(k) = cs.iter().zip(vs).position(|(&c, &v)| key(c, v) == m) {
                    best = cs[k];
                }
            }
        }
        agg[i] = nc;
        if best != NONE {
            agg[best as usize] = nc;
        }
        nc += 1;
    }
    nc as usize
}

/// Greedy aggregation in one pass: each not yet aggregated node `i` (in index order) that
/// is not strongly diagonally dominant forms an aggregate with its up to `size - 1`
/// strongest not yet aggregated neighbours with `-a_ij >= theta max_k (-a_ik)` (the first
/// in row order on ties). Returns the number of aggregates.
pub(super) fn greedy(m: &LevelMat, theta: f64, dd: f64, size: usize, agg: &mut Vec<u32>) -> usize {
    greedy_rows(m.rows(), |i| m.diag(i), theta, dd, size, agg)
}

/// [`greedy`] over borrowed rows `a` whose row `i` has the diagonal entry `diag(i)`.
pub(super) fn greedy_rows(
    a: Rows<'_>,
    diag: impl Fn(usize) -> f64,
    theta: f64,
    dd: f64,
    size: usize,
    agg: &mut Vec<u32>,
) -> usize {
    let n = a.ptr.len() - 1;
    agg.clear();
    agg.resize(n, UNSET);
    let mut nc = 0u32;
    for i in 0..n {
        let (s, e) = (a.ptr[i], a.ptr[i + 1]);
        greedy_row(
            i,
            &a.col[s..e],
            &a.val[s..e],
            diag(i),
            theta,
            dd,
            size,
            agg,
            &mut nc,
        );
    }
    nc as usize
}

/// The members of each of the `nc` aggregates of `agg`, ascending (a counting sort):
/// aggregate `g`'s are `members[ptr[g]..ptr[g + 1]]`; rows in [`NONE`] are in none.
pub(super) fn members_of(agg: &[u32], nc: usize, ptr: &mut Vec<usize>, members: &mut Vec<u32>) {
    ptr.clear();
    ptr.resize(nc + 1, 0);
    for &g in agg.iter().filter(|&&g| g != NONE) {
        ptr[g as usize + 1] += 1;
    }
    for k in 0..nc {
        ptr[k + 1] += ptr[k];
    }
    members.clear();
    members.resize(ptr[nc], 0);
    let mut fill = ptr[..nc].to_vec();
    for (i, &g) in agg.iter().enumerate().filter(|(_, &g)| g != NONE) {
        members[fill[g as usize]] = i as u32;
        fill[g as usize] += 1;
    }
}

/// `sum_j |a_ij|` over the off-diagonal entries of row `i` (columns `cs`, values `vs`).
#[inline]
fn off_diagonal_sum(i: usize, cs: &[u32], vs: &[f64]) -> f64 {
    cs.iter()
        .zip(vs)
        .map(|(&c, &v)| if c as usize == i { 0.0 } else { v.abs() })
        .sum()
}

/// The step of [`greedy`] for row `i` (entries `cs`, `vs`, the diagonal `d` among them).
/// The diagonal is never a candidate: it is positive, so `-a_ii` is below the threshold.
#[inline]
#[allow(clippy::too_many_arguments)]
fn greedy_row(
    i: usize,
    cs: &[u32],
    vs: &[f64],
    d: f64,
    theta: f64,
    dd: f64,
    size: usize,
    agg: &mut [u32],
    nc: &mut u32,
) {
    // up to 32 rows per aggregate (the AMG takes 4, the deflation 12)
    const K: usize = 31;
    if agg[i] != UNSET {
        return;
    }
    let k = size.clamp(1, K + 1) - 1;
    let maxneg = vs.iter().fold(0.0f64, |m, &v| m.max(-v));
    if d >= dd * off_diagonal_sum(i, cs, vs) {
        agg[i] = NONE;
        return;
    }
    // top-k strongest free neighbours, by insertion
    let mut top_c = [NONE; K];
    let mut top_v = [f64::NEG_INFINITY; K];
    let thr = theta * maxneg;
    if maxneg > 0.0 && k > 0 {
        for (&c, &v) in cs.iter().zip(vs) {
            let w = -v;
            if w >= thr && w > top_v[k - 1] && agg[c as usize] == UNSET {
                let mut p = k - 1;
                while p > 0 && w > top_v[p - 1] {
                    top_v[p] = top_v[p - 1];
                    top_c[p] = top_c[p - 1];
                    p -= 1;
                }
                top_v[p] = w;
                top_c[p] = c;
            }
        }
    }
    agg[i] = *nc;
    for &c in &top_c[..k] {
        if c != NONE {
            agg[c as usize] = *nc;
        }
    }
    *nc += 1;
}

/// Scratch of the Galerkin product.
#[derive(Clone, Debug, Default)]
pub(super) struct GalerkinWork {
    member_ptr: Vec<usize>,
    members: Vec<u32>,
    marker: Vec<u32>,
    acc: Vec<f64>,
    row_col: Vec<u32>,
}

/// Borrowed compressed rows (row `i` is `ptr[i]..ptr[i + 1]` of `col` and `val`, any order
/// within a row), the input of [`galerkin`].
#[derive(Clone, Copy)]
pub(super) struct Rows<'a> {
    pub ptr: &'a [usize],
    pub col: &'a [u32],
    pub val: &'a [f64],
}

impl LevelMat {
    pub(super) fn rows(&self) -> Rows<'_> {
        Rows {
            ptr: &self.ptr,
            col: &self.col,
            val: &self.val,
        }
    }
}

/// `out = P^T A P` for the piecewise-constant `P` of `agg` (`nc` aggregates); `false` if a
/// coarse diagonal entry is not positive.
pub(super) fn galerkin(
    a: Rows<'_>,
    agg: &[u32],
    nc: usize,
    w: &mut GalerkinWork,
    out: &mut LevelMat,
) -> bool {
    galerkin_cols(a, agg, |c| agg[c as usize], nc, w, out)
}

/// [`galerkin`] with the aggregates of the columns given apart, `col_agg(c)` ([`NONE`]: in
/// none): the identity for a matrix whose columns are aggregates already (`A P`).
pub(super) fn galerkin_cols(
    a: Rows<'_>,
    agg: &[u32],
    col_agg: impl Fn(u32) -> u32,
    nc: usize,
    w: &mut GalerkinWork,
    out: &mut LevelMat,
) -> bool {
    members_of(agg, nc, &mut w.member_ptr, &mut w.members);
    // Dense accumulator over the coarse columns (slot `nc` collects the excluded ones);
    // `marker[c] == ci` once column `c` is listed for coarse row `ci`. No branches per
    // entry; each coarse entry is summed in the order of the fine entries.
    w.marker.clear();
    w.marker.resize(nc + 1, NONE);
    // all zeros between uses (each slot is reset when its entry is taken), so only new
    // slots are initialised
    if w.acc.len() < 4 * (nc + 1) {
        w.acc.resize(4 * (nc + 1), 0.0);
    }
    let dummy = nc as u32;
    out.clear(nc);
    for ci in 0..nc {
        let members = &w.members[w.member_ptr[ci]..w.member_ptr[ci + 1]];
        let bound: usize = members
            .iter()
            .map(|&i| a.ptr[i as usize + 1] - a.ptr[i as usize])
            .sum::<usize>()
            + 1;
        if w.row_col.len() < bound {
            w.row_col.resize(bound, 0);
        }
        let mut len = 0usize;
        let ci32 = ci as u32;
        for &i in members {
            let i = i as usize;
            let (s, e) = (a.ptr[i], a.ptr[i + 1]);
            // four accumulator lanes per coarse column (entry k to lane k mod 4), so that
            // consecutive fine entries of the same aggregate do not wait on each other
            for (k, (&c, &v)) in a.col[s..e].iter().zip(&a.val[s..e]).enumerate() {
                let cj = col_agg(c).min(dummy);
                let new = w.marker[cj as usize] != ci32;
                w.marker[cj as usize] = ci32;
                w.row_col[len] = cj;
                len += new as usize;
                w.acc[4 * cj as usize + (k & 3)] += v;
            }
        }
        let acc = &mut w.acc;
        let mut take = |c: u32| -> f64 {
            let l = &mut acc[4 * c as usize..4 * c as usize + 4];
            let v = (l[0] + l[1]) + (l[2] + l[3]);
            l.fill(0.0);
            v
        };
        take(dummy);
        let row = &w.row_col[..len];
        for &c in row {
            if c < ci32 {
                out.col.push(c);
                out.val.push(take(c));
            }
        }
        // the members' own diagonal entries are in the aggregate's column
        let d = take(ci32);
        out.dpos.push(out.col.len());
        out.col.push(ci32);
        out.val.push(d);
        for &c in row {
            if c > ci32 && c != dummy {
                out.col.push(c);
                out.val.push(take(c));
            }
        }
        out.ptr.push(out.col.len());
        if !(d > 0.0 && d.is_finite()) {
            w.acc.fill(0.0);
            return false;
        }
        out.inv_diag.push(1.0 / d);
    }
    true
}

/// Dense Cholesky factor of the coarsest matrix (row-major lower triangle), computed and
/// applied within the matrix's envelope: row `i` of the factor is zero left of the first
/// column of row `i` of the matrix (`first[i]`), since the factorisation fills no entry
/// there. The coarse matrices of the aggregations have a narrow envelope (aggregates are
/// numbered in the order of their seed rows), so this costs about `n w^2` instead of
/// `n^3 / 6` for an envelope `w` wide. Sums of products take four lanes (`dot_seq`).
#[derive(Clone, Debug, Default)]
pub(super) struct DenseCholesky {
    n: usize,
    l: Vec<f64>,
    first: Vec<usize>,
    /// Pivots replaced in the last factorisation.
    pivot_fixes: usize,
}

impl DenseCholesky {
    pub(super) fn factor(&mut self, m: &LevelMat) -> bool {
        let n = m.n;
        self.n = n;
        self.pivot_fixes = 0;
        // Only the envelope is read and written, so only it is cleared.
        self.l.resize(n * n, 0.0);
        self.first.clear();
        for i in 0..n {
            let lower = &m.col[m.ptr[i]..=m.dpos[i]];
            let first = lower.iter().fold(i, |f, &c| f.min(c as usize));
            self.first.push(first);
            self.l[i * n + first..=i * n + i].fill(0.0);
            for k in m.ptr[i]..=m.dpos[i] {
                self.l[i * n + m.col[k] as usize] = m.val[k];
            }
        }
        let (l, first) = (&mut self.l, &self.first);
        for i in 0..n {
            let ri = i * n;
            for j in first[i]..=i {
                let rj = j * n;
                let k0 = first[i].max(first[j]);
                let mut s = l[ri + j] - dot_seq(&l[ri + k0..ri + j], &l[rj + k0..rj + j]);
                if i == j {
                    if !s.is_finite() {
                        return false;
                    }
                    // A (near-)zero pivot: a singular coarse matrix (e.g. a fluid region
                    // without a Dirichlet particle and no compressibility). Replace it by
                    // the diagonal (Kershaw's fix, as in IC(0)): the coarse solve is then
                    // approximate but the preconditioner stays positive definite.
                    let aii = m.diag(i);
                    if s <= 1e-12 * aii {
                        s = aii;
                        self.pivot_fixes += 1;
                    }
                    l[ri + i] = s.sqrt();
                } else {
                    l[ri + j] = s / l[rj + j];
                }
            }
        }
        true
    }

    /// Pivots replaced in the last factorisation.
    pub(super) fn pivot_fixes(&self) -> usize {
        self.pivot_fixes
    }

    /// `x = A^{-1} b`.
    pub(super) fn solve(&self, b: &[f64], x: &mut [f64]) {
        let (n, l) = (self.n, &self.l);
        for i in 0..n {
            let (ri, f) = (i * n, self.first[i]);
            x[i] = (b[i] - dot_seq(&l[ri + f..ri + i], &x[f..i])) / l[ri + i];
        }
        for i in (0..n).rev() {
            let (ri, f) = (i * n, self.first[i]);
            let xi = x[i] / l[ri + i];
            x[i] = xi;
            for (xk, &lk) in x[f..i].iter_mut().zip(&l[ri + f..ri + i]) {
                *xk -= lk * xi;
            }
        }
    }
}

/// Vectors of one coarse level.
#[derive(Clone, Debug, Default)]
struct Work {
    b: Vec<f64>,
    x: Vec<f64>,
    r: Vec<f64>,
    s: Vec<f64>,
    y: Vec<f64>,
}

/// Aggregation AMG preconditioner (see the module docs); storage reused across setups.
#[derive(Clone, Debug, Default)]
pub struct Amg {
    pub params: AmgParams,
    /// `mats[0..levels]` (the last one is the coarsest, factored densely).
    mats: Vec<LevelMat>,
    /// `aggs[l]` maps level `l` to level `l + 1`.
    aggs: Vec<Vec<u32>>,
    levels: usize,
    coarse: DenseCholesky,
    /// `work[l]` holds level `l + 1`'s vectors.
    work: Vec<Work>,
    /// Fine-level residual.
    r0: Vec<f64>,
    tmp_mat: LevelMat,
    tmp_mat2: LevelMat,
    tmp_agg: Vec<u32>,
    tmp_agg0: Vec<u32>,
    tmp_agg2: Vec<u32>,
    gw: GalerkinWork,
}

impl Amg {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn with_params(params: AmgParams) -> Self {
        Self {
            params,
            ..Self::default()
        }
    }

    /// Pivots of the coarsest level's dense Cholesky replaced in the last setup (a
    /// singular coarse matrix).
    pub fn coarse_pivot_fixes(&self) -> usize {
        self.coarse.pivot_fixes
    }

    /// Number of levels of the last setup (1: the matrix itself is factored densely).
    pub fn levels(&self) -> usize {
        self.levels
    }

    /// Unknowns per level of the last setup.
    pub fn level_sizes(&self) -> Vec<usize> {
        self.mats[..self.levels].iter().map(|m| m.n).collect()
    }

    /// Operator complexity: stored entries of all levels over those of the fine matrix.
    pub fn operator_complexity(&self) -> f64 {
        let all: usize = self.mats[..self.levels].iter().map(LevelMat::nnz).sum();
        all as f64 / self.mats[0].nnz().max(1) as f64
    }

    /// Builds the hierarchy for `a`. `false` if a diagonal entry is missing or not
    /// positive, a coarse matrix is not positive definite, or `n` does not fit in `u32`.
    pub fn setup(&mut self, a: &CsrMatrix) -> bool {
        if a.n >= UNSET as usize {
            return false;
        }
        let p = self.params;
        if self.mats.is_empty() {
            self.mats.push(LevelMat::default());
        }
        // level 0: copied, and with greedy aggregation aggregated in the same pass
        let fused = p.passes == 0 && a.n > p.max_coarse.max(1);
        let nc0 = if fused {
            let agg = &mut self.tmp_agg0;
            self.mats[0].copy_and_aggregate(a, Some((p.theta, p.dd, p.agg_size, agg)))
        } else {
            self.mats[0].copy_and_aggregate(a, None)
        };
        let Some(nc0) = nc0 else {
            return false;
        };
        let mut l = 0;
        loop {
            let n = self.mats[l].n;
            if n <= p.max_coarse.max(1) {
                break;
            }
            // matching passes: tmp_agg = their composition, tmp_mat = the pass's coarse matrix
            let passes = p.passes.max(1);
            let greedy_pass = p.passes == 0;
            let mut nc = n;
            let mut ok = true;
            if self.mats.len() <= l + 1 {
                self.mats.push(LevelMat::default());
            }
            for pass in 0..passes {
                let last = pass + 1 == passes;
                let mut dst = if last {
                    std::mem::take(&mut self.mats[l + 1])
                } else {
                    std::mem::take(&mut self.tmp_mat2)
                };
                let src = if pass == 0 {
                    &self.mats[l]
                } else {
                    &self.tmp_mat
                };
                nc = if greedy_pass && l == 0 && fused {
                    std::mem::swap(&mut self.tmp_agg2, &mut self.tmp_agg0);
                    nc0
                } else if greedy_pass {
                    greedy(src, p.theta, p.dd, p.agg_size, &mut self.tmp_agg2)
                } else {
                    pair(src, p.theta, p.dd, &mut self.tmp_agg2)
                };
                ok = galerkin(src.rows(), &self.tmp_agg2, nc, &mut self.gw, &mut dst);
                if pass == 0 {
                    std::mem::swap(&mut self.tmp_agg, &mut self.tmp_agg2);
                } else {
                    for g in self.tmp_agg.iter_mut() {
                        if *g != NONE {
                            *g = self.tmp_agg2[*g as usize];
                        }
                    }
                }
                if last {
                    self.mats[l + 1] = dst;
                } else {
                    self.tmp_mat2 = dst;
                    std::mem::swap(&mut self.tmp_mat, &mut self.tmp_mat2);
                }
                if !ok {
                    break;
                }
            }
            if !ok {
                return false;
            }
            if self.aggs.len() <= l {
                self.aggs.push(Vec::new());
            }
            std::mem::swap(&mut self.aggs[l], &mut self.tmp_agg);
            if nc as f64 > 0.9 * n as f64 && n <= 2 * p.max_coarse.max(1) {
                // coarsening stalls on a small level: factor it densely
                break;
            }
            if nc as f64 > 0.9 * n as f64 {
                // stalls on a large one: no coarse grid below (Gauss-Seidel only)
                self.aggs[l].fill(NONE);
                self.mats[l + 1].clear(0);
                l += 1;
                break;
            }
            l += 1;
        }
        self.levels = l + 1;
        if !self.coarse.factor(&self.mats[l]) {
            return false;
        }
        if self.work.len() < l {
            self.work.resize_with(l, Work::default);
        }
        for (w, m) in self.work.iter_mut().zip(&self.mats[1..=l]) {
            for v in [&mut w.b, &mut w.x, &mut w.r, &mut w.s, &mut w.y] {
                v.clear();
                v.resize(m.n, 0.0);
            }
        }
        self.r0.clear();
        self.r0.resize(a.n, 0.0);
        true
    }

    /// `z = B r`, one multigrid cycle from zero.
    pub fn apply(&mut self, r: &[f64], z: &mut [f64]) {
        let nl = self.levels;
        assert_eq!(r.len(), self.mats[0].n);
        assert_eq!(z.len(), r.len());
        let p = self.params;
        cycle(
            &self.mats[..nl],
            &self.aggs[..nl - 1],
            &self.coarse,
            &mut self.work[..nl - 1],
            p,
            r,
            z,
            &mut self.r0,
        );
    }
}

/// `x = B_l b` on the level `mats[0]` (coarser levels follow), `r` its scratch residual.
#[allow(clippy::too_many_arguments)]
fn cycle(
    mats: &[LevelMat],
    aggs: &[Vec<u32>],
    coarse: &DenseCholesky,
    work: &mut [Work],
    p: AmgParams,
    b: &[f64],
    x: &mut [f64],
    r: &mut [f64],
) {
    let m = &mats[0];
    if mats.len() == 1 {
        coarse.solve(b, x);
        return;
    }
    let agg = &aggs[0];
    // pre-smoothing and residual
    m.forward_from_zero(b, x, r);
    if p.sweeps > 1 {
        for _ in 1..p.sweeps {
            m.forward(b, x);
        }
        m.residual(b, x, r);
    }
    let (w, rest) = work
        .split_first_mut()
        .expect("a work level per coarse level");
    let Work {
        b: wb,
        x: wx,
        r: wr,
        s: ws,
        y: wy,
    } = w;
    wb.fill(0.0);
    for (&g, &ri) in agg.iter().zip(r.iter()) {
        if g != NONE {
            wb[g as usize] += ri;
        }
    }
    cycle(&mats[1..], &aggs[1..], coarse, rest, p, wb, wx, wr);
    if p.cycle >= 2 && mats.len() > 2 {
        mats[1].residual(wb, wx, ws);
        cycle(&mats[1..], &aggs[1..], coarse, rest, p, ws, wy, wr);
        for (xi, yi) in wx.iter_mut().zip(wy.iter()) {
            *xi += yi;
        }
    }
    for (xi, &g) in x.iter_mut().zip(agg) {
        if g != NONE {
            *xi += wx[g as usize];
        }
    }
    for _ in 0..p.sweeps {
        m.backward(b, x);
    }
}

#[cfg(test)]
mod profile {
    use super::*;
    use crate::linsolve::testgen::mps_lattice_n;
    use std::time::Instant;

    fn ms<T>(f: impl FnMut() -> T) -> f64 {
        let mut f = f;
        f();
        let mut ts: Vec<f64> = (0..5)
            .map(|_| {
                let t = Instant::now();
                std::hint::black_box(f());
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        ts.sort_by(f64::total_cmp);
        ts[2]
    }

    /// `cargo test --release --no-default-features --lib amg_profile -- --ignored --nocapture`
    #[test]
    #[ignore]
    fn amg_profile() {
        for (dim, n) in [(2, 40_000), (3, 20_000)] {
            let s = mps_lattice_n(dim, n, 1e-3, 42);
            let a = &s.a;
            let mut y = vec![0.0; a.n];
            let t_spmv = ms(|| a.mul_vec(&s.b, &mut y));
            let mut m0 = LevelMat::default();
            let t_copy = ms(|| m0.copy_from(a));
            let mut agg = Vec::new();
            let t_pair = ms(|| pair(&m0, 0.25, 5.0, &mut agg));
            let nc = pair(&m0, 0.25, 5.0, &mut agg);
            let mut gw = GalerkinWork::default();
            let mut m1 = LevelMat::default();
            let t_gal = ms(|| galerkin(m0.rows(), &agg, nc, &mut gw, &mut m1));
            let mut agg2 = Vec::new();
            let t_pair2 = ms(|| pair(&m1, 0.25, 5.0, &mut agg2));
            let nc2 = pair(&m1, 0.25, 5.0, &mut agg2);
            let mut m2 = LevelMat::default();
            let t_gal2 = ms(|| galerkin(m1.rows(), &agg2, nc2, &mut gw, &mut m2));
            let mut amg = Amg::new();
            let t_setup = ms(|| amg.setup(a));
            let mut z = vec![0.0; a.n];
            let t_apply = ms(|| amg.apply(&s.b, &mut z));
            let mut r = vec![0.0; a.n];
            let t_fwd0 = ms(|| m0.forward_from_zero(&s.b, &mut z, &mut r));
            let t_bwd = ms(|| m0.backward(&s.b, &mut z));
            let z0 = z.clone();
            let t_bwd2 = ms(|| {
                z.copy_from_slice(&z0);
                m0.backward(&s.b, &mut z)
            });
            let t_bwd3 = ms(|| {
                z.fill(0.0);
                m0.backward(&s.b, &mut z)
            });
            let t_fwd = ms(|| {
                z.fill(0.0);
                m0.forward(&s.b, &mut z)
            });
            let nden = z0.iter().filter(|v| v.is_subnormal()).count();
            eprintln!("  bwd from z0 {t_bwd2:.2}, from 0 {t_bwd3:.2}, fwd from 0 {t_fwd:.2}; subnormal {nden}");
            let t_res = ms(|| m0.residual(&s.b, &z, &mut r));
            eprintln!("  fwd0 {t_fwd0:.2} bwd {t_bwd:.2} residual {t_res:.2} ms");
            eprintln!(
                "{dim}D n={}: nnz/row {:.1}, A1 {} rows nnz/row {:.1}, A2 {} rows nnz/row {:.1}",
                a.n,
                m0.nnz() as f64 / a.n as f64,
                m1.n,
                m1.nnz() as f64 / m1.n as f64,
                m2.n,
                m2.nnz() as f64 / m2.n as f64
            );
            eprintln!(
                "  spmv {t_spmv:.2} copy {t_copy:.2} pair {t_pair:.2} gal {t_gal:.2} pair2 {t_pair2:.2} gal2 {t_gal2:.2} | setup {t_setup:.2} apply {t_apply:.2} ms; levels {:?}",
                amg.level_sizes()
            );
        }
    }
}
