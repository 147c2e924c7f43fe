//! The parameter namespace of a job: every key a sweep file may set, in one table
//! ([`PARAMS`], `table.rs`) that says for each key its range, where it lives in the kernel's
//! [`SceneDescription`], the value that reproduces the behaviour from before it existed, and
//! which identities it enters; and the conversions between a resolved parameter set and the
//! scene, driven by that table.

use super::units::Dimension;
use crate::dem::scene::SceneDescription;
use crate::dem::size_distribution::SizeDistribution;
use std::collections::BTreeMap;

mod table;
pub use table::{PARAMS, UNSAFE_DT_LIMIT};

/// What values a key takes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Kind {
    /// A real number in SI units with bounds; `open_low`/`open_high` exclude the bound itself.
    Number {
        dimension: Dimension,
        low: f64,
        high: f64,
        open_low: bool,
        open_high: bool,
    },
    Integer {
        low: u64,
        high: u64,
    },
    Choice(&'static [&'static str]),
    /// A comma-separated list of numbers in a string (`"3 mm, 4 mm"`), each with the dimension;
    /// stored canonically as SI numbers joined by commas ("" = empty).
    List {
        dimension: Dimension,
    },
}

/// Where a key's value lives.
#[derive(Clone, Copy)]
pub enum Home {
    /// A field of the scene, read and written by these two functions.
    Scene {
        get: fn(&SceneDescription) -> Value,
        set: fn(&mut SceneDescription, &Value),
    },
    /// One of the `grain.size_distribution.*` keys, which together make the scene's size
    /// distribution ([`size_distribution_of`]); `get` reads this key's part of it.
    SizeDistribution { get: fn(&SceneDescription) -> Value },
    /// Not part of the scene (the job's kind, the element test's settings, permissions): a
    /// preset does not set it, so it starts at its [`ParamSpec::since`] value.
    Job,
}

/// A constant parameter value (the table's own values).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Fixed {
    Number(f64),
    Integer(u64),
    Text(&'static str),
}

impl Fixed {
    pub fn value(self) -> Value {
        match self {
            Fixed::Number(x) => Value::Number(x),
            Fixed::Integer(i) => Value::Integer(i),
            Fixed::Text(t) => Value::Text(t.into()),
        }
    }
}

/// When a key enters the canonical identity of a job or bed that reads it.
#[derive(Clone, Copy)]
pub enum InIdentity {
    Always,
    /// Never (a permission or an analysis setting, which changes no trajectory).
    Never,
    /// Left out when this holds: the key is at the value that reproduces the behaviour from
    /// before it existed, so adding it changed no stored key.
    OmittedWhen(fn(&Params) -> bool),
}

/// Which job kinds read a key (and so hash it).
#[derive(Clone, Copy, PartialEq, Eq)]
pub enum ReadBy {
    Penetration,
    /// An element test only (`test`, `triaxial.*`): a penetration job's identity leaves it out.
    Element,
    /// Both: the material and the numerics an element test shares with the scene.
    Both,
}

/// Whether a key shapes a prepared bed (jobs that differ only in keys that do not share one).
#[derive(Clone, Copy, PartialEq, Eq)]
pub enum BedRole {
    Shapes,
    /// Only what comes after the preparation reads it.
    Not,
    /// Shapes the bed with protocol `paper` (the intruder stands in it as it forms), not with
    /// `insert` (the intruder arrives afterwards).
    WithIntruderStanding,
}

/// One key of the table.
pub struct ParamSpec {
    pub key: &'static str,
    pub kind: Kind,
    pub doc: &'static str,
    pub home: Home,
    /// The value that reproduces the behaviour from before the key existed; `None` for the keys
    /// as old as the table. A stored parameter set without the key reads as this value, and a
    /// [`Home::Job`] key starts at it.
    pub since: Option<Fixed>,
    pub identity: InIdentity,
    pub read_by: ReadBy,
    pub bed: BedRole,
    /// Part of the *material*: what an element test and a penetration run of the same grains
    /// share (the grains and the grain–grain contact law).
    pub material: bool,
}

impl ParamSpec {
    /// A penetration key of the scene, as old as the table, in every identity, shaping the bed.
    const fn scene(key: &'static str, kind: Kind, doc: &'static str, home: Home) -> ParamSpec {
        ParamSpec {
            key,
            kind,
            doc,
            home,
            since: None,
            identity: InIdentity::Always,
            read_by: ReadBy::Penetration,
            bed: BedRole::Shapes,
            material: false,
        }
    }
    /// A key outside the scene, read only by element tests, starting at `value`.
    const fn element(key: &'static str, kind: Kind, doc: &'static str, value: Fixed) -> ParamSpec {
        ParamSpec {
            since: Some(value),
            read_by: ReadBy::Element,
            bed: BedRole::Not,
            ..ParamSpec::scene(key, kind, doc, Home::Job)
        }
    }
    const fn since(self, value: Fixed) -> ParamSpec {
        ParamSpec {
            since: Some(value),
            ..self
        }
    }
    const fn identity(self, identity: InIdentity) -> ParamSpec {
        ParamSpec { identity, ..self }
    }
    /// Part of the material (read by element tests too).
    const fn material(self) -> ParamSpec {
        ParamSpec {
            material: true,
            read_by: ReadBy::Both,
            ..self
        }
    }
    /// Read by element tests too, without being part of the material.
    const fn element_too(self) -> ParamSpec {
        ParamSpec {
            read_by: ReadBy::Both,
            ..self
        }
    }
    const fn bed(self, bed: BedRole) -> ParamSpec {
        ParamSpec { bed, ..self }
    }
}

pub fn spec(key: &str) -> Option<&'static ParamSpec> {
    PARAMS.iter().find(|p| p.key == key)
}

/// Whether a resolved parameter set is an element test.
pub fn is_triaxial(p: &Params) -> bool {
    matches!(p.get("test"), Some(Value::Text(t)) if t == "triaxial")
}

/// A resolved parameter value.
#[derive(Clone, Debug, PartialEq)]
pub enum Value {
    Number(f64),
    Integer(u64),
    Text(String),
}

impl Value {
    pub fn to_json(&self) -> serde_json::Value {
        match self {
            Value::Number(x) => serde_json::json!(x),
            Value::Integer(i) => serde_json::json!(i),
            Value::Text(s) => serde_json::json!(s),
        }
    }
    pub fn display(&self) -> String {
        match self {
            Value::Number(x) => format!("{x}"),
            Value::Integer(i) => format!("{i}"),
            Value::Text(s) => s.clone(),
        }
    }
    pub fn as_f64(&self) -> f64 {
        match self {
            Value::Number(x) => *x,
            Value::Integer(i) => *i as f64,
            Value::Text(_) => f64::NAN,
        }
    }
}

/// A fully resolved parameter set: every key of [`PARAMS`], in SI.
pub type Params = BTreeMap<&'static str, Value>;

/// The parameter set of a preset scene: every scene key from the scene, every other key at its
/// starting value.
pub fn params_from_scene(s: &SceneDescription) -> Params {
    PARAMS
        .iter()
        .map(|spec| {
            let value = match spec.home {
                Home::Scene { get, .. } | Home::SizeDistribution { get } => get(s),
                Home::Job => spec
                    .since
                    .expect("a key outside the scene has a starting value")
                    .value(),
            };
            (spec.key, value)
        })
        .collect()
}

/// Builds the kernel's scene from a resolved parameter set (the inverse of
/// [`params_from_scene`]). Panics only if `params` was not produced by this module.
pub fn scene_from_params(p: &Params) -> SceneDescription {
    let mut scene = crate::dem::scene::preset("reduced").expect("the reduced preset exists");
    for spec in PARAMS {
        if let Home::Scene { set, .. } = spec.home {
            let value = p
                .get(spec.key)
                .unwrap_or_else(|| panic!("parameter {} missing", spec.key));
            set(&mut scene, value);
        }
    }
    scene.size_distribution = size_distribution_of(p);
    scene.penetration_dt_fraction = penetration_dt_of(p);
    scene.packing_tolerance = crate::dem::scene::PACKING_TOLERANCE;
    scene.with_mean_diameter()
}
/// The penetration's own time-step fraction, if it is set and differs from the preparation's.
pub fn penetration_dt_of(p: &Params) -> Option<f64> {
    let own = p.get("numerics.penetration_dt_fraction")?.as_f64();
    let preparation = p.get("numerics.dt_fraction")?.as_f64();
    (own > 0.0 && own != preparation).then_some(own)
}

/// The numbers of a canonical list value.
pub fn list_values(text: &str) -> Vec<f64> {
    text.split(',')
        .filter(|s| !s.trim().is_empty())
        .map(|s| s.trim().parse::<f64>().unwrap_or(f64::NAN))
        .collect()
}

pub(super) fn list_text(values: &[f64]) -> String {
    values
        .iter()
        .map(|v| format!("{v}"))
        .collect::<Vec<_>>()
        .join(",")
}

/// The size distribution of a resolved parameter set (None: monodisperse).
pub fn size_distribution_of(p: &Params) -> Option<SizeDistribution> {
    let number = |k: &str| p.get(k).map(Value::as_f64).unwrap_or(0.0);
    let text = |k: &str| match p.get(k) {
        Some(Value::Text(s)) => s.clone(),
        _ => String::new(),
    };
    match text("grain.size_distribution.kind").as_str() {
        "gaussian" => Some(SizeDistribution::TruncatedGaussian {
            mean: number("grain.diameter"),
            sd: number("grain.size_distribution.sd"),
            min: number("grain.size_distribution.min"),
            max: number("grain.size_distribution.max"),
        }),
        "discrete" => Some(SizeDistribution::Discrete {
            diameters: list_values(&text("grain.size_distribution.diameters")),
            fractions: list_values(&text("grain.size_distribution.fractions")),
        }),
        _ => None,
    }
}

/// Describes the allowed range of a number kind, for error messages.
pub fn range_text(kind: &Kind) -> String {
    match kind {
        Kind::Number {
            dimension,
            low,
            high,
            open_low,
            open_high,
        } => {
            let unit = dimension.si_unit();
            let unit = if unit.is_empty() {
                String::new()
            } else {
                format!(" {unit}")
            };
            format!(
                "{}{low}, {high}{}{unit}",
                if *open_low { "(" } else { "[" },
                if *open_high { ")" } else { "]" }
            )
        }
        Kind::Integer { low, high } => format!("integer in [{low}, {high}]"),
        Kind::List { dimension } => format!(
            "a string of comma-separated numbers{}",
            if dimension.si_unit().is_empty() {
                String::new()
            } else {
                format!(" with units ({})", dimension.si_unit())
            }
        ),
        Kind::Choice(options) => format!(
            "one of {}",
            options
                .iter()
                .map(|o| format!("\"{o}\""))
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

pub fn in_range(kind: &Kind, x: f64) -> bool {
    match kind {
        Kind::Number {
            low,
            high,
            open_low,
            open_high,
            ..
        } => {
            x.is_finite()
                && (if *open_low { x > *low } else { x >= *low })
                && (if *open_high { x < *high } else { x <= *high })
        }
        _ => true,
    }
}

pub use super::stored::{bed_params_from_json, params_from_json};
