//! The key space of a serving process, all under `imps/<NAME>/` (documented in
//! `docs/zenoh.md`).

/// The keys of one serving process.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct KeySpace {
    prefix: String,
}

impl KeySpace {
    /// The key space of process `name`: one Zenoh chunk (letters, digits, `_`, `-`, `.`).
    pub fn new(name: &str) -> Result<Self, String> {
        let ok = !name.is_empty()
            && name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'));
        if !ok {
            return Err(format!(
                "invalid name `{name}`: use letters, digits, `_`, `-` and `.` only"
            ));
        }
        Ok(Self {
            prefix: format!("imps/{name}"),
        })
    }

    /// `imps/<NAME>`.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// `imps/<NAME>/frame`: the particle field (`foxglove.PointCloud`).
    pub fn frame(&self) -> String {
        format!("{}/frame", self.prefix)
    }

    /// `imps/<NAME>/stats`: JSON per output interval.
    pub fn stats(&self) -> String {
        format!("{}/stats", self.prefix)
    }

    /// `imps/<NAME>/param/<PARAM>`: put a new value of a wall parameter.
    pub fn param(&self, name: &str) -> String {
        format!("{}/param/{name}", self.prefix)
    }

    /// `imps/<NAME>/param/**`: what the process subscribes to.
    pub fn param_wildcard(&self) -> String {
        format!("{}/param/**", self.prefix)
    }

    /// The parameter name of a key under `param/`.
    pub fn param_name<'a>(&self, key: &'a str) -> Option<&'a str> {
        key.strip_prefix(self.prefix.as_str())?
            .strip_prefix("/param/")
    }

    /// `imps/<NAME>/params`: a query answers every parameter with its value and range.
    pub fn params(&self) -> String {
        format!("{}/params", self.prefix)
    }

    /// `imps/<NAME>/step`: in lock-step mode, advance N steps.
    pub fn step(&self) -> String {
        format!("{}/step", self.prefix)
    }

    /// `imps/<NAME>/error`: every rejected input, with the reason.
    pub fn error(&self) -> String {
        format!("{}/error", self.prefix)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys() {
        let k = KeySpace::new("tank-1").unwrap();
        assert_eq!(k.frame(), "imps/tank-1/frame");
        assert_eq!(k.param("radius"), "imps/tank-1/param/radius");
        assert_eq!(k.param_name("imps/tank-1/param/radius"), Some("radius"));
        assert_eq!(k.param_name("imps/tank-1/params"), None);
        for bad in ["", "a/b", "a*", "a b", "$x"] {
            assert!(KeySpace::new(bad).is_err(), "{bad}");
        }
    }
}
