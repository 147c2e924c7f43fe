//! Sweep files: parsing with file:line:column errors, validation, expansion into jobs
//! (grid, zip, one-at-a-time, replicas) and the canonical job identity.
//!
//! A sweep file names a campaign, a `base` scene (a preset plus overrides), and studies that
//! override the base (their own baseline) and vary parameters. Expansion is pure: the same file
//! always gives the same job list, and nothing here touches the database.

mod expansion;
mod identity;
pub mod params;
mod reading;
mod stored;
mod studies;
pub mod units;
mod validation;

pub use identity::*;
use reading::*;
pub use validation::triaxial_shear_steps;

use params::Params;
use std::fmt;
use toml_edit::ImDocument;

/// Without `--force`, a sweep may expand to at most this many jobs.
pub const DEFAULT_MAX_JOBS: usize = 10_000;
/// The most jobs one submission may expand to, even with `--force` (the scheduler benchmark
/// submits 10⁵).
pub const HARD_MAX_JOBS: usize = 1_000_000;
/// The longest list of values a varied key may have.
pub const MAX_VALUES_PER_KEY: usize = 10_000;
/// The largest sweep file read (a sweep is a few kilobytes; this stops `/dev/zero` and friends).
pub const MAX_SWEEP_BYTES: u64 = 1 << 20;
pub const DEFAULT_PRESET: &str = "quick";

/// How a study combines its varied keys.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// The Cartesian product of the lists (the default).
    Grid,
    /// The lists in lockstep (equal lengths).
    Zip,
    /// The baseline, then each listed value alone.
    OneAtATime,
}

impl Mode {
    /// The mode names as an error message lists them.
    pub const NAMES: &'static str = "\"grid\", \"zip\", \"one-at-a-time\"";
    pub fn parse(text: &str) -> Option<Mode> {
        match text {
            "grid" => Some(Mode::Grid),
            "zip" => Some(Mode::Zip),
            "one-at-a-time" => Some(Mode::OneAtATime),
            _ => None,
        }
    }
}

/// A validation error, always pointing into the file.
#[derive(Clone, Debug, PartialEq)]
pub struct SweepError {
    pub file: String,
    pub line: usize,
    pub column: usize,
    pub key: String,
    pub value: String,
    pub message: String,
}

impl fmt::Display for SweepError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.value.is_empty() {
            write!(
                f,
                "{}:{}:{}: {}: {}",
                self.file, self.line, self.column, self.key, self.message
            )
        } else {
            write!(
                f,
                "{}:{}:{}: {} = {}: {}",
                self.file, self.line, self.column, self.key, self.value, self.message
            )
        }
    }
}
impl std::error::Error for SweepError {}

/// One job of an expanded sweep.
#[derive(Clone, Debug, PartialEq)]
pub struct ExpandedJob {
    pub key: String,
    pub params: Params,
    pub canonical_json: String,
    pub preset: String,
    pub study: String,
    /// The varied parameter(s), comma-separated; empty for a study's baseline.
    pub parameter: String,
    pub value: Option<String>,
    pub replica: u32,
    /// The prepared bed this job starts from (a job of kind `bed`), and its canonical JSON.
    pub bed_key: String,
    pub bed_json: String,
}

#[derive(Clone, Debug)]
pub struct Sweep {
    pub name: String,
    pub description: String,
    pub file: String,
    pub text: String,
    pub jobs: Vec<ExpandedJob>,
    pub warnings: Vec<String>,
}

impl Sweep {
    /// Distinct job keys, in first-appearance order.
    pub fn unique_job_count(&self) -> usize {
        let mut seen = std::collections::HashSet::new();
        self.jobs
            .iter()
            .filter(|j| seen.insert(j.key.clone()))
            .count()
    }
}

#[derive(Clone, Copy, Debug, Default)]
pub struct ExpandOptions {
    /// Accept sweeps larger than their `max_jobs`.
    pub force: bool,
}

pub fn load(path: &std::path::Path, options: ExpandOptions) -> Result<Sweep, SweepError> {
    use std::io::Read;
    let file = path.display().to_string();
    let fail = |message: String| SweepError {
        file: file.clone(),
        line: 0,
        column: 0,
        key: "file".into(),
        value: String::new(),
        message,
    };
    let mut bytes = Vec::new();
    std::fs::File::open(path)
        .and_then(|f| f.take(MAX_SWEEP_BYTES + 1).read_to_end(&mut bytes))
        .map_err(|e| fail(format!("cannot read: {e}")))?;
    if bytes.len() as u64 > MAX_SWEEP_BYTES {
        return Err(fail(format!(
            "the file is larger than {} KiB; a sweep file is a few kilobytes",
            MAX_SWEEP_BYTES / 1024
        )));
    }
    parse_bytes(&file, bytes, options)
}

/// Checks that `bytes` are UTF-8 (the error names the first bad byte), then [`parse`]s them.
pub fn parse_bytes(
    file: &str,
    bytes: Vec<u8>,
    options: ExpandOptions,
) -> Result<Sweep, SweepError> {
    let text = String::from_utf8(bytes).map_err(|e| {
        let at = e.utf8_error().valid_up_to();
        let before = &e.as_bytes()[..at];
        let line = before.iter().filter(|b| **b == b'\n').count() + 1;
        let column = at
            - before
                .iter()
                .rposition(|b| *b == b'\n')
                .map_or(0, |p| p + 1)
            + 1;
        SweepError {
            file: file.to_string(),
            line,
            column,
            key: "file".into(),
            value: format!("byte 0x{:02x}", e.as_bytes()[at]),
            message: format!("not UTF-8: the first bad byte is at offset {at}"),
        }
    })?;
    parse(file, &text, options)
}

/// Parses, validates and expands a sweep. Nothing is written anywhere.
pub fn parse(file: &str, text: &str, options: ExpandOptions) -> Result<Sweep, SweepError> {
    let ctx = Ctx { file, text };
    let document = ImDocument::parse(text).map_err(|e| {
        let offset = e.span().map(|r| r.start).unwrap_or(0);
        let message = e.message().to_string();
        ctx.error(offset, "syntax", "", format!("invalid TOML: {message}"))
    })?;
    let root = document.as_table();
    reject_unknown_keys(&ctx, root, TOP_KEYS, "", "top-level")?;
    let header = studies::read_header(&ctx, root)?;
    let studies = studies::read_studies(&ctx, root, header.replicas)?;
    let mut expansion = expansion::Expansion::new(&ctx, &header, options);
    for study in &studies {
        expansion.add_study(study)?;
    }
    let (jobs, warnings) = expansion.finish();
    Ok(Sweep {
        name: header.name,
        description: header.description,
        file: file.to_string(),
        text: text.to_string(),
        jobs,
        warnings,
    })
}
