//! The case-file schema (TOML). Every table rejects unknown keys; see `docs/case-files.md`.

use crate::geometry::{Params, ShapeSpec};
use crate::mps::{CorrectionTerms, DistanceEstimate, WallGradient, WallLaplacian, WallModelKind};
use crate::schedule::ParamSchedule;
use serde::{Deserialize, Serialize};

/// A case file.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct CaseFile {
    /// Case name (defaults to the file stem).
    #[serde(default)]
    pub name: Option<String>,
    /// Spatial dimension, 2 or 3.
    pub dimension: usize,
    /// The effects this scene simulates; anything not listed is not computed.
    pub effects: Vec<EffectName>,
    pub physics: Physics,
    pub fluid: Fluid,
    pub numerics: Numerics,
    pub wall: WallSection,
    #[serde(default)]
    pub start: Start,
    #[serde(default)]
    pub output: Output,
    /// Scheduled wall-parameter changes (needs the `moving_wall` effect).
    #[serde(default)]
    pub schedule: Vec<ParamSchedule>,
    /// The analysis that judges this case's accuracy (`imps study`, docs/study.md):
    /// `hydrostatic` or `dam_break`; none: only the run's stability is judged.
    #[serde(default)]
    pub analysis: Option<AnalysisName>,
}

/// A case's own analysis (`analysis = ...`).
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum AnalysisName {
    /// Pressure at rest against `rho g (y_s - y)` (`imps hydrostatic`).
    Hydrostatic,
    /// The surge front against the experiments of `data/dambreak/` (`imps dam-break`).
    DamBreak,
}

#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum EffectName {
    Gravity,
    Viscosity,
    Collision,
    Compressibility,
    /// Wall parameters change during the run (`[[schedule]]` or a controller); the wall's
    /// normal velocity enters the collision and viscosity wall terms.
    MovingWall,
}

/// Physical constants.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Physics {
    /// Density `rho` [kg/m^3].
    pub density: f64,
    /// Kinematic viscosity `nu` [m^2/s]; used by the `viscosity` effect.
    #[serde(default)]
    pub viscosity: f64,
    /// The viscosity's wall part (a no-slip wall); `false` makes the wall free-slip.
    #[serde(default = "default_true")]
    pub no_slip: bool,
    /// Gravity vector [m/s^2], `dimension` entries; used by the `gravity` effect.
    #[serde(default)]
    pub gravity: Vec<f64>,
}

/// Fluid regions: each a shape (`f > 0` inside), filled with a square/cubic lattice of
/// spacing `numerics.spacing` and clipped to the wall.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Fluid {
    pub regions: Vec<ShapeSpec>,
    /// Lattice origin offset as a fraction of `l` per axis (default 0.5: points at
    /// `(k + 0.5) l`).
    #[serde(default)]
    pub lattice_offset: Option<Vec<f64>>,
    /// Lattice points closer than this to the wall (in `l`) are left empty (default 0.75).
    #[serde(default = "default_fill_distance")]
    pub wall_clearance: f64,
}

fn default_fill_distance() -> f64 {
    0.75
}

/// Numerical settings.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Numerics {
    /// Initial particle spacing `l` [m].
    pub spacing: f64,
    /// Effective radius in units of `l` (paper: 3.1).
    pub re: f64,
    /// Time step [s].
    pub dt: f64,
    /// Number of steps of `imps run` (overridden by `--steps`).
    pub steps: usize,
    /// Sound speed `c_s` of the compressibility term [m/s] (effect `compressibility`).
    #[serde(default = "default_sound_speed")]
    pub sound_speed: f64,
    /// Free-surface threshold `beta` (paper: 0.97).
    #[serde(default = "default_beta")]
    pub surface_threshold: f64,
    /// Clip negative pressure to zero after the solve.
    #[serde(default = "default_true")]
    pub clamp_negative_pressure: bool,
    #[serde(default)]
    pub ppe: PpeSection,
    #[serde(default)]
    pub collision: CollisionSection,
    #[serde(default)]
    pub free_surface: FreeSurfaceSection,
    /// Courant number limit: when set, each step takes `min(dt, cfl l / max |v|)`.
    #[serde(default)]
    pub cfl: Option<f64>,
    #[serde(default)]
    pub guard: GuardSection,
}

/// The step guard (docs/method.md "The step guard"): a failing step is rolled back and
/// retried with half the time step.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct GuardSection {
    /// Off: a failing step ends the run at once.
    #[serde(default = "default_true")]
    pub enabled: bool,
    /// The largest displacement of a particle in one step, in `l` (the step is retried
    /// beyond it; `re` is the limit in any case).
    #[serde(default = "default_guard_displacement")]
    pub max_displacement: f64,
    /// The smallest time step, in units of `numerics.dt`: a step failing at it ends the
    /// run.
    #[serde(default = "default_guard_min_dt")]
    pub min_dt: f64,
    /// Factor by which the time step grows back per step that passes.
    #[serde(default = "default_guard_growth")]
    pub growth: f64,
    /// Courant number that bounds the time step while it grows back:
    /// `dt <= courant l / max |v|`.
    #[serde(default = "default_guard_courant")]
    pub courant: f64,
}

impl Default for GuardSection {
    fn default() -> Self {
        Self {
            enabled: true,
            max_displacement: default_guard_displacement(),
            min_dt: default_guard_min_dt(),
            growth: default_guard_growth(),
            courant: default_guard_courant(),
        }
    }
}

fn default_guard_displacement() -> f64 {
    1.5
}
fn default_guard_min_dt() -> f64 {
    1.0 / 64.0
}
fn default_guard_growth() -> f64 {
    1.25
}
fn default_guard_courant() -> f64 {
    0.2
}

/// Free-surface detection: which particles get the Dirichlet condition `p = 0`.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct FreeSurfaceSection {
    /// `number_density` (`n* < beta n0`, Koshizuka & Oka 1996) or `distribution`
    /// (`n* < beta n0` and an asymmetric neighbourhood, Khayyer et al. 2009).
    #[serde(default = "default_surface_method")]
    pub method: SurfaceMethodName,
    /// Asymmetry limit `alpha` of `distribution`, in `l`.
    #[serde(default = "default_asymmetry")]
    pub asymmetry: f64,
}

impl Default for FreeSurfaceSection {
    fn default() -> Self {
        Self {
            method: default_surface_method(),
            asymmetry: default_asymmetry(),
        }
    }
}

fn default_surface_method() -> SurfaceMethodName {
    SurfaceMethodName::NumberDensity
}
fn default_asymmetry() -> f64 {
    0.2
}

#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum SurfaceMethodName {
    NumberDensity,
    Distribution,
}

fn default_sound_speed() -> f64 {
    20.0
}
fn default_beta() -> f64 {
    0.97
}
fn default_true() -> bool {
    true
}

/// The pressure Poisson solver.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct PpeSection {
    /// `cg` (preconditioned conjugate gradient) or `cholesky` (sparse direct, faer).
    #[serde(default = "default_method")]
    pub method: MethodName,
    /// `jacobi`, `ic0`, `amg` (aggregation algebraic multigrid), `deflated` (Jacobi
    /// with subdomain deflation), `auto` (default: `jacobi`, or `deflated` after a Jacobi
    /// solve of more than 35 iterations) or `none`.
    #[serde(default = "default_precond")]
    pub preconditioner: PreconditionerName,
    /// Relative residual `||b - Ax|| / ||b||`.
    #[serde(default = "default_tol")]
    pub tolerance: f64,
    #[serde(default = "default_max_iter")]
    pub max_iterations: usize,
    /// Relaxation coefficient `gamma` of the source term `gamma (rho/dt^2)(n* - n0)/n0`
    /// (1: the paper's; MPS-Basic uses 0.2).
    #[serde(default = "default_source_relaxation")]
    pub source_relaxation: f64,
}

impl Default for PpeSection {
    fn default() -> Self {
        Self {
            method: default_method(),
            preconditioner: default_precond(),
            tolerance: default_tol(),
            max_iterations: default_max_iter(),
            source_relaxation: default_source_relaxation(),
        }
    }
}

fn default_method() -> MethodName {
    MethodName::Cg
}
fn default_precond() -> PreconditionerName {
    PreconditionerName::Auto
}

#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum MethodName {
    Cg,
    Cholesky,
}

#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum PreconditionerName {
    Jacobi,
    Ic0,
    Amg,
    Deflated,
    Auto,
    None,
}
fn default_tol() -> f64 {
    1e-8
}
fn default_max_iter() -> usize {
    2000
}
fn default_source_relaxation() -> f64 {
    1.0
}

/// The collision model.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct CollisionSection {
    /// Particle-particle collision distance in `l`.
    #[serde(default = "default_coll")]
    pub distance: f64,
    /// Particle-wall collision distance in `l`.
    #[serde(default = "default_coll")]
    pub wall_distance: f64,
    /// Restitution coefficient.
    #[serde(default = "default_restitution")]
    pub restitution: f64,
}

impl Default for CollisionSection {
    fn default() -> Self {
        Self {
            distance: default_coll(),
            wall_distance: default_coll(),
            restitution: default_restitution(),
        }
    }
}

fn default_coll() -> f64 {
    0.5
}
fn default_restitution() -> f64 {
    0.2
}

/// The wall: shape, named parameters and wall-weight model.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct WallSection {
    /// `flat` (previous method) or `corrected` (Kanetsuki & Nakata).
    pub model: WallModelKind,
    /// `first_order` (`|f|/|grad f|`, paper Eq. 4) or `projected`.
    #[serde(default = "default_distance")]
    pub distance: DistanceEstimate,
    /// PPE wall term: `paper`, `mirror` or `none`.
    #[serde(default = "default_laplacian")]
    pub laplacian: WallLaplacian,
    /// Pressure-gradient wall term: `push` (paper) or `mirror`.
    #[serde(default = "default_gradient")]
    pub gradient: WallGradient,
    /// Which wall terms the curved-wall correction reaches: `density` (the paper's),
    /// `scaled` (every moment times `C`) or `measured` (each moment by its own ratio).
    #[serde(default = "default_correction_terms")]
    pub correction_terms: CorrectionTerms,
    /// Smallest distance resolved by the flat table, in `l`.
    #[serde(default = "default_table_min")]
    pub table_min_distance: f64,
    /// The largest distance the wall may move into the fluid in one step, in `l`: a larger
    /// change of its parameters is applied over as many steps as it needs
    /// (`WallDriver::limit`).
    #[serde(default = "default_max_step_displacement")]
    pub max_step_displacement: f64,
    /// The largest distance the wall may move away from the fluid in one step, in `l`
    /// (nothing is overtaken by a retreating wall: the fluid follows it by falling, so the
    /// limit is larger; `docs/method.md` "Wall jumps").
    #[serde(default = "default_max_step_retreat")]
    pub max_step_retreat: f64,
    /// Bounding box of the fluid domain, required when neither the wall nor the fluid
    /// regions bound it (an expression wall, for example).
    #[serde(default)]
    pub bounds: Option<BoundsSpec>,
    #[serde(default)]
    pub params: Params,
    pub shape: ShapeSpec,
    #[serde(default)]
    pub correction: CorrectionSection,
}

fn default_correction_terms() -> CorrectionTerms {
    CorrectionTerms::Scaled
}
fn default_distance() -> DistanceEstimate {
    DistanceEstimate::FirstOrder
}
fn default_laplacian() -> WallLaplacian {
    WallLaplacian::Mirror
}
fn default_gradient() -> WallGradient {
    WallGradient::Mirror
}
fn default_table_min() -> f64 {
    0.2
}
fn default_max_step_displacement() -> f64 {
    0.05
}
fn default_max_step_retreat() -> f64 {
    0.25
}

/// Precomputation settings of the corrected model.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct CorrectionSection {
    /// `poisson` (PDS + relaxation, the paper's), `poisson_raw` (no relaxation) or
    /// `uniform_grid` (Zhang et al. 2016).
    #[serde(default = "default_arrangement")]
    pub arrangement: ArrangementName,
    /// Background grid spacing in `l`.
    #[serde(default = "default_grid")]
    pub grid_spacing: f64,
    /// Band `[d_lo, d_hi]` (in `l`) where `C_m` is computed directly.
    #[serde(default = "default_band")]
    pub band: [f64; 2],
    /// Thickness of the dummy layer behind the wall, in `re` (paper: 1.5).
    #[serde(default = "default_thickness")]
    pub thickness: f64,
    #[serde(default = "default_iters")]
    pub surface_iterations: usize,
    #[serde(default = "default_iters")]
    pub volume_iterations: usize,
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// Divide `C_m` by the arrangement's own flat-wall ratio, so a flat wall gets `C = 1`.
    #[serde(default = "default_true")]
    pub calibrate: bool,
    /// Width (in `l`) of the window along the wall over which `Z` is averaged.
    #[serde(default = "default_smoothing")]
    pub smoothing: f64,
    /// Where grid nodes with more than one wall surface within reach (corners) take
    /// `C_m` from: `continuum` (the kernel's integral over the solid, noise-free) or
    /// `dummies` (as every other node; the paper's method alone).
    #[serde(default)]
    pub corners: crate::boundary::CornerValues,
    /// When the wall changes, grid nodes whose wall distance moved by more than this (in
    /// `l`) since their value was computed are recomputed, with their neighbourhood.
    #[serde(default = "default_recompute_tolerance")]
    pub recompute_tolerance: f64,
    /// When the exact `C_m` of a changed wall replaces the immediate estimate: `lagged`
    /// (`refresh_lag` steps after the refresh started), `when_ready` (as soon as it is
    /// done), `blocking` (before the step). Unset: `lagged`, and `when_ready` under
    /// `imps serve`.
    #[serde(default)]
    pub refresh: Option<crate::wall_driver::RefreshMode>,
    /// Steps from a refresh's start to its merge in `lagged` mode.
    #[serde(default = "default_refresh_lag")]
    pub refresh_lag: usize,
    /// The dummies of a refresh: `fresh` (placed and relaxed from scratch, as the
    /// precomputation) or `follow` (the last exact grid's, moved to the changed wall and
    /// relaxed with momentum `refresh_momentum`, `refresh_iterations` times on the wall and
    /// `refresh_volume_iterations` times behind it; the `poisson` arrangement only).
    #[serde(default)]
    pub refresh_dummies: RefreshDummies,
    /// Unset: 300.
    #[serde(default)]
    pub refresh_iterations: Option<usize>,
    /// Unset: `refresh_iterations` when that is set, else 100.
    #[serde(default)]
    pub refresh_volume_iterations: Option<usize>,
    #[serde(default = "default_refresh_momentum")]
    pub refresh_momentum: f64,
}

/// The dummies of a refresh (`wall.correction.refresh_dummies`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RefreshDummies {
    Fresh,
    /// The default since the relaxation has momentum (`docs/method.md`, "Dummies that
    /// follow the wall"): as close to a fresh precomputation, several times faster.
    #[default]
    Follow,
}

fn default_refresh_momentum() -> f64 {
    0.8
}

fn default_refresh_lag() -> usize {
    50
}

fn default_recompute_tolerance() -> f64 {
    0.1
}

fn default_smoothing() -> f64 {
    1.0
}

impl CorrectionSection {
    /// The relaxation iterations of dummies that follow a changed wall, on the wall and
    /// behind it (`refresh_iterations`, `refresh_volume_iterations`).
    pub fn follow_iterations(&self) -> (usize, usize) {
        let surface = self.refresh_iterations.unwrap_or(300);
        let volume = self
            .refresh_volume_iterations
            .or(self.refresh_iterations)
            .unwrap_or(100);
        (surface, volume)
    }
}

impl Default for CorrectionSection {
    fn default() -> Self {
        Self {
            arrangement: default_arrangement(),
            grid_spacing: default_grid(),
            band: default_band(),
            thickness: default_thickness(),
            surface_iterations: default_iters(),
            volume_iterations: default_iters(),
            seed: default_seed(),
            calibrate: true,
            smoothing: default_smoothing(),
            corners: Default::default(),
            recompute_tolerance: default_recompute_tolerance(),
            refresh: None,
            refresh_lag: default_refresh_lag(),
            refresh_dummies: RefreshDummies::Follow,
            refresh_iterations: None,
            refresh_volume_iterations: None,
            refresh_momentum: default_refresh_momentum(),
        }
    }
}

fn default_arrangement() -> ArrangementName {
    ArrangementName::Poisson
}

/// Dummy-particle arrangement of the corrected model's precomputation.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum ArrangementName {
    /// Poisson-disk sampling plus relaxation (the paper's, Sec. 3).
    Poisson,
    /// Poisson-disk sampling without relaxation.
    PoissonRaw,
    /// Regular lattice (Zhang et al. 2016).
    UniformGrid,
}
fn default_grid() -> f64 {
    0.5
}
fn default_band() -> [f64; 2] {
    [0.5, 2.1]
}
fn default_thickness() -> f64 {
    1.5
}
fn default_iters() -> usize {
    300
}
fn default_seed() -> u64 {
    1
}

/// The start of the run: gravity ramps up over `settle_steps` with velocity damping.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Start {
    #[serde(default)]
    pub settle_steps: usize,
    #[serde(default)]
    pub damping: f64,
}

impl Default for Start {
    fn default() -> Self {
        Self {
            settle_steps: 0,
            damping: 0.0,
        }
    }
}

/// Outputs.
#[derive(Clone, Debug, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Output {
    /// Steps between frames sent to sinks (0: none).
    #[serde(default)]
    pub interval: usize,
    /// Directory for `final.csv`, `summary.json` and `case.toml` (as `--out`; the flag
    /// wins). Relative to the working directory.
    #[serde(default)]
    pub dir: Option<String>,
    /// Average pressure and position over the last K steps (as `--average-last`; a
    /// non-zero flag wins).
    #[serde(default)]
    pub average_last: usize,
    /// Write an MCAP log to this file (as `--mcap`; the flag wins), read by `imps run` and
    /// `imps serve`. Relative to the working directory.
    #[serde(default)]
    pub mcap: Option<String>,
}

/// An axis-aligned box, `min` and `max` corners.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct BoundsSpec {
    pub min: Vec<f64>,
    pub max: Vec<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ppe_preconditioner_names() {
        for (name, want) in [
            ("jacobi", PreconditionerName::Jacobi),
            ("ic0", PreconditionerName::Ic0),
            ("amg", PreconditionerName::Amg),
            ("deflated", PreconditionerName::Deflated),
            ("auto", PreconditionerName::Auto),
            ("none", PreconditionerName::None),
        ] {
            let s: PpeSection = toml::from_str(&format!("preconditioner = \"{name}\"")).unwrap();
            assert_eq!(s.preconditioner, want);
        }
        assert!(toml::from_str::<PpeSection>("preconditioner = \"multigrid\"").is_err());
        // the default: Jacobi, deflated when Jacobi needs many iterations
        assert_eq!(
            PpeSection::default().preconditioner,
            PreconditionerName::Auto
        );
    }
}
