//! Solver settings: the physical constants, numerics and effect switches of one run,
//! validated by the scene loader before a [`super::Simulation`] is built.

use crate::linsolve::SolverParams;

/// Which wall-weight model gives the wall's share of the number density.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WallModelKind {
    /// Flat-wall table `n_iw = W(d_i)` (Nakata & Sakamoto 2015; the "previous method").
    Flat,
    /// Curved-wall correction `n_iw = C_i W(d_i)` (Kanetsuki & Nakata, Sec. 2.2).
    Corrected,
}

impl WallModelKind {
    pub fn name(&self) -> &'static str {
        match self {
            Self::Flat => "flat",
            Self::Corrected => "corrected",
        }
    }
}

/// How the distance to the wall is estimated.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DistanceEstimate {
    /// `d = |f| / |grad f|` (paper Eq. 4): exact for signed distance functions, first
    /// order otherwise.
    FirstOrder,
    /// Newton projection onto `f = 0` along the gradient, `d = |x - x_proj|`: exact for
    /// level sets whose gradient lines are straight (circles, spheres, planes of any `f`).
    Projected,
}

/// The wall term of the pressure Poisson equation, `<lap p>_iw`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WallLaplacian {
    /// `2 rho (l - d) d / (lambda dt^2)` for `d < l` (paper Sec. 2.1).
    Paper,
    /// Wall virtual particles with mirrored hydrostatic pressure `p_b = p_i + rho g . e`:
    /// `(2D / (lambda n0)) rho g . S(d)` (a Neumann condition `dp/dn = rho g . n`).
    Mirror,
    /// No wall term (homogeneous Neumann).
    None,
}

/// The wall term of the pressure gradient, `<-grad p / rho>_iw`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WallGradient {
    /// The push `(l - d) / dt^2 n` for `d < l` only (paper Sec. 2.1).
    Push,
    /// The push plus, for every particle within `re`, the wall virtual particles with
    /// mirrored hydrostatic pressure: `-(D / (rho n0)) [(p_i - phat_i) G + rho T g]`.
    Mirror,
}

/// Which wall terms the curved-wall correction reaches.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CorrectionTerms {
    /// Only the number density, `n_w = C W(d)` (the paper's method).
    Density,
    /// The number density and every moment of the pressure terms, all times `C`.
    Scaled,
    /// The number density times `C`, each moment times its own ratio measured on the
    /// same dummies.
    Measured,
}

/// Effects a scene can switch on; a phase that is off costs nothing.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Effects {
    pub gravity: bool,
    pub viscosity: bool,
    pub collision: bool,
    pub compressibility: bool,
    pub moving_wall: bool,
}

impl Effects {
    /// Names of the effects that are on, in a fixed order.
    pub fn names(&self) -> Vec<&'static str> {
        let mut v = Vec::new();
        if self.gravity {
            v.push("gravity");
        }
        if self.viscosity {
            v.push("viscosity");
        }
        if self.collision {
            v.push("collision");
        }
        if self.compressibility {
            v.push("compressibility");
        }
        if self.moving_wall {
            v.push("moving_wall");
        }
        v
    }
}

/// Free-surface detection: which particles get the Dirichlet condition `p = 0`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FreeSurface {
    /// `n*_i < beta n0` (Koshizuka & Oka 1996; the paper's, `beta = 0.97`).
    NumberDensity,
    /// `n*_i < beta n0` and an asymmetric neighbourhood,
    /// `|(1/n0) sum_j (x_j - x_i) w_ij + wall part| > alpha l` (Khayyer, Gotoh & Shao 2009
    /// auxiliary condition; `alpha = 0.2`): interior particles that lost a neighbour keep
    /// their pressure.
    Distribution { alpha: f64 },
}

impl FreeSurface {
    pub fn name(&self) -> &'static str {
        match self {
            Self::NumberDensity => "number_density",
            Self::Distribution { .. } => "distribution",
        }
    }
}

/// Everything the stepper needs, in SI units.
#[derive(Clone, Debug)]
pub struct Settings<const D: usize> {
    /// Initial particle spacing `l` [m].
    pub spacing: f64,
    /// Effective radius `re` [m].
    pub re: f64,
    /// Time step [s] (the largest one when `cfl` is set).
    pub dt: f64,
    /// Courant limit: each step takes `min(dt, cfl l / max |v|)`.
    pub cfl: Option<f64>,
    /// Density `rho` [kg/m^3].
    pub density: f64,
    /// Kinematic viscosity `nu` [m^2/s] (used when `effects.viscosity`).
    pub viscosity: f64,
    /// The viscosity's wall part: no-slip (true) or free-slip (false) walls.
    pub no_slip: bool,
    /// Gravity [m/s^2].
    pub gravity: [f64; D],
    /// Sound speed `c_s` of the compressibility term `p / (dt c_s)^2` [m/s].
    pub sound_speed: f64,
    /// Free-surface threshold `beta`: `n < beta n0` means `p = 0` (paper: 0.97).
    pub surface_threshold: f64,
    pub free_surface: FreeSurface,
    /// Clip negative pressure to zero after the solve (as MPS-Basic does).
    pub clamp_negative_pressure: bool,
    /// Particle-particle collision distance as a fraction of `l`.
    pub collision_distance: f64,
    /// Particle-wall collision distance as a fraction of `l`.
    pub wall_collision_distance: f64,
    /// Restitution coefficient of the collision model.
    pub restitution: f64,
    /// Steps over which gravity ramps up from zero at the start, with velocity damping.
    pub settle_steps: usize,
    /// Velocity damping per step during the settling steps (`v <- (1 - damping) v`).
    pub settle_damping: f64,
    pub effects: Effects,
    pub wall_model: WallModelKind,
    pub distance: DistanceEstimate,
    pub wall_laplacian: WallLaplacian,
    pub wall_gradient: WallGradient,
    /// Which wall terms the curved-wall correction reaches.
    pub correction_terms: CorrectionTerms,
    /// Smallest distance of the flat table, as a fraction of `l`.
    pub table_min_distance: f64,
    pub ppe: SolverParams,
    /// Relaxation coefficient `gamma` of the PPE's source term,
    /// `gamma (rho / dt^2) (n* - n0) / n0` (1: the paper's; MPS-Basic uses 0.2).
    pub source_relaxation: f64,
    /// The step guard: retry a failing step with a smaller `dt` (none: fail at once).
    pub guard: Option<super::Guard>,
}

impl<const D: usize> Settings<D> {
    /// `|g|` [m/s^2].
    pub fn gravity_norm(&self) -> f64 {
        self.gravity.iter().map(|v| v * v).sum::<f64>().sqrt()
    }
}
