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
//! The aggregates are those of the AMG's greedy scheme ([`super::Amg`]), up to
//! [`DeflationParams::agg_size`] (12) rows each with no strength threshold, in one pass
//! ([`DeflationParams::passes`]), and more passes (each on the `E` of the one before) while
//! there are more than [`DeflationParams::max_coarse`] (1,024) aggregates. On the paper's
//! case that is about 205 aggregates for 2,150 rows. `(A Z)^T` is kept by rows (about 6
//! entries per row of `A`), so a direction costs about a fifth of an SpMV more, and the
//! setup (the aggregation, `(A Z)^T`, `E` and its envelope Cholesky factor) about twelve.
//! It pays when Jacobi needs more than about 35 iterations in 2D (docs/performance.md,
//! "Subdomain deflation of the PPE"). Everything runs in a fixed order, so the result does
//! not depend on the number of threads.

use super::amg::{galerkin_cols, greedy, greedy_rows, members_of, NONE};
use super::amg::{DenseCholesky, GalerkinWork, LevelMat, Rows};
use super::csr::{rows_dot, CHUNK};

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

/// Scratch of one block of [`AggRows::sum_rows`].
#[derive(Clone, Debug, Default)]
struct SumWork {
    marker: Vec<u32>,
    acc: Vec<f64>,
    list: Vec<u32>,
    /// The block's rows.
    out: AggRows,
}

/// Fewest aggregates per block of [`AggRows::sum_rows`] (the rows do not depend on how
/// they are shared among blocks and threads), and the rows per piece of the direction's
/// restriction.
const SUM_BLOCK: usize = 64;

/// Compressed rows: `(A Z)^T`, row `g` over the columns (rows of `A`) next to aggregate
/// `g`.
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

    fn row(&self, g: usize) -> (&[u32], &[f64]) {
        let (s, e) = (self.ptr[g], self.ptr[g + 1]);
        (&self.col[s..e], &self.val[s..e])
    }

    /// `self = Q^T a` for the piecewise-constant `Q` of `map` (`m` aggregates of `a`'s
    /// rows; rows mapped to [`NONE`] are left out): row `g` sums the rows of `g`'s
    /// members (ascending), its columns listed in the order of their first appearance.
    /// Since `A` is symmetric, `Z^T A = (A Z)^T`. When `parallel`, in blocks of at least
    /// [`SUM_BLOCK`] rows on rayon (each row is computed alone: the same bits);
    /// `members`, `member_ptr` and `blocks` are scratch.
    #[allow(clippy::too_many_arguments)]
    fn sum_rows(
        &mut self,
        a: Rows<'_>,
        ncols: usize,
        map: &[u32],
        m: usize,
        (member_ptr, members): (&mut Vec<usize>, &mut Vec<u32>),
        blocks: &mut Vec<SumWork>,
        parallel: bool,
    ) {
        members_of(map, m, member_ptr, members);
        let (member_ptr, members) = (&member_ptr[..], &members[..]);
        if !parallel {
            // one block, taken as it is
            if blocks.is_empty() {
                blocks.push(SumWork::default());
            }
            sum_block(a, ncols, member_ptr, members, 0..m, &mut blocks[0]);
            std::mem::swap(self, &mut blocks[0].out);
            return;
        }
        // At most four blocks per thread: each holds accumulators over all `ncols`
        // columns (12 bytes each), so their number must not grow with `m`.
        let nb = m
            .div_ceil(SUM_BLOCK)
            .min(4 * rayon::current_num_threads())
            .max(1);
        let per = m.div_ceil(nb);
        if blocks.len() < nb {
            blocks.resize_with(nb, SumWork::default);
        }
        let block = |b: usize, w: &mut SumWork| {
            let rows = (b * per).min(m)..((b + 1) * per).min(m);
            sum_block(a, ncols, member_ptr, members, rows, w);
        };
        use rayon::prelude::*;
        blocks[..nb]
            .par_iter_mut()
            .enumerate()
            .for_each(|(b, w)| block(b, w));
        self.ptr.clear();
        self.ptr.push(0);
        self.col.clear();
        self.val.clear();
        for w in &blocks[..nb] {
            let base = self.col.len();
            self.ptr.extend(w.out.ptr[1..].iter().map(|&e| base + e));
            self.col.extend_from_slice(&w.out.col);
            self.val.extend_from_slice(&w.out.val);
        }
    }
}

/// Rows `rows` of [`AggRows::sum_rows`] into `w.out`. Without branches per entry: a dense
/// accumulator over the columns, and `marker[c] == g` once column `c` is listed for row
/// `g`; a row's entries have distinct columns, so consecutive updates do not wait on each
/// other.
fn sum_block(
    a: Rows<'_>,
    ncols: usize,
    member_ptr: &[usize],
    members: &[u32],
    rows: std::ops::Range<usize>,
    w: &mut SumWork,
) {
    w.marker.clear();
    w.marker.resize(ncols, NONE);
    // all zeros between rows (each slot is reset when its sum is taken)
    w.acc.clear();
    w.acc.resize(ncols, 0.0);
    let out = &mut w.out;
    out.ptr.clear();
    out.ptr.push(0);
    out.col.clear();
    out.val.clear();
    for g in rows {
        let members = &members[member_ptr[g]..member_ptr[g + 1]];
        let bound: usize = members
            .iter()
            .map(|&l| a.ptr[l as usize + 1] - a.ptr[l as usize])
            .sum();
        if w.list.len() < bound {
            w.list.resize(bound, 0);
        }
        let (mut len, g32) = (0usize, g as u32);
        let (marker, acc, list) = (&mut w.marker[..ncols], &mut w.acc[..ncols], &mut w.list);
        for &l in members {
            let (s, e) = (a.ptr[l as usize], a.ptr[l as usize + 1]);
            let (cs, vs) = (&a.col[s..e], &a.val[s..e]);
            assert!(cs.iter().all(|&c| (c as usize) < ncols));
            for (&c, &v) in cs.iter().zip(vs) {
                let c = c as usize;
                // SAFETY: `c < ncols`, the length of `marker` and `acc` (asserted above);
                // `len` counts distinct columns among at most `bound` entries, the length
                // of `list`, and is below the entries seen so far.
                unsafe {
                    let m = marker.get_unchecked_mut(c);
                    let new = *m != g32;
                    *m = g32;
                    *list.get_unchecked_mut(len) = c as u32;
                    len += new as usize;
                    *acc.get_unchecked_mut(c) += v;
                }
            }
        }
        // (Extending from slices reserves once per row, not once per entry.)
        let list = &w.list[..len];
        out.col.extend_from_slice(list);
        out.val
            .extend(list.iter().map(|&c| std::mem::take(&mut acc[c as usize])));
        out.ptr.push(out.col.len());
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
    /// `(A Z)^T` by rows (its columns, rows of `A`, are below `agg.len()`: checked at the
    /// setup).
    azt: AggRows,
    /// `E = Z^T A Z`, factored.
    coarse: DenseCholesky,
    /// The coarse matrix of the last pass (`E` at the end).
    level: LevelMat,
    pass_agg: Vec<u32>,
    identity: Vec<u32>,
    azt_pass: AggRows,
    gw: GalerkinWork,
    member_ptr: Vec<usize>,
    members: Vec<u32>,
    blocks: Vec<SumWork>,
    c: Vec<f64>,
    y: Vec<f64>,
}

impl Deflation {
    /// Number of aggregates of the last setup (0: deflation left out).
    pub fn aggregates(&self) -> usize {
        self.m
    }

    /// Builds `Z`, `E` and `(A Z)^T` for the matrix of rows `ptr`, `col`, `val` with
    /// inverse diagonal `inv_diag` (as checked by `csr::check_rows`). `false` leaves
    /// deflation out (the aggregation stalls, or `E` is singular): the PCG is then plain
    /// Jacobi. `parallel`: `(A Z)^T` on rayon (the same bits).
    ///
    /// Only the first pass reads `A`: it aggregates the rows and forms `(A Z_1)^T`; each
    /// further pass aggregates `E_k = Z_k^T A Z_k` (formed from `(A Z_k)^T`) and sums the
    /// rows of `(A Z_k)^T`, so it costs a pass over `(A Z_k)^T` (about 6 entries per row of
    /// `A`).
    pub(super) fn setup(
        &mut self,
        ptr: &[usize],
        col: &[u32],
        val: &[f64],
        inv_diag: &[f64],
        parallel: bool,
    ) -> bool {
        self.m = 0;
        let n = inv_diag.len();
        let p = self.params;
        let mut m = greedy_rows(
            Rows { ptr, col, val },
            |i| 1.0 / inv_diag[i],
            p.theta,
            p.dd,
            p.agg_size,
            &mut self.agg,
        );
        if m == 0 || m as f64 > 0.9 * n as f64 {
            return false;
        }
        self.azt.sum_rows(
            Rows { ptr, col, val },
            n,
            &self.agg,
            m,
            (&mut self.member_ptr, &mut self.members),
            &mut self.blocks,
            parallel,
        );
        let mut pass = 1;
        loop {
            // E = (A Z)^T Z: each row of (A Z)^T its own aggregate, its columns by `agg`
            if self.identity.len() < m {
                self.identity.extend(self.identity.len() as u32..m as u32);
            }
            let agg = &self.agg;
            if !galerkin_cols(
                self.azt.rows(),
                &self.identity[..m],
                |c| agg[c as usize],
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
            std::mem::swap(&mut self.azt, &mut self.azt_pass);
            self.azt.sum_rows(
                self.azt_pass.rows(),
                n,
                &self.pass_agg,
                mc,
                (&mut self.member_ptr, &mut self.members),
                &mut self.blocks,
                parallel,
            );
            for g in self.agg.iter_mut().filter(|g| **g != NONE) {
                *g = self.pass_agg[*g as usize];
            }
            m = mc;
            pass += 1;
        }
        if m > p.max_coarse || !self.coarse.factor(&self.level) || self.coarse.pivot_fixes() > 0 {
            return false;
        }
        self.c.clear();
        self.c.resize(m, 0.0);
        self.y.clear();
        self.y.resize(m, 0.0);
        if !self.azt.col.iter().all(|&c| (c as usize) < n) {
            return false;
        }
        self.m = m;
        true
    }

    /// `x += Z y`, `r -= A Z y` with `y = E^{-1} Z^T r`: afterwards `Z^T r = 0`.
    pub(super) fn correct(&mut self, x: &mut [f64], r: &mut [f64]) {
        if self.m == 0 {
            return;
        }
        let Self { agg, c, y, azt, .. } = self;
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
        for (g, &yg) in y.iter().enumerate() {
            let (cs, vs) = azt.row(g);
            for (&i, &v) in cs.iter().zip(vs) {
                r[i as usize] -= v * yg;
            }
        }
    }

    /// `p = z + beta p - Z E^{-1} (A Z)^T z`; on rayon when `parallel` (each entry is
    /// computed alone, so the bits do not depend on it).
    pub(super) fn direction(&mut self, beta: f64, p: &mut [f64], z: &[f64], parallel: bool) {
        use rayon::prelude::*;
        #[inline(always)]
        fn update(beta: f64, p: &mut [f64], z: &[f64], agg: &[u32], y: &[f64]) {
            for ((pi, &zi), &g) in p.iter_mut().zip(z).zip(agg) {
                let mu = if g != NONE { y[g as usize] } else { 0.0 };
                *pi = zi + beta * *pi - mu;
            }
        }
        let Self {
            agg, c, y, azt, m, ..
        } = self;
        let below = z.len() == agg.len();
        let restrict = |z: &[f64], g0: usize, c: &mut [f64]| {
            rows_dot((&azt.ptr, &azt.col, &azt.val), g0, z, c, below);
        };
        if *m == 0 {
            for (pi, &zi) in p.iter_mut().zip(z) {
                *pi = zi + beta * *pi;
            }
            return;
        }
        if parallel {
            c.par_chunks_mut(SUM_BLOCK)
                .enumerate()
                .for_each(|(b, cc)| restrict(z, b * SUM_BLOCK, cc));
        } else {
            restrict(z, 0, c);
        }
        self.coarse.solve(c, y);
        if parallel {
            p.par_chunks_mut(CHUNK)
                .zip(z.par_chunks(CHUNK))
                .zip(agg.par_chunks(CHUNK))
                .for_each(|((pc, zc), ac)| update(beta, pc, zc, ac, y));
        } else {
            update(beta, p, z, agg, y);
        }
    }
}
