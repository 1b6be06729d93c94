//! `--set KEY=VALUE`: override any case-file value by its dotted key, editing the
//! document in place (so line numbers of the rest of the file stay valid).

use std::ops::Range;
use toml_edit::{DocumentMut, Item, Table, Value};

/// Parse `VALUE` as a TOML value; a bare word that is not TOML is a string
/// (`--set wall.model=flat`).
fn parse_value(raw: &str) -> Value {
    let doc = format!("v = {raw}");
    match doc.parse::<DocumentMut>() {
        Ok(d) => match d.get("v").and_then(Item::as_value) {
            Some(v) => {
                let mut v = v.clone();
                v.decor_mut().clear();
                v
            }
            None => Value::from(raw),
        },
        Err(_) => Value::from(raw),
    }
}

/// Set `key` (dotted, array elements by index: `fluid.regions.0.type`) to `raw`.
pub fn apply(doc: &mut DocumentMut, key: &str, raw: &str) -> Result<(), String> {
    let parts: Vec<&str> = key.split('.').collect();
    if parts.iter().any(|p| p.is_empty()) {
        return Err("empty key segment".into());
    }
    set_table(doc.as_table_mut(), &parts, parse_value(raw))
}

fn set_item(item: &mut Item, parts: &[&str], value: Value) -> Result<(), String> {
    match item {
        Item::Table(t) => set_table(t, parts, value),
        Item::Value(v) => set_value(v, parts, value),
        Item::ArrayOfTables(a) => {
            let (first, rest) = parts.split_first().ok_or("empty key")?;
            let idx: usize = first
                .parse()
                .map_err(|_| format!("`{first}` is not an index into an array of tables"))?;
            let len = a.len();
            let t = a
                .get_mut(idx)
                .ok_or_else(|| format!("index {idx} out of range (length {len})"))?;
            if rest.is_empty() {
                return Err("cannot replace a whole table".into());
            }
            set_table(t, rest, value)
        }
        Item::None => Err("no such key".into()),
    }
}

fn set_table(t: &mut Table, parts: &[&str], value: Value) -> Result<(), String> {
    let (first, rest) = parts.split_first().ok_or("empty key")?;
    if rest.is_empty() {
        match t.get_mut(first) {
            Some(Item::Value(old)) => {
                let decor = old.decor().clone();
                *old = value;
                *old.decor_mut() = decor;
            }
            // `--set schedule=[]` drops an array of tables (e.g. a case's schedule).
            Some(item @ Item::ArrayOfTables(_))
                if value.as_array().is_some_and(|a| a.is_empty()) =>
            {
                *item = Item::Value(value);
            }
            Some(_) => return Err(format!("`{first}` is a table, not a value")),
            None => {
                t.insert(first, Item::Value(value));
            }
        }
        return Ok(());
    }
    let entry = t.entry(first).or_insert_with(|| {
        let mut nt = Table::new();
        nt.set_implicit(true);
        Item::Table(nt)
    });
    set_item(entry, rest, value)
}

fn set_value(v: &mut Value, parts: &[&str], value: Value) -> Result<(), String> {
    let (first, rest) = parts.split_first().ok_or("empty key")?;
    match v {
        Value::InlineTable(t) => {
            if rest.is_empty() {
                t.insert(*first, value);
                return Ok(());
            }
            if t.get(first).is_none() {
                t.insert(*first, Value::InlineTable(toml_edit::InlineTable::new()));
            }
            set_value(t.get_mut(first).ok_or("no such key")?, rest, value)
        }
        Value::Array(a) => {
            let idx: usize = first
                .parse()
                .map_err(|_| format!("`{first}` is not an index into an array"))?;
            let len = a.len();
            let slot = a
                .get_mut(idx)
                .ok_or_else(|| format!("index {idx} out of range (length {len})"))?;
            if rest.is_empty() {
                *slot = value;
                Ok(())
            } else {
                set_value(slot, rest, value)
            }
        }
        _ => Err(format!("`{first}`'s parent is not a table")),
    }
}

/// Byte span of the value at a dotted key (`wall.shape.radius`, `fluid.regions.0`) in a
/// parsed document, or of its nearest existing parent, for error line numbers.
pub fn span_of(doc: &toml_edit::Document<String>, key: &str) -> Option<Range<usize>> {
    let parts: Vec<&str> = key
        .split(['.', '[', ']'])
        .filter(|p| !p.is_empty())
        .collect();
    span_table(doc.as_table(), &parts)
}

fn span_table(t: &Table, parts: &[&str]) -> Option<Range<usize>> {
    let (first, rest) = parts.split_first()?;
    let key_span = t.key(first).and_then(|k| k.span());
    let item = t.get(first)?;
    span_item(item, rest).or(key_span).or(item.span())
}

fn span_item(item: &Item, parts: &[&str]) -> Option<Range<usize>> {
    if parts.is_empty() {
        return item.span();
    }
    match item {
        Item::Table(t) => span_table(t, parts),
        Item::ArrayOfTables(a) => {
            let t = a.get(parts[0].parse::<usize>().ok()?)?;
            span_table(t, &parts[1..]).or(t.span())
        }
        Item::Value(v) => span_value(v, parts),
        Item::None => None,
    }
}

fn span_value(v: &Value, parts: &[&str]) -> Option<Range<usize>> {
    let Some((first, rest)) = parts.split_first() else {
        return v.span();
    };
    let inner = match v {
        Value::InlineTable(t) => t.get(first),
        Value::Array(a) => a.get(first.parse::<usize>().ok()?),
        _ => None,
    };
    match inner {
        Some(i) => span_value(i, rest).or(i.span()),
        None => v.span(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overrides_keep_lines_and_reach_nested_values() {
        let text = "a = 1\n[wall]\nmodel = \"corrected\" # note\n[wall.params]\nradius = { value = 0.4, min = 0.1 }\n[[r]]\nx = [1, 2]\n";
        let mut doc: DocumentMut = text.parse().unwrap();
        apply(&mut doc, "wall.model", "flat").unwrap();
        apply(&mut doc, "wall.params.radius.value", "0.3").unwrap();
        apply(&mut doc, "r.0.x.1", "5").unwrap();
        apply(&mut doc, "numerics.dt", "0.001").unwrap();
        let out = doc.to_string();
        assert!(out.contains("model = \"flat\" # note"), "{out}");
        assert!(out.contains("value = 0.3"));
        assert!(out.contains("x = [1, 5]"));
        assert!(out.contains("dt = 0.001"));
        assert_eq!(out.lines().position(|l| l.starts_with("model")), Some(2));
        assert!(apply(&mut doc, "wall", "3").is_err());
        assert!(apply(&mut doc, "r.7.x", "3").is_err());
        // An array of tables can be emptied, not replaced.
        assert!(apply(&mut doc, "r", "[1]").is_err());
        apply(&mut doc, "r", "[]").unwrap();
        let v: toml::Value = toml::from_str(&doc.to_string()).unwrap();
        assert_eq!(v["r"].as_array().map(|a| a.len()), Some(0));
    }
}
