//! Neighbour pairs within `re` at the current positions, with their weights, computed once
//! per step at `x*` and shared by the collision, the number density, the PPE assembly and
//! the pressure gradient (which previously each recomputed the distances and weights of all
//! the candidates of the neighbour list). The collision moves a few particles: only the rows
//! of those and of their candidates are recomputed after it ([`NearPairs::update_rows`]).
//!
//! Rows are stored in the slots of the neighbour list's CSR (row `i` starts at
//! `start[i]` and holds `len[i] <= candidates` entries), so no prefix sum is needed and
//! the rows are filled in parallel. Within a row the order is the candidates' order
//! (ascending index), so every sum over a row adds the same terms in the same order as a
//! loop over the candidates that skips the zero weights.

use crate::geometry::Vector;
use crate::kernel::weights_of_squared;
use crate::neighbors::NeighborList;
use rayon::prelude::*;

/// Pairs `(i, j)` with `|x_j - x_i|^2 < re^2` (up to a few ulps more), their squared
/// distances `|x_j - x_i|^2` and weights `w(|x_j - x_i|)`.
#[derive(Clone, Debug, Default)]
pub struct NearPairs {
    start: Vec<usize>,
    len: Vec<u32>,
    index: Vec<u32>,
    weight: Vec<f64>,
    dist2: Vec<f64>,
}

/// Split `data` into the consecutive rows `start[i]..start[i + 1]`.
pub(crate) fn split_rows<'a, T>(mut data: &'a mut [T], start: &[usize]) -> Vec<&'a mut [T]> {
    let mut rows = Vec::with_capacity(start.len().saturating_sub(1));
    for w in start.windows(2) {
        let (head, tail) = data.split_at_mut(w[1] - w[0]);
        rows.push(head);
        data = tail;
    }
    rows
}

impl NearPairs {
    /// Recompute from the candidates of `nl` at positions `pos`.
    pub fn update<const D: usize>(&mut self, nl: &NeighborList, pos: &[Vector<D>], re: f64) {
        let n = pos.len();
        self.start.clear();
        self.len.clear();
        if nl.start.len() != n + 1 {
            // no list yet: no pairs
            self.start.resize(n + 1, 0);
            self.len.resize(n, 0);
            return;
        }
        self.start.extend_from_slice(&nl.start);
        self.len.resize(n, 0);
        let total = nl.index.len();
        self.index.resize(total, 0);
        self.weight.resize(total, 0.0);
        self.dist2.resize(total, 0.0);
        let idx_rows = split_rows(&mut self.index, &self.start);
        let w_rows = split_rows(&mut self.weight, &self.start);
        let d_rows = split_rows(&mut self.dist2, &self.start);
        idx_rows
            .into_par_iter()
            .zip(w_rows)
            .zip(d_rows)
            .zip(self.len.par_iter_mut())
            .enumerate()
            .for_each(|(i, (((ir, wr), dr), len))| {
                *len = fill_row(nl.of(i), pos, &pos[i], re, ir, wr, dr);
            });
    }

    /// Recompute the rows `rows` (distinct) from the candidates of `nl` at
    /// positions `pos`, after [`NearPairs::update`] with the same list: the rows of the
    /// particles a collision moved and of their candidates. The other rows keep their
    /// pairs, which are those of `pos` as long as neither the particle nor any of its
    /// candidates moved.
    pub fn update_rows<const D: usize>(
        &mut self,
        nl: &NeighborList,
        pos: &[Vector<D>],
        re: f64,
        rows: &[u32],
    ) {
        if nl.start.len() != pos.len() + 1 || self.len.len() != pos.len() {
            return;
        }
        for &i in rows {
            let i = i as usize;
            let (s, e) = (self.start[i], self.start[i + 1]);
            self.len[i] = fill_row(
                nl.of(i),
                pos,
                &pos[i],
                re,
                &mut self.index[s..e],
                &mut self.weight[s..e],
                &mut self.dist2[s..e],
            );
        }
    }

    /// Neighbours of `i` within `re` and their weights (possibly 0 exactly at `re` after
    /// rounding).
    #[inline]
    pub fn of(&self, i: usize) -> (&[u32], &[f64]) {
        let s = self.start[i];
        let e = s + self.len[i] as usize;
        (&self.index[s..e], &self.weight[s..e])
    }

    /// Neighbours of `i` within `re`, their weights and their squared distances
    /// `|x_j - x_i|^2` (computed as `(x_j - x_i).norm_squared()`).
    #[inline]
    pub fn with_dist2(&self, i: usize) -> (&[u32], &[f64], &[f64]) {
        let s = self.start[i];
        let e = s + self.len[i] as usize;
        (&self.index[s..e], &self.weight[s..e], &self.dist2[s..e])
    }
}

/// The pairs of `xi` among its candidates `near` into `ir`, `wr`, `dr` (at least as long
/// as `near`); returns their number.
#[inline]
fn fill_row<const D: usize>(
    near: &[u32],
    pos: &[Vector<D>],
    xi: &Vector<D>,
    re: f64,
    ir: &mut [u32],
    wr: &mut [f64],
    dr: &mut [f64],
) -> u32 {
    // Slightly above `re^2`, so that the set also holds every pair with `w(sqrt(r2)) > 0`
    // (the density and PPE test) and not only the pairs with `r2 < re^2` (the gradient
    // test, which its users re-apply).
    let re2 = re * re * (1.0 + 8.0 * f64::EPSILON);
    // Branch-free compaction (about a quarter of the candidates are beyond `re`,
    // unpredictably): every candidate is written at `k`, which only advances for the pairs
    // kept (`k <= ` the candidate's slot).
    let (ir, dr) = (&mut ir[..near.len()], &mut dr[..near.len()]);
    let mut k = 0;
    for (t, &j) in near.iter().enumerate() {
        let r2 = (pos[j as usize] - xi).norm_squared();
        debug_assert!(k <= t);
        // SAFETY: `k <= t < near.len()`, the length of `ir` and `dr`.
        unsafe {
            *ir.get_unchecked_mut(k) = j;
            *dr.get_unchecked_mut(k) = r2;
        }
        k += usize::from(r2 < re2);
    }
    // A separate loop without the compaction, vectorized.
    weights_of_squared(&dr[..k], &mut wr[..k], re);
    k as u32
}

/// Call `f(j, w(|x_j - x_i|))`, in order, for the candidates `j` of `near` within `re`
/// (up to a few ulps more; the others have `w = 0`). A block of candidates at a time: a
/// branch-free compaction of those within reach, then their weights in a loop of their
/// own, vectorized ([`weights_of_squared`]).
#[inline]
pub(crate) fn for_each_near<const D: usize>(
    near: &[u32],
    pos: &[Vector<D>],
    xi: &Vector<D>,
    re: f64,
    mut f: impl FnMut(usize, f64),
) {
    const BLOCK: usize = 32;
    let mut index = [0u32; BLOCK];
    let mut r2 = [0.0; BLOCK];
    let mut w = [0.0; BLOCK];
    for block in near.chunks(BLOCK) {
        let k = fill_row(block, pos, xi, re, &mut index, &mut w, &mut r2) as usize;
        for (&j, &w) in index[..k].iter().zip(&w[..k]) {
            f(j as usize, w);
        }
    }
}
