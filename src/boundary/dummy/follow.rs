//! Dummies that follow a changed wall: the warm start of a refresh of `C_m` after a wall
//! change (`src/wall_driver/refresh.rs`).
//!
//! Placing and relaxing dummies from scratch (Poisson-disk sampling, then thousands of
//! relaxation iterations, Kanetsuki & Nakata Sec. 3) costs seconds; the dummies of the wall
//! before the change are already relaxed. So each old dummy is moved to the changed wall,
//! a surface dummy projected onto it and a volume dummy to the same depth behind it; the
//! count is brought to the changed wall's target (the arrangement's density, as a fresh
//! placement matches it): extra dummies are removed by sample elimination, and where the
//! wall grew fresh Poisson samples are added, those elimination keeps against the moved
//! dummies (the farthest from every dummy); then a short relaxation evens the arrangement
//! out, with momentum (`relaxation.rs`): 300 iterations on the wall and 100 behind it at
//! `beta = 0.8` leave the grid about as close to a fresh precomputation as 1000 of each
//! without it (`docs/method.md`, "Dummies that follow the wall").

use super::elimination::{eliminate, packing_distance};
use super::grid::PointGrid;
use super::poisson_disk::in_band;
use super::relaxation::{relax_surface, relax_volume, RelaxParams};
use super::{surface_raw, targets, volume_raw, DummyParticles, DummySettings};
use crate::geometry::{Aabb, ImplicitField, Vector};
use rayon::prelude::*;

const PROJECT_TOL: f64 = 1e-9;
const PROJECT_ITER: usize = 40;
/// Fresh samples within this fraction of the packing distance of a dummy are no
/// candidates for a top-up.
const HOLE: f64 = 0.5;

/// The dummies of `old` (placed for `old_wall`) inside `region`, moved to `wall` and
/// relaxed `iterations.0` times on the surface and `iterations.1` times in the volume,
/// with momentum `momentum` ([`super::relaxation::RelaxParams::momentum`]).
pub fn follow_dummies<const D: usize, F: ImplicitField<D>, G: ImplicitField<D>>(
    old_wall: &G,
    wall: &F,
    old: &DummyParticles<D>,
    region: &Aabb<D>,
    settings: &DummySettings,
    (surface_iterations, volume_iterations): (usize, usize),
    momentum: f64,
) -> DummyParticles<D> {
    let l = settings.spacing;
    let tol = PROJECT_TOL * l;
    let surface: Vec<Vector<D>> = old
        .surface
        .par_iter()
        .filter(|x| region.contains(x))
        .filter_map(|x| wall.project(x, tol, PROJECT_ITER))
        .filter(|q| region.contains(q))
        .collect();
    let volume: Vec<Vector<D>> = old
        .volume
        .par_iter()
        .filter(|x| region.contains(x))
        .filter_map(|x| {
            let depth = signed_distance(old_wall, x);
            let mut y = *x;
            for _ in 0..3 {
                let (s, n) = signed_distance_normal(wall, &y);
                if !s.is_finite() {
                    return None;
                }
                y += n * (depth - s);
            }
            in_band(wall, region, settings.thickness, &y).then_some(y)
        })
        .collect();
    let (ns, nv) = targets(wall, region, settings);
    let m = settings.match_density;
    let surface = counted(
        surface,
        &[],
        m.then_some(ns),
        packing_distance(l, D - 1),
        || surface_raw(wall, region, settings, None),
    );
    let relax = |iterations| RelaxParams {
        momentum,
        ..settings.relax(iterations)
    };
    let surface = relax_surface(wall, region, &surface, l, &relax(surface_iterations));
    let volume = counted(
        volume,
        &surface,
        m.then_some(nv),
        packing_distance(l, D),
        || volume_raw(wall, region, settings, &surface, None),
    );
    let volume = relax_volume(
        wall,
        region,
        &surface,
        &volume,
        l,
        settings.thickness,
        &relax(volume_iterations),
    );
    DummyParticles { surface, volume }
}

/// `moved` brought to `target` samples: thinned by elimination (support `d`, the packing
/// distance), or topped up with the samples of `fresh()` that elimination keeps against
/// the moved ones (and `fixed`): those farthest from every dummy.
fn counted<const D: usize>(
    moved: Vec<Vector<D>>,
    fixed: &[Vector<D>],
    target: Option<usize>,
    d: f64,
    fresh: impl FnOnce() -> Vec<Vector<D>>,
) -> Vec<Vector<D>> {
    let Some(target) = target else {
        return moved;
    };
    if moved.len() >= target {
        return eliminate(&moved, fixed, target, d);
    }
    let taken: Vec<Vector<D>> = moved.iter().chain(fixed).copied().collect();
    // Where the wall grew, the moved dummies are stretched apart (or leave holes): the
    // fresh samples elimination keeps are those farthest from every dummy. (Samples closer
    // than half the packing distance to one can never be kept: dropped at once.)
    let r = HOLE * d;
    let grid = PointGrid::from_points(r, &taken);
    let holes: Vec<Vector<D>> = fresh()
        .into_iter()
        .filter(|x| !grid.any_within(&taken, x, r))
        .collect();
    let kept = eliminate(&holes, &taken, target - moved.len(), d);
    moved.into_iter().chain(kept).collect()
}

/// The signed distance to `wall` (negative behind it).
fn signed_distance<const D: usize, F: ImplicitField<D>>(wall: &F, x: &Vector<D>) -> f64 {
    signed_distance_normal(wall, x).0
}

/// The signed first-order distance `f / |grad f|` and the unit normal pointing in front of
/// the wall (infinite, signed as `f`, where the gradient vanishes), from one evaluation.
fn signed_distance_normal<const D: usize, F: ImplicitField<D>>(
    wall: &F,
    x: &Vector<D>,
) -> (f64, Vector<D>) {
    let (f, g) = wall.eval(x);
    let norm = g.norm();
    if norm > 0.0 && norm.is_finite() {
        (f / norm, g / norm)
    } else {
        (f64::INFINITY.copysign(f), Vector::<D>::zeros())
    }
}
