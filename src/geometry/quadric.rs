//! Polynomials of degree at most two in the coordinates, `q(x) = c + b.x + x.A x`: the
//! form of a wall expression that is a quadric once its parameters are fixed (the paper's
//! circle `r^2 - x^2 - y^2`, spheres, ellipses, cylinders, planes).
//!
//! A [`super::tape::Tape`] whose expression reads the coordinates only through sums,
//! differences, products, quotients by terms free of them and squares, to degree two, is
//! evaluated from these coefficients: one pass of `D (D + 3) / 2` products for the value
//! and gradient, instead of a closure call per node of the expression's tree (about 120
//! instructions per point on the paper's circle). The expanded form rounds differently
//! from the tree (`(x - a)^2` becomes `x^2 - 2 a x + a^2`): the value agrees to a few units
//! of rounding of the largest term.

use super::Vector;

/// `c + sum_i b_i x_i + sum_{i <= j} a_ij x_i x_j`, with its degree as built (the
/// structure's, whatever the coefficients' values).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Quadric<const D: usize> {
    degree: u8,
    c: f64,
    b: [f64; D],
    /// `a[i][j]` for `i <= j` (zero below the diagonal): the coefficient of `x_i x_j`.
    a: [[f64; D]; D],
}

impl<const D: usize> Quadric<D> {
    /// The constant `c`.
    pub fn constant(c: f64) -> Self {
        Self {
            degree: 0,
            c,
            b: [0.0; D],
            a: [[0.0; D]; D],
        }
    }

    /// The coordinate `x_k`.
    pub fn coordinate(k: usize) -> Self {
        let mut b = [0.0; D];
        b[k] = 1.0;
        Self {
            degree: 1,
            b,
            ..Self::constant(0.0)
        }
    }

    /// The value when the polynomial is a constant (degree 0).
    pub fn as_constant(&self) -> Option<f64> {
        (self.degree == 0).then_some(self.c)
    }

    fn map(&self, f: impl Fn(f64) -> f64) -> Self {
        Self {
            degree: self.degree,
            c: f(self.c),
            b: self.b.map(&f),
            a: self.a.map(|row| row.map(&f)),
        }
    }

    fn zip(&self, o: &Self, f: impl Fn(f64, f64) -> f64) -> Self {
        Self {
            degree: self.degree.max(o.degree),
            c: f(self.c, o.c),
            b: std::array::from_fn(|i| f(self.b[i], o.b[i])),
            a: std::array::from_fn(|i| std::array::from_fn(|j| f(self.a[i][j], o.a[i][j]))),
        }
    }

    pub fn neg(&self) -> Self {
        self.map(|v| -v)
    }

    pub fn add(&self, o: &Self) -> Self {
        self.zip(o, |p, q| p + q)
    }

    pub fn sub(&self, o: &Self) -> Self {
        self.zip(o, |p, q| p - q)
    }

    /// The product, when its degree is at most two.
    pub fn mul(&self, o: &Self) -> Option<Self> {
        match (self.as_constant(), o.as_constant()) {
            (Some(s), _) => Some(o.map(|v| s * v)),
            (_, Some(t)) => Some(self.map(|v| v * t)),
            _ if self.degree == 1 && o.degree == 1 => {
                let (p, q) = (self, o);
                let mut a = [[0.0; D]; D];
                for (i, row) in a.iter_mut().enumerate() {
                    for (j, aij) in row.iter_mut().enumerate().skip(i) {
                        *aij = if i == j {
                            p.b[i] * q.b[i]
                        } else {
                            p.b[i] * q.b[j] + p.b[j] * q.b[i]
                        };
                    }
                }
                Some(Self {
                    degree: 2,
                    c: p.c * q.c,
                    b: std::array::from_fn(|i| p.c * q.b[i] + p.b[i] * q.c),
                    a,
                })
            }
            _ => None,
        }
    }

    /// The quotient by `o`, when `o` is a constant.
    pub fn div(&self, o: &Self) -> Option<Self> {
        let t = o.as_constant()?;
        Some(self.map(|v| v / t))
    }

    /// Value and gradient at `x`.
    #[inline]
    pub fn eval(&self, x: &Vector<D>) -> (f64, Vector<D>) {
        let mut f = self.c;
        let mut g = Vector::<D>::from(self.b);
        for i in 0..D {
            let mut inner = self.b[i];
            for j in i..D {
                let a = self.a[i][j];
                inner += a * x[j];
                g[i] += a * x[j];
                g[j] += a * x[i];
            }
            f += x[i] * inner;
        }
        (f, g)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::vector;

    #[test]
    fn value_and_gradient_of_an_expanded_ellipse() {
        // 2 (x - 0.3)^2 + x y - 1, expanded: 2 x^2 - 1.2 x + x y + (0.18 - 1).
        let x = Quadric::<2>::coordinate(0);
        let y = Quadric::<2>::coordinate(1);
        let shifted = x.sub(&Quadric::constant(0.3));
        let q = Quadric::constant(2.0)
            .mul(&shifted.mul(&shifted).unwrap())
            .unwrap()
            .add(&x.mul(&y).unwrap())
            .sub(&Quadric::constant(1.0));
        let p = vector![0.7, -0.4];
        let (f, g) = q.eval(&p);
        let exact = 2.0 * (0.7f64 - 0.3).powi(2) + 0.7 * -0.4 - 1.0;
        assert!((f - exact).abs() < 1e-15, "{f} against {exact}");
        let grad = vector![4.0 * (0.7 - 0.3) - 0.4, 0.7];
        assert!((g - grad).norm() < 1e-15, "{g} against {grad}");
    }

    #[test]
    fn a_cubic_is_no_quadric() {
        let x = Quadric::<3>::coordinate(0);
        let square = x.mul(&x).unwrap();
        assert!(square.mul(&x).is_none());
        assert!(x.div(&x).is_none());
        assert_eq!(
            square.mul(&Quadric::constant(0.0)).unwrap().as_constant(),
            None
        );
    }
}
