//! PPE linear solver benchmark: Jacobi-PCG vs IC(0)-PCG vs AMG-PCG vs faer CG vs faer
//! sparse Cholesky on MPS lattice Laplacians (see `imps::linsolve::testgen`).
//!
//! `cargo bench --bench linsolve` (single thread unless the id says `par`).
//! Filter e.g. `cargo bench --bench linsolve -- 2d_5k`.
//!
//! `LINSOLVE_AMG_TABLE=1 cargo bench --no-default-features --bench linsolve` prints only
//! the Jacobi / IC0 / AMG table (iterations, median wall time per solve over interleaved
//! repetitions, cold and warm start) for 2D and 3D systems of several sizes and
//! `alpha_rel` in {1e-4, 1e-2}; `LINSOLVE_AMG_SIZES="2:2500,3:5000"` overrides the sizes.

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{BenchmarkId, Criterion};
use imps::linsolve::testgen::{mps_lattice_n, TestSystem};
use imps::linsolve::{faer_cg, Amg, Ic0, Method, PpeSolver, Preconditioner, SolverParams};

fn params(method: Method, pre: Preconditioner, parallel: bool) -> SolverParams {
    SolverParams {
        method,
        preconditioner: pre,
        tolerance: 1e-8,
        max_iterations: 5000,
        parallel_threshold: if parallel { 20_000 } else { usize::MAX },
    }
}

struct Case {
    name: String,
    sys: TestSystem,
    /// warm start: solution for a right-hand side perturbed by ~1 %
    warm: Vec<f64>,
}

fn cases() -> Vec<Case> {
    let mut out = Vec::new();
    for (dim, n, label) in [
        (2, 5_000, "2d_5k"),
        (2, 50_000, "2d_50k"),
        (3, 20_000, "3d_20k"),
    ] {
        for alpha in [1e-3, 1e-1] {
            let sys = mps_lattice_n(dim, n, alpha, 42);
            let mut bp = sys.b.clone();
            for (i, v) in bp.iter_mut().enumerate() {
                *v *= 1.0 + 0.01 * ((i as f64) * 0.37).sin();
            }
            let mut warm = vec![0.0; sys.a.n];
            PpeSolver::new()
                .solve(
                    &sys.a,
                    &bp,
                    &mut warm,
                    &params(Method::Cg, Preconditioner::Ic0, false),
                )
                .unwrap();
            out.push(Case {
                name: format!("{label}_a{alpha:e}"),
                sys,
                warm,
            });
        }
    }
    out
}

/// Minimum wall time over a few repetitions (robust on a loaded machine).
fn time_it<F: FnMut()>(mut f: F) -> Duration {
    f();
    (0..7)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed()
        })
        .min()
        .unwrap()
}

/// Prints iteration counts and quick single-thread timings (criterion numbers follow).
fn summary(cases: &[Case]) {
    eprintln!(
        "{:<16} {:>7} {:>8} | {:>22} | {:>22} | {:>22} | {:>22} | {:>10} | {:>10} | {:>10}",
        "case",
        "N",
        "nnz/row",
        "Jacobi it / ms",
        "IC0 it / ms",
        "AMG it / ms",
        "faerCG(Jac) it / ms",
        "IC0 fact",
        "Cholesky",
        "warm J/IC0"
    );
    for c in cases {
        let (a, b) = (&c.sys.a, &c.sys.b);
        let n = a.n;
        let mut s = PpeSolver::new();
        let mut run = |pre| {
            let mut x = vec![0.0; n];
            let it = s
                .solve(a, b, &mut x, &params(Method::Cg, pre, false))
                .unwrap()
                .iterations;
            let t = time_it(|| {
                let mut x = vec![0.0; n];
                s.solve(a, b, &mut x, &params(Method::Cg, pre, false))
                    .unwrap();
            });
            (it, t)
        };
        let (ij, tj) = run(Preconditioner::Jacobi);
        let (ii, ti) = run(Preconditioner::Ic0);
        let (ia, ta) = run(Preconditioner::Amg);
        let mut x = vec![0.0; n];
        let (ifa, _) = faer_cg(a, b, &mut x, 1e-8, 5000, faer::Par::Seq).unwrap();
        let tf = time_it(|| {
            let mut x = vec![0.0; n];
            faer_cg(a, b, &mut x, 1e-8, 5000, faer::Par::Seq).unwrap();
        });
        let mut ic = Ic0::new();
        let tfact = time_it(|| {
            ic.factor(a);
        });
        let (mut y, mut z) = (vec![0.0; n], vec![0.0; n]);
        let tspmv = time_it(|| a.mul_vec(b, &mut y));
        let tapply = time_it(|| ic.apply(b, &mut z));
        eprintln!(
            "  {}: spmv {:.3} ms, ic0 apply {:.3} ms, ic0 factor {:.3} ms",
            c.name,
            tspmv.as_secs_f64() * 1e3,
            tapply.as_secs_f64() * 1e3,
            tfact.as_secs_f64() * 1e3
        );
        let tc = time_it(|| {
            let mut x = vec![0.0; n];
            PpeSolver::new()
                .solve(
                    a,
                    b,
                    &mut x,
                    &params(Method::Cholesky, Preconditioner::None, false),
                )
                .unwrap();
        });
        let mut warm_it = |pre| {
            let mut x = c.warm.clone();
            let it = s
                .solve(a, b, &mut x, &params(Method::Cg, pre, false))
                .unwrap()
                .iterations;
            let t = time_it(|| {
                x.copy_from_slice(&c.warm);
                s.solve(a, b, &mut x, &params(Method::Cg, pre, false))
                    .unwrap();
            });
            format!("{it} it {:.3} ms", t.as_secs_f64() * 1e3)
        };
        let (wj, wi, wa) = (
            warm_it(Preconditioner::Jacobi),
            warm_it(Preconditioner::Ic0),
            warm_it(Preconditioner::Amg),
        );
        let ms = |d: Duration| d.as_secs_f64() * 1e3;
        eprintln!(
            "{:<16} {:>7} {:>8.1} | {:>8} {:>13.3} | {:>8} {:>13.3} | {:>8} {:>13.3} | {:>8} {:>13.3} | {:>10.3} | {:>10.3} | {} / {} / {}",
            c.name, n, a.nnz() as f64 / n as f64, ij, ms(tj), ii, ms(ti), ia, ms(ta), ifa, ms(tf),
            ms(tfact), ms(tc), wj, wi, wa
        );
    }
}

fn bench(c: &mut Criterion, cases: &[Case]) {
    for case in cases {
        let (a, b) = (&case.sys.a, &case.sys.b);
        let n = a.n;
        let mut g = c.benchmark_group(&case.name);
        let mut s = PpeSolver::new();
        let mut x = vec![0.0; n];
        for (id, pre, par) in [
            ("jacobi", Preconditioner::Jacobi, false),
            ("ic0", Preconditioner::Ic0, false),
            ("amg", Preconditioner::Amg, false),
            ("jacobi_par", Preconditioner::Jacobi, true),
            ("ic0_par", Preconditioner::Ic0, true),
        ] {
            if par && n <= 20_000 {
                continue;
            }
            let p = params(Method::Cg, pre, par);
            g.bench_function(BenchmarkId::new("cold", id), |bch| {
                bch.iter(|| {
                    x.fill(0.0);
                    black_box(s.solve(a, b, &mut x, &p).unwrap())
                })
            });
            if !par {
                g.bench_function(BenchmarkId::new("warm", id), |bch| {
                    bch.iter(|| {
                        x.copy_from_slice(&case.warm);
                        black_box(s.solve(a, b, &mut x, &p).unwrap())
                    })
                });
            }
        }
        g.bench_function(BenchmarkId::new("cold", "faer_cg_jacobi"), |bch| {
            bch.iter(|| {
                x.fill(0.0);
                black_box(faer_cg(a, b, &mut x, 1e-8, 5000, faer::Par::Seq).unwrap())
            })
        });
        // fresh solver each time: symbolic analysis included (the pattern changes every step)
        let p = params(Method::Cholesky, Preconditioner::None, false);
        g.bench_function(BenchmarkId::new("direct", "cholesky"), |bch| {
            bch.iter(|| black_box(PpeSolver::new().solve(a, b, &mut x, &p).unwrap()))
        });
        g.finish();
    }
}

/// Jacobi / IC0 / AMG: iterations and median time per solve (cold and warm start), one
/// thread, the three preconditioners interleaved in each repetition.
fn amg_table() {
    let sizes: Vec<(usize, usize)> = std::env::var("LINSOLVE_AMG_SIZES")
        .unwrap_or_else(|_| "2:2500,2:10000,2:40000,2:160000,3:5000,3:20000,3:80000".into())
        .split(',')
        .map(|t| {
            let (d, n) = t.split_once(':').expect("dim:n");
            (d.parse().unwrap(), n.parse().unwrap())
        })
        .collect();
    let reps: usize = std::env::var("LINSOLVE_AMG_REPS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(9);
    let pres = [
        Preconditioner::Jacobi,
        Preconditioner::Ic0,
        Preconditioner::Amg,
    ];
    println!(
        "| dim | N | nnz/row | alpha_rel | start | Jacobi it / ms | IC0 it / ms | AMG it / ms (setup ms) | Jacobi / AMG time |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for &(dim, target) in &sizes {
        for alpha in [1e-4, 1e-2] {
            let sys = mps_lattice_n(dim, target, alpha, 42);
            let (a, b) = (&sys.a, &sys.b);
            let n = a.n;
            let mut bp = b.clone();
            for (i, v) in bp.iter_mut().enumerate() {
                *v *= 1.0 + 0.01 * ((i as f64) * 0.37).sin();
            }
            let mut warm = vec![0.0; n];
            PpeSolver::new()
                .solve(
                    a,
                    &bp,
                    &mut warm,
                    &params(Method::Cg, Preconditioner::Amg, false),
                )
                .unwrap();
            let mut amg = Amg::new();
            let mut setup_ms = Vec::new();
            for start in ["cold", "warm"] {
                let mut s = PpeSolver::new();
                let mut its = [0usize; 3];
                let mut times: [Vec<f64>; 3] = Default::default();
                for rep in 0..=reps {
                    for (k, &pre) in pres.iter().enumerate() {
                        let mut x = if start == "cold" {
                            vec![0.0; n]
                        } else {
                            warm.clone()
                        };
                        let t = Instant::now();
                        let info = s
                            .solve(a, b, &mut x, &params(Method::Cg, pre, false))
                            .unwrap();
                        let dt = t.elapsed().as_secs_f64() * 1e3;
                        its[k] = info.iterations;
                        if rep > 0 {
                            times[k].push(dt);
                        }
                    }
                    if start == "cold" && rep > 0 {
                        let t = Instant::now();
                        amg.setup(a);
                        setup_ms.push(t.elapsed().as_secs_f64() * 1e3);
                    }
                }
                let med = |v: &mut Vec<f64>| {
                    v.sort_by(f64::total_cmp);
                    v[v.len() / 2]
                };
                let m: Vec<f64> = times.iter_mut().map(med).collect();
                let tsetup = med(&mut setup_ms.clone());
                println!(
                    "| {dim}D | {n} | {:.1} | {alpha:e} | {start} | {} / {:.2} | {} / {:.2} | {} / {:.2} ({tsetup:.2}) | {:.2} |",
                    a.nnz() as f64 / n as f64,
                    its[0],
                    m[0],
                    its[1],
                    m[1],
                    its[2],
                    m[2],
                    m[0] / m[2]
                );
            }
        }
    }
}

fn main() {
    if std::env::var_os("LINSOLVE_AMG_TABLE").is_some() {
        amg_table();
        return;
    }
    let cases = cases();
    if std::env::var_os("LINSOLVE_SUMMARY_ONLY").is_some() {
        summary(&cases);
        return;
    }
    summary(&cases);
    let mut c = Criterion::default()
        .sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2))
        .configure_from_args();
    bench(&mut c, &cases);
    c.final_summary();
}
