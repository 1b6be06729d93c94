//! Test/benchmark support: realistic MPS pressure-Poisson matrices on a lattice.
//!
//! Particles sit on a square (2D) or cubic (3D) lattice of spacing `l = 1`; neighbours
//! within `re = 3.1 l` interact with the MPS weight `w(r) = re / r - 1`.
//! `A_ii = sum_j w_ij + alpha`, `A_ij = -w_ij`, where `alpha = alpha_rel * mean_i(sum_j w_ij)`
//! is the compressibility term. Free-surface particles (the top two layers plus ~2 % random
//! "splash" particles) are Dirichlet (`p = 0`): their rows and columns are deleted while
//! their weights stay in the neighbours' diagonals, as in an MPS solver. Walls are not
//! modelled: particles near the other faces simply have truncated neighbourhoods.

use super::CsrMatrix;
use crate::rng::SplitMix64;

/// Interaction radius in lattice spacings.
pub const RE: f64 = 3.1;

/// A generated system.
#[derive(Clone, Debug)]
pub struct TestSystem {
    pub a: CsrMatrix,
    pub b: Vec<f64>,
    /// Lattice side length (particles per axis, before removal).
    pub side: usize,
    pub dim: usize,
}

fn offsets(dim: usize) -> Vec<([i64; 3], f64)> {
    let m = RE.floor() as i64;
    let mut out = Vec::new();
    let zr = if dim == 3 { -m..=m } else { 0..=0 };
    for dz in zr {
        for dy in -m..=m {
            for dx in -m..=m {
                let r2 = (dx * dx + dy * dy + dz * dz) as f64;
                if r2 == 0.0 {
                    continue;
                }
                let r = r2.sqrt();
                if r < RE {
                    out.push(([dx, dy, dz], RE / r - 1.0));
                }
            }
        }
    }
    out
}

/// Index map lattice -> unknown (`usize::MAX` for Dirichlet particles).
fn dirichlet_map(dim: usize, side: usize, seed: u64) -> (Vec<usize>, usize) {
    let nz = if dim == 3 { side } else { 1 };
    let total = side * side * nz;
    let mut rng = SplitMix64::new(seed);
    let mut map = vec![usize::MAX; total];
    let mut n = 0;
    for (cell, m) in map.iter_mut().enumerate() {
        // "up" is the last axis: y in 2D, z in 3D
        let up = if dim == 3 {
            cell / (side * side)
        } else {
            cell / side
        };
        let splash = rng.next_f64() < 0.02;
        if up + 2 < side && !splash {
            *m = n;
            n += 1;
        }
    }
    (map, n)
}

/// Smallest lattice side giving at least `target_n` unknowns.
pub fn side_for(dim: usize, target_n: usize, seed: u64) -> usize {
    let mut side = 3;
    while dirichlet_map(dim, side, seed).1 < target_n {
        side += 1;
    }
    side
}

/// MPS Laplacian on a `side^dim` lattice (see module docs).
pub fn mps_lattice(dim: usize, side: usize, alpha_rel: f64, seed: u64) -> TestSystem {
    assert!(dim == 2 || dim == 3);
    let offs = offsets(dim);
    let (map, n) = dirichlet_map(dim, side, seed);
    let nz = if dim == 3 { side } else { 1 };
    let s = side as i64;
    let coord = |cell: usize| -> [i64; 3] {
        [
            (cell % side) as i64,
            ((cell / side) % side) as i64,
            (cell / (side * side)) as i64,
        ]
    };
    let inside = |c: [i64; 3]| {
        c[0] >= 0 && c[0] < s && c[1] >= 0 && c[1] < s && c[2] >= 0 && c[2] < nz as i64
    };
    let lin = |c: [i64; 3]| (c[0] + s * (c[1] + s * c[2])) as usize;

    // pass 1: weight sums -> alpha
    let mut wsum = vec![0.0; n];
    for (cell, &i) in map.iter().enumerate() {
        if i == usize::MAX {
            continue;
        }
        let c = coord(cell);
        for (d, w) in &offs {
            let cj = [c[0] + d[0], c[1] + d[1], c[2] + d[2]];
            if inside(cj) {
                wsum[i] += w;
            }
        }
    }
    let alpha = alpha_rel * wsum.iter().sum::<f64>() / n.max(1) as f64;

    let mut a = CsrMatrix::with_capacity(n, n * (offs.len() + 1));
    let mut row = Vec::with_capacity(offs.len() + 1);
    let mut rng = SplitMix64::new(seed ^ 0x5eed);
    let mut b = Vec::with_capacity(n);
    let l = side as f64;
    for (cell, &i) in map.iter().enumerate() {
        if i == usize::MAX {
            continue;
        }
        let c = coord(cell);
        row.clear();
        row.push((i, wsum[i] + alpha));
        for (d, w) in &offs {
            let cj = [c[0] + d[0], c[1] + d[1], c[2] + d[2]];
            if inside(cj) {
                let j = map[lin(cj)];
                if j != usize::MAX {
                    row.push((j, -w));
                }
            }
        }
        // a neighbour-search order, not sorted: diagonal first
        a.push_row(row.iter().copied());
        let (x, y) = (c[0] as f64 / l, c[1] as f64 / l);
        b.push(
            (std::f64::consts::TAU * x).sin() * (std::f64::consts::PI * y).cos()
                + 0.3 * (rng.next_f64() - 0.5),
        );
    }
    TestSystem { a, b, side, dim }
}

/// System with about `target_n` unknowns.
pub fn mps_lattice_n(dim: usize, target_n: usize, alpha_rel: f64, seed: u64) -> TestSystem {
    mps_lattice(dim, side_for(dim, target_n, seed), alpha_rel, seed)
}
