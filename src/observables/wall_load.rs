//! The fluid's load on the wall: net force, mean and max pressure, wetted area.
//!
//! The wall `f = 0` is cut into elements ([`wall_elements`]: 2D segments, 3D triangles,
//! sampled at spacing `h`), each with centre `x_w`, size `A` and unit normal `n` out of
//! the fluid. The wall pressure at an element is a Shepard average over the particles `j`
//! within `re` of `x_w`, each pressure carried hydrostatically from the particle to the
//! element:
//!
//! `p_w = max(0, Σ_j w_j (p_j + ρ g·(x_w - x_j)) / Σ_j w_j)`,  `w_j = (1 - r_j/re)²`,
//!
//! (`r_j = |x_w - x_j|`, `ρ` the density, `g` the full gravity, [`gravity`], also during
//! the settling ramp): exact for a hydrostatic field whatever the particles' arrangement
//! and distance from the wall; the rest of the pressure (its dynamic part) is averaged
//! over `re`. The clamp at 0 drops suction, which the solver clamps too by default.
//!
//! An element is dry, and contributes nothing (no force, no area), when
//! - fewer particles than [`DRY_FRACTION`] of those a full half-space of lattice particles
//!   puts within `re` ([`half_space_count`]) are within `re` of it (2 in 2D, 9 in 3D at
//!   `re = 3.1 l`), or
//! - its extrapolated pressure, before the clamp, is below `-ρ |g| l / 2`: it lies above
//!   the fluid's hydrostatic free surface by more than half a particle (the solver's
//!   surface particles carry `p = 0` at their centres, half a particle below the fluid's
//!   top). Such an element only ever has `p_w = 0`, so this refines the wetted area and
//!   the mean pressure, never the force.
//!
//! Over the wetted elements,
//!
//! `F = Σ p_w n A`,  `A_wet = Σ A`,  `p_mean = Σ p_w A / A_wet`,  `p_max = max p_w`.

use super::gravity::gravity;
use super::half_space::half_space_count;
use super::particle_grid::ParticleGrid;
use super::wall_elements::{wall_elements, WallElement};
use crate::geometry::{Aabb, Vector, Wall};
use crate::mps::Simulation;
use rayon::prelude::*;

/// The wetness threshold: an element with fewer particles within `re` than this fraction
/// of [`half_space_count`] is dry. About an eighth (2 particles of 16 in 2D, 9 of 68 in 3D at
/// `re = 3.1 l`) keeps wet the corners of the filled tanks the tests check (a right-angled
/// corner, 90- and 60-degree V apexes) where the fill's clearance leaves a gap of 1.5 l to
/// both walls (a quarter, 4 particles in 2D, lost 10% of the box tank's force there and
/// 16% of the wedges' at `l = 0.02`). A lone splash particle does not wet the wall.
pub const DRY_FRACTION: f64 = 0.12;

/// Walls of fewer elements are measured on the calling thread (a 2D wall: some hundred
/// segments, a tenth of a millisecond), larger ones (3D meshes) on rayon's pool.
const PARALLEL_ELEMENTS: usize = 1024;

/// The fluid's load on the wall (`Default`: no load, a dry wall).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WallLoad<const D: usize> {
    /// Net force of the fluid on the wall [N/m in 2D (per unit depth), N in 3D], the
    /// integral of `p n` over the wetted wall, `n` the wall's outward normal (pointing
    /// out of the fluid, i.e. along `-grad f`).
    pub force: Vector<D>,
    /// Mean pressure over the wetted wall [Pa] (area-weighted mean; 0 when dry).
    pub mean_pressure: f64,
    /// Max pressure over the wetted wall [Pa] (0 when dry).
    pub max_pressure: f64,
    /// Wetted wall area [m in 2D, m² in 3D].
    pub wetted_area: f64,
}

impl<const D: usize> Default for WallLoad<D> {
    fn default() -> Self {
        Self {
            force: Vector::<D>::zeros(),
            mean_pressure: 0.0,
            max_pressure: 0.0,
            wetted_area: 0.0,
        }
    }
}

/// Measures [`WallLoad`]; keeps the wall's discretisation and redraws it only when the
/// wall (its shape or its parameters' values) changes. Only the wall within the bounds
/// (and one sample beyond) is drawn, and only particles near it are looked at.
pub struct WallLoadProbe<const D: usize> {
    bounds: Aabb<D>,
    h: f64,
    /// The wall the elements were drawn from: its shape and parameter values.
    drawn: Option<Wall<D>>,
    elements: Vec<WallElement<D>>,
    /// The particle grid, with its cell size (`re`).
    grid: Option<(f64, ParticleGrid<D>)>,
    draws: usize,
    dry_fraction: f64,
    /// Per element, the wall pressure of the last measurement (`None`: dry).
    pressures: Vec<Option<f64>>,
}

impl<const D: usize> WallLoadProbe<D> {
    /// `bounds`: the region the wall is drawn in (the fluid's reach); `h`: the wall
    /// sampling spacing (use the particle spacing `l`).
    pub fn new(bounds: Aabb<D>, h: f64) -> Self {
        assert!(
            h > 0.0 && h.is_finite(),
            "WallLoadProbe needs a positive spacing"
        );
        Self {
            bounds,
            h,
            drawn: None,
            elements: Vec::new(),
            grid: None,
            draws: 0,
            dry_fraction: DRY_FRACTION,
            pressures: Vec::new(),
        }
    }

    /// The probe with another wetness threshold (default [`DRY_FRACTION`]).
    pub fn with_dry_fraction(mut self, fraction: f64) -> Self {
        self.dry_fraction = fraction;
        self
    }

    /// The wall elements of the last measurement (empty before the first).
    pub fn elements(&self) -> &[WallElement<D>] {
        &self.elements
    }

    /// Per element of [`WallLoadProbe::elements`], its wall pressure `p_w` [Pa] in the
    /// last measurement, `None` when it was dry.
    pub fn pressures(&self) -> &[Option<f64>] {
        &self.pressures
    }

    /// How many times the wall was drawn (once, plus once per wall change).
    pub fn draws(&self) -> usize {
        self.draws
    }

    /// Redraw the elements if `wall` differs from the one they were drawn from.
    fn refresh(&mut self, wall: &Wall<D>) {
        let same = self.drawn.as_ref().is_some_and(|w| {
            w.shape() == wall.shape() && w.params().values() == wall.params().values()
        });
        if !same {
            self.elements = wall_elements(wall, &self.bounds, self.h);
            self.drawn = Some(wall.clone());
            self.draws += 1;
        }
    }

    /// The load of `sim`'s fluid on its wall.
    pub fn measure(&mut self, sim: &Simulation<D, Wall<D>>) -> WallLoad<D> {
        self.refresh(sim.wall());
        let s = sim.settings();
        let re = s.re;
        let margin = re + self.h;
        let grid = match &mut self.grid {
            Some((cell, grid)) if *cell == re => grid,
            slot => {
                let grid = ParticleGrid::new(&self.bounds.inflated(margin), re);
                &mut slot.insert((re, grid)).1
            }
        };
        let p = sim.particles();
        grid.fill(&p.position);
        let wet = Wetness {
            min_count: self.dry_fraction * half_space_count::<D>(s.spacing, re) as f64,
            min_pressure: -0.5 * s.density * gravity(s).norm() * s.spacing,
        };
        let grid = &*grid;
        let at = |e: &WallElement<D>| wall_pressure(sim, grid, e, &wet);
        if self.elements.len() < PARALLEL_ELEMENTS {
            self.pressures.clear();
            self.pressures.extend(self.elements.iter().map(at));
        } else {
            self.elements
                .par_iter()
                .with_min_len(256)
                .map(at)
                .collect_into_vec(&mut self.pressures);
        }
        let mut load = WallLoad::<D>::default();
        let mut pa = 0.0;
        for (e, pw) in self.elements.iter().zip(&self.pressures) {
            let Some(pw) = *pw else { continue };
            load.force += e.normal * (pw * e.area);
            load.wetted_area += e.area;
            load.max_pressure = load.max_pressure.max(pw);
            pa += pw * e.area;
        }
        if load.wetted_area > 0.0 {
            load.mean_pressure = pa / load.wetted_area;
        }
        load
    }
}

/// When an element counts as wetted.
struct Wetness {
    /// Fewest particles within `re`.
    min_count: f64,
    /// Lowest extrapolated pressure (before the clamp at 0) [Pa].
    min_pressure: f64,
}

/// The pressure `p_w` at wall element `e` (see the module's doc), `None` when dry.
fn wall_pressure<const D: usize>(
    sim: &Simulation<D, Wall<D>>,
    grid: &ParticleGrid<D>,
    e: &WallElement<D>,
    wet: &Wetness,
) -> Option<f64> {
    let s = sim.settings();
    let (re, rho, g) = (s.re, s.density, gravity(s));
    let p = sim.particles();
    let (mut count, mut sw, mut swp) = (0usize, 0.0, 0.0);
    grid.for_each_within(&p.position, &e.centre, re, |j, r| {
        let w = (1.0 - r / re).powi(2);
        count += 1;
        sw += w;
        swp += w * (p.pressure[j] + rho * g.dot(&(e.centre - p.position[j])));
    });
    if (count as f64) < wet.min_count || sw <= 0.0 {
        return None;
    }
    let pw = swp / sw;
    // A NaN pressure stays wet and shows in the load.
    if pw.is_finite() && pw < wet.min_pressure {
        return None;
    }
    // The clamp keeps a NaN (a diverged run shows in the load).
    Some(if pw < 0.0 { 0.0 } else { pw })
}
