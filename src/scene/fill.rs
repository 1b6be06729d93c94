//! Fluid fill: a square/cubic lattice of spacing `l` over each fluid region, clipped to the
//! wall (points with `f > 0` at least `wall_clearance l` from it).

use super::{Scene, SceneError};
use crate::geometry::{build_wall_at, Aabb, ImplicitField, Vector, Wall};
use crate::mps::{wall_terms::wall_distance, Settings};

/// Lattice points of the scene's fluid regions inside the wall.
pub fn fill_regions<const D: usize>(
    scene: &Scene,
    wall: &Wall<D>,
    settings: &Settings<D>,
) -> Result<Vec<Vector<D>>, SceneError> {
    let c = &scene.case;
    let l = settings.spacing;
    let clearance = c.fluid.wall_clearance * l;
    let mut offset = Vector::<D>::repeat(0.5 * l);
    if let Some(o) = &c.fluid.lattice_offset {
        for k in 0..D {
            offset[k] = o[k] * l;
        }
    }
    let mut points: Vec<Vector<D>> = Vec::new();
    for (r, spec) in c.fluid.regions.iter().enumerate() {
        let key = format!("fluid.regions.{r}");
        let region: Wall<D> = build_wall_at(spec, c.wall.params.clone(), &key)
            .map_err(|e| scene.error_at(&key, e.to_string()))?;
        let bounds = match (region.bounds(), scene.domain_bounds(wall)) {
            (Some(a), Some(b)) => intersect(&a, &b),
            (Some(a), None) => Some(a),
            (None, Some(b)) => Some(b),
            (None, None) => {
                return Err(scene.error_at(
                    &key,
                    "the fluid region is unbounded and the wall does not bound it",
                ))
            }
        };
        let Some(bounds) = bounds else {
            return Err(scene.error_at(&key, "the fluid region lies outside the wall"));
        };
        let mut lo = [0i64; D];
        let mut count = [0usize; D];
        for k in 0..D {
            lo[k] = ((bounds.min[k] - offset[k]) / l).floor() as i64;
            let hi = ((bounds.max[k] - offset[k]) / l).ceil() as i64;
            count[k] = (hi - lo[k] + 1).max(0) as usize;
        }
        let total: usize = count.iter().product();
        if total > 50_000_000 {
            return Err(scene.error_at(
                &key,
                format!("the region would hold {total} lattice points"),
            ));
        }
        let before = points.len();
        for idx in 0..total {
            let mut rest = idx;
            let mut x = Vector::<D>::zeros();
            for k in 0..D {
                x[k] = (lo[k] + (rest % count[k]) as i64) as f64 * l + offset[k];
                rest /= count[k];
            }
            if region.value(&x) <= 0.0 {
                continue;
            }
            let (s, _) = wall_distance(wall, &x, settings.distance, 1e-6 * l);
            if s >= clearance {
                points.push(x);
            }
        }
        if points.len() == before {
            return Err(scene.error_at(
                &key,
                "the fluid region holds no particle inside the wall (empty, or outside the wall)",
            ));
        }
    }
    // Overlapping regions: drop duplicates.
    points.sort_by(|a, b| a.iter().partial_cmp(b.iter()).unwrap());
    points.dedup_by(|a, b| (*a - *b).norm() < 1e-9 * l);
    Ok(points)
}

fn intersect<const D: usize>(a: &Aabb<D>, b: &Aabb<D>) -> Option<Aabb<D>> {
    let mut out = *a;
    for k in 0..D {
        out.min[k] = a.min[k].max(b.min[k]);
        out.max[k] = a.max[k].min(b.max[k]);
        if out.min[k] > out.max[k] {
            return None;
        }
    }
    Some(out)
}
