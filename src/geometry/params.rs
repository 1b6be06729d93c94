//! Named wall parameters: an ordered table of `name = value` with optional ranges.
//!
//! Shapes refer to parameters by index (see [`Scalar::Param`](super::Scalar::Param)), so
//! the order of the table is fixed once it is built; only values change afterwards.
//!
//! In a TOML case file a parameter is either a bare number or a table:
//! ```toml
//! [wall.params]
//! height = 0.3
//! radius = { value = 0.4, min = 0.05, max = 1.0, unit = "m" }
//! ```
//! `unit` (optional) is the value's unit as FMI and SI write it (`m`, `rad`, `m/s`); the
//! FMU declares it on the parameter's variables (`docs/fmu.md`).
//! The table keeps the order in which the deserializer yields the keys (for the `toml`
//! crate without its `preserve_order` feature: sorted by name).

use std::fmt;

use serde::de::{self, MapAccess, Visitor};
use serde::ser::SerializeMap;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// Errors from defining or changing a parameter.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ParamError {
    #[error("unknown parameter `{name}` (known: {known})")]
    Unknown { name: String, known: String },
    #[error("parameter `{name}`: value {value} is not finite")]
    NonFinite { name: String, value: f64 },
    #[error("parameter `{name}`: value {value} is out of range {}", fmt_range(*.min, *.max))]
    OutOfRange {
        name: String,
        value: f64,
        min: Option<f64>,
        max: Option<f64>,
    },
    #[error("parameter `{name}`: invalid range {}", fmt_range(*.min, *.max))]
    InvalidRange {
        name: String,
        min: Option<f64>,
        max: Option<f64>,
    },
    #[error("parameter `{name}` is defined twice")]
    Duplicate { name: String },
    #[error("invalid parameter name `{name}`: {reason}")]
    InvalidName { name: String, reason: String },
    #[error("parameter `{name}` is driven by the case's [[schedule]]; run the case with `--set schedule=[]` to control it")]
    Scheduled { name: String },
}

fn fmt_range(min: Option<f64>, max: Option<f64>) -> String {
    let lo = min.map_or("-inf".to_string(), |v| v.to_string());
    let hi = max.map_or("inf".to_string(), |v| v.to_string());
    format!("[{lo}, {hi}]")
}

/// One parameter's definition: its name and optional inclusive range.
#[derive(Clone, Debug, PartialEq)]
pub struct ParamDef {
    pub name: String,
    pub min: Option<f64>,
    pub max: Option<f64>,
    /// The value's unit (`m`, `rad`), when the case gives one.
    pub unit: Option<String>,
}

impl ParamDef {
    fn check(&self, value: f64) -> Result<(), ParamError> {
        if !value.is_finite() {
            return Err(ParamError::NonFinite {
                name: self.name.clone(),
                value,
            });
        }
        let below = self.min.is_some_and(|m| value < m);
        let above = self.max.is_some_and(|m| value > m);
        if below || above {
            return Err(ParamError::OutOfRange {
                name: self.name.clone(),
                value,
                min: self.min,
                max: self.max,
            });
        }
        Ok(())
    }
}

/// Names that may not be parameters: the coordinates and the names `exmex` reserves for
/// its operators and constants (an expression could not refer to such a parameter).
fn check_name(name: &str) -> Result<(), ParamError> {
    let invalid = |reason: &str| ParamError::InvalidName {
        name: name.to_string(),
        reason: reason.to_string(),
    };
    let mut chars = name.chars();
    let first_ok = chars
        .next()
        .is_some_and(|c| c.is_ascii_alphabetic() || c == '_');
    if !first_ok || !chars.all(|c| c.is_ascii_alphanumeric() || c == '_') {
        return Err(invalid(
            "must start with a letter or `_` and contain only letters, digits and `_`",
        ));
    }
    if matches!(name, "x" | "y" | "z") {
        return Err(invalid("`x`, `y` and `z` are the coordinates"));
    }
    use exmex::MakeOperators;
    let reserved = exmex::FloatOpsFactory::<f64>::make()
        .iter()
        .any(|op| op.repr() == name);
    if reserved {
        return Err(invalid(
            "it is an operator or constant of the expression language",
        ));
    }
    Ok(())
}

/// An ordered table of named parameters with current values.
///
/// Every successful [`set`](Params::set) bumps [`revision`](Params::revision), so callers
/// can cheaply detect that a wall changed (e.g. to redo a precomputation).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Params {
    defs: Vec<ParamDef>,
    values: Vec<f64>,
    revision: u64,
}

impl Params {
    pub fn new() -> Self {
        Self::default()
    }

    /// Append a parameter; returns its index. Fails on a duplicate or invalid name, a bad
    /// range (`min > max` or non-finite bounds) or a value outside the range.
    pub fn add(
        &mut self,
        name: impl Into<String>,
        value: f64,
        min: Option<f64>,
        max: Option<f64>,
    ) -> Result<usize, ParamError> {
        let name = name.into();
        check_name(&name)?;
        if self.index(&name).is_some() {
            return Err(ParamError::Duplicate { name });
        }
        let bad_bound = |b: Option<f64>| b.is_some_and(|v| !v.is_finite());
        if bad_bound(min) || bad_bound(max) || matches!((min, max), (Some(a), Some(b)) if a > b) {
            return Err(ParamError::InvalidRange { name, min, max });
        }
        let def = ParamDef {
            name,
            min,
            max,
            unit: None,
        };
        def.check(value)?;
        self.defs.push(def);
        self.values.push(value);
        Ok(self.defs.len() - 1)
    }

    /// Give the parameter at index `i` a unit (panics if `i` is out of bounds).
    pub fn set_unit(&mut self, i: usize, unit: impl Into<String>) {
        self.defs[i].unit = Some(unit.into());
    }

    /// Builder form of [`add`](Params::add) without a range.
    pub fn with(mut self, name: &str, value: f64) -> Result<Self, ParamError> {
        self.add(name, value, None, None)?;
        Ok(self)
    }

    /// Builder form of [`add`](Params::add) with a range `[min, max]`.
    pub fn with_range(
        mut self,
        name: &str,
        value: f64,
        min: f64,
        max: f64,
    ) -> Result<Self, ParamError> {
        self.add(name, value, Some(min), Some(max))?;
        Ok(self)
    }

    pub fn len(&self) -> usize {
        self.defs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.defs.is_empty()
    }

    /// Position of `name` in the table.
    pub fn index(&self, name: &str) -> Option<usize> {
        self.defs.iter().position(|d| d.name == name)
    }

    /// Current value of `name`.
    pub fn get(&self, name: &str) -> Option<f64> {
        self.index(name).map(|i| self.values[i])
    }

    /// Definition (name and range) of `name`.
    pub fn def(&self, name: &str) -> Option<&ParamDef> {
        self.index(name).map(|i| &self.defs[i])
    }

    /// Range `(min, max)` of `name`; `None` bounds are open.
    pub fn range(&self, name: &str) -> Option<(Option<f64>, Option<f64>)> {
        self.def(name).map(|d| (d.min, d.max))
    }

    /// Change a value. Rejects unknown names, non-finite values and values out of range;
    /// on success bumps the revision.
    pub fn set(&mut self, name: &str, value: f64) -> Result<(), ParamError> {
        let i = self.index(name).ok_or_else(|| ParamError::Unknown {
            name: name.to_string(),
            known: self.known(),
        })?;
        self.set_index(i, value)
    }

    /// Change the value at index `i` (panics if `i` is out of bounds).
    pub fn set_index(&mut self, i: usize, value: f64) -> Result<(), ParamError> {
        self.defs[i].check(value)?;
        self.values[i] = value;
        self.revision += 1;
        Ok(())
    }

    /// Parameter names in table order.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.defs.iter().map(|d| d.name.as_str())
    }

    /// Current values in table order (indexed by [`Scalar::Param`](super::Scalar::Param)).
    pub fn values(&self) -> &[f64] {
        &self.values
    }

    /// `(definition, value)` pairs in table order.
    pub fn iter(&self) -> impl Iterator<Item = (&ParamDef, f64)> {
        self.defs.iter().zip(self.values.iter().copied())
    }

    /// Counter bumped on every successful change; starts at 0.
    pub fn revision(&self) -> u64 {
        self.revision
    }

    /// Comma-separated list of names, for error messages.
    pub(crate) fn known(&self) -> String {
        if self.defs.is_empty() {
            "none".to_string()
        } else {
            let names: Vec<String> = self.names().map(|n| format!("`{n}`")).collect();
            names.join(", ")
        }
    }
}

/// The table form of a parameter in TOML: `{ value = .., min = .., max = .. }`.
#[derive(Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct ParamTable {
    value: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    min: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    max: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    unit: Option<String>,
}

/// A bare number or a [`ParamTable`].
enum ParamEntry {
    Number(f64),
    Table(ParamTable),
}

impl<'de> Deserialize<'de> for ParamEntry {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct EntryVisitor;
        impl<'de> Visitor<'de> for EntryVisitor {
            type Value = ParamEntry;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a number or a table { value = .., min = .., max = .., unit = .. }")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<ParamEntry, E> {
                Ok(ParamEntry::Number(v))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<ParamEntry, E> {
                Ok(ParamEntry::Number(v as f64))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<ParamEntry, E> {
                Ok(ParamEntry::Number(v as f64))
            }
            fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<ParamEntry, A::Error> {
                let table = ParamTable::deserialize(de::value::MapAccessDeserializer::new(map))?;
                Ok(ParamEntry::Table(table))
            }
        }
        d.deserialize_any(EntryVisitor)
    }
}

impl Serialize for Params {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut map = s.serialize_map(Some(self.len()))?;
        for (def, value) in self.iter() {
            if def.min.is_none() && def.max.is_none() && def.unit.is_none() {
                map.serialize_entry(&def.name, &value)?;
            } else {
                let table = ParamTable {
                    value,
                    min: def.min,
                    max: def.max,
                    unit: def.unit.clone(),
                };
                map.serialize_entry(&def.name, &table)?;
            }
        }
        map.end()
    }
}

impl<'de> Deserialize<'de> for Params {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct ParamsVisitor;
        impl<'de> Visitor<'de> for ParamsVisitor {
            type Value = Params;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a table of parameters `name = value` or `name = { value, min, max }`")
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Params, A::Error> {
                let mut params = Params::new();
                while let Some(name) = map.next_key::<String>()? {
                    // `toml` appends "in `name`" to errors from the value itself.
                    let entry: ParamEntry = map.next_value()?;
                    let (value, min, max, unit) = match entry {
                        ParamEntry::Number(v) => (v, None, None, None),
                        ParamEntry::Table(t) => (t.value, t.min, t.max, t.unit),
                    };
                    let i = params
                        .add(name, value, min, max)
                        .map_err(de::Error::custom)?;
                    if let Some(unit) = unit {
                        params.set_unit(i, unit);
                    }
                }
                Ok(params)
            }
        }
        d.deserialize_map(ParamsVisitor)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Params {
        Params::new()
            .with_range("radius", 0.4, 0.05, 1.0)
            .unwrap()
            .with("height", 2.0)
            .unwrap()
    }

    #[test]
    fn get_set_and_revision() {
        let mut p = sample();
        assert_eq!(p.names().collect::<Vec<_>>(), ["radius", "height"]);
        assert_eq!(p.values(), &[0.4, 2.0]);
        assert_eq!(p.index("height"), Some(1));
        assert_eq!(p.get("radius"), Some(0.4));
        assert_eq!(p.revision(), 0);
        p.set("radius", 0.5).unwrap();
        assert_eq!(p.get("radius"), Some(0.5));
        assert_eq!(p.revision(), 1);
        p.set("height", -3.0).unwrap();
        assert_eq!(p.revision(), 2);
        assert_eq!(p.iter().count(), 2);
    }

    #[test]
    fn set_errors() {
        let mut p = sample();
        let e = p.set("radus", 0.5).unwrap_err();
        assert!(matches!(e, ParamError::Unknown { .. }));
        assert!(e.to_string().contains("`radus`"), "{e}");
        let e = p.set("radius", 2.0).unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("`radius`") && msg.contains("[0.05, 1]"),
            "{msg}"
        );
        let e = p.set("height", f64::NAN).unwrap_err();
        assert!(matches!(e, ParamError::NonFinite { .. }));
        assert_eq!(p.revision(), 0);
        assert_eq!(p.get("radius"), Some(0.4));
    }

    #[test]
    fn add_errors() {
        let mut p = sample();
        assert!(matches!(
            p.add("radius", 1.0, None, None),
            Err(ParamError::Duplicate { .. })
        ));
        for bad in ["x", "z", "sin", "PI", "e", "2a", "a-b", ""] {
            assert!(
                matches!(
                    p.add(bad, 1.0, None, None),
                    Err(ParamError::InvalidName { .. })
                ),
                "{bad}"
            );
        }
        assert!(matches!(
            p.add("w", 1.0, Some(2.0), Some(1.0)),
            Err(ParamError::InvalidRange { .. })
        ));
        assert!(matches!(p.add("w", 5.0, Some(0.0), None), Ok(2)));
    }

    #[test]
    fn toml_forms() {
        let p: Params = toml::from_str(
            "zeta = 1\nradius = { value = 0.4, min = 0.05, max = 1.0 }\nalpha = -2.5\n\
             beta = { value = 0.1, unit = \"rad\" }\n",
        )
        .unwrap();
        assert_eq!(p.def("beta").unwrap().unit.as_deref(), Some("rad"));
        assert_eq!(p.def("radius").unwrap().unit, None);
        // The `toml` crate hands keys over sorted (no `preserve_order`).
        assert_eq!(
            p.names().collect::<Vec<_>>(),
            ["alpha", "beta", "radius", "zeta"]
        );
        assert_eq!(p.values(), &[-2.5, 0.1, 0.4, 1.0]);
        assert_eq!(p.range("radius"), Some((Some(0.05), Some(1.0))));
        assert_eq!(p.range("zeta"), Some((None, None)));
        let text = toml::to_string(&p).unwrap();
        let q: Params = toml::from_str(&text).unwrap();
        assert_eq!(p, q);
    }

    #[test]
    fn toml_errors() {
        let e = toml::from_str::<Params>("r = { value = 0.4, mni = 0.0 }").unwrap_err();
        assert!(e.to_string().contains("`mni`"), "{e}");
        let e = toml::from_str::<Params>("r = { value = 2.0, min = 0.0, max = 1.0 }").unwrap_err();
        assert!(e.to_string().contains("out of range"), "{e}");
        let e = toml::from_str::<Params>("r = \"big\"").unwrap_err();
        assert!(
            e.to_string().contains("expected a number or a table"),
            "{e}"
        );
    }
}
