//! Sweep files: parsing with file:line:column errors, validation, expansion into jobs
//! (grid, zip, one-at-a-time, replicas) and the canonical job identity.
//!
//! A sweep file names a campaign, a `base` scene (a preset plus overrides), and studies that
//! override the base (their own baseline) and vary parameters. Expansion is pure: the same file
//! always gives the same job list, and nothing here touches the database.

pub mod params;
pub mod units;

use crate::dem::scene::{self, GRAVITY};
use crate::dem::timestep;
use params::{in_range, range_text, spec, Kind, Params, Value};
use std::collections::BTreeMap;
use std::fmt;
use toml_edit::{ImDocument, Item};

/// Without `--force`, a sweep may expand to at most this many jobs.
pub const DEFAULT_MAX_JOBS: usize = 10_000;
pub const DEFAULT_PRESET: &str = "quick";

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

/// Canonical identity of a parameter set: sorted-key JSON of the SI values plus the kernel
/// model version, hashed with blake3 (first 16 bytes, hex).
pub fn canonical_identity(params: &Params) -> (String, String) {
    let mut map = serde_json::Map::new();
    for (k, v) in params {
        map.insert((*k).to_string(), v.to_json());
    }
    let mut root = serde_json::Map::new();
    root.insert(
        "model_version".into(),
        serde_json::Value::String(crate::dem::MODEL_VERSION.into()),
    );
    root.insert("params".into(), serde_json::Value::Object(map));
    let json = serde_json::to_string(&serde_json::Value::Object(root)).expect("json");
    let hash = blake3::hash(json.as_bytes());
    (hex(&hash.as_bytes()[..16]), json)
}

/// Keys that do not shape the prepared bed: jobs differing only in these share one bed.
pub const PENETRATION_ONLY_KEYS: [&str; 3] = [
    "intruder.speed",
    "penetration.target_depth",
    "penetration.fdr_interval",
];
/// With protocol `insert` the intruder is absent while the bed forms, so these do not shape it
/// either (sharing across μ_gi is possible only then).
pub const INSERT_INTRUDER_KEYS: [&str; 4] = [
    "intruder.diameter",
    "intruder.length",
    "friction.grain_intruder",
    "preparation.immersion",
];

/// The parameters that shape a job's bed.
pub fn bed_params(params: &Params) -> Params {
    let insert =
        matches!(params.get("preparation.protocol"), Some(Value::Text(p)) if p == "insert");
    params
        .iter()
        .filter(|(k, _)| {
            !PENETRATION_ONLY_KEYS.contains(k) && !(insert && INSERT_INTRUDER_KEYS.contains(k))
        })
        .map(|(k, v)| (*k, v.clone()))
        .collect()
}

/// Identity of a prepared bed: like a job's, over [`bed_params`], marked `"kind": "bed"`.
pub fn bed_identity(params: &Params) -> (String, String) {
    let mut map = serde_json::Map::new();
    for (k, v) in &bed_params(params) {
        map.insert((*k).to_string(), v.to_json());
    }
    let mut root = serde_json::Map::new();
    root.insert("kind".into(), serde_json::Value::String("bed".into()));
    root.insert(
        "model_version".into(),
        serde_json::Value::String(crate::dem::MODEL_VERSION.into()),
    );
    root.insert("params".into(), serde_json::Value::Object(map));
    let json = serde_json::to_string(&serde_json::Value::Object(root)).expect("json");
    (hex(&blake3::hash(json.as_bytes()).as_bytes()[..16]), json)
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Seed of replica `r` of a point whose seed is `base`: replica 0 keeps `base`; replica r ≥ 1
/// takes the first 8 bytes (little endian) of blake3(base ‖ r), both as u64 little endian.
pub fn replica_seed(base: u64, replica: u32) -> u64 {
    if replica == 0 {
        return base;
    }
    let mut input = [0u8; 16];
    input[..8].copy_from_slice(&base.to_le_bytes());
    input[8..].copy_from_slice(&(replica as u64).to_le_bytes());
    let hash = blake3::hash(&input);
    u64::from_le_bytes(hash.as_bytes()[..8].try_into().unwrap())
}

pub fn load(path: &std::path::Path, options: ExpandOptions) -> Result<Sweep, SweepError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| SweepError {
        file: file.clone(),
        line: 0,
        column: 0,
        key: "file".into(),
        value: String::new(),
        message: format!("cannot read: {e}"),
    })?;
    parse(&file, &text, options)
}

/// A value set somewhere in the file.
#[derive(Clone, Debug)]
struct Setting {
    key: &'static str,
    value: Value,
    span: usize,
    raw: String,
}

struct Ctx<'a> {
    file: &'a str,
    text: &'a str,
}

impl Ctx<'_> {
    fn error(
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

fn item_span(item: &Item) -> usize {
    item.span().map(|r| r.start).unwrap_or(0)
}

fn raw_text(item: &Item) -> String {
    match item {
        Item::Value(v) => v.to_string().trim().to_string(),
        Item::Table(_) => "<table>".into(),
        Item::ArrayOfTables(_) => "<array of tables>".into(),
        Item::None => String::new(),
    }
}

fn type_name(item: &Item) -> &'static str {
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
fn flatten<'a>(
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

fn known_keys_hint() -> String {
    params::PARAMS
        .iter()
        .map(|p| p.key)
        .collect::<Vec<_>>()
        .join(", ")
}

/// Converts one TOML value for parameter `key`.
fn convert(ctx: &Ctx, key: &str, item: &Item, offset: usize) -> Result<Setting, SweepError> {
    let raw = raw_text(item);
    let Some(spec) = spec(key) else {
        let suggestion = params::PARAMS
            .iter()
            .find(|p| p.key.rsplit('.').next() == key.rsplit('.').next())
            .map(|p| format!(" (did you mean {}?)", p.key))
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
            Value::Number(x)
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
            for part in s.value().split(',').filter(|p| !p.trim().is_empty()) {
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
fn read_overrides(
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

/// A point to check and expand: the resolved parameters plus where each came from.
#[derive(Clone)]
struct Point {
    params: Params,
    origin: BTreeMap<&'static str, (usize, String)>,
    preset_span: usize,
}

impl Point {
    fn apply(&mut self, s: &Setting) {
        self.params.insert(s.key, s.value.clone());
        self.origin.insert(s.key, (s.span, s.raw.clone()));
    }
    fn num(&self, key: &str) -> f64 {
        self.params[key].as_f64()
    }
    /// Where to point an error about `keys`: the latest one set in the file, else the preset.
    fn blame(&self, keys: &[&str]) -> (usize, String, String) {
        let mut best: Option<(usize, String, String)> = None;
        for k in keys {
            if let Some((span, raw)) = self.origin.get(k) {
                if best.as_ref().is_none_or(|b| *span > b.0) {
                    best = Some((*span, k.to_string(), raw.clone()));
                }
            }
        }
        best.unwrap_or((
            self.preset_span,
            keys[0].to_string(),
            self.params[keys[0]].display(),
        ))
    }
}

/// Physical consistency of one resolved point. Errors are fatal (and name the point);
/// warnings are returned without the point, so the caller can count repeats.
fn check_point(ctx: &Ctx, point: &Point, context: &str) -> Result<Vec<String>, SweepError> {
    let mut warnings = Vec::new();
    let d = point.num("grain.diameter");
    let big_d = point.num("container.diameter");
    let d1 = point.num("intruder.diameter");
    let h = point.num("bed.height");
    let length = point.num("intruder.length");
    let depth = point.num("penetration.target_depth");
    let immersion = point.num("preparation.immersion") * d;
    let mm = |x: f64| format!("{:.3} mm", x * 1e3);
    let fail = |keys: &[&str], message: String| {
        let (span, key, raw) = point.blame(keys);
        ctx.error(span, &key, &raw, format!("{message}{context}"))
    };
    if (big_d - d1) / 2.0 < 5.0 * d {
        return Err(fail(
            &["container.diameter", "intruder.diameter", "grain.diameter"],
            format!("the container must be at least 5 grain diameters wider than the intruder on each side: (D − D₁)/2 = {} < 5 d = {}", mm((big_d - d1) / 2.0), mm(5.0 * d)),
        ));
    }
    if big_d / d1 < 6.0 {
        warnings.push(format!(
            "D/D₁ = {:.2} < 6 (the paper uses 6.7): side walls may affect the FDR",
            big_d / d1
        ));
    }
    if immersion + depth >= length - 2.0 * d {
        return Err(fail(
            &["penetration.target_depth", "intruder.length", "preparation.immersion"],
            format!("immersion + target depth = {} must stay below the intruder length − 2 d = {} (grains would spill over its top)", mm(immersion + depth), mm(length - 2.0 * d)),
        ));
    }
    if immersion + depth >= h - d {
        return Err(fail(
            &["penetration.target_depth", "bed.height"],
            format!("immersion + target depth = {} must stay above the floor: at most bed height − d = {}", mm(immersion + depth), mm(h - d)),
        ));
    }
    let final_clearance = h - immersion - depth;
    let apex = 1.63 * 0.5 * d1 + 5.0 * d;
    if final_clearance < apex {
        warnings.push(format!(
            "the floor is {} below the final intruder bottom, closer than the stagnant cone (H̃_ss·R + 5 d = {})",
            mm(final_clearance),
            mm(apex)
        ));
    }
    if point.num("container.height") < h + 5.0 * d {
        return Err(fail(
            &["container.height", "bed.height"],
            format!("the container ({}) must be at least 5 grain diameters taller than the bed ({}) to pour it", mm(point.num("container.height")), mm(h)),
        ));
    }
    let text = |k: &str| match &point.params[k] {
        params::Value::Text(t) => t.clone(),
        _ => String::new(),
    };
    let size_keys = [
        "grain.size_distribution.kind",
        "grain.size_distribution.sd",
        "grain.size_distribution.min",
        "grain.size_distribution.max",
        "grain.size_distribution.diameters",
        "grain.size_distribution.fractions",
        "grain.diameter",
    ];
    if let Some(sizes) = params::size_distribution_of(&point.params) {
        if text("grain.shape") != "sphere" {
            return Err(fail(
                &["grain.shape", "grain.size_distribution.kind"],
                "size distributions are for spheres; dimers and trimers are monodisperse".into(),
            ));
        }
        if let Err(reason) = sizes.validate() {
            return Err(fail(
                &size_keys,
                format!("grain size distribution: {reason}"),
            ));
        }
        if sizes.largest() > 2.0 * sizes.smallest() {
            warnings.push(format!(
                "the largest grain ({}) is over twice the smallest ({}): the time step follows the smallest, the neighbour cells the largest",
                mm(sizes.largest()),
                mm(sizes.smallest())
            ));
        }
    }
    let packing = point.num("preparation.packing_fraction");
    if packing != 0.0 && packing < 0.50 {
        return Err(fail(
            &["preparation.packing_fraction"],
            "a packing-fraction target must be 0 (not controlled) or in [0.50, 0.66] for spheres"
                .into(),
        ));
    }
    if point.num("penetration.fdr_interval") > depth / 10.0 {
        return Err(fail(
            &["penetration.fdr_interval", "penetration.target_depth"],
            format!(
                "the FDR interval must be at most a tenth of the target depth ({})",
                mm(depth / 10.0)
            ),
        ));
    }
    let scene = params::scene_from_params(&point.params);
    let dt = scene.dt();
    let m = scene.material.density * std::f64::consts::PI / 6.0 * d * d * d;
    let drop_height = 6.0 * d;
    let impact = (2.0 * GRAVITY * drop_height).sqrt() + scene.intruder_speed;
    let t_hertz = timestep::hertz_collision_time(
        m,
        0.5 * d,
        scene.material.effective_youngs_grain_rigid(),
        impact,
    );
    if t_hertz / dt < 5.0 {
        return Err(fail(
            &["numerics.dt_fraction", "grain.shear_modulus"],
            format!("a {impact:.2} m/s impact lasts only {:.1} time steps (at least 5 needed, 10 advised)", t_hertz / dt),
        ));
    }
    if t_hertz / dt < 10.0 {
        warnings.push(format!(
            "a {impact:.2} m/s impact lasts only {:.1} steps (10 advised)",
            t_hertz / dt
        ));
    }
    if scene.intruder_speed > scene.critical_speed() {
        warnings.push(format!(
            "intruder speed {:.2} cm/s exceeds v_c = √(2gd)/10 = {:.2} cm/s",
            scene.intruder_speed * 100.0,
            scene.critical_speed() * 100.0
        ));
    }
    Ok(warnings)
}

fn base_point(ctx: &Ctx, preset: &str, preset_span: usize) -> Result<Point, SweepError> {
    let scene = scene::preset(preset).ok_or_else(|| {
        ctx.error(
            preset_span,
            "preset",
            preset,
            format!(
                "unknown preset; allowed: {}",
                scene::PRESET_NAMES.join(", ")
            ),
        )
    })?;
    Ok(Point {
        params: params::params_from_scene(&scene),
        origin: BTreeMap::new(),
        preset_span,
    })
}

const TOP_KEYS: &[&str] = &[
    "name",
    "description",
    "replicas",
    "max_jobs",
    "base",
    "study",
];
const STUDY_KEYS: &[&str] = &["name", "mode", "replicas", "base", "vary"];

fn replicas_of(ctx: &Ctx, item: Option<&Item>, default: u32) -> Result<u32, SweepError> {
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
fn reject_unknown_keys(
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
        Some(item) => item
            .as_str()
            .ok_or_else(|| {
                ctx.error(
                    item_span(item),
                    "description",
                    &raw_text(item),
                    "expected a string",
                )
            })?
            .to_string(),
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
    let top_replicas = replicas_of(&ctx, root.get("replicas"), 1)?;
    let (base_preset, base_settings) = match root.get("base") {
        None => (None, Vec::new()),
        Some(item) => {
            let table = item.as_table_like().ok_or_else(|| {
                ctx.error(item_span(item), "base", &raw_text(item), "expected a table")
            })?;
            read_overrides(&ctx, table)?
        }
    };

    struct Study<'a> {
        name: String,
        mode: String,
        mode_span: usize,
        replicas: u32,
        preset: Option<(String, usize)>,
        settings: Vec<Setting>,
        vary: Vec<(String, &'a Item, usize)>,
        span: usize,
    }
    let mut studies = Vec::new();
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
            let span = table.span().map(|r| r.start).unwrap_or(0);
            reject_unknown_keys(&ctx, table, STUDY_KEYS, "study.", "study")?;
            let study_name = match table.get("name") {
                Some(item) => item
                    .as_str()
                    .ok_or_else(|| {
                        ctx.error(
                            item_span(item),
                            "study.name",
                            &raw_text(item),
                            "expected a string",
                        )
                    })?
                    .to_string(),
                None => format!("study{}", index + 1),
            };
            let (mode, mode_span) = match table.get("mode") {
                Some(item) => (
                    item.as_str()
                        .ok_or_else(|| {
                            ctx.error(
                                item_span(item),
                                "study.mode",
                                &raw_text(item),
                                "expected \"grid\", \"zip\" or \"one-at-a-time\"",
                            )
                        })?
                        .to_string(),
                    item_span(item),
                ),
                None => ("grid".to_string(), span),
            };
            if !["grid", "zip", "one-at-a-time"].contains(&mode.as_str()) {
                return Err(ctx.error(
                    mode_span,
                    "study.mode",
                    &mode,
                    "mode must be one of \"grid\", \"zip\", \"one-at-a-time\"",
                ));
            }
            let replicas = replicas_of(&ctx, table.get("replicas"), top_replicas)?;
            let (preset, settings) = match table.get("base") {
                None => (None, Vec::new()),
                Some(item) => {
                    let t = item.as_table_like().ok_or_else(|| {
                        ctx.error(
                            item_span(item),
                            "study.base",
                            &raw_text(item),
                            "expected a table",
                        )
                    })?;
                    read_overrides(&ctx, t)?
                }
            };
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
            studies.push(Study {
                name: study_name,
                mode,
                mode_span,
                replicas,
                preset,
                settings,
                vary,
                span,
            });
        }
    }
    if studies.is_empty() {
        studies.push(Study {
            name: "base".into(),
            mode: "grid".into(),
            mode_span: 0,
            replicas: top_replicas,
            preset: None,
            settings: Vec::new(),
            vary: Vec::new(),
            span: 0,
        });
    }

    let mut jobs = Vec::new();
    // Warning text → (points it applies to, the first point), in first-seen order.
    let mut warning_order: Vec<String> = Vec::new();
    let mut warning_points: std::collections::HashMap<String, (usize, String)> =
        std::collections::HashMap::new();
    let mut checked: BTreeMap<String, ()> = BTreeMap::new();
    for study in &studies {
        let (preset, preset_span) = study
            .preset
            .clone()
            .or_else(|| base_preset.clone())
            .unwrap_or((DEFAULT_PRESET.to_string(), study.span));
        let mut baseline = base_point(&ctx, &preset, preset_span)?;
        for s in base_settings.iter().chain(study.settings.iter()) {
            baseline.apply(s);
        }
        // Value lists.
        let mut axes: Vec<(&'static str, Vec<Setting>)> = Vec::new();
        for (key, item, offset) in &study.vary {
            let array = match item {
                Item::Value(toml_edit::Value::Array(a)) => a,
                _ => {
                    return Err(ctx.error(
                        *offset,
                        key,
                        &raw_text(item),
                        "a varied parameter needs a list of values, e.g. [0.1, 0.3]",
                    ))
                }
            };
            if array.is_empty() {
                return Err(ctx.error(*offset, key, "[]", "the list of values is empty"));
            }
            let mut values = Vec::new();
            for v in array.iter() {
                let value_item = Item::Value(v.clone());
                let span = v.span().map(|r| r.start).unwrap_or(*offset);
                values.push(convert(&ctx, key, &value_item, span)?);
            }
            axes.push((values[0].key, values));
        }
        // Points as lists of settings.
        let mut points: Vec<(String, Option<String>, Vec<Setting>)> = Vec::new();
        match study.mode.as_str() {
            "one-at-a-time" => {
                points.push((String::new(), None, Vec::new()));
                for (key, values) in &axes {
                    for v in values {
                        points.push((key.to_string(), Some(v.value.display()), vec![v.clone()]));
                    }
                }
            }
            "zip" => {
                let lengths: Vec<usize> = axes.iter().map(|(_, v)| v.len()).collect();
                if lengths.iter().any(|&l| l != lengths[0]) {
                    let (key, values) = axes.iter().find(|(_, v)| v.len() != lengths[0]).unwrap();
                    return Err(ctx.error(
                        values[0].span,
                        key,
                        &values
                            .iter()
                            .map(|v| v.raw.clone())
                            .collect::<Vec<_>>()
                            .join(", "),
                        format!("zip needs lists of equal length; lengths are {lengths:?}"),
                    ));
                }
                let names = axes.iter().map(|(k, _)| *k).collect::<Vec<_>>().join(",");
                for i in 0..lengths.first().copied().unwrap_or(0) {
                    let settings: Vec<Setting> = axes.iter().map(|(_, v)| v[i].clone()).collect();
                    let value = settings
                        .iter()
                        .map(|s| s.value.display())
                        .collect::<Vec<_>>()
                        .join(",");
                    points.push((names.clone(), Some(value), settings));
                }
                if axes.is_empty() {
                    points.push((String::new(), None, Vec::new()));
                }
            }
            _ => {
                let names = axes.iter().map(|(k, _)| *k).collect::<Vec<_>>().join(",");
                let mut combos: Vec<Vec<Setting>> = vec![Vec::new()];
                for (_, values) in &axes {
                    let mut next = Vec::with_capacity(combos.len() * values.len());
                    for c in &combos {
                        for v in values {
                            let mut c2 = c.clone();
                            c2.push(v.clone());
                            next.push(c2);
                        }
                    }
                    combos = next;
                    if combos.len() > max_jobs.max(DEFAULT_MAX_JOBS) * 1000 {
                        break;
                    }
                }
                for settings in combos {
                    let value = (!settings.is_empty()).then(|| {
                        settings
                            .iter()
                            .map(|s| s.value.display())
                            .collect::<Vec<_>>()
                            .join(",")
                    });
                    points.push((
                        if settings.is_empty() {
                            String::new()
                        } else {
                            names.clone()
                        },
                        value,
                        settings,
                    ));
                }
            }
        }
        let expected = points.len() * study.replicas as usize + jobs.len();
        if expected > max_jobs && !options.force {
            return Err(ctx.error(
                study.mode_span.max(study.span),
                &format!("study {}", study.name),
                &format!("{expected} jobs"),
                format!("the sweep expands to more than max_jobs = {max_jobs} jobs; pass --force (or raise max_jobs) if this is intended"),
            ));
        }
        for (parameter, value, settings) in points {
            let mut point = baseline.clone();
            for s in &settings {
                point.apply(s);
            }
            let base_seed = match point.params["seed"] {
                Value::Integer(s) => s,
                _ => unreachable!(),
            };
            for replica in 0..study.replicas {
                let mut p = point.clone();
                p.params
                    .insert("seed", Value::Integer(replica_seed(base_seed, replica)));
                let (key, canonical_json) = canonical_identity(&p.params);
                let (bed_key, bed_json) = bed_identity(&p.params);
                if checked.insert(key.clone(), ()).is_none() {
                    let context = if parameter.is_empty() {
                        format!(" (study \"{}\" baseline)", study.name)
                    } else {
                        format!(
                            " (study \"{}\", {} = {})",
                            study.name,
                            parameter,
                            value.clone().unwrap_or_default()
                        )
                    };
                    for w in check_point(&ctx, &p, &context)? {
                        match warning_points.get_mut(&w) {
                            Some(entry) => entry.0 += 1,
                            None => {
                                warning_points.insert(w.clone(), (1, context.trim().to_string()));
                                warning_order.push(w);
                            }
                        }
                    }
                }
                jobs.push(ExpandedJob {
                    key,
                    params: p.params,
                    canonical_json,
                    preset: preset.clone(),
                    study: study.name.clone(),
                    parameter: parameter.clone(),
                    value: value.clone(),
                    replica,
                    bed_key,
                    bed_json,
                });
            }
        }
    }
    let warnings = warning_order
        .into_iter()
        .map(|w| {
            let (count, first) = &warning_points[&w];
            if *count == 1 {
                format!("{w} {first}")
            } else {
                format!("{w} {first} and {} more points", count - 1)
            }
        })
        .collect();
    Ok(Sweep {
        name,
        description,
        file: file.to_string(),
        text: text.to_string(),
        jobs,
        warnings,
    })
}
