//! Errors from building a wall.

use super::expr::ExprError;
use super::params::ParamError;

/// A wall could not be built. `path` locates the offending field in the case file, e.g.
/// `wall.shape.children[1].radius`.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{path}: {kind}")]
pub struct GeometryError {
    pub path: String,
    pub kind: GeometryErrorKind,
}

/// What went wrong, see [`GeometryError`].
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum GeometryErrorKind {
    #[error("unknown parameter `{name}` (known: {known})")]
    UnknownParam { name: String, known: String },
    #[error("expected a vector of {expected} components, found {found}")]
    WrongLength { expected: usize, found: usize },
    #[error(transparent)]
    Expr(#[from] ExprError),
    #[error(transparent)]
    Param(#[from] ParamError),
    #[error("{0}")]
    Invalid(String),
    #[error("walls exist in 2 or 3 dimensions, not {0}")]
    Dimension(usize),
}

impl GeometryError {
    pub fn new(path: impl Into<String>, kind: impl Into<GeometryErrorKind>) -> Self {
        Self {
            path: path.into(),
            kind: kind.into(),
        }
    }

    pub(crate) fn invalid(path: impl Into<String>, message: impl Into<String>) -> Self {
        Self::new(path, GeometryErrorKind::Invalid(message.into()))
    }
}
