//! The corrected wall weight of Kanetsuki & Nakata (Sec. 2.2), after Zhang et al. (2016):
//! on a background grid, `Z_m = sum_b w(|x_b - x_m|)` over dummy particles `b` placed on and
//! behind the real (curved) wall, and `C_m = Z_m / W(d_m)`. During the run a particle's
//! wall number density is `n_iw = C_i W(d_i)` with `C_i` interpolated bi/trilinearly.
//!
//! `C_m` is only meaningful where `W(d_m)` is: below the band `[d_lo, d_hi]` the weights are
//! dominated by the single nearest dummy, above it `W` tends to zero and the ratio to the
//! error of the distance estimate. Grid nodes outside the band (including nodes behind the
//! wall) take the value at the band edge along their normal: `x' = x_m + (d_c - d_m) n_m`
//! with `d_c` the distance clamped to the band, `C_m = Z(x') / W(d_c)`. Nodes farther than
//! `re + 2 h` from the wall, in front of it or behind, keep `C_m = 1`: no particle within
//! the kernel's reach interpolates them (grid spacing `h`).
//!
//! Two refinements keep `C_m` a measure of curvature alone (both are this project's, not
//! the paper's text; see `docs/method.md`):
//! - Lateral averaging: `Z` at one point depends strongly on where the nearest surface
//!   dummies happen to lie (the weight is singular at `r = 0`), so `Zbar_m` averages `Z`
//!   over points at the same distance within `+-l/2` along the wall, and the denominator is
//!   the flat table averaged the same way, `Wbar(d)`.
//! - Flat-wall calibration: a sampled arrangement need not reproduce the lattice's density
//!   exactly (Poisson-disk sets come out a few percent denser near the wall), so `C_m` is
//!   divided by `B(d) = Zbar_flat(d) / Wbar(d)` measured with the same arrangement behind a
//!   flat wall. A flat wall then gets `C = 1` whatever the arrangement.
//!
//! Where the wall has corners (issue 13, docs/method.md "Corners"), a node that more than
//! one surface reaches takes the continuum integral of `crate::boundary::continuum`
//! instead of the dummies (`wall.correction.corners`), a node that only a plane reaches
//! takes 1, and a node near a corner stores `K_m = Z_m / sum_k W(d_k)` over the corner's
//! surfaces, smooth across the corner's bisector (`NodeContext::corner_share`).

use super::continuum::{ContinuumSums, CornerValues};
use super::flat_wall::{FlatWallTable, FlatWallValues};
use crate::geometry::{Aabb, ImplicitField, Surfaces, Vector};
use crate::kernel::weight;
use crate::neighbors::PointGrid;
use rayon::prelude::*;

/// The band of distances where `C_m` is computed directly.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CorrectionBand {
    pub d_lo: f64,
    pub d_hi: f64,
}

/// The background grid of `C_m` values.
#[derive(Clone, Debug)]
pub struct CorrectionGrid<const D: usize> {
    origin: Vector<D>,
    h: f64,
    dims: [usize; D],
    /// Per node: the ratios of the dummy sums to the flat table's, for the density
    /// (`C_m`) and each moment (see `flat_wall`).
    values: Vec<FlatWallValues>,
    /// Per node: the signed wall distance its value was computed at (to find where a
    /// changed wall moved).
    node_distance: Vec<f64>,
}

/// What computing a node needs besides the wall.
struct NodeContext<'a, const D: usize> {
    table: &'a FlatWallTable,
    dummies: PointGrid<D>,
    band: CorrectionBand,
    calibration: &'a FlatCalibration,
    width: f64,
    l: f64,
    /// The continuum sums of nodes near a corner (`None`: the dummies there too).
    continuum: Option<ContinuumSums<D>>,
}

impl<'a, const D: usize> NodeContext<'a, D> {
    #[allow(clippy::too_many_arguments)]
    fn new(
        table: &'a FlatWallTable,
        dummies: &[Vector<D>],
        band: CorrectionBand,
        calibration: &'a FlatCalibration,
        width: f64,
        l: f64,
        corners: CornerValues,
    ) -> Self {
        Self {
            table,
            dummies: PointGrid::new(dummies, table.re()),
            band,
            calibration,
            width,
            l,
            continuum: (corners == CornerValues::Continuum)
                .then(|| ContinuumSums::new(table.re(), l)),
        }
    }

    /// `W(d_1) / sum_k W(d_k)` at `x` (signed distance `s`, normal `n`), over the surfaces
    /// of a corner within `re` as a particle there sees them (`crate::mps::wall_terms`);
    /// 1 away from corners. A node near a corner stores `C_m` times it,
    /// `K_m = Z_m / sum_k W(d_k)`: the dummies' (or the continuum's) density over the flat
    /// sum of the corner's surfaces, which is smooth across the corner's bisector where
    /// `C = Z / W(d_1)` has a kink (the nearest wall changes there), so it interpolates
    /// without cutting the corner's peak.
    fn corner_share<F: ImplicitField<D>>(
        &self,
        wall: &F,
        x: &Vector<D>,
        s: f64,
        n: &Vector<D>,
    ) -> f64 {
        let re = self.table.re();
        let mut near = Surfaces::new();
        if !(s < re && wall.corner_surfaces(x, re, &mut near)) {
            return 1.0;
        }
        let w1 = self.table.density(s.max(0.0));
        let total = near
            .others(n)
            .fold(w1, |t, (d, _)| t + self.table.density(d.max(0.0)));
        if w1 > 0.0 && total > 0.0 {
            w1 / total
        } else {
            1.0
        }
    }

    /// The ratios of a node at `x` (signed distance `s`, normal `n`) where the wall's
    /// surfaces are known (`crate::boundary::continuum`): the continuum integral if more
    /// than one surface lies within the reach of the node's value (the kernel, the
    /// interpolation and the lateral window of the dummy nodes beside it), exactly one if
    /// the only surface within reach is a plane; `None` (the dummies) otherwise.
    fn known_ratios<F, G>(
        &self,
        wall: &F,
        distance: &G,
        x: &Vector<D>,
        s: f64,
        n: &Vector<D>,
        h: f64,
    ) -> Option<FlatWallValues>
    where
        F: ImplicitField<D>,
        G: Fn(&Vector<D>) -> (f64, Vector<D>),
    {
        let continuum = self.continuum.as_ref()?;
        let re = self.table.re();
        // Evaluated no nearer the wall than the cell picture's solid (`l / 2`: a particle
        // reinserted there has the solid at its feet) and where the flat sums do not
        // vanish; outside, the value at that distance along the normal.
        let dc = s.clamp(self.band.d_lo.max(0.5 * self.l), re - 0.1 * self.l);
        let xp = x + n * (dc - s);
        let mut near = Surfaces::new();
        let reach = re + 2.0 * h + 0.5 * self.width;
        if !wall.corner_surfaces(&xp, reach, &mut near) {
            return None;
        }
        match near.len() {
            0 => None,
            1 if near.planar() => Some(FlatWallValues::ones()),
            1 => None,
            _ => Some(continuum.ratios(wall, distance, &xp, dc, n)),
        }
    }
}

impl<const D: usize> CorrectionGrid<D> {
    /// Precompute `C_m` on a grid of spacing `h` covering `region`, from `dummies`.
    /// `distance` is the wall distance and normal the run uses, so `C_m W(d_m)` reproduces
    /// the dummy sum whatever distance estimate is chosen.
    #[allow(clippy::too_many_arguments)]
    pub fn build<F, G>(
        wall: &F,
        distance: G,
        table: &FlatWallTable,
        dummies: &[Vector<D>],
        region: &Aabb<D>,
        h: f64,
        band: CorrectionBand,
        calibration: &FlatCalibration,
        width: f64,
        l: f64,
        corners: CornerValues,
    ) -> Self
    where
        F: ImplicitField<D>,
        G: Fn(&Vector<D>) -> (f64, Vector<D>) + Sync,
    {
        let origin = region.min;
        let dims: [usize; D] =
            std::array::from_fn(|c| ((region.max[c] - region.min[c]) / h).ceil() as usize + 1);
        let total: usize = dims.iter().product();
        let mut grid = Self {
            origin,
            h,
            dims,
            values: vec![FlatWallValues::ones(); total],
            node_distance: vec![f64::INFINITY; total],
        };
        let all: Vec<usize> = (0..total).collect();
        let ctx = NodeContext::new(table, dummies, band, calibration, width, l, corners);
        grid.compute_nodes(wall, &distance, &ctx, &all);
        grid
    }

    /// Position of node `idx`.
    fn node(&self, idx: usize) -> Vector<D> {
        let mut rest = idx;
        let mut x = self.origin;
        for c in 0..D {
            x[c] += (rest % self.dims[c]) as f64 * self.h;
            rest /= self.dims[c];
        }
        x
    }

    /// (Re)compute the nodes `ids` from the dummies of `ctx`.
    fn compute_nodes<F, G>(
        &mut self,
        wall: &F,
        distance: &G,
        ctx: &NodeContext<'_, D>,
        ids: &[usize],
    ) where
        F: ImplicitField<D>,
        G: Fn(&Vector<D>) -> (f64, Vector<D>) + Sync,
    {
        let values = self.node_values(wall, distance, ctx, ids.to_vec());
        self.apply(&values);
    }

    /// The values of the nodes `ids` from the dummies of `ctx` (the grid is not changed).
    fn node_values<F, G>(
        &self,
        wall: &F,
        distance: &G,
        ctx: &NodeContext<'_, D>,
        ids: Vec<usize>,
    ) -> NodeValues
    where
        F: ImplicitField<D>,
        G: Fn(&Vector<D>) -> (f64, Vector<D>) + Sync,
    {
        let re = ctx.table.re();
        let h = self.h;
        let out: Vec<(FlatWallValues, f64)> = ids
            .par_iter()
            .map(|&idx| {
                let x = self.node(idx);
                let f = wall.value(&x);
                let (d, n) = distance(&x);
                if !d.is_finite() || n.norm_squared() == 0.0 {
                    return (FlatWallValues::ones(), f64::INFINITY);
                }
                // Signed distance: negative behind the wall. No particle within the
                // kernel's reach of the wall (in front or behind) interpolates a node
                // farther than `re + 2 h` from it: such a node keeps 1.
                let s = if f > 0.0 { d } else { -d };
                if s.abs() >= re + 2.0 * h {
                    return (FlatWallValues::ones(), s);
                }
                let share = ctx.corner_share(wall, &x, s, &n);
                if let Some(v) = ctx.known_ratios(wall, distance, &x, s, &n, h) {
                    return (v.scaled(share), s);
                }
                let dc = s.clamp(ctx.band.d_lo, ctx.band.d_hi);
                let xp = x + n * (dc - s);
                let flat = ctx.table.mean_values(dc).times(&ctx.calibration.eval(dc));
                let v = if flat.density > 0.0 {
                    lateral_mean_sums(&ctx.dummies, distance, &xp, &n, ctx.width, ctx.l, re)
                        .ratio(&flat)
                } else {
                    FlatWallValues::ones()
                };
                (v.scaled(share), s)
            })
            .collect();
        let (values, distances) = out.into_iter().unzip();
        NodeValues {
            ids,
            values,
            distances,
        }
    }

    /// Write node values computed by [`CorrectionGrid::region_values`].
    pub fn apply(&mut self, v: &NodeValues) {
        for ((&idx, val), &s) in v.ids.iter().zip(&v.values).zip(&v.distances) {
            self.values[idx] = *val;
            self.node_distance[idx] = s;
        }
    }

    /// The values of the nodes inside `region` from `dummies` placed for the changed wall
    /// (they must cover `region` grown by `re`), without writing them ([`CorrectionGrid::apply`]
    /// does): a refresh off the stepping thread computes them from a shared grid.
    #[allow(clippy::too_many_arguments)]
    pub fn region_values<F, G>(
        &self,
        wall: &F,
        distance: G,
        table: &FlatWallTable,
        dummies: &[Vector<D>],
        region: &Aabb<D>,
        band: CorrectionBand,
        calibration: &FlatCalibration,
        width: f64,
        l: f64,
        corners: CornerValues,
    ) -> NodeValues
    where
        F: ImplicitField<D>,
        G: Fn(&Vector<D>) -> (f64, Vector<D>) + Sync,
    {
        let ids: Vec<usize> = (0..self.values.len())
            .filter(|&idx| region.contains(&self.node(idx)))
            .collect();
        let ctx = NodeContext::new(table, dummies, band, calibration, width, l, corners);
        self.node_values(wall, &distance, &ctx, ids)
    }

    /// The nodes a changed wall moved: those whose signed distance changed by more than
    /// `tolerance` and that lie in the band `-back < s < front` of the wall before or
    /// after (what a refresh recomputes around; until it is done the steps read this grid
    /// where the earlier wall was as far away, `mps::models::wall_weight::Corrected::made_for`).
    ///
    /// Only the nodes the wall can have reached are evaluated: first those in the old band,
    /// then, while the largest shift `|s - s_m|` found so far grows, those within
    /// `1.5 max|s - s_m| + h` beyond it (a distance changes by at most the walls'
    /// separation, which the nodes nearest the wall see). A wall that appears where none was
    /// near is not seen here; [`CorrectionGrid::flipped`] finds it.
    ///
    /// `signed` gives the changed wall's signed distance (negative behind it) and normal.
    ///
    /// `order` is [`CorrectionGrid::distance_order`] of this grid: the nodes within a
    /// margin of the band are a run of it, found by bisection instead of a pass over every
    /// node. The nodes come in the order of their distances.
    pub fn moved<G>(
        &self,
        signed: &G,
        (back, front): (f64, f64),
        tolerance: f64,
        order: &[u32],
    ) -> Vec<usize>
    where
        G: Fn(&Vector<D>) -> (f64, Vector<D>) + Sync,
    {
        let within = |s: f64, m: f64| s > -back - m && s < front + m;
        let mut seen = vec![false; self.values.len()];
        let (mut margin, mut shift) = (-1.0f64, 0.0f64);
        let mut moved = Vec::new();
        let nd = &self.node_distance;
        loop {
            let m = margin.max(0.0);
            let lo = order.partition_point(|&i| nd[i as usize] <= -back - m);
            let hi = order.partition_point(|&i| nd[i as usize] < front + m);
            let ids: Vec<usize> = order[lo..hi.max(lo)]
                .iter()
                .map(|&i| i as usize)
                .filter(|&i| !seen[i] && within(nd[i], m))
                .collect();
            if ids.is_empty() && margin >= 0.0 {
                break;
            }
            ids.iter().for_each(|&i| seen[i] = true);
            let out: Vec<(usize, f64)> = ids
                .into_par_iter()
                .map(|idx| (idx, signed(&self.node(idx)).0))
                .collect();
            for (idx, s) in out {
                let old = nd[idx];
                let diff = (s - old).abs();
                if diff.is_finite() {
                    shift = shift.max(diff);
                }
                // (NaN compares false: a node without a distance counts as moved.)
                let within_tolerance = diff <= tolerance;
                if (within(s, 0.0) || within(old, 0.0)) && !within_tolerance {
                    moved.push(idx);
                }
            }
            let needed = 1.5 * shift + self.h;
            if needed <= margin {
                break;
            }
            margin = needed;
        }
        moved
    }

    /// The nodes with a finite or infinite (not NaN) distance, by increasing signed
    /// distance: what [`CorrectionGrid::moved`] looks its bands up in.
    pub fn distance_order(&self) -> Vec<u32> {
        let nd = &self.node_distance;
        let mut order: Vec<u32> = (0..nd.len() as u32)
            .filter(|&i| !nd[i as usize].is_nan())
            .collect();
        order.sort_unstable_by(|&a, &b| nd[a as usize].total_cmp(&nd[b as usize]));
        order
    }

    /// The nodes on the other side of the changed `wall` than this grid's: where a wall
    /// appeared far from every wall of this grid (or vanished), which
    /// [`CorrectionGrid::moved`] does not look for. One evaluation of `f` per node
    /// outside the band `-back < s_m < front` (the nodes inside it are [`CorrectionGrid::moved`]'s).
    pub fn flipped<F: ImplicitField<D>>(&self, wall: &F, (back, front): (f64, f64)) -> Vec<usize> {
        (0..self.values.len())
            .into_par_iter()
            .filter(|&idx| {
                let old = self.node_distance[idx];
                if !old.is_finite() || (old > -back && old < front) {
                    return false;
                }
                let f = wall.value(&self.node(idx));
                f.is_finite() && (f > 0.0) != (old > 0.0)
            })
            .collect()
    }

    /// The box of the grid.
    pub fn extent(&self) -> Aabb<D> {
        let max = Vector::<D>::from_fn(|c, _| self.origin[c] + (self.dims[c] - 1) as f64 * self.h);
        Aabb::new(self.origin, max)
    }

    /// The box around the given nodes.
    pub fn nodes_box(&self, ids: &[usize]) -> Option<Aabb<D>> {
        let first = self.node(*ids.first()?);
        let (mut lo, mut hi) = (first, first);
        for &i in ids {
            let x = self.node(i);
            for c in 0..D {
                lo[c] = lo[c].min(x[c]);
                hi[c] = hi[c].max(x[c]);
            }
        }
        Some(Aabb::new(lo, hi))
    }

    /// Number of grid nodes.
    pub fn len(&self) -> usize {
        self.values.len()
    }

    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    /// `C_i` at `x` by bi/trilinear interpolation (clamped to the grid).
    #[inline]
    pub fn eval(&self, x: &Vector<D>) -> f64 {
        self.eval_all(x).density
    }

    /// All correction ratios at `x` (density `C_i` and the moments).
    #[inline]
    pub fn eval_all(&self, x: &Vector<D>) -> FlatWallValues {
        let mut base = [0usize; D];
        let mut t = [0.0f64; D];
        for c in 0..D {
            let s = ((x[c] - self.origin[c]) / self.h).clamp(0.0, (self.dims[c] - 1) as f64);
            let k = (s as usize).min(self.dims[c].saturating_sub(2));
            base[c] = k;
            t[c] = s - k as f64;
        }
        let mut acc = FlatWallValues::default();
        for corner in 0..(1usize << D) {
            let mut wgt = 1.0;
            let mut id = 0;
            for c in (0..D).rev() {
                let bit = (corner >> c) & 1;
                let k = (base[c] + bit).min(self.dims[c] - 1);
                id = id * self.dims[c] + k;
                wgt *= if bit == 1 { t[c] } else { 1.0 - t[c] };
            }
            let v = self.values[id].scaled(wgt);
            acc = acc + v;
        }
        acc
    }

    /// Grid nodes and values, for figures and tests.
    pub fn nodes(&self) -> impl Iterator<Item = (Vector<D>, f64)> + '_ {
        (0..self.values.len()).map(move |idx| (self.node(idx), self.values[idx].density))
    }

    /// The grid as plain numbers (a saved state's copy of it).
    pub fn to_parts(&self) -> GridParts {
        GridParts {
            origin: self.origin.iter().copied().collect(),
            h: self.h,
            dims: self.dims.to_vec(),
            values: self
                .values
                .iter()
                .flat_map(|v| [v.density, v.first_moment, v.gradient, v.t_nn, v.t_tt])
                .collect(),
            node_distance: self.node_distance.clone(),
        }
    }

    /// The grid of [`CorrectionGrid::to_parts`], checked for consistency.
    pub fn from_parts(p: GridParts) -> Result<Self, String> {
        let nodes: usize = p.dims.iter().product();
        if p.origin.len() != D || p.dims.len() != D {
            return Err(format!("a {D}D grid needs {D} axes"));
        }
        if p.values.len() != 5 * nodes || p.node_distance.len() != nodes || p.h <= 0.0 {
            return Err(format!(
                "{} values and {} distances for {nodes} nodes",
                p.values.len(),
                p.node_distance.len()
            ));
        }
        Ok(Self {
            origin: Vector::<D>::from_fn(|k, _| p.origin[k]),
            h: p.h,
            dims: std::array::from_fn(|k| p.dims[k]),
            values: p
                .values
                .chunks_exact(5)
                .map(|v| FlatWallValues {
                    density: v[0],
                    first_moment: v[1],
                    gradient: v[2],
                    t_nn: v[3],
                    t_tt: v[4],
                })
                .collect(),
            node_distance: p.node_distance,
        })
    }

    /// The grid's identity: a 64-bit FNV-1a hash of its geometry and of every value's bits.
    /// Two grids with the same fingerprint give the same correction (up to a hash
    /// collision); a saved state names its grid by it.
    pub fn fingerprint(&self) -> u64 {
        let p = self.to_parts();
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        let mut eat = |x: u64| {
            for b in x.to_le_bytes() {
                h ^= u64::from(b);
                h = h.wrapping_mul(0x0000_0100_0000_01b3);
            }
        };
        p.dims.iter().for_each(|&d| eat(d as u64));
        eat(p.h.to_bits());
        for v in p.origin.iter().chain(&p.values).chain(&p.node_distance) {
            eat(v.to_bits());
        }
        h
    }
}

/// Values of some grid nodes (from [`CorrectionGrid::region_values`]): node index,
/// ratios, and the signed distance they are for.
#[derive(Clone, Debug, Default)]
pub struct NodeValues {
    pub ids: Vec<usize>,
    pub values: Vec<FlatWallValues>,
    pub distances: Vec<f64>,
}

/// A [`CorrectionGrid`] as plain numbers: node values flattened five per node
/// (`density, first_moment, gradient, t_nn, t_tt`).
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct GridParts {
    pub origin: Vec<f64>,
    pub h: f64,
    pub dims: Vec<usize>,
    pub values: Vec<f64>,
    pub node_distance: Vec<f64>,
}

/// The dummy sums at `x` in the frame of the wall normal `n`: `Z = sum w` and the moments
/// `sum (e.n) w`, `sum (e.n) w/r^2`, `sum (e.n)^2 w/r^2` and the mean tangential
/// `sum (e.t)^2 w/r^2`, with `e = x_b - x`.
fn dummy_sums<const D: usize>(
    grid: &PointGrid<D>,
    x: &Vector<D>,
    n: &Vector<D>,
    re: f64,
) -> FlatWallValues {
    let mut s = FlatWallValues::default();
    grid.for_each_within(x, re, |b| {
        let e = b - x;
        let r2 = e.norm_squared();
        if r2 == 0.0 {
            return;
        }
        let w = weight(r2.sqrt(), re);
        let en = e.dot(n);
        s.density += w;
        s.first_moment += en * w;
        s.gradient += en * w / r2;
        s.t_nn += en * en * w / r2;
        s.t_tt += (r2 - en * en) / (D - 1) as f64 * w / r2;
    });
    s
}

/// `Zbar` and its moments: the dummy sums averaged over points within `+-width/2` of `x` along the wall's tangent
/// plane (normal `n`), 4 points per `l` and axis. Over a stretch of half-width `a` the
/// wall's curvature changes the distance by about `a^2 / (2 R)`, small for `R >> a`.
pub fn lateral_mean_sums<const D: usize, G>(
    grid: &PointGrid<D>,
    distance: &G,
    x: &Vector<D>,
    n: &Vector<D>,
    width: f64,
    l: f64,
    re: f64,
) -> FlatWallValues
where
    G: Fn(&Vector<D>) -> (f64, Vector<D>),
{
    let d_target = distance(x).0;
    let tangents = tangent_basis(n);
    let per_axis = ((4.0 * width / l).ceil() as usize).max(1);
    let total = per_axis.pow(D as u32 - 1);
    let mut sum = FlatWallValues::default();
    for idx in 0..total {
        let mut rest = idx;
        let mut p = *x;
        for t in tangents.iter().take(D - 1) {
            let s = ((rest % per_axis) as f64 + 0.5) / per_axis as f64 - 0.5;
            rest /= per_axis;
            p += t * (s * width);
        }
        // Back to the distance of `x` (the tangent plane leaves a curved wall).
        let (dp, np) = distance(&p);
        if dp.is_finite() {
            p += np * (d_target - dp);
        }
        let v = dummy_sums(grid, &p, n, re);
        sum = sum + v;
    }
    sum.scaled(1.0 / total as f64)
}

/// Unit vectors spanning the plane normal to `n` (one in 2D, two in 3D).
fn tangent_basis<const D: usize>(n: &Vector<D>) -> [Vector<D>; 2] {
    let mut out = [Vector::<D>::zeros(); 2];
    if D == 2 {
        out[0][0] = -n[1];
        out[0][1] = n[0];
    } else {
        // Gram-Schmidt from the axis least aligned with n.
        let mut k = 0;
        for c in 0..D {
            if n[c].abs() < n[k].abs() {
                k = c;
            }
        }
        let mut a = Vector::<D>::zeros();
        a[k] = 1.0;
        let t1 = (a - n * n.dot(&a)).normalize();
        // t2 = n x t1
        let mut t2 = Vector::<D>::zeros();
        t2[0] = n[1] * t1[2] - n[2] * t1[1];
        t2[1] = n[2] * t1[0] - n[0] * t1[2];
        t2[2] = n[0] * t1[1] - n[1] * t1[0];
        out[0] = t1;
        out[1] = t2;
    }
    out
}

/// The flat wall `f = x_{D-1}` (fluid above), used for the calibration.
pub struct FlatField;

impl<const D: usize> ImplicitField<D> for FlatField {
    fn eval(&self, x: &Vector<D>) -> (f64, Vector<D>) {
        let mut g = Vector::<D>::zeros();
        g[D - 1] = 1.0;
        (x[D - 1], g)
    }
}

/// The flat-wall calibration `B(d) = Zbar_flat(d) / Wbar(d)` of a dummy arrangement,
/// tabulated over the band.
#[derive(Clone, Debug)]
pub struct FlatCalibration {
    d: Vec<f64>,
    ratio: Vec<FlatWallValues>,
}

impl FlatCalibration {
    /// No calibration (`B = 1`).
    pub fn identity() -> Self {
        Self {
            d: vec![0.0],
            ratio: vec![FlatWallValues::ones()],
        }
    }

    /// Measure `B(d)` for dummies placed behind the flat wall `f = x_{D-1}` by `place`
    /// (which receives the wall and the region to fill).
    pub fn measure<const D: usize, P>(
        table: &FlatWallTable,
        band: CorrectionBand,
        width: f64,
        l: f64,
        thickness: f64,
        place: P,
    ) -> Self
    where
        P: Fn(&FlatField, &Aabb<D>) -> Vec<Vector<D>>,
    {
        let re = table.re();
        let up = D - 1;
        let flat = FlatField;
        let flat_distance = |x: &Vector<D>| ImplicitField::<D>::distance_normal(&flat, x);
        let half = if D == 2 { 40.0 * l } else { 10.0 * l };
        let mut lo = Vector::<D>::repeat(-half);
        let mut hi = Vector::<D>::repeat(half);
        lo[up] = -(thickness + l);
        hi[up] = re + l;
        let dummies = place(&flat, &Aabb::new(lo, hi));
        let grid = PointGrid::new(&dummies, re);
        let mut n = Vector::<D>::zeros();
        n[up] = 1.0;
        let inner = half - re - l;
        let lateral: usize = if D == 2 { 24 } else { 5 };
        let samples = 24;
        let mut d = Vec::with_capacity(samples);
        let mut ratio = Vec::with_capacity(samples);
        for k in 0..samples {
            let dk = band.d_lo + (band.d_hi - band.d_lo) * k as f64 / (samples - 1) as f64;
            let mut z = FlatWallValues::default();
            let mut count = 0;
            for a in 0..lateral.pow(D as u32 - 1) {
                let mut x = Vector::<D>::zeros();
                let mut rest = a;
                for c in 0..D - 1 {
                    x[c] = -inner + 2.0 * inner * ((rest % lateral) as f64 + 0.5) / lateral as f64;
                    rest /= lateral;
                }
                x[up] = dk;
                let v = lateral_mean_sums(&grid, &flat_distance, &x, &n, width, l, re);
                z = z + v;
                count += 1;
            }
            d.push(dk);
            ratio.push(z.scaled(1.0 / count as f64).ratio(&table.mean_values(dk)));
        }
        Self { d, ratio }
    }

    /// `B(d)` (per moment), linear between samples, constant beyond the ends.
    pub fn eval(&self, d: f64) -> FlatWallValues {
        let n = self.d.len();
        if n == 1 || d <= self.d[0] {
            return self.ratio[0];
        }
        if d >= self.d[n - 1] {
            return self.ratio[n - 1];
        }
        let k = self.d.partition_point(|&x| x <= d) - 1;
        let t = (d - self.d[k]) / (self.d[k + 1] - self.d[k]);
        self.ratio[k].lerp(&self.ratio[k + 1], t)
    }

    /// The tabulated `(d, B(d))` pairs.
    pub fn samples(&self) -> impl Iterator<Item = (f64, f64)> + '_ {
        self.d
            .iter()
            .copied()
            .zip(self.ratio.iter().map(|r| r.density))
    }
}
