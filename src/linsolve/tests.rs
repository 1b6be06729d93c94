use super::testgen::{mps_lattice, mps_lattice_n};
use super::*;

const ALL_PRE: [Preconditioner; 5] = [
    Preconditioner::Jacobi,
    Preconditioner::Ic0,
    Preconditioner::None,
    Preconditioner::Amg,
    Preconditioner::Deflated,
];

fn cg(pre: Preconditioner, tol: f64) -> SolverParams {
    SolverParams {
        method: Method::Cg,
        preconditioner: pre,
        tolerance: tol,
        ..Default::default()
    }
}

fn chol() -> SolverParams {
    SolverParams {
        method: Method::Cholesky,
        ..Default::default()
    }
}

/// Dense Gaussian elimination with partial pivoting (reference).
fn dense_solve(a: &CsrMatrix, b: &[f64]) -> Vec<f64> {
    let n = a.n;
    let mut m = a.to_dense();
    let mut x = b.to_vec();
    for k in 0..n {
        let piv = (k..n)
            .max_by(|&i, &j| m[i * n + k].abs().total_cmp(&m[j * n + k].abs()))
            .unwrap();
        if piv != k {
            for c in 0..n {
                m.swap(k * n + c, piv * n + c);
            }
            x.swap(k, piv);
        }
        for i in k + 1..n {
            let f = m[i * n + k] / m[k * n + k];
            for c in k..n {
                m[i * n + c] -= f * m[k * n + c];
            }
            x[i] -= f * x[k];
        }
    }
    for k in (0..n).rev() {
        let mut s = x[k];
        for c in k + 1..n {
            s -= m[k * n + c] * x[c];
        }
        x[k] = s / m[k * n + k];
    }
    x
}

fn rel_residual(a: &CsrMatrix, b: &[f64], x: &[f64]) -> f64 {
    let mut ax = vec![0.0; a.n];
    a.mul_vec(x, &mut ax);
    let num: f64 = ax.iter().zip(b).map(|(p, q)| (p - q) * (p - q)).sum();
    let den: f64 = b.iter().map(|v| v * v).sum();
    (num / den).sqrt()
}

fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(p, q)| (p - q).abs())
        .fold(0.0, f64::max)
}

fn max_abs(a: &[f64]) -> f64 {
    a.iter().map(|v| v.abs()).fold(0.0, f64::max)
}

#[test]
fn generator_is_symmetric_with_diagonal() {
    for (dim, side) in [(2, 12), (3, 6)] {
        let s = mps_lattice(dim, side, 1e-3, 7);
        let n = s.a.n;
        assert!(s.a.is_complete());
        let d = s.a.to_dense();
        for i in 0..n {
            assert!(d[i * n + i] > 0.0);
            for j in 0..n {
                assert_eq!(d[i * n + j], d[j * n + i]);
            }
        }
        assert_eq!(s.a.diagonal().len(), n);
    }
}

#[test]
fn small_system_matches_dense_solve() {
    let s = mps_lattice(2, 10, 0.1, 1);
    let exact = dense_solve(&s.a, &s.b);
    let scale = max_abs(&exact);
    let mut solver = PpeSolver::new();
    for pre in ALL_PRE {
        let mut x = vec![0.0; s.a.n];
        let info = solver.solve(&s.a, &s.b, &mut x, &cg(pre, 1e-12)).unwrap();
        assert!(info.converged && info.iterations > 0, "{pre:?}: {info:?}");
        assert!(max_diff(&x, &exact) <= 1e-9 * scale, "{pre:?}");
    }
    let mut x = vec![0.0; s.a.n];
    let info = solver.solve(&s.a, &s.b, &mut x, &chol()).unwrap();
    assert!(info.converged);
    assert!(max_diff(&x, &exact) <= 1e-11 * scale);
}

#[test]
fn cg_converges_with_each_preconditioner() {
    let tol = 1e-8;
    for dim in [2, 3] {
        let s = mps_lattice_n(dim, 2000, 1e-3, 3);
        let mut solver = PpeSolver::new();
        let mut iters = Vec::new();
        for pre in ALL_PRE {
            let mut x = vec![0.0; s.a.n];
            let info = solver.solve(&s.a, &s.b, &mut x, &cg(pre, tol)).unwrap();
            assert!(info.converged);
            assert!(info.iterations > 0);
            assert!(info.residual <= tol, "{pre:?}: {info:?}");
            let true_res = rel_residual(&s.a, &s.b, &x);
            assert!(true_res <= tol * 1.0001, "{pre:?}: {true_res}");
            assert!((true_res - info.residual).abs() <= 1e-3 * tol);
            iters.push(info.iterations);
        }
        // IC(0) needs fewer iterations than Jacobi, Jacobi no more than plain CG
        assert!(iters[1] < iters[0], "{dim}D iterations {iters:?}");
        assert!(iters[0] <= iters[2] + 2, "{dim}D iterations {iters:?}");
    }
}

#[test]
fn warm_start_from_solution_takes_at_most_one_iteration() {
    let s = mps_lattice_n(2, 1500, 1e-3, 4);
    let mut solver = PpeSolver::new();
    let mut x = vec![0.0; s.a.n];
    solver.solve(&s.a, &s.b, &mut x, &chol()).unwrap();
    for pre in ALL_PRE {
        let mut y = x.clone();
        let info = solver.solve(&s.a, &s.b, &mut y, &cg(pre, 1e-8)).unwrap();
        assert!(info.iterations <= 1, "{pre:?}: {info:?}");
        assert!(info.converged);
    }
}

#[test]
fn zero_rhs_gives_zero_solution() {
    let s = mps_lattice(2, 10, 1e-3, 5);
    let b = vec![0.0; s.a.n];
    let mut solver = PpeSolver::new();
    for params in [
        cg(Preconditioner::Jacobi, 1e-8),
        cg(Preconditioner::Ic0, 1e-8),
        cg(Preconditioner::None, 1e-8),
        cg(Preconditioner::Amg, 1e-8),
        cg(Preconditioner::Deflated, 1e-8),
        chol(),
    ] {
        let mut x = vec![1.5; s.a.n];
        let info = solver.solve(&s.a, &b, &mut x, &params).unwrap();
        assert_eq!(info.iterations, 0);
        assert_eq!(info.residual, 0.0);
        assert!(info.converged);
        assert!(x.iter().all(|&v| v == 0.0));
    }
}

#[test]
fn cholesky_matches_cg_and_caches_symbolic() {
    for dim in [2, 3] {
        let s = mps_lattice_n(dim, 3000, 1e-3, 6);
        let mut solver = PpeSolver::new();
        let mut xc = vec![0.0; s.a.n];
        let info = solver.solve(&s.a, &s.b, &mut xc, &chol()).unwrap();
        assert!(info.residual < 1e-12, "{info:?}");
        let mut xg = vec![0.0; s.a.n];
        solver
            .solve(&s.a, &s.b, &mut xg, &cg(Preconditioner::Ic0, 1e-11))
            .unwrap();
        assert!(max_diff(&xc, &xg) <= 1e-8 * max_abs(&xc));
        // same pattern, new values: symbolic analysis reused
        let mut a2 = s.a.clone();
        for v in &mut a2.val {
            *v *= 2.0;
        }
        let mut x2 = vec![0.0; s.a.n];
        solver.solve(&a2, &s.b, &mut x2, &chol()).unwrap();
        assert_eq!(solver.cholesky.symbolic_count, 1);
        assert!(
            max_diff(&x2.iter().map(|v| v * 2.0).collect::<Vec<_>>(), &xc) <= 1e-10 * max_abs(&xc)
        );
    }
}

#[test]
fn not_converged_keeps_iterate() {
    let s = mps_lattice_n(2, 3000, 1e-3, 8);
    let mut solver = PpeSolver::new();
    for pre in ALL_PRE {
        let mut x = vec![0.0; s.a.n];
        let params = SolverParams {
            max_iterations: 1,
            ..cg(pre, 1e-8)
        };
        match solver.solve(&s.a, &s.b, &mut x, &params) {
            Err(SolveError::NotConverged {
                iterations,
                residual,
            }) => {
                assert_eq!(iterations, 1);
                assert!(residual > 1e-8 && residual.is_finite(), "{residual}");
                assert!((rel_residual(&s.a, &s.b, &x) - residual).abs() < 1e-12);
                assert!(x.iter().any(|&v| v != 0.0));
            }
            other => panic!("{pre:?}: expected NotConverged, got {other:?}"),
        }
    }
}

#[test]
fn non_finite_input_rejected() {
    let s = mps_lattice(2, 10, 1e-3, 9);
    let mut solver = PpeSolver::new();
    let n = s.a.n;
    for params in [
        cg(Preconditioner::Jacobi, 1e-8),
        cg(Preconditioner::Ic0, 1e-8),
        chol(),
    ] {
        let mut b = s.b.clone();
        b[3] = f64::NAN;
        let mut x = vec![0.0; n];
        assert_eq!(
            solver.solve(&s.a, &b, &mut x, &params),
            Err(SolveError::NonFinite)
        );
        let mut a = s.a.clone();
        a.val[5] = f64::INFINITY;
        assert_eq!(
            solver.solve(&a, &s.b, &mut x, &params),
            Err(SolveError::NonFinite)
        );
        let mut x = vec![0.0; n];
        x[0] = f64::NAN;
        assert_eq!(
            solver.solve(&s.a, &s.b, &mut x, &params),
            Err(SolveError::NonFinite)
        );
    }
}

#[test]
fn bad_structure_rejected() {
    let mut a = CsrMatrix::new(2);
    a.push_row([(0, 2.0), (1, -1.0)].into_iter());
    let mut x = vec![0.0; 2];
    let mut solver = PpeSolver::new();
    let p = SolverParams::default();
    assert!(matches!(
        solver.solve(&a, &[1.0, 1.0], &mut x, &p),
        Err(SolveError::DimensionMismatch(_))
    ));
    a.push_row([(0, -1.0)].into_iter()); // no diagonal
    assert_eq!(
        solver.solve(&a, &[1.0, 1.0], &mut x, &p),
        Err(SolveError::BadDiagonal { row: 1 })
    );
    // indefinite matrix: CG detects non-positive curvature, Cholesky a bad pivot
    a.clear();
    a.push_row([(0, 1.0), (1, 2.0)].into_iter());
    a.push_row([(1, 1.0), (0, 2.0)].into_iter());
    for pre in ALL_PRE {
        let r = solver.solve(&a, &[1.0, -1.0], &mut [0.0; 2], &cg(pre, 1e-8));
        assert_eq!(r, Err(SolveError::NotPositiveDefinite), "{pre:?}");
    }
    assert_eq!(
        solver.solve(&a, &[1.0, -1.0], &mut [0.0; 2], &chol()),
        Err(SolveError::NotPositiveDefinite)
    );
}

#[test]
fn ic0_is_exact_without_fill() {
    // tridiagonal SPD: IC(0) = complete Cholesky, so PCG converges in one step
    let n = 50;
    let mut a = CsrMatrix::new(n);
    for i in 0..n {
        let mut row = vec![(i, 2.5)];
        if i > 0 {
            row.push((i - 1, -1.0));
        }
        if i + 1 < n {
            row.push((i + 1, -1.0));
        }
        row.reverse(); // unsorted
        a.push_row(row.into_iter());
    }
    let b: Vec<f64> = (0..n).map(|i| (i as f64).sin() + 1.0).collect();
    let mut x = vec![0.0; n];
    let info = PpeSolver::new()
        .solve(&a, &b, &mut x, &cg(Preconditioner::Ic0, 1e-12))
        .unwrap();
    assert_eq!(info.iterations, 1, "{info:?}");
}

#[test]
fn parallel_result_is_bitwise_identical() {
    let s = mps_lattice_n(2, 9000, 1e-3, 10);
    let mut solver = PpeSolver::new();
    for params in [
        cg(Preconditioner::Jacobi, 1e-9),
        cg(Preconditioner::Ic0, 1e-9),
        cg(Preconditioner::None, 1e-9),
        cg(Preconditioner::Amg, 1e-9),
        cg(Preconditioner::Deflated, 1e-9),
    ] {
        let mut xs = vec![0.0; s.a.n];
        let is = solver
            .solve(
                &s.a,
                &s.b,
                &mut xs,
                &SolverParams {
                    parallel_threshold: usize::MAX,
                    ..params
                },
            )
            .unwrap();
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(3)
            .build()
            .unwrap();
        let mut xp = vec![0.0; s.a.n];
        let ip = pool
            .install(|| {
                solver.solve(
                    &s.a,
                    &s.b,
                    &mut xp,
                    &SolverParams {
                        parallel_threshold: 0,
                        ..params
                    },
                )
            })
            .unwrap();
        assert_eq!(is, ip);
        assert!(xs.iter().zip(&xp).all(|(p, q)| p.to_bits() == q.to_bits()));
    }
}

#[test]
fn matrix_reuse_and_mul_vec() {
    let s = mps_lattice(2, 8, 1e-1, 11);
    let mut a = s.a.clone();
    let x: Vec<f64> = (0..a.n).map(|i| i as f64 * 0.1).collect();
    let mut y1 = vec![0.0; a.n];
    a.mul_vec(&x, &mut y1);
    let mut y2 = vec![0.0; a.n];
    a.mul_vec_par(&x, &mut y2, true);
    assert_eq!(y1, y2);
    let cap = a.col.capacity();
    let rows: Vec<Vec<(usize, f64)>> = (0..a.n)
        .map(|i| {
            (a.row_ptr[i]..a.row_ptr[i + 1])
                .map(|k| (a.col[k], a.val[k]))
                .collect()
        })
        .collect();
    a.clear();
    for r in rows.iter().rev().collect::<Vec<_>>().into_iter().rev() {
        a.push_row(r.iter().rev().copied());
    }
    assert_eq!(a.col.capacity(), cap);
    let mut y3 = vec![0.0; a.n];
    a.mul_vec(&x, &mut y3);
    assert!(max_diff(&y1, &y3) < 1e-12);
    assert_eq!(a.diagonal(), s.a.diagonal());
}

#[test]
fn faer_cg_reference_agrees() {
    let s = mps_lattice_n(2, 2000, 1e-3, 12);
    let mut x = vec![0.0; s.a.n];
    let (it_faer, _) = faer_cg(&s.a, &s.b, &mut x, 1e-10, 2000, faer::Par::Seq).unwrap();
    let mut y = vec![0.0; s.a.n];
    let info = PpeSolver::new()
        .solve(&s.a, &s.b, &mut y, &cg(Preconditioner::Jacobi, 1e-10))
        .unwrap();
    assert!(max_diff(&x, &y) <= 1e-7 * max_abs(&y));
    assert!(
        (it_faer as i64 - info.iterations as i64).abs() <= 3,
        "{it_faer} vs {info:?}"
    );
}

/// The SpMV kernels on 32-bit columns (the AVX2 kernel where available) and on `usize`
/// columns (portable) agree bit for bit, and so do the fused residual and `p . Ap`.
#[test]
fn spmv_kernels_bit_identical() {
    for (dim, n) in [(2, 3_000), (3, 2_000)] {
        let s = mps_lattice_n(dim, n, 1e-2, 11);
        let a = &s.a;
        let x: Vec<f64> = (0..a.n).map(|i| (i as f64 * 0.37).sin() + 0.1).collect();
        let (mut buf, mut inv) = (Vec::new(), Vec::new());
        let v32 = csr::check_rows(a, &mut inv, Some(&mut buf), false)
            .expect("a valid matrix")
            .expect("columns fit u32");
        let v64 = csr::CsrView::of(a);
        let (mut q32, mut q64) = (vec![0.0; a.n], vec![0.0; a.n]);
        for parallel in [false, true] {
            let d32 = spmv_dot(v32, &x, &mut q32, parallel);
            let d64 = spmv_dot(v64, &x, &mut q64, parallel);
            assert_eq!(d32.to_bits(), d64.to_bits());
            assert!(q32
                .iter()
                .zip(&q64)
                .all(|(u, v)| u.to_bits() == v.to_bits()));
            let r32 = residual(v32, &s.b, &x, &mut q32, parallel);
            let r64 = residual(v64, &s.b, &x, &mut q64, parallel);
            assert_eq!(r32.to_bits(), r64.to_bits());
            assert!(q32
                .iter()
                .zip(&q64)
                .all(|(u, v)| u.to_bits() == v.to_bits()));
        }
    }
}

#[test]
fn amg_matches_jacobi_solution() {
    for (dim, n) in [(2, 6000), (3, 5000)] {
        for alpha in [1e-4, 1e-2] {
            let s = mps_lattice_n(dim, n, alpha, 21);
            let mut solver = PpeSolver::new();
            let mut xj = vec![0.0; s.a.n];
            let ij = solver
                .solve(&s.a, &s.b, &mut xj, &cg(Preconditioner::Jacobi, 1e-11))
                .unwrap();
            let mut xa = vec![0.0; s.a.n];
            let ia = solver
                .solve(&s.a, &s.b, &mut xa, &cg(Preconditioner::Amg, 1e-11))
                .unwrap();
            assert!(
                solver.amg().levels() >= 3,
                "{:?}",
                solver.amg().level_sizes()
            );
            assert!(ia.residual <= 1e-11 && rel_residual(&s.a, &s.b, &xa) <= 1.0001e-11);
            let d = max_diff(&xj, &xa) / max_abs(&xj);
            assert!(d <= 1e-7, "{dim}D alpha {alpha}: {d:e} ({ij:?}, {ia:?})");
            assert!(
                3 * ia.iterations < ij.iterations,
                "{dim}D alpha {alpha}: {ia:?} vs {ij:?}"
            );
        }
    }
}

#[test]
fn amg_iterations_grow_little_with_size() {
    let mut its = Vec::new();
    for n in [2_500, 10_000, 40_000] {
        let s = mps_lattice_n(2, n, 1e-3, 22);
        let mut solver = PpeSolver::new();
        let mut it = [0; 2];
        for (k, pre) in [Preconditioner::Jacobi, Preconditioner::Amg]
            .into_iter()
            .enumerate()
        {
            let mut x = vec![0.0; s.a.n];
            it[k] = solver
                .solve(&s.a, &s.b, &mut x, &cg(pre, 1e-8))
                .unwrap()
                .iterations;
        }
        its.push((s.a.n, it, solver.amg().level_sizes()));
    }
    let (j_last, a_last) = (its[2].1[0], its[2].1[1]);
    let a_first = its[0].1[1];
    // a broken hierarchy behaves like (at best) a smoother: iterations ~ sqrt(condition)
    assert!(4 * a_last <= j_last, "{its:?}");
    // 16x the unknowns: Jacobi ~4x the iterations; AMG at most ~2x
    assert!(a_last <= 2 * a_first + 4, "{its:?}");
}

#[test]
fn amg_small_and_diagonal_systems() {
    let mut solver = PpeSolver::new();
    let params = cg(Preconditioner::Amg, 1e-12);
    // n = 1
    let mut a = CsrMatrix::new(1);
    a.push_row([(0, 4.0)].into_iter());
    let mut x = vec![0.0];
    let info = solver.solve(&a, &[2.0], &mut x, &params).unwrap();
    assert_eq!(info.iterations, 1);
    assert!((x[0] - 0.5).abs() < 1e-15);
    // n = 2
    let mut a = CsrMatrix::new(2);
    a.push_row([(0, 2.0), (1, -1.0)].into_iter());
    a.push_row([(1, 2.0), (0, -1.0)].into_iter());
    let mut x = vec![0.0; 2];
    let info = solver.solve(&a, &[1.0, 1.0], &mut x, &params).unwrap();
    assert_eq!(info.iterations, 1);
    assert!((x[0] - 1.0).abs() < 1e-14 && (x[1] - 1.0).abs() < 1e-14);
    // no off-diagonals, above the coarse size: Gauss-Seidel alone is exact
    for n in [150, 5000] {
        let mut a = CsrMatrix::new(n);
        for i in 0..n {
            a.push_row([(i, 1.0 + i as f64)].into_iter());
        }
        let b: Vec<f64> = (0..n).map(|i| (i as f64).cos()).collect();
        let mut x = vec![0.0; n];
        let info = solver.solve(&a, &b, &mut x, &params).unwrap();
        assert_eq!(info.iterations, 1, "n = {n}");
        for i in 0..n {
            assert!((x[i] * (1.0 + i as f64) - b[i]).abs() < 1e-13);
        }
    }
}

#[test]
fn amg_handles_a_singular_consistent_system() {
    // pure-Neumann 2D grid Laplacian (row sums zero), right-hand side orthogonal to the
    // constants: the coarse matrices are singular too, the dense factor fixes its pivot
    let side = 40;
    let n = side * side;
    let mut a = CsrMatrix::new(n);
    for i in 0..n {
        let (x, y) = (i % side, i / side);
        let mut row = Vec::new();
        for (ok, j) in [
            (x > 0, i.wrapping_sub(1)),
            (x + 1 < side, i + 1),
            (y > 0, i.wrapping_sub(side)),
            (y + 1 < side, i + side),
        ] {
            if ok {
                row.push((j, -1.0));
            }
        }
        row.push((i, row.len() as f64));
        a.push_row(row.into_iter());
    }
    let mut b: Vec<f64> = (0..n).map(|i| ((i * 7 % 13) as f64).sin()).collect();
    let mean = b.iter().sum::<f64>() / n as f64;
    b.iter_mut().for_each(|v| *v -= mean);
    let mut solver = PpeSolver::new();
    let mut x = vec![0.0; n];
    let ia = solver
        .solve(&a, &b, &mut x, &cg(Preconditioner::Amg, 1e-8))
        .unwrap();
    assert!(solver.amg().coarse_pivot_fixes() >= 1);
    assert!(rel_residual(&a, &b, &x) <= 1.0001e-8, "{ia:?}");
}

#[test]
fn amg_preconditioner_is_symmetric_positive_definite() {
    for dim in [2, 3] {
        let s = mps_lattice_n(dim, 3000, 1e-3, 23);
        let mut amg = Amg::new();
        assert!(amg.setup(&s.a));
        assert!(amg.levels() >= 3);
        let n = s.a.n;
        let u: Vec<f64> = (0..n).map(|i| (i as f64 * 0.7).sin()).collect();
        let v: Vec<f64> = (0..n).map(|i| (i as f64 * 1.3).cos() + 0.2).collect();
        let (mut bu, mut bv) = (vec![0.0; n], vec![0.0; n]);
        amg.apply(&u, &mut bu);
        amg.apply(&v, &mut bv);
        let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(p, q)| p * q).sum::<f64>();
        let (vbu, ubv) = (dot(&v, &bu), dot(&u, &bv));
        assert!(
            (vbu - ubv).abs() <= 1e-10 * (vbu.abs() + ubv.abs()),
            "{vbu} {ubv}"
        );
        assert!(dot(&u, &bu) > 0.0 && dot(&v, &bv) > 0.0);
    }
}

/// Tuning aid: `cargo test --release --no-default-features --lib amg_tuning -- --ignored --nocapture`.
#[test]
#[ignore]
fn amg_tuning() {
    use std::time::Instant;
    // AMG_VARIANTS="c1p2,c2p0g4,...": c = cycle, p = passes, g = agg_size, m = max_coarse,
    // t = theta * 100, s = sweeps
    let spec = std::env::var("AMG_VARIANTS").unwrap_or("c1p2,c2p2,c1p0g4,c2p0g4".into());
    let variants: Vec<(String, AmgParams)> = spec
        .split(',')
        .map(|tok| {
            let mut p = AmgParams::default();
            let mut chars = tok.chars().peekable();
            while let Some(k) = chars.next() {
                let mut num = String::new();
                while let Some(c) = chars.peek().filter(|c| c.is_ascii_digit()) {
                    num.push(*c);
                    chars.next();
                }
                let v: usize = num.parse().unwrap();
                match k {
                    'c' => p.cycle = v,
                    'p' => p.passes = v,
                    'g' => p.agg_size = v,
                    'm' => p.max_coarse = v,
                    't' => p.theta = v as f64 / 100.0,
                    's' => p.sweeps = v,
                    _ => panic!("bad variant {tok}"),
                }
            }
            (tok.to_string(), p)
        })
        .collect();
    let sizes: Vec<(usize, usize)> = std::env::var("AMG_SIZES")
        .unwrap_or("2:10000,2:40000,3:20000".into())
        .split(',')
        .map(|t| {
            let (d, n) = t.split_once(':').unwrap();
            (d.parse().unwrap(), n.parse().unwrap())
        })
        .collect();
    for (dim, n) in sizes {
        for alpha in [1e-4, 1e-2] {
            let s = mps_lattice_n(dim, n, alpha, 42);
            let mut solver = PpeSolver::new();
            let run = |solver: &mut PpeSolver, pre| {
                let mut x = vec![0.0; s.a.n];
                let it = solver
                    .solve(&s.a, &s.b, &mut x, &cg(pre, 1e-8))
                    .unwrap()
                    .iterations;
                let mut ts: Vec<f64> = (0..5)
                    .map(|_| {
                        let mut x = vec![0.0; s.a.n];
                        let t = Instant::now();
                        solver.solve(&s.a, &s.b, &mut x, &cg(pre, 1e-8)).unwrap();
                        t.elapsed().as_secs_f64() * 1e3
                    })
                    .collect();
                ts.sort_by(f64::total_cmp);
                (it, ts[2])
            };
            let (ij, tj) = run(&mut solver, Preconditioner::Jacobi);
            eprintln!(
                "{dim}D n={} alpha={alpha:e}: jacobi {ij} it {tj:.2} ms",
                s.a.n
            );
            for (name, p) in &variants {
                solver.amg_mut().params = *p;
                let (ia, ta) = run(&mut solver, Preconditioner::Amg);
                let mut amg = Amg::with_params(*p);
                let t = Instant::now();
                amg.setup(&s.a);
                let tsetup = t.elapsed().as_secs_f64() * 1e3;
                eprintln!(
                    "   {name}: {ia} it {ta:.2} ms (setup {tsetup:.2} ms, levels {:?}, op cx {:.2})",
                    amg.level_sizes(),
                    amg.operator_complexity()
                );
            }
        }
    }
}

#[test]
fn amg_reused_buffers_give_the_same_bits() {
    let s2 = mps_lattice_n(2, 4000, 1e-3, 31);
    let s3 = mps_lattice_n(3, 3000, 1e-2, 32);
    let p = cg(Preconditioner::Amg, 1e-10);
    let solve = |solver: &mut PpeSolver, s: &super::testgen::TestSystem| {
        let mut x = vec![0.0; s.a.n];
        solver.solve(&s.a, &s.b, &mut x, &p).unwrap();
        x.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
    };
    let fresh2 = solve(&mut PpeSolver::new(), &s2);
    let fresh3 = solve(&mut PpeSolver::new(), &s3);
    let mut solver = PpeSolver::new();
    for _ in 0..2 {
        assert_eq!(solve(&mut solver, &s2), fresh2);
        assert_eq!(solve(&mut solver, &s3), fresh3);
    }
}

/// The one-pass check of the PCG's input gives the same inverse diagonal and `u32`
/// columns on one thread as in blocks on rayon, and reports the first bad row whichever
/// block it lies in.
#[test]
fn check_rows_same_in_blocks_and_first_bad_row() {
    let s = mps_lattice_n(2, 3_000, 1e-2, 5);
    let a = &s.a;
    let (mut c_seq, mut c_par, mut d_seq, mut d_par) = (vec![], vec![], vec![], vec![]);
    csr::check_rows(a, &mut d_seq, Some(&mut c_seq), false).unwrap();
    csr::check_rows(a, &mut d_par, Some(&mut c_par), true).unwrap();
    assert_eq!(c_seq, c_par);
    assert!(c_seq.iter().zip(&a.col).all(|(&u, &c)| u as usize == c));
    assert!(d_seq
        .iter()
        .zip(&d_par)
        .all(|(u, v)| u.to_bits() == v.to_bits()));
    assert!((0..a.n).all(|i| d_seq[i] == 1.0 / a.diagonal_entry(i)));
    // two rows without a positive diagonal, in different blocks: the first is reported
    let mut bad = a.clone();
    for row in [2_900, 700] {
        let k = (bad.row_ptr[row]..bad.row_ptr[row + 1])
            .find(|&k| bad.col[k] == row)
            .unwrap();
        bad.val[k] = -1.0;
    }
    for parallel in [false, true] {
        let r = csr::check_rows(&bad, &mut d_par, Some(&mut c_par), parallel);
        assert_eq!(r.err(), Some(SolveError::BadDiagonal { row: 700 }));
    }
    // a column out of range comes before a bad diagonal; a NaN before it too
    let mut oob = bad.clone();
    oob.col[oob.row_ptr[1_500]] = oob.n;
    let mut nan = bad.clone();
    nan.val[nan.row_ptr[2_000]] = f64::NAN;
    for parallel in [false, true] {
        let r = csr::check_rows(&oob, &mut d_par, Some(&mut c_par), parallel);
        assert!(
            matches!(r, Err(SolveError::DimensionMismatch(_))),
            "{:?}",
            r.err()
        );
        let r = csr::check_rows(&nan, &mut d_par, None, parallel);
        assert_eq!(r.err(), Some(SolveError::NonFinite));
    }
}

#[test]
fn deflation_matches_jacobi_with_fewer_iterations() {
    // Deflation must converge to the same solution (the corrected start and the
    // A-orthogonal directions), and take out the smooth modes: a broken projection either
    // stalls or needs Jacobi's iterations.
    // (2D at 20,000 unknowns: two aggregation passes, to stay below `max_coarse`)
    for (dim, n) in [(2, 8000), (2, 20_000), (3, 8000)] {
        for alpha in [1e-4, 1e-2] {
            let s = mps_lattice_n(dim, n, alpha, 31);
            let mut solver = PpeSolver::new();
            let mut xj = vec![0.0; s.a.n];
            let ij = solver
                .solve(&s.a, &s.b, &mut xj, &cg(Preconditioner::Jacobi, 1e-11))
                .unwrap();
            let mut xd = vec![0.0; s.a.n];
            let id = solver
                .solve(&s.a, &s.b, &mut xd, &cg(Preconditioner::Deflated, 1e-11))
                .unwrap();
            let m = solver.deflation.aggregates();
            assert!(m > 0 && m < s.a.n / 4, "{dim}D: {m} aggregates");
            assert!(id.residual <= 1e-11 && rel_residual(&s.a, &s.b, &xd) <= 1.0001e-11);
            let d = max_diff(&xj, &xd) / max_abs(&xj);
            assert!(d <= 1e-7, "{dim}D alpha {alpha}: {d:e} ({ij:?}, {id:?})");
            assert!(
                3 * id.iterations < 2 * ij.iterations,
                "{dim}D alpha {alpha}: {id:?} vs {ij:?}"
            );
        }
    }
}

#[test]
fn deflation_left_out_is_plain_jacobi() {
    // Rows that are all strongly diagonally dominant form no aggregate: the solve is
    // Jacobi's, bit for bit.
    let n = 3000;
    let mut a = CsrMatrix::new(n);
    for i in 0..n {
        let mut row = vec![(i, 10.0 + (i % 7) as f64)];
        if i > 0 {
            row.push((i - 1, -0.5));
        }
        if i + 1 < n {
            row.push((i + 1, -0.5));
        }
        row.sort_by_key(|e| e.0);
        a.push_row(row.into_iter());
    }
    let b: Vec<f64> = (0..n).map(|i| (i as f64 * 0.1).sin()).collect();
    let mut solver = PpeSolver::new();
    let mut xj = vec![0.0; n];
    let ij = solver
        .solve(&a, &b, &mut xj, &cg(Preconditioner::Jacobi, 1e-10))
        .unwrap();
    let mut xd = vec![0.0; n];
    let id = solver
        .solve(&a, &b, &mut xd, &cg(Preconditioner::Deflated, 1e-10))
        .unwrap();
    assert_eq!(solver.deflation.aggregates(), 0);
    assert_eq!(ij, id);
    assert_eq!(xj, xd);
}

#[test]
fn auto_switches_to_deflation_and_probes() {
    // A lattice on which Jacobi needs more than SWITCH_AT iterations and deflation fewer.
    let s = mps_lattice_n(2, 20_000, 1e-4, 33);
    let params = cg(Preconditioner::Auto, 1e-8);
    let mut solver = PpeSolver::new();
    let mut its = Vec::new();
    for _ in 0..(PROBE_EVERY as usize + 3) {
        let mut x = vec![0.0; s.a.n];
        its.push(
            solver
                .solve(&s.a, &s.b, &mut x, &params)
                .unwrap()
                .iterations,
        );
        assert!(rel_residual(&s.a, &s.b, &x) <= 1.0001e-8);
    }
    let (jacobi, deflated) = (its[0], its[1]);
    assert!(jacobi > SWITCH_AT && deflated < jacobi / 2, "{its:?}");
    // deflated from the second solve on, a Jacobi probe after PROBE_EVERY of them
    let probe = 1 + PROBE_EVERY as usize;
    assert!(its[1..probe].iter().all(|&i| i == deflated), "{its:?}");
    assert_eq!(its[probe], jacobi, "{its:?}");
    assert_eq!(its[probe + 1], deflated, "{its:?}");
    // an easy system (diagonal rows dominate): Jacobi after the next Jacobi solve
    let mut easy = CsrMatrix::new(3);
    for i in 0..3 {
        easy.push_row([(i, 2.0)].into_iter());
    }
    let choice = AutoChoice {
        deflate: true,
        since_probe: PROBE_EVERY,
    };
    solver.set_auto_choice(choice);
    let mut x = vec![0.0; 3];
    solver.solve(&easy, &[1.0; 3], &mut x, &params).unwrap();
    assert_eq!(solver.auto_choice(), AutoChoice::default());
    assert_eq!(solver.auto_choice().pick(), Preconditioner::Jacobi);
}
