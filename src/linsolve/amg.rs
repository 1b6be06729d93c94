//! Aggregation-based algebraic multigrid (AMG) preconditioner for the PPE.
//!
//! The hierarchy is built from the matrix alone, every solve (the MPS pattern changes
//! every step), so the setup is kept to a few passes over the entries:
//!
//! * **Aggregation**: pairwise matching applied twice per level (aggregates of up to 4
//!   nodes), after Notay's aggregation AMG (Y. Notay, "An aggregation-based algebraic
//!   multigrid method", ETNA 37, 2010; A. Napov and Y. Notay, SIAM J. Sci. Comput. 34,
//!   2012). Each not yet matched node `i` (in index order) is paired with the not yet
//!   matched neighbour `j` of the strongest negative coupling among the strong ones,
//!   `-a_ij >= theta max_k (-a_ik)`; nodes without such a neighbour stay single. Rows
//!   that are strongly diagonally dominant (`a_ii >= dd sum_j |a_ij|`, e.g. next to the
//!   free surface when the compressibility term is large) are left out of the coarse
//!   grid, as in Notay's method: the smoother handles them.
//! * **Prolongation**: piecewise constant (unsmoothed aggregation), so the Galerkin
//!   coarse matrix `P^T A P` is simply `A_c[I][J] = sum_{i in I, j in J} a_ij`, one pass
//!   over the fine entries.
//! * **Levels** until at most [`AmgParams::max_coarse`] unknowns, then a dense Cholesky
//!   factor on the coarsest level.
//! * **Cycle**: one forward Gauss-Seidel sweep before and one backward sweep after the
//!   coarse correction (a symmetric V-cycle, so the preconditioner is symmetric positive
//!   definite and plain CG applies), optionally a W-cycle ([`AmgParams::cycle`] = 2). The
//!   first forward sweep starts from zero, so it only reads the strictly lower part of a
//!   row, and the residual after it, `r = -U x`, is accumulated in the same pass by
//!   symmetry (`r_k -= a_ik x_i` for `k < i`): the pre-smoothing plus residual cost half
//!   a matrix-vector product, the backward sweep one.
//!
//! The matrix is assumed symmetric (as the PCG does). Setup and cycle run sequentially,
//! with sums in a fixed order, so the preconditioner (and the PCG result) is bit-identical
//! for any number of rayon threads.

use super::csr::CsrMatrix;

/// Not in any aggregate (excluded from the coarse grid).
const NONE: u32 = u32::MAX;
/// Not yet aggregated (during the matching).
const UNSET: u32 = u32::MAX - 1;

/// Tuning of [`Amg`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AmgParams {
    /// Strength threshold of the matching: `-a_ij >= theta max_k (-a_ik)`.
    pub theta: f64,
    /// Rows with `a_ii >= dd sum_j |a_ij|` are not aggregated.
    pub dd: f64,
    /// Pairwise matching passes per level (2: aggregates of up to 4).
    pub passes: usize,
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
            passes: 2,
            max_coarse: 200,
            cycle: 1,
            sweeps: 1,
        }
    }
}

/// One level's matrix: diagonal apart, each row's strictly lower entries first, then the
/// strictly upper ones.
#[derive(Clone, Debug, Default)]
struct LevelMat {
    n: usize,
    /// Row `i` is `ptr[i]..ptr[i + 1]`; its lower part ends at `mid[i]`.
    ptr: Vec<usize>,
    mid: Vec<usize>,
    col: Vec<u32>,
    val: Vec<f64>,
    diag: Vec<f64>,
    inv_diag: Vec<f64>,
}

impl LevelMat {
    fn clear(&mut self, n: usize) {
        self.n = n;
        self.ptr.clear();
        self.ptr.push(0);
        self.mid.clear();
        self.col.clear();
        self.val.clear();
        self.diag.clear();
        self.inv_diag.clear();
    }

    /// Copies `a`; `false` if a diagonal entry is missing or not positive.
    fn copy_from(&mut self, a: &CsrMatrix) -> bool {
        let n = a.n;
        self.clear(n);
        for i in 0..n {
            let (s, e) = (a.row_ptr[i], a.row_ptr[i + 1]);
            let (cs, vs) = (&a.col[s..e], &a.val[s..e]);
            let mut d = f64::NAN;
            for (&c, &v) in cs.iter().zip(vs) {
                if c < i {
                    self.col.push(c as u32);
                    self.val.push(v);
                } else if c == i {
                    d = v;
                }
            }
            self.mid.push(self.col.len());
            for (&c, &v) in cs.iter().zip(vs) {
                if c > i {
                    self.col.push(c as u32);
                    self.val.push(v);
                }
            }
            self.ptr.push(self.col.len());
            if !(d > 0.0 && d.is_finite()) {
                return false;
            }
            self.diag.push(d);
            self.inv_diag.push(1.0 / d);
        }
        true
    }

    fn nnz(&self) -> usize {
        self.col.len() + self.n
    }

    /// `x = ` one forward Gauss-Seidel sweep from `x = 0`, and `r = b - A x`.
    fn forward_from_zero(&self, b: &[f64], x: &mut [f64], r: &mut [f64]) {
        r.fill(0.0);
        for i in 0..self.n {
            let (s, m) = (self.ptr[i], self.mid[i]);
            let (cs, vs) = (&self.col[s..m], &self.val[s..m]);
            let xi = (b[i] - sparse_dot(cs, vs, x)) * self.inv_diag[i];
            x[i] = xi;
            // r_k = -sum_{j > k} a_kj x_j, accumulated from row i's lower part by symmetry
            for (&c, &v) in cs.iter().zip(vs) {
                r[c as usize] -= v * xi;
            }
        }
    }

    /// One forward Gauss-Seidel sweep on `x`.
    fn forward(&self, b: &[f64], x: &mut [f64]) {
        for i in 0..self.n {
            let (s, e) = (self.ptr[i], self.ptr[i + 1]);
            x[i] = (b[i] - sparse_dot(&self.col[s..e], &self.val[s..e], x)) * self.inv_diag[i];
        }
    }

    /// One backward Gauss-Seidel sweep on `x`.
    fn backward(&self, b: &[f64], x: &mut [f64]) {
        for i in (0..self.n).rev() {
            let (s, e) = (self.ptr[i], self.ptr[i + 1]);
            x[i] = (b[i] - sparse_dot(&self.col[s..e], &self.val[s..e], x)) * self.inv_diag[i];
        }
    }

    /// `r = b - A x`.
    fn residual(&self, b: &[f64], x: &[f64], r: &mut [f64]) {
        for i in 0..self.n {
            let (s, e) = (self.ptr[i], self.ptr[i + 1]);
            r[i] = b[i] - self.diag[i] * x[i] - sparse_dot(&self.col[s..e], &self.val[s..e], x);
        }
    }
}

/// `sum_k vals[k] x[cols[k]]`, 4 accumulators in a fixed order.
#[inline(always)]
fn sparse_dot(cols: &[u32], vals: &[f64], x: &[f64]) -> f64 {
    let mut acc = [0.0f64; 4];
    let mut cc = cols.chunks_exact(4);
    let mut vc = vals.chunks_exact(4);
    for (c, v) in (&mut cc).zip(&mut vc) {
        acc[0] += v[0] * x[c[0] as usize];
        acc[1] += v[1] * x[c[1] as usize];
        acc[2] += v[2] * x[c[2] as usize];
        acc[3] += v[3] * x[c[3] as usize];
    }
    for (&c, &v) in cc.remainder().iter().zip(vc.remainder()) {
        acc[0] += v * x[c as usize];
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
        let off: f64 = m.val[m.ptr[i]..m.ptr[i + 1]].iter().map(|v| v.abs()).sum();
        if m.diag[i] >= dd * off {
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
        let mut best_v = theta * maxneg;
        if maxneg > 0.0 {
            for (&c, &v) in cs.iter().zip(vs) {
                if -v >= best_v && (best == NONE || -v > best_v) && agg[c as usize] == UNSET {
                    best = c;
                    best_v = -v;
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

/// Scratch of the Galerkin product.
#[derive(Clone, Debug, Default)]
struct GalerkinWork {
    member_ptr: Vec<usize>,
    members: Vec<u32>,
    marker: Vec<u32>,
    row_col: Vec<u32>,
    row_val: Vec<f64>,
}

/// `out = P^T A P` for the piecewise-constant `P` of `agg` (`nc` aggregates); `false` if a
/// coarse diagonal entry is not positive.
fn galerkin(
    a: &LevelMat,
    agg: &[u32],
    nc: usize,
    w: &mut GalerkinWork,
    out: &mut LevelMat,
) -> bool {
    // members of each aggregate, ascending (counting sort)
    w.member_ptr.clear();
    w.member_ptr.resize(nc + 1, 0);
    for &g in agg {
        if g != NONE {
            w.member_ptr[g as usize + 1] += 1;
        }
    }
    for k in 0..nc {
        w.member_ptr[k + 1] += w.member_ptr[k];
    }
    w.members.clear();
    w.members.resize(w.member_ptr[nc], 0);
    w.marker.clear();
    w.marker.resize(nc, 0); // fill position
    for (i, &g) in agg.iter().enumerate() {
        if g != NONE {
            let p = &mut w.marker[g as usize];
            w.members[w.member_ptr[g as usize] + *p as usize] = i as u32;
            *p += 1;
        }
    }
    w.marker.fill(NONE);
    out.clear(nc);
    for ci in 0..nc {
        w.row_col.clear();
        w.row_val.clear();
        let mut d = 0.0;
        for &i in &w.members[w.member_ptr[ci]..w.member_ptr[ci + 1]] {
            let i = i as usize;
            d += a.diag[i];
            let (s, e) = (a.ptr[i], a.ptr[i + 1]);
            for (&c, &v) in a.col[s..e].iter().zip(&a.val[s..e]) {
                let cj = agg[c as usize];
                if cj == NONE {
                    continue;
                }
                if cj as usize == ci {
                    d += v;
                } else {
                    let slot = &mut w.marker[cj as usize];
                    if *slot == NONE {
                        *slot = w.row_col.len() as u32;
                        w.row_col.push(cj);
                        w.row_val.push(v);
                    } else {
                        w.row_val[*slot as usize] += v;
                    }
                }
            }
        }
        for &c in &w.row_col {
            w.marker[c as usize] = NONE;
        }
        for (&c, &v) in w.row_col.iter().zip(&w.row_val) {
            if (c as usize) < ci {
                out.col.push(c);
                out.val.push(v);
            }
        }
        out.mid.push(out.col.len());
        for (&c, &v) in w.row_col.iter().zip(&w.row_val) {
            if (c as usize) > ci {
                out.col.push(c);
                out.val.push(v);
            }
        }
        out.ptr.push(out.col.len());
        if !(d > 0.0 && d.is_finite()) {
            return false;
        }
        out.diag.push(d);
        out.inv_diag.push(1.0 / d);
    }
    true
}

/// Dense Cholesky factor of the coarsest matrix (row-major lower triangle).
#[derive(Clone, Debug, Default)]
struct DenseCholesky {
    n: usize,
    l: Vec<f64>,
}

impl DenseCholesky {
    fn factor(&mut self, m: &LevelMat) -> bool {
        let n = m.n;
        self.n = n;
        self.l.clear();
        self.l.resize(n * n, 0.0);
        for i in 0..n {
            self.l[i * n + i] = m.diag[i];
            for k in m.ptr[i]..m.mid[i] {
                self.l[i * n + m.col[k] as usize] = m.val[k];
            }
        }
        let l = &mut self.l;
        for i in 0..n {
            for j in 0..=i {
                let (ri, rj) = (i * n, j * n);
                let mut s = l[ri + j];
                for k in 0..j {
                    s -= l[ri + k] * l[rj + k];
                }
                if i == j {
                    if !(s > 0.0 && s.is_finite()) {
                        return false;
                    }
                    l[ri + i] = s.sqrt();
                } else {
                    l[ri + j] = s / l[rj + j];
                }
            }
        }
        true
    }

    /// `x = A^{-1} b`.
    fn solve(&self, b: &[f64], x: &mut [f64]) {
        let (n, l) = (self.n, &self.l);
        for i in 0..n {
            let row = &l[i * n..i * n + i];
            let s: f64 = row.iter().zip(&x[..i]).map(|(a, b)| a * b).sum();
            x[i] = (b[i] - s) / l[i * n + i];
        }
        for i in (0..n).rev() {
            let xi = x[i] / l[i * n + i];
            x[i] = xi;
            for k in 0..i {
                x[k] -= l[i * n + k] * xi;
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
        if !self.mats[0].copy_from(a) {
            return false;
        }
        let mut l = 0;
        loop {
            let n = self.mats[l].n;
            if n <= p.max_coarse.max(1) {
                break;
            }
            // matching passes: tmp_agg = their composition, tmp_mat = the pass's coarse matrix
            let passes = p.passes.max(1);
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
                nc = pair(src, p.theta, p.dd, &mut self.tmp_agg2);
                ok = galerkin(src, &self.tmp_agg2, nc, &mut self.gw, &mut dst);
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
