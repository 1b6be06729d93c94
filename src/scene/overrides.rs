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
    let value = parse_value(raw);
    let mut item: &mut Item = doc.as_item_mut();
    for (k, part) in parts.iter().enumerate() {
        let last = k + 1 == parts.len();
        if let Ok(idx) = part.parse::<usize>() {
            item = match item {
                Item::ArrayOfTables(a) => {
                    let len = a.len();
                    let t = a
                        .get_mut(idx)
                        .ok_or_else(|| format!("index {idx} out of range (length {len})"))?;
                    if last {
                        return Err("cannot replace a whole table".into());
                    }
                    // Re-enter as an item over the table.
                    return set_in_table(t, &parts[k + 1..], value);
                }
                Item::Value(Value::Array(a)) => {
                    let len = a.len();
                    if last {
                        let slot = a
                            .get_mut(idx)
                            .ok_or_else(|| format!("index {idx} out of range (length {len})"))?;
                        *slot = value;
                        return Ok(());
                    }
                    let v = a
                        .get_mut(idx)
                        .ok_or_else(|| format!("index {idx} out of range (length {len})"))?;
                    match v {
                        Value::InlineTable(t) => return set_in_inline(t, &parts[k + 1..], value),
                        _ => return Err(format!("`{part}` is not a table")),
                    }
                }
                _ => return Err(format!("`{part}` indexes something that is not an array")),
            };
        }
        if last {
            return set_leaf(item, part, value);
        }
        item = match item {
            Item::Table(t) => t.entry(part).or_insert_with(|| Item::Table(Table::new())),
            Item::Value(Value::InlineTable(t)) => {
                return set_in_inline(t, &parts[k..], value);
            }
            _ => return Err(format!("`{part}`'s parent is not a table")),
        };
    }
    Ok(())
}

fn set_leaf(item: &mut Item, part: &str, value: Value) -> Result<(), String> {
    match item {
        Item::Table(t) => {
            set_table_value(t, part, value);
            Ok(())
        }
        Item::Value(Value::InlineTable(t)) => set_in_inline(t, &[part], value),
        _ => Err(format!("`{part}`'s parent is not a table")),
    }
}

fn set_table_value(t: &mut Table, part: &str, value: Value) {
    match t.get_mut(part) {
        Some(Item::Value(old)) => {
            let decor = old.decor().clone();
            *old = value;
            *old.decor_mut() = decor;
        }
        _ => {
            t.insert(part, Item::Value(value));
        }
    }
}

fn set_in_table(t: &mut Table, parts: &[&str], value: Value) -> Result<(), String> {
    let mut item = Item::Table(std::mem::take(t));
    let r = (|| {
        let mut cur = &mut item;
        for (k, part) in parts.iter().enumerate() {
            if k + 1 == parts.len() {
                return set_leaf(cur, part, value.clone());
            }
            cur = match cur {
                Item::Table(t) => t.entry(part).or_insert_with(|| Item::Table(Table::new())),
                Item::Value(Value::InlineTable(t)) => return set_in_inline(t, &parts[k..], value.clone()),
                _ => return Err(format!("`{part}`'s parent is not a table")),
            };
        }
        Ok(())
    })();
    if let Item::Table(back) = item {
        *t = back;
    }
    r
}

fn set_in_inline(t: &mut toml_edit::InlineTable, parts: &[&str], value: Value) -> Result<(), String> {
    let (first, rest) = parts.split_first().ok_or("empty key")?;
    if rest.is_empty() {
        t.insert(*first, value);
        return Ok(());
    }
    match t.get_mut(first) {
        Some(Value::InlineTable(inner)) => set_in_inline(inner, rest, value),
        Some(_) => Err(format!("`{first}` is not a table")),
        None => {
            let mut inner = toml_edit::InlineTable::new();
            set_in_inline(&mut inner, rest, value)?;
            t.insert(*first, Value::InlineTable(inner));
            Ok(())
        }
    }
}

/// Byte span of the value at a dotted key (`wall.shape.radius`, `fluid.regions.0`) in a
/// parsed document, or of its nearest existing parent, for error line numbers.
pub fn span_of(doc: &toml_edit::Document<String>, key: &str) -> Option<Range<usize>> {
    let parts: Vec<&str> = key.split(['.', '[', ']']).filter(|p| !p.is_empty()).collect();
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
