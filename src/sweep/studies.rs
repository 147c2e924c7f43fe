//! Reading a sweep file's header (name, description, limits, replicas, `[base]`) and its
//! `[[study]]` tables, with file:line:column errors; nothing is expanded here.

use super::reading::*;
use super::{Mode, SweepError, DEFAULT_MAX_JOBS};
use toml_edit::{Item, Table};

/// The top level of a sweep file.
pub(super) struct Header {
    pub name: String,
    pub description: String,
    pub max_jobs: usize,
    /// Replicas of every study that does not set its own.
    pub replicas: u32,
    /// `[base]`: its preset (with the span it was read at) and overrides.
    pub preset: Option<(String, usize)>,
    pub settings: Vec<Setting>,
}

/// One `[[study]]` table as read.
pub(super) struct Study<'a> {
    pub name: String,
    pub mode: Mode,
    pub mode_span: usize,
    pub replicas: u32,
    pub preset: Option<(String, usize)>,
    pub settings: Vec<Setting>,
    /// Varied keys with their value lists and where they are.
    pub vary: Vec<(String, &'a Item, usize)>,
    pub span: usize,
}

pub(super) fn read_header(ctx: &Ctx, root: &Table) -> Result<Header, SweepError> {
    let name_item = root
        .get("name")
        .ok_or_else(|| ctx.error(0, "name", "", "a sweep needs a campaign name"))?;
    let name = name_item
        .as_str()
        .filter(|n| {
            !n.is_empty()
                && n.chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
        })
        .ok_or_else(|| {
            ctx.error(
                item_span(name_item),
                "name",
                &raw_text(name_item),
                "campaign name must be a non-empty string of letters, digits, '-' and '_'",
            )
        })?
        .to_string();
    let description = match root.get("description") {
        None => String::new(),
        Some(item) => string_of(ctx, item, "description")?,
    };
    let max_jobs = match root.get("max_jobs") {
        None => DEFAULT_MAX_JOBS,
        Some(item) => match item.as_integer() {
            Some(n) if n >= 1 => n as usize,
            _ => {
                return Err(ctx.error(
                    item_span(item),
                    "max_jobs",
                    &raw_text(item),
                    "max_jobs must be a positive integer",
                ))
            }
        },
    };
    let replicas = replicas_of(ctx, root.get("replicas"), 1)?;
    let (preset, settings) = overrides_of(ctx, root.get("base"), "base")?;
    Ok(Header {
        name,
        description,
        max_jobs,
        replicas,
        preset,
        settings,
    })
}

fn string_of(ctx: &Ctx, item: &Item, key: &str) -> Result<String, SweepError> {
    item.as_str()
        .map(str::to_string)
        .ok_or_else(|| ctx.error(item_span(item), key, &raw_text(item), "expected a string"))
}

/// A `base` table's preset and overrides (none when absent).
#[allow(clippy::type_complexity)]
fn overrides_of(
    ctx: &Ctx,
    item: Option<&Item>,
    key: &str,
) -> Result<(Option<(String, usize)>, Vec<Setting>), SweepError> {
    match item {
        None => Ok((None, Vec::new())),
        Some(item) => {
            let table = item.as_table_like().ok_or_else(|| {
                ctx.error(item_span(item), key, &raw_text(item), "expected a table")
            })?;
            read_overrides(ctx, table)
        }
    }
}

/// The `[[study]]` tables, or one study named "base" (the base point alone) when there are none.
pub(super) fn read_studies<'a>(
    ctx: &Ctx,
    root: &'a Table,
    top_replicas: u32,
) -> Result<Vec<Study<'a>>, SweepError> {
    let mut studies: Vec<Study<'a>> = Vec::new();
    if let Some(item) = root.get("study") {
        let array = item.as_array_of_tables().ok_or_else(|| {
            ctx.error(
                item_span(item),
                "study",
                &raw_text(item),
                "expected [[study]] tables",
            )
        })?;
        for (index, table) in array.iter().enumerate() {
            let study = read_study(ctx, index, table, top_replicas)?;
            if let Some(item) = table.get("name") {
                if studies.iter().any(|s| s.name == study.name) {
                    return Err(ctx.error(
                        item_span(item),
                        "study.name",
                        &raw_text(item),
                        format!("a second study named {:?}: study names must differ (results are grouped by them)", study.name),
                    ));
                }
            }
            studies.push(study);
        }
    }
    if studies.is_empty() {
        studies.push(Study {
            name: "base".into(),
            mode: Mode::Grid,
            mode_span: 0,
            replicas: top_replicas,
            preset: None,
            settings: Vec::new(),
            vary: Vec::new(),
            span: 0,
        });
    }
    Ok(studies)
}

fn read_study<'a>(
    ctx: &Ctx,
    index: usize,
    table: &'a Table,
    top_replicas: u32,
) -> Result<Study<'a>, SweepError> {
    let span = table.span().map(|r| r.start).unwrap_or(0);
    reject_unknown_keys(ctx, table, STUDY_KEYS, "study.", "study")?;
    let name = match table.get("name") {
        Some(item) => string_of(ctx, item, "study.name")?,
        None => format!("study{}", index + 1),
    };
    let (mode, mode_span) = match table.get("mode") {
        None => (Mode::Grid, span),
        Some(item) => {
            let text = item.as_str().ok_or_else(|| {
                ctx.error(
                    item_span(item),
                    "study.mode",
                    &raw_text(item),
                    "expected \"grid\", \"zip\" or \"one-at-a-time\"",
                )
            })?;
            let mode = Mode::parse(text).ok_or_else(|| {
                ctx.error(
                    item_span(item),
                    "study.mode",
                    text,
                    format!("mode must be one of {}", Mode::NAMES),
                )
            })?;
            (mode, item_span(item))
        }
    };
    let replicas = replicas_of(ctx, table.get("replicas"), top_replicas)?;
    let (preset, settings) = overrides_of(ctx, table.get("base"), "study.base")?;
    let mut vary = Vec::new();
    if let Some(item) = table.get("vary") {
        let t = item.as_table_like().ok_or_else(|| {
            ctx.error(
                item_span(item),
                "study.vary",
                &raw_text(item),
                "expected a table of value lists",
            )
        })?;
        flatten("", t, &mut vary);
    }
    Ok(Study {
        name,
        mode,
        mode_span,
        replicas,
        preset,
        settings,
        vary,
        span,
    })
}
