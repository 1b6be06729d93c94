//! Subdomain deflation of the Jacobi PCG ([`super::Preconditioner::Deflated`]).
//!
//! With the Jacobi preconditioner alone, the PCG's iterations grow with the size of the
//! fluid region in particle spacings: its slowest modes are the smooth pressure modes
//! across the whole region. Deflation takes a coarse space `Z` out of the iteration
//! (R. A. Nicolaides, "Deflation of conjugate gradients with applications to boundary
//! value problems", SIAM J. Numer. Anal. 24, 1987; the algorithm of Y. Saad, M. Yeung,
//! J. Erhel and F. Guyomarc'h, "A deflated version of the conjugate gradient algorithm",
//! SIAM J. Sci. Comput. 21, 2000):
//!
//! * `Z` is piecewise constant on aggregates of rows, `E = Z^T A Z` is factored densely;
//! * the start is corrected so that the residual is orthogonal to `Z`:
//!   `x += Z E^{-1} Z^T r`, `r -= A Z E^{-1} Z^T r` ([`Deflation::correct`]);
//! * every search direction is made `A`-orthogonal to `Z`:
//!   `p = z + beta p - Z E^{-1} (A Z)^T z` ([`Deflation::direction`]), `z = D^{-1} r`.
//!
//! The CG then works on the complement of `Z`, whose condition number is set by the
//! aggregates' size rather than the region's; the iterate still converges to the
//! solution of `A x = b`, and the residual the PCG tests is the true one.
//!
//! The aggregates are those of the AMG ([`super::Amg`], greedy, up to
//! [`DeflationParams::agg_size`] rows each) applied [`DeflationParams::passes`] times
//! (each pass on the Galerkin matrix of the one before), and more while there are more
//! than [`DeflationParams::max_coarse`]: about 40 rows per aggregate in 2D. `A Z` is kept
//! by rows (each row: the aggregates of its columns, 1-4 of them), so a direction costs
//! about a tenth of an SpMV more. Everything runs in a fixed order, so the result does
//! not depend on the number of threads.

use super::amg::{galerkin_cols, greedy, greedy_row, DenseCholesky, GalerkinWork, LevelMat, Rows};
use super::amg::{NONE, UNSET};
use super::csr::row_dot;

/// Tuning of [`Deflation`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DeflationParams {
    /// Strength threshold of the aggregation, as [`super::AmgParams::theta`] (0: a row
    /// aggregates with its strongest neighbours, however weak).
    pub theta: f64,
    /// Rows with `a_ii >= dd sum_j |a_ij|` are in no aggregate, as [`super::AmgParams::dd`].
    pub dd: f64,
    /// Rows (then aggregates) per aggregate of one pass (at most 32).
    pub agg_size: usize,
    /// Aggregation passes.
    pub passes: usize,
    /// At most this many aggregates (further passes until there are; deflation is left
    /// out when the aggregation stalls above it).
    pub max_coarse: usize,
}

impl Default for DeflationParams {
    fn default() -> Self {
        Self {
            theta: 0.0,
            dd: 5.0,
            agg_size: 12,
            passes: 1,
            max_coarse: 1024,
        }
    }
}

/// Scratch of [`AggRows::coarsen_columns`].
#[derive(Clone, Debug, Default)]
struct CoarsenWork {
    marker: Vec<u32>,
    acc: Vec<f64>,
    list: Vec<u32>,
}

/// Compressed rows whose columns are aggregates (`A Z` by rows, or its transpose).
#[derive(Clone, Debug, Default)]
struct AggRows {
    ptr: Vec<usize>,
    col: Vec<u32>,
    val: Vec<f64>,
}

impl AggRows {
    fn rows(&self) -> Rows<'_> {
        Rows {
            ptr: &self.ptr,
            col: &self.col,
            val: &self.val,
        }
    }

    fn row(&self, i: usize) -> (&[u32], &[f64]) {
        let (s, e) = (self.ptr[i], self.ptr[i + 1]);
        (&self.col[s..e], &self.val[s..e])
    }

    /// `self = a Q` for the piecewise-constant `Q` of `map` (`m` columns): each row's
    /// entries summed by `map` of their column, listed in the order of their first
    /// appearance; columns mapped to [`NONE`] are dropped. Without branches per entry, as
    /// in [`super::amg::galerkin`]: a dense accumulator of four lanes per column (entry `k`
    /// to lane `k mod 4`), and `marker[g] == i` once column `g` is listed for row `i`.
    fn coarsen_columns(&mut self, a: Rows<'_>, map: &[u32], m: usize, w: &mut CoarsenWork) {
        let n = a.ptr.len() - 1;
        self.ptr.clear();
        self.ptr.push(0);
        self.col.clear();
        self.val.clear();
        let dummy = m as u32;
        w.marker.clear();
        w.marker.resize(m + 1, NONE);
        // all zeros between rows (each slot is reset when its sum is taken)
        w.acc.clear();
        w.acc.resize(4 * (m + 1), 0.0);
        for i in 0..n {
            let (s, e) = (a.ptr[i], a.ptr[i + 1]);
            if w.list.len() < e - s {
                w.list.resize(e - s, 0);
            }
            let mut len = 0usize;
            let i32 = i as u32;
            for (k, (&c, &v)) in a.col[s..e].iter().zip(&a.val[s..e]).enumerate() {
                let g = map[c as usize].min(dummy);
                let new = w.marker[g as usize] != i32;
                w.marker[g as usize] = i32;
                w.list[len] = g;
                len += new as usize;
                w.acc[4 * g as usize + (k & 3)] += v;
            }
            for &g in &w.list[..len] {
                let l = &mut w.acc[4 * g as usize..4 * g as usize + 4];
                let v = (l[0] + l[1]) + (l[2] + l[3]);
                l.fill(0.0);
                if g != dummy {
                    self.col.push(g);
                    self.val.push(v);
                }
            }
            self.ptr.push(self.col.len());
        }
    }

    /// `self = a^T` for `a` with `m` columns (counting sort: each row's entries in
    /// ascending order of `a`'s rows).
    fn transpose_of(&mut self, a: &AggRows, m: usize) {
        self.ptr.clear();
        self.ptr.resize(m + 1, 0);
        for &g in &a.col {
            self.ptr[g as usize + 1] += 1;
        }
        for g in 0..m {
            self.ptr[g + 1] += self.ptr[g];
        }
        let nnz = a.col.len();
        self.col.clear();
        self.col.resize(nnz, 0);
        self.val.clear();
        self.val.resize(nnz, 0.0);
        let mut fill = self.ptr[..m].to_vec();
        for i in 0..a.ptr.len() - 1 {
            let (cs, vs) = a.row(i);
            for (&g, &v) in cs.iter().zip(vs) {
                let at = &mut fill[g as usize];
                self.col[*at] = i as u32;
                self.val[*at] = v;
                *at += 1;
            }
        }
    }
}

/// The deflation space of the last [`Deflation::setup`], and scratch reused across solves.
#[derive(Clone, Debug, Default)]
pub struct Deflation {
    pub params: DeflationParams,
    /// Aggregate of each row ([`NONE`]: in none).
    agg: Vec<u32>,
    /// Number of aggregates (0: no deflation).
    m: usize,
    /// `A Z` by rows, and by columns.
    az: AggRows,
    azt: AggRows,
    /// `E = Z^T A Z`, factored.
    coarse: DenseCholesky,
    /// The coarse matrix of the last pass (`E` at the end).
    level: LevelMat,
    pass_agg: Vec<u32>,
    az_pass: AggRows,
    gw: GalerkinWork,
    cw: CoarsenWork,
    c: Vec<f64>,
    y: Vec<f64>,
}

impl Deflation {
    /// Number of aggregates of the last setup (0: deflation left out).
    pub fn aggregates(&self) -> usize {
        self.m
    }

    /// Builds `Z`, `E` and `A Z` for the matrix of rows `ptr`, `col`, `val` with inverse
    /// diagonal `inv_diag` (as checked by `csr::check_rows`). `false` leaves deflation out
    /// (the aggregation stalls, or `E` is singular): the PCG is then plain Jacobi.
    ///
    /// Only the first pass reads `A`: it aggregates the rows and forms `A Z_1` by rows;
    /// each further pass aggregates `Z_k^T A Z_k` (formed from `A Z_k`) and coarsens the
    /// columns of `A Z_k`, so it costs a pass over `A Z_k` (about 4 entries per row).
    pub(super) fn setup(
        &mut self,
        ptr: &[usize],
        col: &[u32],
        val: &[f64],
        inv_diag: &[f64],
    ) -> bool {
        self.m = 0;
        let n = inv_diag.len();
        let p = self.params;
        self.agg.clear();
        self.agg.resize(n, UNSET);
        let mut nc = 0u32;
        for (i, &di) in inv_diag.iter().enumerate() {
            let (s, e) = (ptr[i], ptr[i + 1]);
            greedy_row(
                i,
                &col[s..e],
                &val[s..e],
                1.0 / di,
                p.theta,
                p.dd,
                p.agg_size,
                &mut self.agg,
                &mut nc,
            );
        }
        let mut m = nc as usize;
        if m == 0 || m as f64 > 0.9 * n as f64 {
            return false;
        }
        self.az
            .coarsen_columns(Rows { ptr, col, val }, &self.agg, m, &mut self.cw);
        let mut pass = 1;
        loop {
            // Z^T A Z from A Z
            if !galerkin_cols(
                self.az.rows(),
                &self.agg,
                |c| c,
                m,
                &mut self.gw,
                &mut self.level,
            ) {
                return false;
            }
            if pass >= p.passes && m <= p.max_coarse {
                break;
            }
            let mc = greedy(&self.level, p.theta, p.dd, p.agg_size, &mut self.pass_agg);
            if mc == 0 || mc as f64 > 0.9 * m as f64 {
                break;
            }
            std::mem::swap(&mut self.az, &mut self.az_pass);
            self.az
                .coarsen_columns(self.az_pass.rows(), &self.pass_agg, mc, &mut self.cw);
            for g in self.agg.iter_mut().filter(|g| **g != NONE) {
                *g = self.pass_agg[*g as usize];
            }
            m = mc;
            pass += 1;
        }
        if m > p.max_coarse || !self.coarse.factor(&self.level) || self.coarse.pivot_fixes() > 0 {
            return false;
        }
        self.azt.transpose_of(&self.az, m);
        self.c.clear();
        self.c.resize(m, 0.0);
        self.y.clear();
        self.y.resize(m, 0.0);
        self.m = m;
        true
    }

    /// `x += Z y`, `r -= A Z y` with `y = E^{-1} Z^T r`: afterwards `Z^T r = 0`.
    pub(super) fn correct(&mut self, x: &mut [f64], r: &mut [f64]) {
        if self.m == 0 {
            return;
        }
        let Self { agg, c, y, az, .. } = self;
        c.fill(0.0);
        for (&g, &ri) in agg.iter().zip(r.iter()) {
            if g != NONE {
                c[g as usize] += ri;
            }
        }
        self.coarse.solve(c, y);
        for (xi, &g) in x.iter_mut().zip(agg.iter()) {
            if g != NONE {
                *xi += y[g as usize];
            }
        }
        for (i, ri) in r.iter_mut().enumerate() {
            let (cs, vs) = az.row(i);
            *ri -= row_dot(cs, vs, y);
        }
    }

    /// `p = z + beta p - Z E^{-1} (A Z)^T z`.
    pub(super) fn direction(&mut self, beta: f64, p: &mut [f64], z: &[f64]) {
        let Self {
            agg, c, y, azt, m, ..
        } = self;
        if *m == 0 {
            for (pi, &zi) in p.iter_mut().zip(z) {
                *pi = zi + beta * *pi;
            }
            return;
        }
        for (g, cg) in c.iter_mut().enumerate() {
            let (cs, vs) = azt.row(g);
            *cg = row_dot(cs, vs, z);
        }
        self.coarse.solve(c, y);
        for ((pi, &zi), &g) in p.iter_mut().zip(z).zip(agg.iter()) {
            let mu = if g != NONE { y[g as usize] } else { 0.0 };
            *pi = zi + beta * *pi - mu;
        }
    }
}
