//! Reading the TOML document: settings with their source spans, unit conversion and range checks
//! per key, overrides, replica counts, unknown keys with suggestions.

use super::params::{in_range, range_text, spec, Kind, Value};
use super::*;
use crate::dem::scene::{self};
use toml_edit::Item;

/// A value set somewhere in the file.
#[derive(Clone, Debug)]
pub(super) struct Setting {
    pub(super) key: &'static str,
    pub(super) value: Value,
    pub(super) span: usize,
    pub(super) raw: String,
}

pub(super) struct Ctx<'a> {
    pub(super) file: &'a str,
    pub(super) text: &'a str,
}

impl Ctx<'_> {
    pub(super) fn error(
        &self,
        offset: usize,
        key: &str,
        value: &str,
        message: impl Into<String>,
    ) -> SweepError {
        let before = &self.text[..offset.min(self.text.len())];
        let line = before.matches('\n').count() + 1;
        let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
        SweepError {
            file: self.file.to_string(),
            line,
            column,
            key: key.to_string(),
            value: value.to_string(),
            message: message.into(),
        }
    }
}

pub(super) fn item_span(item: &Item) -> usize {
    item.span().map(|r| r.start).unwrap_or(0)
}

pub(super) fn raw_text(item: &Item) -> String {
    match item {
        Item::Value(v) => v.to_string().trim().to_string(),
        Item::Table(_) => "<table>".into(),
        Item::ArrayOfTables(_) => "<array of tables>".into(),
        Item::None => String::new(),
    }
}

pub(super) fn type_name(item: &Item) -> &'static str {
    match item {
        Item::Value(toml_edit::Value::String(_)) => "a string",
        Item::Value(toml_edit::Value::Integer(_)) => "an integer",
        Item::Value(toml_edit::Value::Float(_)) => "a float",
        Item::Value(toml_edit::Value::Boolean(_)) => "a boolean",
        Item::Value(toml_edit::Value::Datetime(_)) => "a datetime",
        Item::Value(toml_edit::Value::Array(_)) => "an array",
        Item::Value(toml_edit::Value::InlineTable(_)) | Item::Table(_) => "a table",
        Item::ArrayOfTables(_) => "an array of tables",
        Item::None => "nothing",
    }
}

/// Flattens nested tables into dotted keys: (key, item, span of the key).
pub(super) fn flatten<'a>(
    prefix: &str,
    table: &'a dyn toml_edit::TableLike,
    out: &mut Vec<(String, &'a Item, usize)>,
) {
    for (k, item) in table.iter() {
        let key_span = table
            .get_key_value(k)
            .and_then(|(key, _)| key.span())
            .map(|r| r.start);
        let full = if prefix.is_empty() {
            k.to_string()
        } else {
            format!("{prefix}.{k}")
        };
        match item.as_table_like() {
            Some(sub) if !matches!(item, Item::Value(toml_edit::Value::Array(_))) => {
                flatten(&full, sub, out)
            }
            _ => out.push((full, item, key_span.unwrap_or_else(|| item_span(item)))),
        }
    }
}

/// The known key nearest to a mistyped one: the smallest Damerau–Levenshtein distance over the
/// whole dotted key (a typo anywhere: `grain.diamter`, `grian.diameter`), within a quarter of
/// its length; else a key with the same last part (a right name under the wrong table).
pub(super) fn suggest_key(key: &str) -> Option<&'static str> {
    let nearest = params::PARAMS
        .iter()
        .map(|p| (strsim::damerau_levenshtein(key, p.key), p.key))
        .min()?;
    let allowed = (key.len() / 4).max(2);
    if nearest.0 <= allowed {
        return Some(nearest.1);
    }
    params::PARAMS
        .iter()
        .find(|p| p.key.rsplit('.').next() == key.rsplit('.').next())
        .map(|p| p.key)
}

pub(super) fn known_keys_hint() -> String {
    params::PARAMS
        .iter()
        .map(|p| p.key)
        .collect::<Vec<_>>()
        .join(", ")
}

/// Converts one TOML value for parameter `key`.
pub(super) fn convert(
    ctx: &Ctx,
    key: &str,
    item: &Item,
    offset: usize,
) -> Result<Setting, SweepError> {
    let raw = raw_text(item);
    let Some(spec) = spec(key) else {
        let suggestion = suggest_key(key)
            .map(|k| format!(" (did you mean {k}?)"))
            .unwrap_or_default();
        return Err(ctx.error(
            offset,
            key,
            &raw,
            format!(
                "unknown parameter{suggestion}; known parameters: {}",
                known_keys_hint()
            ),
        ));
    };
    let value = match (&spec.kind, item) {
        (Kind::Number { dimension, .. }, Item::Value(v)) => {
            let x = match v {
                toml_edit::Value::Integer(i) => *i.value() as f64,
                toml_edit::Value::Float(f) => *f.value(),
                toml_edit::Value::String(s) => units::parse_quantity(s.value(), *dimension)
                    .map_err(|e| ctx.error(offset, key, &raw, e.0))?,
                _ => {
                    return Err(ctx.error(
                        offset,
                        key,
                        &raw,
                        format!(
                            "expected a number (SI) or a string with a unit, found {}",
                            type_name(item)
                        ),
                    ))
                }
            };
            if !in_range(&spec.kind, x) {
                return Err(ctx.error(
                    offset,
                    key,
                    &raw,
                    format!("{} must be in {}", spec.doc, range_text(&spec.kind)),
                ));
            }
            // −0 and 0 are the same physics: one canonical number, one job key.
            Value::Number(if x == 0.0 { 0.0 } else { x })
        }
        (Kind::Integer { low, high }, Item::Value(v)) => {
            let n: Option<u64> = match v {
                toml_edit::Value::Integer(i) => u64::try_from(*i.value()).ok(),
                toml_edit::Value::String(s) => s.value().trim().parse::<u64>().ok(),
                _ => None,
            };
            match n {
                Some(n) if n >= *low && n <= *high => Value::Integer(n),
                _ => {
                    return Err(ctx.error(
                        offset,
                        key,
                        &raw,
                        format!("{} must be an {}", spec.doc, range_text(&spec.kind)),
                    ))
                }
            }
        }
        (Kind::List { dimension }, Item::Value(toml_edit::Value::String(s))) => {
            let mut values = Vec::new();
            let parts: Vec<&str> = s.value().split(',').collect();
            // An empty string is the empty list; an empty item inside a list is a typo.
            let parts = if s.value().trim().is_empty() {
                Vec::new()
            } else {
                parts
            };
            for (position, part) in parts.into_iter().enumerate() {
                if part.trim().is_empty() {
                    return Err(ctx.error(
                        offset,
                        key,
                        &raw,
                        format!(
                            "list item {} is empty (two commas, or a trailing one?)",
                            position + 1
                        ),
                    ));
                }
                let x = units::parse_quantity(part.trim(), *dimension).map_err(|e| {
                    ctx.error(
                        offset,
                        key,
                        &raw,
                        format!("list item {:?}: {}", part.trim(), e.0),
                    )
                })?;
                if !(x.is_finite() && x > 0.0) {
                    return Err(ctx.error(
                        offset,
                        key,
                        &raw,
                        format!("list item {:?} must be > 0", part.trim()),
                    ));
                }
                values.push(format!("{x}"));
            }
            Value::Text(values.join(","))
        }
        // A yes/no key takes a TOML boolean (or the strings "true"/"false").
        (Kind::Choice(options), Item::Value(toml_edit::Value::Boolean(b)))
            if *options == ["false", "true"] =>
        {
            Value::Text(b.value().to_string())
        }
        (Kind::Choice(options), Item::Value(toml_edit::Value::String(s))) => {
            if !options.contains(&s.value().as_str()) {
                return Err(ctx.error(
                    offset,
                    key,
                    &raw,
                    format!("{} must be {}", spec.doc, range_text(&spec.kind)),
                ));
            }
            Value::Text(s.value().clone())
        }
        (kind, _) => {
            return Err(ctx.error(
                offset,
                key,
                &raw,
                format!("expected {}, found {}", range_text(kind), type_name(item)),
            ));
        }
    };
    Ok(Setting {
        key: spec.key,
        value,
        span: offset,
        raw,
    })
}

/// Reads a `base`-like table: returns (preset, its span, overrides).
pub(super) fn read_overrides(
    ctx: &Ctx,
    table: &dyn toml_edit::TableLike,
) -> Result<(Option<(String, usize)>, Vec<Setting>), SweepError> {
    let mut flat = Vec::new();
    flatten("", table, &mut flat);
    let mut preset = None;
    let mut settings = Vec::new();
    for (key, item, offset) in flat {
        if key == "preset" {
            let name = item.as_str().ok_or_else(|| {
                ctx.error(
                    offset,
                    "preset",
                    &raw_text(item),
                    "expected a preset name string",
                )
            })?;
            if scene::preset(name).is_none() {
                return Err(ctx.error(
                    offset,
                    "preset",
                    &raw_text(item),
                    format!(
                        "unknown preset; allowed: {}",
                        scene::PRESET_NAMES.join(", ")
                    ),
                ));
            }
            preset = Some((name.to_string(), offset));
            continue;
        }
        settings.push(convert(ctx, &key, item, offset)?);
    }
    Ok((preset, settings))
}

pub(super) const TOP_KEYS: &[&str] = &[
    "name",
    "description",
    "replicas",
    "max_jobs",
    "base",
    "study",
];

pub(super) const STUDY_KEYS: &[&str] = &["name", "mode", "replicas", "base", "vary"];

pub(super) fn replicas_of(ctx: &Ctx, item: Option<&Item>, default: u32) -> Result<u32, SweepError> {
    match item {
        None => Ok(default),
        Some(item) => match item.as_integer() {
            Some(n) if (1..=1000).contains(&n) => Ok(n as u32),
            _ => Err(ctx.error(
                item_span(item),
                "replicas",
                &raw_text(item),
                "replicas must be an integer in [1, 1000]",
            )),
        },
    }
}

/// Errors on the first key of `table` outside `allowed`, pointing at that key.
pub(super) fn reject_unknown_keys(
    ctx: &Ctx,
    table: &toml_edit::Table,
    allowed: &[&str],
    prefix: &str,
    what: &str,
) -> Result<(), SweepError> {
    for (k, item) in table.iter() {
        if !allowed.contains(&k) {
            let offset = table
                .key(k)
                .and_then(|key| key.span())
                .map(|r| r.start)
                .unwrap_or_else(|| item_span(item));
            return Err(ctx.error(
                offset,
                &format!("{prefix}{k}"),
                &raw_text(item),
                format!("unknown {what} key; allowed: {}", allowed.join(", ")),
            ));
        }
    }
    Ok(())
}
