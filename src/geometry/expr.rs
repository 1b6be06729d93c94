//! User-written wall expressions `f(x, y[, z], params...)`, compiled once with `exmex`.
//!
//! Gradients are symbolic (`exmex` feature `partial`) where `exmex` can differentiate the
//! expression; for operators without a derivative (`abs`, `min`, `max`, `atan2`, `floor`,
//! ...) and wherever the symbolic derivative is not finite, a central difference is used.

use exmex::prelude::*;
use exmex::FlatEx;
use std::sync::Arc;

use super::params::Params;
use super::tape::Tape;
use super::Vector;

/// What one positional `exmex` variable stands for.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Slot {
    Coord(usize),
    Param(usize),
}

/// How the derivative with respect to one coordinate is obtained.
#[derive(Clone, Debug)]
enum Partial {
    /// The expression does not mention this coordinate.
    Zero,
    Symbolic(Arc<FlatEx<f64>>),
    Numeric,
}

/// A compiled expression field. Its sign convention is whatever the user wrote; walls
/// expect `f > 0` inside the fluid. It is not, in general, a distance function.
#[derive(Clone, Debug)]
pub struct Expr<const D: usize> {
    text: String,
    /// Shared: a `FlatEx` is ~20 kB of inline small-vectors and never changes after the
    /// parse, and a wall is cloned at every parameter change (`WallDriver::limit` and
    /// `set_params`), which copied it and its partials.
    f: Arc<FlatEx<f64>>,
    slots: Vec<Slot>,
    partials: Vec<Partial>,
    /// The expression compiled to a tape (value and gradient in one pass), when it reads
    /// the text and agrees with `exmex` at the check points.
    tape: Option<Tape<D>>,
}

/// Why an expression could not be compiled.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ExprError {
    #[error("cannot parse expression `{text}`: {message}")]
    Parse { text: String, message: String },
    #[error("unknown variable `{name}` in expression `{text}` (coordinates: {coords}; parameters: {known})")]
    UnknownVariable {
        name: String,
        text: String,
        coords: String,
        known: String,
    },
}

const COORDS: [&str; 3] = ["x", "y", "z"];

impl<const D: usize> Expr<D> {
    /// Parse `text`, resolve its variables to coordinates (`x`, `y`, and `z` in 3D) or
    /// parameters of `params`, and prepare the partial derivatives.
    pub fn new(text: &str, params: &Params) -> Result<Self, ExprError> {
        let f = exmex::parse::<f64>(text).map_err(|e| ExprError::Parse {
            text: text.to_string(),
            message: e.to_string(),
        })?;
        let coords = &COORDS[..D.min(3)];
        let mut slots = Vec::new();
        for name in f.var_names() {
            let slot = if let Some(k) = coords.iter().position(|c| c == name) {
                Slot::Coord(k)
            } else if let Some(i) = params.index(name) {
                Slot::Param(i)
            } else {
                return Err(ExprError::UnknownVariable {
                    name: name.clone(),
                    text: text.to_string(),
                    coords: coords.join(", "),
                    known: params.known(),
                });
            };
            slots.push(slot);
        }
        let partials = (0..D)
            .map(|k| match slots.iter().position(|s| *s == Slot::Coord(k)) {
                None => Partial::Zero,
                Some(var) => match f.clone().partial(var) {
                    Ok(df) => Partial::Symbolic(Arc::new(df)),
                    Err(_) => Partial::Numeric,
                },
            })
            .collect();
        let names = f.var_names().to_vec();
        // The tape reads a coordinate from the point and a parameter from the parameters'
        // values: its slots are the parameters' indices.
        let tape = Tape::compile(text, |name| {
            Some(match slots[names.iter().position(|n| n == name)?] {
                Slot::Coord(k) => (k, Some(k)),
                Slot::Param(i) => (i, None),
            })
        });
        let mut e = Self {
            text: text.to_string(),
            f: Arc::new(f),
            slots,
            partials,
            tape: None,
        };
        e.tape = tape.filter(|t| e.gradient_checks(t, params.values()));
        Ok(e)
    }

    /// The check points: a lattice of odd multiples of `1.5 / 7` over `[-1.5, 1.5]^D`,
    /// shifted per axis so that no point is symmetric.
    fn check_points() -> impl Iterator<Item = Vector<D>> {
        (0..64usize).map(|i| {
            Vector::<D>::from_fn(|k, _| {
                let m = (i * (2 * k + 3) + 5 * k) % 8;
                (2.0 * m as f64 - 7.0 + 0.37 * (k as f64 + 1.0)) * 1.5 / 7.0
            })
        })
    }

    /// Whether `tape`'s gradient matches the central difference of its value at the check
    /// points with the parameters' current values (where both are finite): a guard on the
    /// tape's derivative rules.
    fn gradient_checks(&self, tape: &Tape<D>, params: &[f64]) -> bool {
        let value = |x: &Vector<D>| tape.eval(x, params);
        Self::check_points().all(|x| {
            let (_, g) = value(&x);
            (0..D).all(|k| {
                let h = 1e-6 * x[k].abs().max(1.0);
                let (mut hi, mut lo) = (x, x);
                hi[k] += h;
                lo[k] -= h;
                let fd = (value(&hi).0 - value(&lo).0) / (hi[k] - lo[k]);
                close(g[k], fd, 1e-5)
            })
        })
    }

    /// Whether the expression runs on its compiled tape (else on `exmex`).
    pub fn is_compiled(&self) -> bool {
        self.tape.is_some()
    }

    /// The source text.
    pub fn text(&self) -> &str {
        &self.text
    }

    /// Indices of the parameters the expression reads.
    pub fn param_indices(&self) -> impl Iterator<Item = usize> + '_ {
        self.slots.iter().filter_map(|s| match s {
            Slot::Param(i) => Some(*i),
            Slot::Coord(_) => None,
        })
    }

    fn fill(&self, x: &Vector<D>, params: &[f64], vars: &mut [f64]) {
        for (v, slot) in vars.iter_mut().zip(&self.slots) {
            *v = match *slot {
                Slot::Coord(k) => x[k],
                Slot::Param(i) => params[i],
            };
        }
    }

    fn run(ex: &FlatEx<f64>, vars: &[f64]) -> f64 {
        ex.eval(vars).unwrap_or(f64::NAN)
    }

    /// Value and gradient at `x` with the given parameter values: from the tape, or from
    /// `exmex` where the tape's gradient is not finite (a kink, `sqrt` at 0) or there is
    /// no tape.
    pub fn eval(&self, x: &Vector<D>, params: &[f64]) -> (f64, Vector<D>) {
        if let Some(tape) = &self.tape {
            let (f, g) = tape.eval(x, params);
            if g.iter().all(|c| c.is_finite()) {
                return (f, g);
            }
        }
        self.interpreted(x, params)
    }

    /// [`Expr::eval`] with the parameters' values fixed to `params`: the tape with them
    /// folded in ([`Tape::fixed`]), the same bits.
    pub fn fixed(&self, params: &[f64]) -> impl Fn(&Vector<D>) -> (f64, Vector<D>) + Send + Sync {
        let tape = self.tape.as_ref().map(|t| t.fixed(params));
        let (expr, params) = (self.clone(), params.to_vec());
        move |x| {
            if let Some(tape) = &tape {
                let (f, g) = tape(x);
                if g.iter().all(|c| c.is_finite()) {
                    return (f, g);
                }
            }
            expr.interpreted(x, &params)
        }
    }

    /// [`Expr::eval`] by `exmex`: the value and each partial derivative.
    fn interpreted(&self, x: &Vector<D>, params: &[f64]) -> (f64, Vector<D>) {
        let n = self.slots.len();
        let mut stack = [0.0; 16];
        let mut heap = Vec::new();
        let vars: &mut [f64] = if n <= stack.len() {
            &mut stack[..n]
        } else {
            heap.resize(n, 0.0);
            &mut heap
        };
        self.fill(x, params, vars);
        let value = Self::run(&self.f, vars);
        let mut grad = Vector::<D>::zeros();
        for (k, partial) in self.partials.iter().enumerate() {
            grad[k] = match partial {
                Partial::Zero => 0.0,
                Partial::Symbolic(df) => {
                    let g = Self::run(df, vars);
                    if g.is_finite() {
                        g
                    } else {
                        self.central_difference(x, params, k, vars)
                    }
                }
                Partial::Numeric => self.central_difference(x, params, k, vars),
            };
        }
        (value, grad)
    }

    /// `(f(x + h e_k) - f(x - h e_k)) / 2h`; leaves `vars` filled for `x`.
    fn central_difference(&self, x: &Vector<D>, params: &[f64], k: usize, vars: &mut [f64]) -> f64 {
        let h = 1e-6 * x[k].abs().max(1.0);
        let mut xs = *x;
        xs[k] = x[k] + h;
        let hi = xs[k];
        self.fill(&xs, params, vars);
        let f_hi = Self::run(&self.f, vars);
        xs[k] = x[k] - h;
        let lo = xs[k];
        self.fill(&xs, params, vars);
        let f_lo = Self::run(&self.f, vars);
        self.fill(x, params, vars);
        (f_hi - f_lo) / (hi - lo)
    }
}

/// Whether `p` is within `tol` (relative) of `q`; two non-finite numbers are.
fn close(p: f64, q: f64, tol: f64) -> bool {
    (!p.is_finite() && !q.is_finite()) || (p - q).abs() <= tol * (1.0 + q.abs())
}

impl<const D: usize> PartialEq for Expr<D> {
    fn eq(&self, other: &Self) -> bool {
        self.text == other.text && self.slots == other.slots
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::vector;

    fn params() -> Params {
        Params::new()
            .with("radius", 0.5)
            .unwrap()
            .with("a", 2.0)
            .unwrap()
    }

    fn check_fd<const D: usize>(e: &Expr<D>, x: Vector<D>, p: &[f64]) {
        let (_, g) = e.eval(&x, p);
        for k in 0..D {
            let h = 1e-5;
            let mut xp = x;
            xp[k] += h;
            let mut xm = x;
            xm[k] -= h;
            let fd = (e.eval(&xp, p).0 - e.eval(&xm, p).0) / (2.0 * h);
            assert!(
                (fd - g[k]).abs() < 1e-6,
                "{} d/dx{k}: {} vs {fd}",
                e.text(),
                g[k]
            );
        }
    }

    #[test]
    fn circle_expression() {
        let p = params();
        let e = Expr::<2>::new("radius^2 - x^2 - y^2", &p).unwrap();
        let (f, g) = e.eval(&vector![-0.3, 0.2], p.values());
        assert!((f - (0.25 - 0.09 - 0.04)).abs() < 1e-14);
        assert!((g - vector![0.6, -0.4]).norm() < 1e-12, "{g}");
        check_fd(&e, vector![-0.3, 0.2], p.values());
        // parameters are read at evaluation time
        let (f, _) = e.eval(&vector![0.0, 0.0], &[1.0, 2.0]);
        assert!((f - 1.0).abs() < 1e-14);
    }

    #[test]
    fn gradients_3d_and_fallbacks() {
        let p = params();
        let x = vector![0.3, -0.7, 1.1];
        for text in [
            "a*sin(x)*cos(y) - z^3 + radius",
            "exp(-x^2) * y + z / a",
            "abs(x) + max(y, z) - radius",
            "atan2(y, x) - z",
            "sqrt(x^2 + y^2) - radius",
        ] {
            let e = Expr::<3>::new(text, &p).unwrap();
            check_fd(&e, x, p.values());
        }
        // no coordinate at all
        let e = Expr::<3>::new("a - radius", &p).unwrap();
        assert_eq!(e.eval(&x, p.values()), (1.5, Vector::<3>::zeros()));
    }

    /// The compiled tape gives `exmex`'s value and gradient away from the check points
    /// too, with `exmex`'s rule that a unary minus binds before `^` (`-x^2` is `x^2`).
    #[test]
    fn the_tape_reads_exmex_expressions_with_their_values() {
        let p = params();
        let texts = [
            "radius^2 - x^2 - y^2 - z^2",
            "-x^2 + 1 - y / a / 2 * z",
            "a*sin(x)*cos(y) - z^3 + radius",
            "exp(-x^2) * y + z / a - 2^a",
            "abs(x) + max(y, z) - min(radius, x * 0.25)",
            "atan2(y, x) - z + PI * tanh(z) - log10(a) + x^radius",
            "sqrt(x^2 + y^2) - radius - -z",
        ];
        for text in texts {
            let e = Expr::<3>::new(text, &p).unwrap();
            assert!(e.is_compiled(), "`{text}` stayed with exmex");
            let mut rng = crate::rng::SplitMix64::new(7);
            for _ in 0..200 {
                let x = Vector::<3>::from_fn(|_, _| rng.uniform(0.2, 1.0));
                let (f, _) = e.eval(&x, p.values());
                let (fi, _) = e.interpreted(&x, p.values());
                assert!(
                    (f - fi).abs() <= 1e-12 * (1.0 + fi.abs()),
                    "`{text}`: {f} vs {fi}"
                );
                check_fd(&e, x, p.values());
            }
        }
        // exmex 0.21 reads `sqrt(x^2 + y^2 + 1.5)` as `x^2 + sqrt(y^2 + 1.5)`; the tape
        // reads it as written.
        let e = Expr::<3>::new("sqrt(x^2 + y^2 + 1.5) - radius", &p).unwrap();
        let x = vector![0.4, 0.5, 0.7];
        assert!((e.eval(&x, p.values()).0 - ((1.91f64).sqrt() - 0.5)).abs() < 1e-15);
        assert!((e.interpreted(&x, p.values()).0 - (0.16 + (1.75f64).sqrt() - 0.5)).abs() < 1e-15);
        let e = Expr::<2>::new("-x^2 + 1", &p).unwrap();
        assert_eq!(e.eval(&vector![0.5, 0.0], p.values()).0, 1.25);
        // Text the tape does not read runs on exmex as before.
        let e = Expr::<2>::new("(y) atan2 (x)", &p).unwrap();
        assert!(!e.is_compiled());
        let (f, _) = e.eval(&vector![1.0, 1.0], p.values());
        assert!((f - std::f64::consts::FRAC_PI_4).abs() < 1e-15);
    }

    #[test]
    fn errors() {
        let p = params();
        let e = Expr::<2>::new("radus^2 - x^2", &p).unwrap_err();
        assert!(e.to_string().contains("`radus`"), "{e}");
        let e = Expr::<2>::new("radius - z", &p).unwrap_err();
        assert!(matches!(e, ExprError::UnknownVariable { ref name, .. } if name == "z"));
        let e = Expr::<2>::new("x + (y", &p).unwrap_err();
        assert!(matches!(e, ExprError::Parse { .. }), "{e}");
    }
}
