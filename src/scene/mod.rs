//! Case files: parse a TOML scene, apply `--set` overrides, validate it once, and build
//! the solver's inputs (settings, wall, particles, precomputation plan).

pub mod error;
pub mod fill;
pub mod overrides;
pub mod plan;
pub mod schema;

pub use error::SceneError;
pub use schema::CaseFile;

use crate::geometry::{build_wall, Wall};
use crate::linsolve::{Method, Preconditioner, SolverParams};
use crate::mps::{Effects, FreeSurface, Particles, Settings};
use error::line_of;
use schema::{EffectName, MethodName, PreconditionerName, SurfaceMethodName};
use std::path::Path;

/// A parsed, validated case.
#[derive(Clone, Debug)]
pub struct Scene {
    /// Case name (the `name` key or the file stem).
    pub name: String,
    /// The file name errors refer to.
    pub origin: String,
    /// The case text after overrides (what `--out` saves as `case.toml`).
    pub text: String,
    pub case: CaseFile,
}

/// Everything a run of dimension `D` is built from: the case validated and turned into
/// the solver's inputs, so no front end reads a case-file field itself.
pub struct Setup<const D: usize> {
    pub settings: Settings<D>,
    pub wall: Wall<D>,
    pub particles: Particles<D>,
    /// The corrected model's precomputation (none for the flat model).
    pub precompute: Option<plan::PrecomputePlan<D>>,
    /// Scheduled parameters: `(name, motion, value in the case file)`.
    pub schedule: Vec<(String, crate::schedule::Motion, f64)>,
    /// A wall change recomputes `C_m` where a node's wall distance moved more than this [m].
    pub recompute_tolerance: f64,
    /// When a changed wall's exact `C_m` replaces the estimate.
    pub refresh: crate::wall_driver::RefreshPolicy,
    /// The largest wall displacement of one step into the fluid [m]
    /// (`wall.max_step_displacement` times l).
    pub max_step_displacement: f64,
    /// The largest wall displacement of one step away from the fluid [m]
    /// (`wall.max_step_retreat` times l).
    pub max_step_retreat: f64,
    /// The outputs the case file asks for.
    pub output: plan::OutputPlan,
}

impl Scene {
    /// Read and validate a case file with `--set` overrides `(key, value)`.
    pub fn load(path: &Path, overrides: &[(String, String)]) -> Result<Self, SceneError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path)
            .map_err(|e| SceneError::new(&origin, None, None, format!("cannot read: {e}")))?;
        let stem = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "case".into());
        Self::parse(&text, &origin, &stem, overrides)
    }

    /// Validate case `text` (named `origin` in errors).
    pub fn parse(
        text: &str,
        origin: &str,
        default_name: &str,
        overrides: &[(String, String)],
    ) -> Result<Self, SceneError> {
        let mut doc: toml_edit::DocumentMut = text.parse().map_err(|e: toml_edit::TomlError| {
            let line = e.span().map(|s| line_of(text, s.start));
            SceneError::new(origin, line, None, e.message())
        })?;
        for (key, value) in overrides {
            overrides::apply(&mut doc, key, value).map_err(|m| {
                SceneError::new(origin, None, Some(key), format!("--set {key}={value}: {m}"))
            })?;
        }
        let text = doc.to_string();
        let case: CaseFile = toml::from_str(&text).map_err(|e| {
            let line = e.span().map(|s| line_of(&text, s.start));
            // Name the key written on that line when the message does not.
            let key = line
                .and_then(|l| text.lines().nth(l - 1))
                .and_then(|t| t.split_once('='))
                .map(|(k, _)| k.trim().trim_start_matches('[').to_string())
                .filter(|k| !k.is_empty() && !e.message().contains(k.as_str()));
            SceneError::new(origin, line, key.as_deref(), e.message())
        })?;
        let name = case
            .name
            .clone()
            .unwrap_or_else(|| default_name.to_string());
        let scene = Self {
            name,
            origin: origin.to_string(),
            text,
            case,
        };
        scene.validate()?;
        Ok(scene)
    }

    /// An error at dotted `key`, with the line it is on.
    pub fn error_at(&self, key: &str, message: impl Into<String>) -> SceneError {
        let line = self
            .text
            .parse::<toml_edit::Document<String>>()
            .ok()
            .and_then(|d| overrides::span_of(&d, key))
            .map(|s| line_of(&self.text, s.start));
        SceneError::new(&self.origin, line, Some(key), message)
    }

    /// Checks that need more than the types: ranges and consistency. Geometry and
    /// fluid-fill checks run in [`Scene::build`] (which `imps check` also runs).
    fn validate(&self) -> Result<(), SceneError> {
        let c = &self.case;
        let positive = |key: &str, v: f64| -> Result<(), SceneError> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(self.error_at(key, format!("must be a positive number, got {v}")))
            }
        };
        let fraction = |key: &str, v: f64| -> Result<(), SceneError> {
            if v > 0.0 && v <= 1.0 {
                Ok(())
            } else {
                Err(self.error_at(key, format!("must lie in (0, 1], got {v}")))
            }
        };
        if c.dimension != 2 && c.dimension != 3 {
            return Err(self.error_at("dimension", format!("must be 2 or 3, got {}", c.dimension)));
        }
        positive("physics.density", c.physics.density)?;
        positive("numerics.spacing", c.numerics.spacing)?;
        positive("numerics.dt", c.numerics.dt)?;
        if !(c.numerics.re.is_finite() && c.numerics.re > 1.0) {
            return Err(self.error_at(
                "numerics.re",
                format!(
                    "the effective radius (in units of l) must exceed 1 so a particle has neighbours, got {}",
                    c.numerics.re
                ),
            ));
        }
        if !(c.physics.viscosity.is_finite() && c.physics.viscosity >= 0.0) {
            return Err(self.error_at("physics.viscosity", "must be zero or positive"));
        }
        if c.effects.contains(&EffectName::Gravity) && c.physics.gravity.len() != c.dimension {
            return Err(self.error_at(
                "physics.gravity",
                format!(
                    "the `gravity` effect needs a gravity vector of {} entries, got {}",
                    c.dimension,
                    c.physics.gravity.len()
                ),
            ));
        }
        if c.physics.gravity.iter().any(|g| !g.is_finite()) {
            return Err(self.error_at("physics.gravity", "must be finite"));
        }
        if c.effects.contains(&EffectName::Compressibility) {
            positive("numerics.sound_speed", c.numerics.sound_speed)?;
        }
        let beta = c.numerics.surface_threshold;
        if !(beta > 0.0 && beta <= 1.0) {
            return Err(self.error_at("numerics.surface_threshold", "must lie in (0, 1]"));
        }
        positive("numerics.ppe.tolerance", c.numerics.ppe.tolerance)?;
        if c.numerics.ppe.max_iterations == 0 {
            return Err(self.error_at("numerics.ppe.max_iterations", "must be at least 1"));
        }
        let col = &c.numerics.collision;
        positive("numerics.collision.distance", col.distance)?;
        // The collision reads the pairs within `re` (`crate::mps::pairs`).
        if col.distance >= c.numerics.re {
            return Err(self.error_at(
                "numerics.collision.distance",
                format!(
                    "must be below numerics.re = {} (in l), got {}",
                    c.numerics.re, col.distance
                ),
            ));
        }
        positive("numerics.collision.wall_distance", col.wall_distance)?;
        if !(0.0..=1.0).contains(&col.restitution) {
            return Err(self.error_at("numerics.collision.restitution", "must lie in [0, 1]"));
        }
        if !(0.0..1.0).contains(&c.start.damping) {
            return Err(self.error_at("start.damping", "must lie in [0, 1)"));
        }
        let corr = &c.wall.correction;
        positive("wall.correction.grid_spacing", corr.grid_spacing)?;
        positive("wall.correction.thickness", corr.thickness)?;
        positive("wall.correction.smoothing", corr.smoothing)?;
        let [lo, hi] = corr.band;
        if !(lo > 0.0 && hi > lo && hi < c.numerics.re) {
            return Err(self.error_at(
                "wall.correction.band",
                format!(
                    "needs 0 < d_lo < d_hi < re = {} (in l), got [{lo}, {hi}]",
                    c.numerics.re
                ),
            ));
        }
        for (key, step) in [
            ("wall.max_step_displacement", c.wall.max_step_displacement),
            ("wall.max_step_retreat", c.wall.max_step_retreat),
        ] {
            if !(step.is_finite() && step > 0.0) {
                return Err(
                    self.error_at(key, format!("must be a positive number (in l), got {step}"))
                );
            }
        }
        if !(c.wall.table_min_distance > 0.0 && c.wall.table_min_distance < 1.0) {
            return Err(self.error_at("wall.table_min_distance", "must lie in (0, 1)"));
        }
        if let Some(b) = &c.wall.bounds {
            if b.min.len() != c.dimension || b.max.len() != c.dimension {
                return Err(
                    self.error_at("wall.bounds", "min and max need one entry per dimension")
                );
            }
            if b.min
                .iter()
                .zip(&b.max)
                .any(|(a, b)| !(a.is_finite() && b.is_finite() && a < b))
            {
                return Err(self.error_at("wall.bounds", "needs finite min < max on every axis"));
            }
        }
        if c.fluid.regions.is_empty() {
            return Err(self.error_at("fluid.regions", "at least one fluid region is needed"));
        }
        let fs = &c.numerics.free_surface;
        if !(fs.asymmetry.is_finite() && fs.asymmetry >= 0.0) {
            return Err(self.error_at(
                "numerics.free_surface.asymmetry",
                "must be zero or positive",
            ));
        }
        fraction(
            "numerics.ppe.source_relaxation",
            c.numerics.ppe.source_relaxation,
        )?;
        let guard = &c.numerics.guard;
        positive("numerics.guard.max_displacement", guard.max_displacement)?;
        fraction("numerics.guard.min_dt", guard.min_dt)?;
        fraction("numerics.guard.courant", guard.courant)?;
        if !(guard.growth > 1.0 && guard.growth.is_finite()) {
            return Err(self.error_at(
                "numerics.guard.growth",
                format!("must be a finite number above 1, got {}", guard.growth),
            ));
        }
        if let Some(cfl) = c.numerics.cfl {
            fraction("numerics.cfl", cfl)?;
        }
        if !(0.0..1.0).contains(&corr.refresh_momentum) {
            return Err(self.error_at(
                "wall.correction.refresh_momentum",
                format!(
                    "must be at least 0 and below 1, got {}",
                    corr.refresh_momentum
                ),
            ));
        }
        if !(corr.recompute_tolerance.is_finite() && corr.recompute_tolerance > 0.0) {
            return Err(self.error_at(
                "wall.correction.recompute_tolerance",
                "must be a positive number",
            ));
        }
        self.validate_schedule()?;
        if let Some(off) = &c.fluid.lattice_offset {
            if off.len() != c.dimension {
                return Err(self.error_at("fluid.lattice_offset", "needs one entry per dimension"));
            }
        }
        Ok(())
    }

    /// Scheduled parameter changes: known parameters, well-formed motions whose values stay
    /// within the parameter's range, and the `moving_wall` effect.
    fn validate_schedule(&self) -> Result<(), SceneError> {
        let c = &self.case;
        let moving = c.effects.contains(&EffectName::MovingWall);
        if !c.schedule.is_empty() && !moving {
            return Err(self.error_at(
                "schedule",
                "scheduled wall-parameter changes need the `moving_wall` effect",
            ));
        }
        let params = &c.wall.params;
        for (k, sch) in c.schedule.iter().enumerate() {
            let key = format!("schedule[{k}].param");
            let Some(initial) = params.get(&sch.param) else {
                let known: Vec<&str> = params.names().collect();
                return Err(self.error_at(
                    &key,
                    format!(
                        "unknown wall parameter `{}` (known: {})",
                        sch.param,
                        if known.is_empty() {
                            "none".to_string()
                        } else {
                            known.join(", ")
                        }
                    ),
                ));
            };
            if let Some(m) = sch.motion.problem() {
                return Err(self.error_at(&format!("schedule[{k}]"), m));
            }
            let (lo, hi) = sch.motion.value_range(initial);
            if let Some((min, max)) = params.range(&sch.param) {
                let below = min.is_some_and(|m| lo < m);
                let above = max.is_some_and(|m| hi > m);
                if below || above {
                    return Err(self.error_at(
                        &format!("schedule[{k}]"),
                        format!(
                            "`{}` would range over [{lo}, {hi}], outside its range [{}, {}]",
                            sch.param,
                            min.map_or("-inf".into(), |v| v.to_string()),
                            max.map_or("inf".into(), |v| v.to_string())
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    /// The fluid domain's bounding box: `wall.bounds` when given, else the wall's own.
    pub fn domain_bounds<const D: usize>(
        &self,
        wall: &Wall<D>,
    ) -> Option<crate::geometry::Aabb<D>> {
        match &self.case.wall.bounds {
            Some(b) => Some(crate::geometry::Aabb::new(
                crate::geometry::Vector::<D>::from_fn(|k, _| b.min[k]),
                crate::geometry::Vector::<D>::from_fn(|k, _| b.max[k]),
            )),
            None => wall.bounds(),
        }
    }

    /// The effects this scene asks for.
    pub fn effects(&self) -> Effects {
        let has = |e| self.case.effects.contains(&e);
        Effects {
            gravity: has(EffectName::Gravity),
            viscosity: has(EffectName::Viscosity),
            collision: has(EffectName::Collision),
            compressibility: has(EffectName::Compressibility),
            moving_wall: has(EffectName::MovingWall),
        }
    }

    /// Build the wall, the settings and the fluid particles for dimension `D`
    /// (`D` must equal `dimension`).
    pub fn build<const D: usize>(&self) -> Result<Setup<D>, SceneError> {
        if D != self.case.dimension {
            return Err(self.error_at(
                "dimension",
                format!("the case is {}D but was built as {D}D", self.case.dimension),
            ));
        }
        let c = &self.case;
        let geo = |e: crate::geometry::GeometryError| {
            let key = e.path.clone();
            self.error_at(&key, e.to_string())
        };
        let wall: Wall<D> = build_wall(&c.wall.shape, c.wall.params.clone()).map_err(geo)?;
        let l = c.numerics.spacing;
        let mut gravity = [0.0; D];
        for (k, g) in c.physics.gravity.iter().take(D).enumerate() {
            gravity[k] = *g;
        }
        let ppe = SolverParams {
            method: match c.numerics.ppe.method {
                MethodName::Cg => Method::Cg,
                MethodName::Cholesky => Method::Cholesky,
            },
            preconditioner: match c.numerics.ppe.preconditioner {
                PreconditionerName::Jacobi => Preconditioner::Jacobi,
                PreconditionerName::Ic0 => Preconditioner::Ic0,
                PreconditionerName::Amg => Preconditioner::Amg,
                PreconditionerName::Deflated => Preconditioner::Deflated,
                PreconditionerName::Auto => Preconditioner::Auto,
                PreconditionerName::None => Preconditioner::None,
            },
            tolerance: c.numerics.ppe.tolerance,
            max_iterations: c.numerics.ppe.max_iterations,
            ..SolverParams::default()
        };
        let settings = Settings {
            spacing: l,
            re: c.numerics.re * l,
            dt: c.numerics.dt,
            cfl: c.numerics.cfl,
            density: c.physics.density,
            viscosity: c.physics.viscosity,
            no_slip: c.physics.no_slip,
            gravity,
            sound_speed: c.numerics.sound_speed,
            surface_threshold: c.numerics.surface_threshold,
            free_surface: match c.numerics.free_surface.method {
                SurfaceMethodName::NumberDensity => FreeSurface::NumberDensity,
                SurfaceMethodName::Distribution => FreeSurface::Distribution {
                    alpha: c.numerics.free_surface.asymmetry,
                },
            },
            clamp_negative_pressure: c.numerics.clamp_negative_pressure,
            collision_distance: c.numerics.collision.distance,
            wall_collision_distance: c.numerics.collision.wall_distance,
            restitution: c.numerics.collision.restitution,
            settle_steps: c.start.settle_steps,
            settle_damping: c.start.damping,
            effects: self.effects(),
            wall_model: c.wall.model,
            distance: c.wall.distance,
            wall_laplacian: c.wall.laplacian,
            wall_gradient: c.wall.gradient,
            correction_terms: c.wall.correction_terms,
            table_min_distance: c.wall.table_min_distance,
            ppe,
            source_relaxation: c.numerics.ppe.source_relaxation,
            guard: c.numerics.guard.enabled.then_some(crate::mps::Guard {
                max_displacement: c.numerics.guard.max_displacement * l,
                min_dt: c.numerics.guard.min_dt * c.numerics.dt,
                growth: c.numerics.guard.growth,
                courant: c.numerics.guard.courant,
            }),
        };
        let positions = fill::fill_regions(self, &wall, &settings)?;
        let particles = Particles::at_rest(positions);
        let precompute = (settings.wall_model == crate::mps::WallModelKind::Corrected).then(|| {
            plan::PrecomputePlan {
                settings: plan::precompute_settings(self, &settings),
                region: plan::correction_region(self, &wall, &particles, settings.re),
            }
        });
        let schedule = c
            .schedule
            .iter()
            .map(|s| {
                let init = c.wall.params.get(&s.param).unwrap_or(0.0);
                (s.param.clone(), s.motion.clone(), init)
            })
            .collect();
        Ok(Setup {
            recompute_tolerance: c.wall.correction.recompute_tolerance * l,
            refresh: crate::wall_driver::RefreshPolicy {
                mode: c.wall.correction.refresh.unwrap_or_default(),
                lag: c.wall.correction.refresh_lag,
                follow: (c.wall.correction.refresh_dummies == schema::RefreshDummies::Follow)
                    .then_some(crate::wall_driver::Follow {
                        iterations: c.wall.correction.follow_iterations(),
                        momentum: c.wall.correction.refresh_momentum,
                    }),
            },
            max_step_displacement: c.wall.max_step_displacement * l,
            max_step_retreat: c.wall.max_step_retreat * l,
            output: plan::OutputPlan::of(self),
            settings,
            wall,
            particles,
            precompute,
            schedule,
        })
    }
}
