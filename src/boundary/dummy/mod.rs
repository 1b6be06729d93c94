//! Dummy-particle placement for the corrected wall model (precomputation only).
//!
//! Kanetsuki & Nakata's improved wall boundary condition precomputes the wall's number
//! density on a grid from dummy particles placed *on* the wall `f = 0` and *behind* it
//! (`f < 0`, first-order distance `d = |f| / |grad f| <= T`, the caller passes
//! `T = 1.5 r_e`). This module places those dummies in one of three [`Arrangement`]s:
//!
//! * [`Arrangement::PoissonRelaxed`] (default): Poisson disk sampling of the surface and of
//!   the band ([`poisson_disk`], Bridson 2007), thinned to the sample count of a lattice of
//!   spacing `l` ([`elimination`], Yuksel 2015), then relaxed by repulsion with the surface
//!   re-projected and the band enforced ([`relaxation`], Schechter & Bridson 2012).
//! * [`Arrangement::PoissonRaw`]: the same without relaxation.
//! * [`Arrangement::UniformGrid`]: lattice nodes behind the wall ([`uniform_grid`], Zhang et
//!   al. 2016), for comparison.
//!
//! # Matching the number density of a lattice of spacing `l`
//!
//! The wall number density of the precomputation must be that of the fluid's lattice, so
//! the dummies must have `1 / l^(D-1)` samples per unit wall area and `1 / l^D` per unit
//! volume behind it. A Poisson disk set of radius `r` is sparser than a lattice of spacing
//! `r` (and its density depends on the dimension and on the random fill), so radius tuning
//! alone cannot hit the density. Instead:
//!
//! 1. the wall area `A` inside the region and the band volume
//!    `V = |{ l/2 <= d <= T, f < 0 }|` are integrated on a fine grid (`measure`);
//! 2. the targets are `N_s = round(A / l^(D-1))` and `N_v = round(V / l^D)`;
//! 3. Poisson disk sets are drawn at a *smaller* radius (`0.5 l` on the surface,
//!    `0.7 l` in the volume by default; shrunk and redrawn if they come out with fewer than
//!    `1.2 N` samples) and thinned by sample elimination to exactly `N_s` and `N_v`;
//! 4. relaxation keeps the counts, so it only evens out the spacing.
//!
//! The inner edge `l/2` of the volume measure (`DummySettings::volume_offset`) accounts for
//! the surface layer: on a lattice the wall-layer particle stands for the slab `|d| < l/2`
//! and the first layer behind for `l/2 < d < 3l/2`. For a flat wall the count per unit area is
//! `(1 + (T - l/2)/l) / l^(D-1)`, i.e. `5.15 / l^(D-1)` for `T = 4.65 l`, while a lattice with a
//! node layer on the wall has `floor(T/l) + 1 = 5` layers: the lattice's count is a step
//! function of `T` whose continuum equivalent ends at `4.5 l`; the density near the wall,
//! the part the fluid particles see, is the same (see the flat-wall tests).

pub mod elimination;
mod follow;
mod grid;
mod measure;
pub mod poisson_disk;
pub mod relaxation;
pub mod uniform_grid;
mod verlet;

use rayon::prelude::*;

use crate::geometry::{Aabb, ImplicitField, Vector};
use crate::rng::SplitMix64;
use grid::PointGrid;
use relaxation::RelaxParams;

pub use follow::follow_dummies;

/// Parameters of the placement. [`DummySettings::new`] gives the defaults.
#[derive(Clone, Debug, PartialEq)]
pub struct DummySettings {
    /// Target spacing `l` (the fluid particle spacing).
    pub spacing: f64,
    /// Band thickness `T` behind the wall (the solver passes `1.5 r_e`).
    pub thickness: f64,
    /// Relaxation iterations on the surface (default 100).
    pub surface_iterations: usize,
    /// Relaxation iterations in the volume (default 100).
    pub volume_iterations: usize,
    /// Seed of the sampling RNG; the result is a pure function of the inputs and this seed.
    pub seed: u64,
    /// Bridson's candidate count `k` (default 30).
    pub candidates: usize,
    /// Surface Poisson disk radius in units of `l` (default 0.5).
    pub surface_radius: f64,
    /// Volume Poisson disk radius in units of `l` (default 0.7).
    pub volume_radius: f64,
    /// Thin the Poisson sets to the lattice counts (default true). When false the raw
    /// Poisson disk sets at the radii above are used and the density is not controlled.
    pub match_density: bool,
    /// Inner edge of the volume measure, in units of `l` (default 0.5, see module docs).
    pub volume_offset: f64,
    /// Relaxation strength `s` (default 0.5), see [`relaxation`].
    pub relax_strength: f64,
    /// Relaxation step cap in units of `l` (default 0.2).
    pub relax_cap: f64,
    /// Relaxation kernel support in units of `l` (default 1.5).
    pub relax_support: f64,
    /// Origin of the lattice for [`Arrangement::UniformGrid`] (first `D` entries used).
    pub lattice_origin: [f64; 3],
}

impl DummySettings {
    pub fn new(spacing: f64, thickness: f64) -> Self {
        assert!(
            spacing > 0.0 && spacing.is_finite(),
            "spacing must be positive"
        );
        assert!(
            thickness >= 0.0 && thickness.is_finite(),
            "thickness must be >= 0"
        );
        Self {
            spacing,
            thickness,
            surface_iterations: 100,
            volume_iterations: 100,
            seed: 0x5EED_D011,
            candidates: 30,
            surface_radius: 0.5,
            volume_radius: 0.7,
            match_density: true,
            volume_offset: 0.5,
            relax_strength: 0.5,
            relax_cap: 0.2,
            relax_support: 1.5,
            lattice_origin: [0.0; 3],
        }
    }

    fn relax(&self, iterations: usize) -> RelaxParams {
        RelaxParams {
            iterations,
            strength: self.relax_strength,
            cap: self.relax_cap,
            support: self.relax_support,
            momentum: 0.0,
        }
    }
}

/// Which dummy arrangement to build.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Arrangement {
    /// Poisson disk sampling, density-matched, relaxed (the default).
    #[default]
    PoissonRelaxed,
    /// Poisson disk sampling, density-matched, not relaxed.
    PoissonRaw,
    /// Lattice nodes of spacing `l` behind the wall.
    UniformGrid,
}

/// The dummies: samples on the wall and samples behind it.
///
/// For [`Arrangement::UniformGrid`] there are no nodes exactly on a general wall; the
/// lattice nodes closer than `l/2` to it (the wall layer) are reported as `surface`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DummyParticles<const D: usize> {
    pub surface: Vec<Vector<D>>,
    pub volume: Vec<Vector<D>>,
}

impl<const D: usize> DummyParticles<D> {
    /// All dummies, surface first.
    pub fn all(&self) -> impl Iterator<Item = &Vector<D>> + '_ {
        self.surface.iter().chain(self.volume.iter())
    }

    pub fn len(&self) -> usize {
        self.surface.len() + self.volume.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// The stages of the Poisson arrangement, for before/after figures. The raw volume is
/// sampled against the *relaxed* surface (the one the volume relaxation holds fixed).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DummyStages<const D: usize> {
    pub surface_raw: Vec<Vector<D>>,
    pub surface_relaxed: Vec<Vector<D>>,
    pub volume_raw: Vec<Vector<D>>,
    pub volume_relaxed: Vec<Vector<D>>,
}

/// Decorrelates the volume stream from the surface stream of the same seed.
const VOLUME_STREAM: u64 = 0xA5A5_5A5A_C3C3_3C3C;
/// Poisson sets with fewer than this many times the target count are redrawn smaller.
const MIN_OVERSAMPLING: f64 = 1.2;

fn targets<const D: usize, F: ImplicitField<D>>(
    wall: &F,
    region: &Aabb<D>,
    s: &DummySettings,
) -> (usize, usize) {
    let l = s.spacing;
    let m = measure::estimate(wall, region, l, s.volume_offset * l, s.thickness);
    let ns = (m.area / l.powi(D as i32 - 1)).round() as usize;
    let nv = (m.band_volume / l.powi(D as i32)).round() as usize;
    (ns, nv)
}

/// Draws a Poisson set with `draw(radius)`, shrinking the radius until it holds at least
/// `MIN_OVERSAMPLING * target` samples (at most 4 draws), then thins it to `target`.
fn matched(
    target: Option<usize>,
    radius: f64,
    manifold_dim: usize,
    mut draw: impl FnMut(f64) -> usize,
) -> (f64, usize) {
    let mut r = radius;
    let mut count = draw(r);
    if let Some(t) = target {
        let want = (MIN_OVERSAMPLING * t as f64).ceil() as usize;
        let mut attempt = 1;
        while count < want && attempt < 4 {
            let ratio =
                poisson_disk::root(count.max(1) as f64 / (1.5 * t as f64), manifold_dim as i32);
            r *= ratio.clamp(0.5, 0.95);
            count = draw(r);
            attempt += 1;
        }
    }
    (r, count)
}

fn surface_raw<const D: usize, F: ImplicitField<D>>(
    wall: &F,
    region: &Aabb<D>,
    s: &DummySettings,
    target: Option<usize>,
) -> Vec<Vector<D>> {
    let l = s.spacing;
    let mut rng = SplitMix64::new(s.seed);
    let mut pts = Vec::new();
    matched(target, s.surface_radius * l, D - 1, |r| {
        pts = poisson_disk::sample_surface(wall, region, r, s.candidates, 2.0 * r, &mut rng);
        pts.len()
    });
    match target {
        Some(t) => elimination::eliminate(&pts, &[], t, elimination::packing_distance(l, D - 1)),
        None => pts,
    }
}

fn volume_raw<const D: usize, F: ImplicitField<D>>(
    wall: &F,
    region: &Aabb<D>,
    s: &DummySettings,
    surface: &[Vector<D>],
    target: Option<usize>,
) -> Vec<Vector<D>> {
    let l = s.spacing;
    let mut rng = SplitMix64::new(s.seed ^ VOLUME_STREAM);
    let mut pts = Vec::new();
    matched(target, s.volume_radius * l, D, |r| {
        pts = poisson_disk::sample_volume(
            wall,
            region,
            r,
            s.thickness,
            surface,
            s.candidates,
            2.0 * r,
            &mut rng,
        );
        pts.len()
    });
    match target {
        Some(t) => elimination::eliminate(&pts, surface, t, elimination::packing_distance(l, D)),
        None => pts,
    }
}

fn checked<const D: usize>(settings: &DummySettings) {
    assert!((2..=3).contains(&D), "dummy placement supports D = 2, 3");
    assert!(settings.spacing > 0.0, "spacing must be positive");
}

/// Places the dummies of `arrangement` for `wall` inside `region`.
pub fn place_dummies<const D: usize, F: ImplicitField<D>>(
    wall: &F,
    region: &Aabb<D>,
    settings: &DummySettings,
    arrangement: Arrangement,
) -> DummyParticles<D> {
    checked::<D>(settings);
    match arrangement {
        Arrangement::PoissonRelaxed => {
            let st = place_dummies_staged(wall, region, settings);
            DummyParticles {
                surface: st.surface_relaxed,
                volume: st.volume_relaxed,
            }
        }
        Arrangement::PoissonRaw => {
            let (ns, nv) = targets(wall, region, settings);
            let m = settings.match_density;
            let surface = surface_raw(wall, region, settings, m.then_some(ns));
            let volume = volume_raw(wall, region, settings, &surface, m.then_some(nv));
            DummyParticles { surface, volume }
        }
        Arrangement::UniformGrid => {
            let l = settings.spacing;
            let origin = Vector::<D>::from_fn(|k, _| settings.lattice_origin[k]);
            let nodes = uniform_grid::lattice_dummies(wall, region, l, settings.thickness, &origin);
            let (surface, volume) = nodes
                .into_iter()
                .partition(|x| wall.distance_normal(x).0 < 0.5 * l);
            DummyParticles { surface, volume }
        }
    }
}

/// The Poisson arrangement stage by stage (raw and relaxed surface and volume).
pub fn place_dummies_staged<const D: usize, F: ImplicitField<D>>(
    wall: &F,
    region: &Aabb<D>,
    settings: &DummySettings,
) -> DummyStages<D> {
    checked::<D>(settings);
    let l = settings.spacing;
    let (ns, nv) = targets(wall, region, settings);
    let m = settings.match_density;
    let s_raw = surface_raw(wall, region, settings, m.then_some(ns));
    let s_rel = relaxation::relax_surface(
        wall,
        region,
        &s_raw,
        l,
        &settings.relax(settings.surface_iterations),
    );
    let v_raw = volume_raw(wall, region, settings, &s_rel, m.then_some(nv));
    let v_rel = relaxation::relax_volume(
        wall,
        region,
        &s_rel,
        &v_raw,
        l,
        settings.thickness,
        &settings.relax(settings.volume_iterations),
    );
    DummyStages {
        surface_raw: s_raw,
        surface_relaxed: s_rel,
        volume_raw: v_raw,
        volume_relaxed: v_rel,
    }
}

/// Nearest-neighbour distance statistics of a point set.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SpacingStats {
    /// Mean nearest-neighbour distance.
    pub mean: f64,
    /// Standard deviation (population) of the nearest-neighbour distance.
    pub std: f64,
    /// Coefficient of variation `std / mean`.
    pub cv: f64,
    /// Smallest nearest-neighbour distance.
    pub min: f64,
    /// Fraction of points whose nearest neighbour is closer than `0.8 * spacing`.
    pub close_fraction: f64,
    pub count: usize,
}

/// Nearest-neighbour distance statistics of `points` (`NaN` fields for fewer than 2 points).
pub fn spacing_stats<const D: usize>(points: &[Vector<D>], spacing: f64) -> SpacingStats {
    let n = points.len();
    if n < 2 {
        return SpacingStats {
            mean: f64::NAN,
            std: f64::NAN,
            cv: f64::NAN,
            min: f64::NAN,
            close_fraction: f64::NAN,
            count: n,
        };
    }
    let reach = 2.0 * spacing;
    let grid = PointGrid::from_points(reach, points);
    let nn: Vec<f64> = (0..n)
        .into_par_iter()
        .map(|i| {
            let mut best = f64::INFINITY;
            grid.for_each_within(points, &points[i], reach, |j, d2| {
                if j != i {
                    best = best.min(d2);
                }
            });
            if best.is_infinite() {
                for (j, q) in points.iter().enumerate() {
                    if j != i {
                        best = best.min((q - points[i]).norm_squared());
                    }
                }
            }
            best.sqrt()
        })
        .collect();
    let mean = nn.iter().sum::<f64>() / n as f64;
    let var = nn.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / n as f64;
    let std = var.sqrt();
    SpacingStats {
        mean,
        std,
        cv: std / mean,
        min: nn.iter().copied().fold(f64::INFINITY, f64::min),
        close_fraction: nn.iter().filter(|&&d| d < 0.8 * spacing).count() as f64 / n as f64,
        count: n,
    }
}

#[cfg(test)]
mod tests;
