//! The corrected model's precomputation, end to end: dummy particles on and behind the
//! wall (Kanetsuki & Nakata, Sec. 3), then the `C_m` grid (Sec. 2.2).

use super::continuum::CornerValues;
use super::corrected::{CorrectionBand, CorrectionGrid, FlatCalibration};
use super::dummy::{place_dummies, place_dummies_staged, Arrangement, DummySettings};
use super::flat_wall::FlatWallTable;
use crate::geometry::{Aabb, ImplicitField, Vector};
use std::time::Instant;

/// What the precomputation needs besides the wall.
#[derive(Clone, Debug)]
pub struct PrecomputeSettings {
    pub arrangement: Arrangement,
    /// Background grid spacing [m].
    pub grid_spacing: f64,
    /// Band of direct `C_m` evaluation [m].
    pub band: CorrectionBand,
    pub dummy: DummySettings,
    /// Divide `C_m` by the arrangement's flat-wall ratio `B(d)` (see `corrected`).
    pub calibrate: bool,
    /// Width of the lateral average of `Z` along the wall [m].
    pub smoothing: f64,
    /// Where the nodes near a corner take `C_m` from (`crate::boundary::continuum`).
    pub corners: CornerValues,
}

/// A finished precomputation.
pub struct Precomputed<const D: usize> {
    pub grid: CorrectionGrid<D>,
    pub dummy_count: usize,
    /// Seconds spent placing dummies and filling the grid.
    pub dummy_seconds: f64,
    pub grid_seconds: f64,
    pub calibration: FlatCalibration,
    /// The dummies before relaxation (empty for arrangements without one) and as used
    /// (surface first), kept for logs that show them.
    pub dummies_raw: Vec<Vector<D>>,
    pub dummies: Vec<Vector<D>>,
    /// How many of `dummies` are on the wall (the rest are behind it).
    pub surface_count: usize,
}

/// Place dummies within `region` (the fluid domain's box) and compute `C_m` there.
///
/// Runs on a rayon worker, so the thousands of parallel loops of the relaxation's
/// iterations start there in place instead of each handing itself from the calling thread
/// to the pool and back (two thread wake-ups each, as in `Runner::run_steps`).
pub fn precompute<const D: usize, F, G>(
    wall: &F,
    distance: G,
    table: &FlatWallTable,
    region: &Aabb<D>,
    settings: &PrecomputeSettings,
) -> Precomputed<D>
where
    F: ImplicitField<D>,
    G: Fn(&Vector<D>) -> (f64, Vector<D>) + Sync,
{
    rayon::scope(|_| {
        let t0 = Instant::now();
        let reach = settings.dummy.thickness + table.re();
        let reach_region = region.inflated(reach);
        let (dummies_raw, all, surface_count): (Vec<Vector<D>>, Vec<Vector<D>>, usize) =
            match settings.arrangement {
                Arrangement::PoissonRelaxed => {
                    let st = place_dummies_staged(wall, &reach_region, &settings.dummy);
                    let raw = st.surface_raw.iter().chain(&st.volume_raw).copied();
                    let relaxed = st.surface_relaxed.iter().chain(&st.volume_relaxed).copied();
                    let n = st.surface_relaxed.len();
                    (raw.collect(), relaxed.collect(), n)
                }
                a => {
                    let d = place_dummies(wall, &reach_region, &settings.dummy, a);
                    (Vec::new(), d.all().copied().collect(), d.surface.len())
                }
            };
        let l = settings.dummy.spacing;
        let calibration = calibration::<D>(table, settings);
        let t1 = Instant::now();
        let grid = CorrectionGrid::build(
            wall,
            &distance,
            table,
            &all,
            &region.inflated(settings.grid_spacing),
            settings.grid_spacing,
            settings.band,
            &calibration,
            settings.smoothing,
            l,
            settings.corners,
        );
        Precomputed {
            grid,
            dummy_count: all.len(),
            dummy_seconds: (t1 - t0).as_secs_f64(),
            grid_seconds: t1.elapsed().as_secs_f64(),
            calibration,
            dummies_raw,
            dummies: all,
            surface_count,
        }
    })
}

/// The arrangement's flat-wall ratio `B(d)` that `C_m` is divided by (identity when
/// `calibrate` is off): dummies of the same arrangement behind a flat wall. Seeded, so
/// the same settings give the same bits (a restored run recomputes it).
pub fn calibration<const D: usize>(
    table: &FlatWallTable,
    settings: &PrecomputeSettings,
) -> FlatCalibration {
    if !settings.calibrate {
        return FlatCalibration::identity();
    }
    FlatCalibration::measure::<D, _>(
        table,
        settings.band,
        settings.smoothing,
        settings.dummy.spacing,
        settings.dummy.thickness,
        |w, r| {
            place_dummies(w, r, &settings.dummy, settings.arrangement)
                .all()
                .copied()
                .collect()
        },
    )
}
