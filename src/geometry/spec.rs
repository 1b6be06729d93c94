//! Case-file form of shapes ([`ShapeSpec`], tag field `type`) and [`build_wall`], which
//! checks a spec against the parameter table and the dimension and builds a [`Wall`].
//!
//! ```toml
//! [wall.params]
//! radius = { value = 0.4, min = 0.05, max = 1.0 }
//! [wall.shape]
//! type = "sphere"          # alias "circle"
//! center = [0.0, 0.0]
//! radius = "radius"        # a string is a parameter reference, a number a constant
//! ```
//! Vectors are arrays of scalars (numbers or parameter names) with exactly `D` entries.

use std::fmt;

use serde::de::{self, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use super::error::{GeometryError, GeometryErrorKind};
use super::expr::Expr;
use super::params::Params;
use super::shape::{Scalar, Shape};
use super::wall::Wall;

/// A scalar in a case file: a number (constant) or a string (parameter name).
#[derive(Clone, Debug, PartialEq)]
pub enum ScalarSpec {
    Number(f64),
    Param(String),
}

impl From<f64> for ScalarSpec {
    fn from(v: f64) -> Self {
        ScalarSpec::Number(v)
    }
}

impl From<&str> for ScalarSpec {
    fn from(name: &str) -> Self {
        ScalarSpec::Param(name.to_string())
    }
}

impl Serialize for ScalarSpec {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            ScalarSpec::Number(v) => s.serialize_f64(*v),
            ScalarSpec::Param(name) => s.serialize_str(name),
        }
    }
}

impl<'de> Deserialize<'de> for ScalarSpec {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct ScalarVisitor;
        impl Visitor<'_> for ScalarVisitor {
            type Value = ScalarSpec;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a number or a parameter name")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<ScalarSpec, E> {
                Ok(ScalarSpec::Number(v))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<ScalarSpec, E> {
                Ok(ScalarSpec::Number(v as f64))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<ScalarSpec, E> {
                Ok(ScalarSpec::Number(v as f64))
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<ScalarSpec, E> {
                Ok(ScalarSpec::Param(v.to_string()))
            }
        }
        d.deserialize_any(ScalarVisitor)
    }
}

/// A vector of scalars, e.g. `[0.0, "height"]`.
pub type VecSpec = Vec<ScalarSpec>;

/// The case-file form of a [`Shape`]; `type` selects the variant. Every node has `f > 0`
/// inside; see [`Shape`] for the exact definitions.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum ShapeSpec {
    /// `type = "half_space"` (alias `"halfspace"`): keeps the side `normal` points into.
    #[serde(alias = "halfspace")]
    HalfSpace { point: VecSpec, normal: VecSpec },
    /// `type = "sphere"` (alias `"circle"`).
    #[serde(alias = "circle")]
    Sphere { center: VecSpec, radius: ScalarSpec },
    /// `type = "box"` (alias `"rectangle"`): axis-aligned.
    #[serde(alias = "rectangle")]
    Box {
        center: VecSpec,
        half_extents: VecSpec,
    },
    /// `type = "cylinder"`: infinite without `half_length`; a slab/rectangle in 2D.
    Cylinder {
        center: VecSpec,
        axis: VecSpec,
        radius: ScalarSpec,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        half_length: Option<ScalarSpec>,
    },
    /// `type = "capsule"`: segment `a`–`b` with `radius`.
    Capsule {
        a: VecSpec,
        b: VecSpec,
        radius: ScalarSpec,
    },
    /// `type = "union"`.
    Union { children: Vec<ShapeSpec> },
    /// `type = "intersection"`.
    Intersection { children: Vec<ShapeSpec> },
    /// `type = "smooth_union"` with blend width `k`.
    SmoothUnion {
        children: Vec<ShapeSpec>,
        k: ScalarSpec,
    },
    /// `type = "smooth_intersection"` with blend width `k`.
    SmoothIntersection {
        children: Vec<ShapeSpec>,
        k: ScalarSpec,
    },
    /// `type = "difference"`: `a` minus `b`.
    Difference {
        a: Box<ShapeSpec>,
        b: Box<ShapeSpec>,
    },
    /// `type = "complement"` (alias `"not"`).
    #[serde(alias = "not")]
    Complement { shape: Box<ShapeSpec> },
    /// `type = "translate"`.
    Translate {
        offset: VecSpec,
        shape: Box<ShapeSpec>,
    },
    /// `type = "rotate"`: `angle` in radians; `axis` required in 3D, absent in 2D;
    /// `center` defaults to the origin.
    Rotate {
        angle: ScalarSpec,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        axis: Option<VecSpec>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        center: Option<VecSpec>,
        shape: Box<ShapeSpec>,
    },
    /// `type = "expr"` (alias `"expression"`): `f` of `x`, `y` (`z` in 3D) and parameters.
    #[serde(alias = "expression")]
    Expr { f: String },
}

/// Build a wall from a spec, reporting errors with paths starting at `wall.shape`.
pub fn build_wall<const D: usize>(
    shape: &ShapeSpec,
    params: Params,
) -> Result<Wall<D>, GeometryError> {
    build_wall_at(shape, params, "wall.shape")
}

/// Like [`build_wall`] with the path of `shape` in the case file given as `path`.
pub fn build_wall_at<const D: usize>(
    shape: &ShapeSpec,
    params: Params,
    path: &str,
) -> Result<Wall<D>, GeometryError> {
    if !(2..=3).contains(&D) {
        return Err(GeometryError::new(path, GeometryErrorKind::Dimension(D)));
    }
    let shape = Builder { params: &params }.shape::<D>(shape, path)?;
    Wall::new(shape, params)
}

struct Builder<'a> {
    params: &'a Params,
}

impl Builder<'_> {
    fn scalar(&self, s: &ScalarSpec, path: &str) -> Result<Scalar, GeometryError> {
        match s {
            ScalarSpec::Number(v) if v.is_finite() => Ok(Scalar::Const(*v)),
            ScalarSpec::Number(v) => {
                Err(GeometryError::invalid(path, format!("{v} is not finite")))
            }
            ScalarSpec::Param(name) => match self.params.index(name) {
                Some(i) => Ok(Scalar::Param(i)),
                None => Err(GeometryError::new(
                    path,
                    GeometryErrorKind::UnknownParam {
                        name: name.clone(),
                        known: self.params.known(),
                    },
                )),
            },
        }
    }

    /// A scalar that must not be negative when it is a constant.
    fn nonneg(&self, s: &ScalarSpec, path: &str) -> Result<Scalar, GeometryError> {
        let v = self.scalar(s, path)?;
        match v {
            Scalar::Const(c) if c < 0.0 => Err(GeometryError::invalid(
                path,
                format!("must not be negative, got {c}"),
            )),
            _ => Ok(v),
        }
    }

    fn vector<const D: usize>(
        &self,
        v: &[ScalarSpec],
        path: &str,
    ) -> Result<[Scalar; D], GeometryError> {
        if v.len() != D {
            return Err(GeometryError::new(
                path,
                GeometryErrorKind::WrongLength {
                    expected: D,
                    found: v.len(),
                },
            ));
        }
        let mut out = [Scalar::Const(0.0); D];
        for (k, s) in v.iter().enumerate() {
            out[k] = self.scalar(s, &format!("{path}[{k}]"))?;
        }
        Ok(out)
    }

    /// A direction: a vector that must not be all-zero constants.
    fn direction<const D: usize>(
        &self,
        v: &[ScalarSpec],
        path: &str,
    ) -> Result<[Scalar; D], GeometryError> {
        let out = self.vector::<D>(v, path)?;
        if out.iter().all(|s| *s == Scalar::Const(0.0)) {
            return Err(GeometryError::invalid(path, "must not be the zero vector"));
        }
        Ok(out)
    }

    fn children<const D: usize>(
        &self,
        c: &[ShapeSpec],
        path: &str,
    ) -> Result<Vec<Shape<D>>, GeometryError> {
        if c.is_empty() {
            return Err(GeometryError::invalid(
                format!("{path}.children"),
                "needs at least one shape",
            ));
        }
        c.iter()
            .enumerate()
            .map(|(i, s)| self.shape(s, &format!("{path}.children[{i}]")))
            .collect()
    }

    fn boxed<const D: usize>(
        &self,
        s: &ShapeSpec,
        path: &str,
    ) -> Result<Box<Shape<D>>, GeometryError> {
        self.shape(s, path).map(Box::new)
    }

    fn shape<const D: usize>(
        &self,
        spec: &ShapeSpec,
        path: &str,
    ) -> Result<Shape<D>, GeometryError> {
        let at = |field: &str| format!("{path}.{field}");
        Ok(match spec {
            ShapeSpec::HalfSpace { point, normal } => Shape::HalfSpace {
                point: self.vector(point, &at("point"))?,
                normal: self.direction(normal, &at("normal"))?,
            },
            ShapeSpec::Sphere { center, radius } => Shape::Sphere {
                center: self.vector(center, &at("center"))?,
                radius: self.nonneg(radius, &at("radius"))?,
            },
            ShapeSpec::Box {
                center,
                half_extents,
            } => {
                let half_extents = self.vector(half_extents, &at("half_extents"))?;
                if let Some(Scalar::Const(c)) = half_extents
                    .iter()
                    .find(|s| matches!(s, Scalar::Const(c) if *c < 0.0))
                {
                    return Err(GeometryError::invalid(
                        at("half_extents"),
                        format!("must not be negative, got {c}"),
                    ));
                }
                Shape::Box {
                    center: self.vector(center, &at("center"))?,
                    half_extents,
                }
            }
            ShapeSpec::Cylinder {
                center,
                axis,
                radius,
                half_length,
            } => Shape::Cylinder {
                center: self.vector(center, &at("center"))?,
                axis: self.direction(axis, &at("axis"))?,
                radius: self.nonneg(radius, &at("radius"))?,
                half_length: half_length
                    .as_ref()
                    .map(|h| self.nonneg(h, &at("half_length")))
                    .transpose()?,
            },
            ShapeSpec::Capsule { a, b, radius } => Shape::Capsule {
                a: self.vector(a, &at("a"))?,
                b: self.vector(b, &at("b"))?,
                radius: self.nonneg(radius, &at("radius"))?,
            },
            ShapeSpec::Union { children } => Shape::Union(self.children(children, path)?),
            ShapeSpec::Intersection { children } => {
                Shape::Intersection(self.children(children, path)?)
            }
            ShapeSpec::SmoothUnion { children, k } => Shape::SmoothUnion {
                children: self.children(children, path)?,
                k: self.nonneg(k, &at("k"))?,
            },
            ShapeSpec::SmoothIntersection { children, k } => Shape::SmoothIntersection {
                children: self.children(children, path)?,
                k: self.nonneg(k, &at("k"))?,
            },
            ShapeSpec::Difference { a, b } => {
                Shape::Difference(self.boxed(a, &at("a"))?, self.boxed(b, &at("b"))?)
            }
            ShapeSpec::Complement { shape } => Shape::Complement(self.boxed(shape, &at("shape"))?),
            ShapeSpec::Translate { offset, shape } => Shape::Translate {
                offset: self.vector(offset, &at("offset"))?,
                shape: self.boxed(shape, &at("shape"))?,
            },
            ShapeSpec::Rotate {
                angle,
                axis,
                center,
                shape,
            } => {
                let axis = match (D, axis) {
                    (2, Some(_)) => {
                        return Err(GeometryError::invalid(
                            at("axis"),
                            "a 2D rotation takes no axis",
                        ))
                    }
                    (3, None) => {
                        return Err(GeometryError::invalid(
                            at("axis"),
                            "a 3D rotation needs an axis",
                        ))
                    }
                    (_, axis) => axis
                        .as_ref()
                        .map(|a| self.direction(a, &at("axis")))
                        .transpose()?,
                };
                Shape::Rotate {
                    angle: self.scalar(angle, &at("angle"))?,
                    axis,
                    center: center
                        .as_ref()
                        .map(|c| self.vector(c, &at("center")))
                        .transpose()?,
                    shape: self.boxed(shape, &at("shape"))?,
                }
            }
            ShapeSpec::Expr { f } => {
                Shape::Expr(Expr::new(f, self.params).map_err(|e| GeometryError::new(at("f"), e))?)
            }
        })
    }
}
