//! A wall expression compiled once to a tape: a list of instructions in evaluation order,
//! each computing its value and its gradient with respect to the coordinates (forward-mode
//! differentiation), so one pass gives `f` and `grad f` together. The instructions run as a
//! tree of closures ([`Tape`]), with the parameters' values folded in for a wall
//! ([`Tape::fixed`]); an expression that is a quadric in the coordinates runs from its
//! coefficients instead (`quadric.rs`).
//!
//! The `exmex` interpreter ([`super::Expr`]) evaluates the expression and each partial
//! derivative separately (`1 + D` passes, each copying its node list), which cost about a
//! quarter of a 3D step on an expression wall (issue 14). The tape reads the grammar of
//! `exmex`'s default operators with its rules (binary priorities `^` 4, `/` 3, `*` 2, `-` 1,
//! `+` 0, left to right at equal priority; unary operators, `-x` and `sin(x)`, bind to the
//! operand that follows them before any binary operator, so `-x^2` is `(-x)^2`); `atan2`,
//! `min` and `max` are read in call form `min(a, b)`. [`super::Expr`] keeps a tape whose
//! gradient passes its check against central differences; text the tape does not read stays
//! with `exmex` (`docs/case-files.md`, `expr`).

use super::quadric::Quadric;
use super::Vector;

/// A one-argument function of `exmex`'s default operators.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Fun {
    Abs,
    Signum,
    Sin,
    Cos,
    Tan,
    Asin,
    Acos,
    Atan,
    Sinh,
    Cosh,
    Tanh,
    Asinh,
    Acosh,
    Atanh,
    Floor,
    Round,
    Ceil,
    Trunc,
    Fract,
    Exp,
    Sqrt,
    Cbrt,
    Ln,
    Log2,
    Log10,
}

impl Fun {
    fn named(name: &str) -> Option<Self> {
        Some(match name {
            "abs" => Self::Abs,
            "signum" => Self::Signum,
            "sin" => Self::Sin,
            "cos" => Self::Cos,
            "tan" => Self::Tan,
            "asin" => Self::Asin,
            "acos" => Self::Acos,
            "atan" => Self::Atan,
            "sinh" => Self::Sinh,
            "cosh" => Self::Cosh,
            "tanh" => Self::Tanh,
            "asinh" => Self::Asinh,
            "acosh" => Self::Acosh,
            "atanh" => Self::Atanh,
            "floor" => Self::Floor,
            "round" => Self::Round,
            "ceil" => Self::Ceil,
            "trunc" => Self::Trunc,
            "fract" => Self::Fract,
            "exp" => Self::Exp,
            "sqrt" => Self::Sqrt,
            "cbrt" => Self::Cbrt,
            "ln" | "log" => Self::Ln,
            "log2" => Self::Log2,
            "log10" => Self::Log10,
            _ => return None,
        })
    }

    /// The value `f(a)` and the derivative `f'(a)`.
    fn apply(self, a: f64) -> (f64, f64) {
        match self {
            Self::Abs => (a.abs(), a.signum()),
            Self::Signum => (a.signum(), 0.0),
            Self::Sin => (a.sin(), a.cos()),
            Self::Cos => (a.cos(), -a.sin()),
            Self::Tan => {
                let t = a.tan();
                (t, 1.0 + t * t)
            }
            Self::Asin => (a.asin(), 1.0 / (1.0 - a * a).sqrt()),
            Self::Acos => (a.acos(), -1.0 / (1.0 - a * a).sqrt()),
            Self::Atan => (a.atan(), 1.0 / (1.0 + a * a)),
            Self::Sinh => (a.sinh(), a.cosh()),
            Self::Cosh => (a.cosh(), a.sinh()),
            Self::Tanh => {
                let t = a.tanh();
                (t, 1.0 - t * t)
            }
            Self::Asinh => (a.asinh(), 1.0 / (a * a + 1.0).sqrt()),
            Self::Acosh => (a.acosh(), 1.0 / (a * a - 1.0).sqrt()),
            Self::Atanh => (a.atanh(), 1.0 / (1.0 - a * a)),
            Self::Floor => (a.floor(), 0.0),
            Self::Round => (a.round(), 0.0),
            Self::Ceil => (a.ceil(), 0.0),
            Self::Trunc => (a.trunc(), 0.0),
            Self::Fract => (a.fract(), 1.0),
            Self::Exp => {
                let e = a.exp();
                (e, e)
            }
            Self::Sqrt => {
                let s = a.sqrt();
                (s, 0.5 / s)
            }
            Self::Cbrt => {
                let c = a.cbrt();
                (c, 1.0 / (3.0 * c * c))
            }
            Self::Ln => (a.ln(), 1.0 / a),
            Self::Log2 => (a.log2(), 1.0 / (a * std::f64::consts::LN_2)),
            Self::Log10 => (a.log10(), 1.0 / (a * std::f64::consts::LN_10)),
        }
    }
}

/// One instruction; operands are indices of earlier instructions.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Op {
    Const(f64),
    Coord(usize),
    /// A variable slot that is not a coordinate (a parameter, constant during a pass).
    Slot(usize),
    Neg(usize),
    Add(usize, usize),
    Sub(usize, usize),
    Mul(usize, usize),
    Div(usize, usize),
    /// `a^n` for an integer literal `n`.
    PowI(usize, i32),
    /// `a^b` with `b` free of the coordinates.
    PowConst(usize, usize),
    Pow(usize, usize),
    Fun(Fun, usize),
    Atan2(usize, usize),
    Min(usize, usize),
    Max(usize, usize),
}

/// A compiled expression. Its variables are coordinates, read from the point, or slots
/// (parameters), read from the slot values given to [`Tape::eval`].
///
/// The instructions are built once into a tree of closures ([`Node`]): a subtree free of
/// the coordinates computes its value alone, the others their value and gradient, so an
/// evaluation needs neither a register file nor a dispatch per instruction (a register
/// tape interpreted per point cost about 470 instructions on the paper's circle, the tree
/// with its parameters folded in about 120).
///
/// An expression that is a polynomial of degree at most two in the coordinates (a
/// quadric: the paper's circle, spheres, ellipses) is evaluated from its coefficients
/// instead ([`Quadric`]), by [`Tape::eval`] and [`Tape::fixed`] alike.
#[derive(Clone)]
pub struct Tape<const D: usize> {
    ops: Vec<Op>,
    root: Dual<D>,
    /// The expression is a quadric whatever the slots' values.
    quadric: bool,
}

impl<const D: usize> std::fmt::Debug for Tape<D> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Tape").field("ops", &self.ops).finish()
    }
}

impl<const D: usize> PartialEq for Tape<D> {
    fn eq(&self, other: &Self) -> bool {
        self.ops == other.ops
    }
}

/// A value and its gradient with respect to the coordinates.
type Vg<const D: usize> = (f64, [f64; D]);
/// A subtree that reads the coordinates: its value and gradient at `x` with the slots.
type Dual<const D: usize> = std::sync::Arc<dyn Fn(&Vector<D>, &[f64]) -> Vg<D> + Send + Sync>;
/// A subtree free of the coordinates: its value alone (its gradient is zero).
type Value = std::sync::Arc<dyn Fn(&[f64]) -> f64 + Send + Sync>;

/// A compiled subtree.
#[derive(Clone)]
enum Node<const D: usize> {
    /// Free of the coordinates and of the slots, folded to its value.
    Const(f64),
    Value(Value),
    Dual(Dual<D>),
}

impl<const D: usize> Node<D> {
    /// As a subtree free of the coordinates (`None` when it reads them).
    fn value(self) -> Option<Value> {
        match self {
            Self::Const(c) => Some(std::sync::Arc::new(move |_| c)),
            Self::Value(v) => Some(v),
            Self::Dual(_) => None,
        }
    }

    /// As a subtree with a gradient (zero for a value).
    fn dual(self) -> Dual<D> {
        match self {
            Self::Dual(d) => d,
            Self::Const(c) => std::sync::Arc::new(move |_, _| (c, [0.0; D])),
            Self::Value(v) => std::sync::Arc::new(move |_, s| (v(s), [0.0; D])),
        }
    }
}

/// `value(a)` with the gradient `d(a) * grad a` of a one-operand instruction.
fn unary<const D: usize>(
    a: Node<D>,
    value: impl Fn(f64) -> f64 + Send + Sync + 'static,
    with_derivative: impl Fn(f64) -> (f64, f64) + Send + Sync + 'static,
) -> Node<D> {
    match a {
        Node::Const(a) => Node::Const(value(a)),
        Node::Value(a) => Node::Value(std::sync::Arc::new(move |s| value(a(s)))),
        Node::Dual(a) => Node::Dual(std::sync::Arc::new(move |x, s| {
            let (va, ga) = a(x, s);
            let (v, d) = with_derivative(va);
            (v, ga.map(|p| d * p))
        })),
    }
}

/// A two-operand instruction: `value(a, b)` when both are free of the coordinates, else
/// `dual((va, ga), (vb, gb))`.
fn binary<const D: usize>(
    a: Node<D>,
    b: Node<D>,
    value: impl Fn(f64, f64) -> f64 + Send + Sync + 'static,
    dual: impl Fn(Vg<D>, Vg<D>) -> Vg<D> + Send + Sync + 'static,
) -> Node<D> {
    match (a, b) {
        (Node::Const(a), Node::Const(b)) => Node::Const(value(a, b)),
        // A constant operand is captured, not called.
        (Node::Dual(a), Node::Const(b)) => Node::Dual(std::sync::Arc::new(move |x, s| {
            dual(a(x, s), (b, [0.0; D]))
        })),
        (Node::Const(a), Node::Dual(b)) => Node::Dual(std::sync::Arc::new(move |x, s| {
            dual((a, [0.0; D]), b(x, s))
        })),
        (Node::Dual(a), b) => {
            let b = b.dual();
            Node::Dual(std::sync::Arc::new(move |x, s| dual(a(x, s), b(x, s))))
        }
        (a, Node::Dual(b)) => {
            let a = a.dual();
            Node::Dual(std::sync::Arc::new(move |x, s| dual(a(x, s), b(x, s))))
        }
        (a, b) => {
            let (a, b) = (a.value(), b.value());
            let (a, b) = (a.expect("free of x"), b.expect("free of x"));
            Node::Value(std::sync::Arc::new(move |s| value(a(s), b(s))))
        }
    }
}

/// The compiled subtree of instruction `i`; with `fixed`, the slots' values are fixed to
/// them and folded in.
fn build<const D: usize>(ops: &[Op], i: usize, fixed: Option<&[f64]>) -> Node<D> {
    let node = |j: usize| build::<D>(ops, j, fixed);
    match ops[i] {
        Op::Const(c) => Node::Const(c),
        Op::Slot(k) => match fixed {
            Some(values) => Node::Const(values[k]),
            None => Node::Value(std::sync::Arc::new(move |s| s[k])),
        },
        Op::Coord(k) => {
            let mut e = [0.0; D];
            e[k] = 1.0;
            Node::Dual(std::sync::Arc::new(move |x, _| (x[k], e)))
        }
        Op::Neg(a) => unary(node(a), |a| -a, |a| (-a, -1.0)),
        Op::Add(a, b) => binary(
            node(a),
            node(b),
            |a, b| a + b,
            |(va, ga), (vb, gb)| (va + vb, zip(&ga, &gb, |p, q| p + q)),
        ),
        Op::Sub(a, b) => binary(
            node(a),
            node(b),
            |a, b| a - b,
            |(va, ga), (vb, gb)| (va - vb, zip(&ga, &gb, |p, q| p - q)),
        ),
        Op::Mul(a, b) => binary(
            node(a),
            node(b),
            |a, b| a * b,
            |(va, ga), (vb, gb)| (va * vb, zip(&ga, &gb, |p, q| p * vb + va * q)),
        ),
        Op::Div(a, b) => binary(
            node(a),
            node(b),
            |a, b| a / b,
            |(va, ga), (vb, gb)| {
                let q = va / vb;
                (q, zip(&ga, &gb, |p, r| (p - q * r) / vb))
            },
        ),
        // The common squares and cubes without the exponent's dispatch (the same bits).
        Op::PowI(a, 2) => unary(node(a), |a| a * a, |a| (a * a, 2.0 * a)),
        Op::PowI(a, 3) => unary(node(a), |a| a * a * a, |a| (a * a * a, 3.0 * (a * a))),
        Op::PowI(a, k) => unary(
            node(a),
            move |a| pow_int(a, k),
            move |a| (pow_int(a, k), f64::from(k) * pow_int(a, k - 1)),
        ),
        Op::PowConst(a, b) => binary(node(a), node(b), f64::powf, |(va, ga), (vb, _)| {
            let d = vb * va.powf(vb - 1.0);
            (va.powf(vb), ga.map(|p| d * p))
        }),
        Op::Pow(a, b) => binary(node(a), node(b), f64::powf, |(va, ga), (vb, gb)| {
            let val = va.powf(vb);
            let da = vb * va.powf(vb - 1.0);
            let db = val * va.ln();
            (val, zip(&ga, &gb, |p, q| da * p + db * q))
        }),
        Op::Fun(f, a) => unary(node(a), move |a| f.apply(a).0, move |a| f.apply(a)),
        Op::Atan2(a, b) => binary(node(a), node(b), f64::atan2, |(y, gy), (xx, gx)| {
            let r2 = y * y + xx * xx;
            (y.atan2(xx), zip(&gy, &gx, |p, q| (xx * p - y * q) / r2))
        }),
        Op::Min(a, b) => binary(node(a), node(b), min_of, |a, b| {
            if a.0 <= b.0 || b.0.is_nan() {
                a
            } else {
                b
            }
        }),
        Op::Max(a, b) => binary(node(a), node(b), max_of, |a, b| {
            if a.0 >= b.0 || b.0.is_nan() {
                a
            } else {
                b
            }
        }),
    }
}

/// `exmex`'s `min`: `a` unless `b` is smaller (`a` when `b` is NaN).
fn min_of(a: f64, b: f64) -> f64 {
    if a <= b || b.is_nan() {
        a
    } else {
        b
    }
}

/// `exmex`'s `max`: `a` unless `b` is larger (`a` when `b` is NaN).
fn max_of(a: f64, b: f64) -> f64 {
    if a >= b || b.is_nan() {
        a
    } else {
        b
    }
}

/// Instruction `i` as a polynomial of degree at most two in the coordinates, with the
/// slots' values `slots` ([`Quadric`]); `None` when it is not one. A subterm free of the
/// coordinates is a constant of the tree's value (the same operations).
fn quadric_of<const D: usize>(ops: &[Op], i: usize, slots: &[f64]) -> Option<Quadric<D>> {
    let q = |j: usize| quadric_of::<D>(ops, j, slots);
    let c = |j: usize| q(j)?.as_constant();
    let constant = |v: f64| Some(Quadric::constant(v));
    match ops[i] {
        Op::Const(v) => constant(v),
        Op::Slot(k) => constant(*slots.get(k)?),
        Op::Coord(k) => Some(Quadric::coordinate(k)),
        Op::Neg(a) => Some(q(a)?.neg()),
        Op::Add(a, b) => Some(q(a)?.add(&q(b)?)),
        Op::Sub(a, b) => Some(q(a)?.sub(&q(b)?)),
        Op::Mul(a, b) => q(a)?.mul(&q(b)?),
        Op::Div(a, b) => q(a)?.div(&q(b)?),
        Op::PowI(a, k) => {
            let a = q(a)?;
            match (a.as_constant(), k) {
                (Some(v), _) => constant(pow_int(v, k)),
                (None, 1) => Some(a),
                (None, 2) => a.mul(&a),
                _ => None,
            }
        }
        Op::PowConst(a, b) | Op::Pow(a, b) => constant(c(a)?.powf(c(b)?)),
        Op::Fun(f, a) => constant(f.apply(c(a)?).0),
        Op::Atan2(a, b) => constant(c(a)?.atan2(c(b)?)),
        Op::Min(a, b) => constant(min_of(c(a)?, c(b)?)),
        Op::Max(a, b) => constant(max_of(c(a)?, c(b)?)),
    }
}

impl<const D: usize> Tape<D> {
    /// Compile `text`; `slot_of(name)` gives a variable's slot and whether it is the
    /// coordinate `k` (`Some(Some(k))`), a parameter (`Some(None)`), or unknown (`None`).
    /// `None` when the tape does not read the text (the caller keeps `exmex`).
    pub fn compile(
        text: &str,
        slot_of: impl Fn(&str) -> Option<(usize, Option<usize>)>,
    ) -> Option<Self> {
        let tokens = lex(text)?;
        let mut p = Parser {
            tokens,
            pos: 0,
            ops: Vec::new(),
            slot_of: &slot_of,
        };
        p.binary(0)?;
        if p.pos != p.tokens.len() || p.ops.len() >= u16::MAX as usize {
            return None;
        }
        let last = p.ops.len() - 1;
        let root = build::<D>(&p.ops, last, None).dual();
        // Whether it is a quadric does not depend on the slots' values (the degree is the
        // structure's), so any values tell.
        let slots = 1 + p.ops.iter().fold(0, |m, op| match op {
            Op::Slot(k) => m.max(*k),
            _ => m,
        });
        let quadric = quadric_of::<D>(&p.ops, last, &vec![1.0; slots]).is_some();
        Some(Self {
            ops: p.ops,
            root,
            quadric,
        })
    }

    /// The coefficients with the slots' values `slots`, when the expression is a quadric.
    fn quadric(&self, slots: &[f64]) -> Option<Quadric<D>> {
        self.quadric
            .then(|| quadric_of::<D>(&self.ops, self.ops.len() - 1, slots))
            .flatten()
    }

    /// Value and gradient at coordinates `x` with the slots' values `slots`.
    pub fn eval(&self, x: &Vector<D>, slots: &[f64]) -> (f64, Vector<D>) {
        if let Some(q) = self.quadric(slots) {
            return q.eval(x);
        }
        let (f, g) = (self.root)(x, slots);
        (f, Vector::<D>::from(g))
    }

    /// The tape with the slots' values fixed to `slots` and folded in: the subtrees free
    /// of the coordinates become constants, a quadric its coefficients. It gives
    /// [`Tape::eval`]'s bits with these slots (the same operations in the same order).
    pub fn fixed(&self, slots: &[f64]) -> impl Fn(&Vector<D>) -> (f64, Vector<D>) + Send + Sync {
        enum Fixed<const D: usize> {
            Quadric(Quadric<D>),
            Tree(Dual<D>),
        }
        let fixed = match self.quadric(slots) {
            Some(q) => Fixed::Quadric(q),
            None => Fixed::Tree(build::<D>(&self.ops, self.ops.len() - 1, Some(slots)).dual()),
        };
        move |x| match &fixed {
            Fixed::Quadric(q) => q.eval(x),
            Fixed::Tree(root) => {
                let (f, g) = root(x, &[]);
                (f, Vector::<D>::from(g))
            }
        }
    }
}

fn zip<const D: usize>(a: &[f64; D], b: &[f64; D], f: impl Fn(f64, f64) -> f64) -> [f64; D] {
    std::array::from_fn(|k| f(a[k], b[k]))
}

/// `a^k` by `powi` for small exponents (exact products), `powf` otherwise.
#[inline]
fn pow_int(a: f64, k: i32) -> f64 {
    match k {
        0 => 1.0,
        1 => a,
        2 => a * a,
        3 => a * a * a,
        _ => a.powi(k),
    }
}

#[derive(Clone, Debug, PartialEq)]
enum Tok {
    Num(f64),
    Name(String),
    Op(char),
    Open,
    Close,
    Comma,
}

fn lex(text: &str) -> Option<Vec<Tok>> {
    let chars: Vec<char> = text.chars().collect();
    let mut out = Vec::new();
    let mut i = 0;
    while i < chars.len() {
        let c = chars[i];
        if c.is_whitespace() {
            i += 1;
        } else if c.is_ascii_digit()
            || (c == '.' && chars.get(i + 1).is_some_and(char::is_ascii_digit))
        {
            let start = i;
            while i < chars.len() && (chars[i].is_ascii_digit() || chars[i] == '.') {
                i += 1;
            }
            // An exponent only when digits follow (`2e` is left to `exmex`).
            if i < chars.len() && chars[i] == 'e' {
                let mut j = i + 1;
                if j < chars.len() && (chars[j] == '+' || chars[j] == '-') {
                    j += 1;
                }
                if j < chars.len() && chars[j].is_ascii_digit() {
                    i = j;
                    while i < chars.len() && chars[i].is_ascii_digit() {
                        i += 1;
                    }
                }
            }
            let s: String = chars[start..i].iter().collect();
            out.push(Tok::Num(s.parse().ok()?));
        } else if c.is_alphabetic() || c == '_' {
            let start = i;
            while i < chars.len() && (chars[i].is_alphanumeric() || chars[i] == '_') {
                i += 1;
            }
            out.push(Tok::Name(chars[start..i].iter().collect()));
        } else {
            out.push(match c {
                '+' | '-' | '*' | '/' | '^' => Tok::Op(c),
                '(' => Tok::Open,
                ')' => Tok::Close,
                ',' => Tok::Comma,
                _ => return None,
            });
            i += 1;
        }
    }
    Some(out)
}

struct Parser<'a, F> {
    tokens: Vec<Tok>,
    pos: usize,
    ops: Vec<Op>,
    slot_of: &'a F,
}

/// `exmex`'s priorities of the binary operators.
fn priority(op: char) -> i32 {
    match op {
        '^' => 4,
        '/' => 3,
        '*' => 2,
        '-' => 1,
        _ => 0,
    }
}

impl<F: Fn(&str) -> Option<(usize, Option<usize>)>> Parser<'_, F> {
    fn push(&mut self, op: Op) -> usize {
        self.ops.push(op);
        self.ops.len() - 1
    }

    fn peek(&self) -> Option<&Tok> {
        self.tokens.get(self.pos)
    }

    fn expect(&mut self, t: &Tok) -> Option<()> {
        (self.peek() == Some(t)).then(|| self.pos += 1)
    }

    /// Binary operators of priority at least `min`, left to right.
    fn binary(&mut self, min: i32) -> Option<usize> {
        let mut lhs = self.unary()?;
        while let Some(Tok::Op(op)) = self.peek().cloned() {
            let p = priority(op);
            if p < min {
                break;
            }
            self.pos += 1;
            let rhs = self.binary(p + 1)?;
            lhs = self.combine(op, lhs, rhs);
        }
        Some(lhs)
    }

    fn combine(&mut self, op: char, a: usize, b: usize) -> usize {
        let op = match op {
            '+' => Op::Add(a, b),
            '-' => Op::Sub(a, b),
            '*' => Op::Mul(a, b),
            '/' => Op::Div(a, b),
            _ => match self.ops[b] {
                Op::Const(c) if c.fract() == 0.0 && c.abs() <= 64.0 => Op::PowI(a, c as i32),
                _ if !self.reads_coords(b) => Op::PowConst(a, b),
                _ => Op::Pow(a, b),
            },
        };
        self.push(op)
    }

    /// Whether instruction `i` depends on a coordinate.
    fn reads_coords(&self, i: usize) -> bool {
        match self.ops[i] {
            Op::Const(_) | Op::Slot(_) => false,
            Op::Coord(_) => true,
            Op::Neg(a) | Op::PowI(a, _) | Op::Fun(_, a) => self.reads_coords(a),
            Op::Add(a, b)
            | Op::Sub(a, b)
            | Op::Mul(a, b)
            | Op::Div(a, b)
            | Op::PowConst(a, b)
            | Op::Pow(a, b)
            | Op::Atan2(a, b)
            | Op::Min(a, b)
            | Op::Max(a, b) => self.reads_coords(a) || self.reads_coords(b),
        }
    }

    /// Unary operators bind to the operand that follows them, before any binary one.
    fn unary(&mut self) -> Option<usize> {
        match self.peek()?.clone() {
            Tok::Op('-') => {
                self.pos += 1;
                let a = self.unary()?;
                Some(self.push(Op::Neg(a)))
            }
            Tok::Op('+') => {
                self.pos += 1;
                self.unary()
            }
            Tok::Num(c) => {
                self.pos += 1;
                Some(self.push(Op::Const(c)))
            }
            Tok::Open => {
                self.pos += 1;
                let a = self.binary(0)?;
                self.expect(&Tok::Close)?;
                Some(a)
            }
            Tok::Name(name) => {
                self.pos += 1;
                self.named(&name)
            }
            _ => None,
        }
    }

    fn named(&mut self, name: &str) -> Option<usize> {
        let constant = match name {
            "PI" | "π" => Some(std::f64::consts::PI),
            "E" | "e" => Some(std::f64::consts::E),
            "TAU" | "τ" => Some(std::f64::consts::TAU),
            _ => None,
        };
        if let Some(c) = constant {
            return Some(self.push(Op::Const(c)));
        }
        if let Some(f) = Fun::named(name) {
            // Call form only; `sin x` and the like are left to `exmex`.
            if self.peek() != Some(&Tok::Open) {
                return None;
            }
            let a = self.unary()?;
            return Some(self.push(Op::Fun(f, a)));
        }
        if matches!(name, "atan2" | "min" | "max") {
            self.expect(&Tok::Open)?;
            let a = self.binary(0)?;
            self.expect(&Tok::Comma)?;
            let b = self.binary(0)?;
            self.expect(&Tok::Close)?;
            let op = match name {
                "atan2" => Op::Atan2(a, b),
                "min" => Op::Min(a, b),
                _ => Op::Max(a, b),
            };
            return Some(self.push(op));
        }
        let (slot, coord) = (self.slot_of)(name)?;
        Some(self.push(coord.map_or(Op::Slot(slot), Op::Coord)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `x` and `y` are the coordinates, `radius` and `k` the slots 0 and 1.
    fn compile(text: &str) -> Tape<2> {
        Tape::compile(text, |name| match name {
            "x" => Some((0, Some(0))),
            "y" => Some((1, Some(1))),
            "radius" => Some((0, None)),
            "k" => Some((1, None)),
            _ => None,
        })
        .unwrap_or_else(|| panic!("{text} compiles"))
    }

    const SLOTS: [f64; 2] = [0.4, -1.5];

    /// Points of `[-2, 2]^2` in a fixed pseudo-random order.
    fn points() -> impl Iterator<Item = Vector<2>> {
        (0..500).map(|i| {
            let t = i as f64;
            Vector::<2>::new(2.0 * (1.7 * t).sin(), 2.0 * (2.3 * t + 0.5).cos())
        })
    }

    #[test]
    fn quadrics_are_evaluated_from_their_coefficients_as_the_tree_evaluates_them() {
        for text in [
            "radius^2 - x^2 - y^2",
            "radius^2 - (x - 0.3)^2 - 2*y^2",
            "(x*y - 1)/radius + 3*x - k",
            "x^2/4 + (y - radius)^2 * k - 1",
            "-(x + y)^2 + sin(radius) * x - min(radius, k) * y + atan2(k, 2)^3",
        ] {
            let tape = compile(text);
            assert!(tape.quadric, "{text} is a quadric");
            let fixed = tape.fixed(&SLOTS);
            for x in points() {
                let (f, g) = (tape.root)(&x, &SLOTS);
                let (fq, gq) = tape.eval(&x, &SLOTS);
                // The expanded form rounds differently: a few units of the largest term.
                let scale = 1.0 + x.norm_squared();
                assert!((f - fq).abs() <= 1e-14 * scale, "{text} at {x:?}: {f} {fq}");
                for k in 0..2 {
                    assert!(
                        (g[k] - gq[k]).abs() <= 1e-14 * scale,
                        "{text}: grad at {x:?}"
                    );
                }
                let (ff, gf) = fixed(&x);
                assert_eq!((ff.to_bits(), gf), (fq.to_bits(), gq), "{text}: fixed");
            }
        }
        // The paper's circle gives the tree's bits.
        let tape = compile("radius^2 - x^2 - y^2");
        for x in points() {
            let (f, g) = (tape.root)(&x, &SLOTS);
            assert_eq!(tape.eval(&x, &SLOTS), (f, Vector::<2>::from(g)));
        }
    }

    #[test]
    fn other_expressions_keep_the_tree() {
        for text in [
            "x^3 - y",
            "x*y*x - 1",
            "sqrt(x^2 + y^2) - radius",
            "1/x + y",
            "x^radius",
            "sin(x) + y^2",
            "min(x, y)",
            "(x^2)^2",
        ] {
            let tape = compile(text);
            assert!(!tape.quadric, "{text} is no quadric");
            for x in points().take(20) {
                let (f, g) = (tape.root)(&x, &SLOTS);
                let (fe, ge) = tape.eval(&x, &SLOTS);
                assert_eq!(f.to_bits(), fe.to_bits(), "{text}");
                assert_eq!(g.map(f64::to_bits), [ge[0].to_bits(), ge[1].to_bits()]);
            }
        }
    }
}
