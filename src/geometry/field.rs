//! The interface every implicit wall offers to the solver and to the precomputation.

/// A point or vector in `D` dimensions.
pub type Vector<const D: usize> = nalgebra::SVector<f64, D>;

/// An implicit wall field `f(x)`: `f > 0` inside the fluid domain, `f < 0` outside,
/// `f = 0` on the wall (Kanetsuki & Nakata, Sec. 2.1).
pub trait ImplicitField<const D: usize>: Sync {
    /// Value `f(x)` and gradient `grad f(x)`.
    fn eval(&self, x: &Vector<D>) -> (f64, Vector<D>);

    /// The surfaces within `reach` of `x` that meet at a corner, nearest first, into `out`
    /// (`geometry::surfaces`); returns false, leaving `out` empty, when the field is one
    /// surface everywhere (the default).
    fn corner_surfaces(&self, _x: &Vector<D>, _reach: f64, _out: &mut super::Surfaces<D>) -> bool {
        false
    }

    /// Value `f(x)` alone.
    fn value(&self, x: &Vector<D>) -> f64 {
        self.eval(x).0
    }

    /// First-order distance to the wall and unit normal pointing into the fluid:
    /// `d = |f| / |grad f|`, `n = grad f / |grad f|` (paper Eq. 4 and Sec. 3).
    /// Where the gradient vanishes the distance is infinite and the normal zero.
    fn distance_normal(&self, x: &Vector<D>) -> (f64, Vector<D>) {
        distance_normal_of(self.eval(x))
    }

    /// Project `x` onto the surface `f = 0` by Newton steps along the gradient,
    /// `x <- x - f grad f / |grad f|^2` (SPEC, precomputation step 1). Returns `None` when
    /// the iteration does not reach `|f| / |grad f| < tol` within `max_iter` steps.
    fn project(&self, x: &Vector<D>, tol: f64, max_iter: usize) -> Option<Vector<D>> {
        self.project_from(x, self.eval(x), tol, max_iter)
    }

    /// [`ImplicitField::project`] when `at_x = self.eval(x)` is already known (saves
    /// that evaluation; the result is the same).
    fn project_from(
        &self,
        x: &Vector<D>,
        at_x: (f64, Vector<D>),
        tol: f64,
        max_iter: usize,
    ) -> Option<Vector<D>> {
        self.project_with_value(x, at_x, tol, max_iter)
            .map(|(p, _)| p)
    }

    /// [`ImplicitField::project_from`] that also returns the value and gradient at the
    /// projected point (its last evaluation: a caller that needs them there saves one).
    fn project_with_value(
        &self,
        x: &Vector<D>,
        at_x: (f64, Vector<D>),
        tol: f64,
        max_iter: usize,
    ) -> Option<(Vector<D>, (f64, Vector<D>))> {
        let mut p = *x;
        for k in 0..max_iter {
            let (f, g) = if k == 0 { at_x } else { self.eval(&p) };
            let g2 = g.norm_squared();
            if g2 == 0.0 || !g2.is_finite() {
                return None;
            }
            if f.abs() / g2.sqrt() < tol {
                return Some((p, (f, g)));
            }
            p -= g * (f / g2);
        }
        let (f, g) = if max_iter == 0 { at_x } else { self.eval(&p) };
        (f.abs() / g.norm() < tol).then_some((p, (f, g)))
    }
}

/// [`ImplicitField::distance_normal`] from the value and gradient `(f, grad f)` at the point.
pub fn distance_normal_of<const D: usize>((f, g): (f64, Vector<D>)) -> (f64, Vector<D>) {
    let norm = g.norm();
    if norm > 0.0 && norm.is_finite() {
        (f.abs() / norm, g / norm)
    } else {
        (f64::INFINITY, Vector::<D>::zeros())
    }
}

/// Any closure returning value and gradient is a field (handy in tests).
impl<const D: usize, F> ImplicitField<D> for F
where
    F: Fn(&Vector<D>) -> (f64, Vector<D>) + Sync,
{
    fn eval(&self, x: &Vector<D>) -> (f64, Vector<D>) {
        self(x)
    }
}

/// An axis-aligned box.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb<const D: usize> {
    pub min: Vector<D>,
    pub max: Vector<D>,
}

impl<const D: usize> Aabb<D> {
    pub fn new(min: Vector<D>, max: Vector<D>) -> Self {
        Self { min, max }
    }

    /// The box grown by `margin` on every side.
    pub fn inflated(&self, margin: f64) -> Self {
        Self {
            min: self.min.add_scalar(-margin),
            max: self.max.add_scalar(margin),
        }
    }

    pub fn contains(&self, x: &Vector<D>) -> bool {
        (0..D).all(|k| x[k] >= self.min[k] && x[k] <= self.max[k])
    }

    pub fn extent(&self) -> Vector<D> {
        self.max - self.min
    }
}
