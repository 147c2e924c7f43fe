//! The parameter namespace of a job: every key a sweep file may set, its dimension, its allowed
//! range, and the conversion between a resolved parameter set and the kernel's
//! [`SceneDescription`].

use super::units::Dimension;
use crate::dem::params::{GrainMaterial, RollingModel};
use crate::dem::scene::{Protocol, SceneDescription};
use crate::dem::shapes::GrainShape;
use crate::dem::size_distribution::SizeDistribution;
/// The largest time step a sweep can ask for at all, with `numerics.allow_unsafe_dt`.
pub const UNSAFE_DT_LIMIT: f64 = 0.5;
use std::collections::BTreeMap;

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

pub struct ParamSpec {
    pub key: &'static str,
    pub kind: Kind,
    pub doc: &'static str,
}

const fn number(
    dimension: Dimension,
    low: f64,
    high: f64,
    open_low: bool,
    open_high: bool,
) -> Kind {
    Kind::Number {
        dimension,
        low,
        high,
        open_low,
        open_high,
    }
}
use Dimension::*;

/// Every parameter of a job. Keys are the sweep-file names (dotted).
pub const PARAMS: &[ParamSpec] = &[
    ParamSpec {
        key: "grain.diameter",
        kind: number(Length, 0.0, 1.0, true, false),
        doc: "grain diameter d",
    },
    ParamSpec {
        key: "grain.density",
        kind: number(Density, 0.0, 1e5, true, false),
        doc: "grain density ρ_g",
    },
    ParamSpec {
        key: "grain.shear_modulus",
        kind: number(Pressure, 0.0, 1e12, true, false),
        doc: "grain shear modulus G",
    },
    ParamSpec {
        key: "grain.poisson_ratio",
        kind: number(Dimensionless, -1.0, 0.5, true, true),
        doc: "Poisson ratio ν",
    },
    ParamSpec {
        key: "grain.restitution",
        kind: number(Dimensionless, 0.0, 1.0, true, false),
        doc: "coefficient of restitution e",
    },
    ParamSpec {
        key: "grain.shape",
        kind: Kind::Choice(&["sphere", "dimer", "trimer"]),
        doc: "grain shape: sphere, or rigid clumps of 2 or 3 spheres of diameter d in a line, centres d/2 apart",
    },
    ParamSpec {
        key: "grain.size_distribution.kind",
        kind: Kind::Choice(&["mono", "gaussian", "discrete"]),
        doc: "sphere diameters: all d, a truncated Gaussian of mean d, or a discrete list",
    },
    ParamSpec {
        key: "grain.size_distribution.sd",
        kind: number(Length, 0.0, 1.0, false, false),
        doc: "standard deviation of the Gaussian diameters (before truncation)",
    },
    ParamSpec {
        key: "grain.size_distribution.min",
        kind: number(Length, 0.0, 1.0, false, false),
        doc: "lower cut-off of the Gaussian diameters",
    },
    ParamSpec {
        key: "grain.size_distribution.max",
        kind: number(Length, 0.0, 1.0, false, false),
        doc: "upper cut-off of the Gaussian diameters",
    },
    ParamSpec {
        key: "grain.size_distribution.diameters",
        kind: Kind::List { dimension: Length },
        doc: "discrete diameters, e.g. \"2 mm, 3 mm\"",
    },
    ParamSpec {
        key: "grain.size_distribution.fractions",
        kind: Kind::List { dimension: Dimensionless },
        doc: "number fractions of the discrete diameters, summing to 1",
    },
    ParamSpec {
        key: "friction.grain_grain",
        kind: number(Dimensionless, 0.0, 10.0, false, false),
        doc: "sliding friction μ between grains",
    },
    ParamSpec {
        key: "friction.grain_intruder",
        kind: number(Dimensionless, 0.0, 10.0, false, false),
        doc: "sliding friction μ_gi grain–intruder",
    },
    ParamSpec {
        key: "friction.grain_wall",
        kind: number(Dimensionless, 0.0, 10.0, false, false),
        doc: "sliding friction grain–container",
    },
    ParamSpec {
        key: "friction.rolling",
        kind: number(Dimensionless, 0.0, 1.0, false, false),
        doc: "rolling friction μ_r (grain–grain, grain–intruder)",
    },
    ParamSpec {
        key: "friction.rolling_wall",
        kind: number(Dimensionless, 0.0, 1.0, false, false),
        doc: "rolling friction grain–container",
    },
    ParamSpec {
        key: "friction.rolling_model",
        kind: Kind::Choice(&["own-spin", "relative-cdt"]),
        doc: "rolling law: paper eq 4 or LIGGGHTS cdt",
    },
    ParamSpec {
        key: "container.diameter",
        kind: number(Length, 0.0, 10.0, true, false),
        doc: "container inner diameter D",
    },
    ParamSpec {
        key: "container.height",
        kind: number(Length, 0.0, 10.0, true, false),
        doc: "container side-wall height",
    },
    ParamSpec {
        key: "bed.height",
        kind: number(Length, 0.0, 10.0, true, false),
        doc: "target bed height H",
    },
    ParamSpec {
        key: "intruder.diameter",
        kind: number(Length, 0.0, 10.0, true, false),
        doc: "intruder diameter D₁ = 2R",
    },
    ParamSpec {
        key: "intruder.length",
        kind: number(Length, 0.0, 10.0, true, false),
        doc: "intruder length",
    },
    ParamSpec {
        key: "intruder.speed",
        kind: number(Speed, 0.0, 10.0, true, false),
        doc: "penetration speed v",
    },
    ParamSpec {
        key: "penetration.target_depth",
        kind: number(Length, 0.0, 10.0, true, false),
        doc: "final displacement h of the intruder",
    },
    ParamSpec {
        key: "penetration.fdr_interval",
        kind: number(Length, 0.0, 1.0, true, false),
        doc: "depth interval of FDR averages",
    },
    ParamSpec {
        key: "numerics.dt_fraction",
        kind: number(Dimensionless, 0.0, UNSAFE_DT_LIMIT, true, false),
        doc: "time step / Rayleigh time (above MAX_DT_FRACTION = 0.3 only with numerics.allow_unsafe_dt)",
    },
    ParamSpec {
        key: "numerics.penetration_dt_fraction",
        kind: number(Dimensionless, 0.0, UNSAFE_DT_LIMIT, false, false),
        doc: "time step of lowering and penetration / Rayleigh time; 0 = numerics.dt_fraction (the bed is prepared at that, so one bed serves several)",
    },
    ParamSpec {
        key: "numerics.allow_unsafe_dt",
        kind: Kind::Choice(&["false", "true"]),
        doc: "accept time steps above MAX_DT_FRACTION (for convergence studies; flagged in every output)",
    },
    ParamSpec {
        key: "numerics.skin_fraction",
        kind: number(Dimensionless, 0.0, 1.0, true, false),
        doc: "Verlet skin / grain diameter",
    },
    ParamSpec {
        key: "preparation.protocol",
        kind: Kind::Choice(&["paper", "insert"]),
        doc: "intruder standing during pouring (paper) or lowered after (insert)",
    },
    ParamSpec {
        key: "preparation.immersion",
        kind: number(Dimensionless, 1.5, 3.5, false, false),
        doc: "intruder bottom below the surface, in grain diameters",
    },
    ParamSpec {
        key: "preparation.settle_energy_ratio",
        kind: number(Dimensionless, 0.0, 1.0, true, true),
        doc: "settled when KE < ratio × KE after pouring",
    },
    ParamSpec {
        key: "preparation.packing_fraction",
        kind: number(Dimensionless, 0.0, 0.66, false, false),
        doc: "target ψ_core of the bed, 0 = not controlled (else 0.50–0.66)",
    },
    ParamSpec {
        key: "preparation.settle_time_cap",
        kind: number(Time, 0.0, 100.0, true, false),
        doc: "simulated-time cap of each settling stage",
    },
    ParamSpec {
        key: "test",
        kind: Kind::Choice(&["penetration", "triaxial"]),
        doc: "what the job runs: the penetration scene, or a triaxial element test of its grains",
    },
    ParamSpec {
        key: "triaxial.grains",
        kind: Kind::Integer {
            low: 100,
            high: 1_000_000,
        },
        doc: "grains in the element test's box",
    },
    ParamSpec {
        key: "triaxial.confining_stress",
        kind: number(Pressure, 0.0, 1e9, true, false),
        doc: "confining stress σ₃ of the lateral walls",
    },
    ParamSpec {
        key: "triaxial.inertial_number",
        kind: number(Dimensionless, 0.0, 0.1, true, false),
        doc: "inertial number I = ε̇ d / √(σ₃/ρ) of the axial compression",
    },
    ParamSpec {
        key: "triaxial.final_strain",
        kind: number(Dimensionless, 0.0, 0.5, true, false),
        doc: "axial strain at which the test ends",
    },
    ParamSpec {
        key: "triaxial.preparation_friction",
        kind: number(Dimensionless, 0.0, 2.0, false, false),
        doc: "grain–grain friction during the isotropic compression (sets the packing fraction)",
    },
    ParamSpec {
        key: "triaxial.size_spread",
        kind: number(Dimensionless, 0.0, 0.3, false, false),
        doc: "diameters uniform in d(1 ± spread) (keeps monodisperse boxes from crystallising)",
    },
    ParamSpec {
        key: "seed",
        kind: Kind::Integer {
            low: 0,
            high: u64::MAX,
        },
        doc: "seed of the ChaCha8 RNG that places the grains",
    },
];

pub fn spec(key: &str) -> Option<&'static ParamSpec> {
    PARAMS.iter().find(|p| p.key == key)
}

/// Values of the keys that only an element test reads, taken by every job that does not set
/// them; a penetration job's identity leaves all of them out (see `sweep::identity`).
pub const TRIAXIAL_DEFAULTS: [(&str, f64); 6] = [
    ("triaxial.grains", 2000.0),
    ("triaxial.confining_stress", 5000.0),
    ("triaxial.inertial_number", 1e-3),
    ("triaxial.final_strain", 0.3),
    ("triaxial.preparation_friction", 0.0),
    ("triaxial.size_spread", 0.05),
];

/// Inserts the element-test keys at their defaults, and `test = "penetration"`.
fn insert_test_defaults(p: &mut Params) {
    p.insert("test", Value::Text("penetration".into()));
    for (key, value) in TRIAXIAL_DEFAULTS {
        p.insert(
            key,
            if key == "triaxial.grains" {
                Value::Integer(value as u64)
            } else {
                Value::Number(value)
            },
        );
    }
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

fn rolling_name(model: RollingModel) -> &'static str {
    match model {
        RollingModel::OwnSpin => "own-spin",
        RollingModel::RelativeCdt => "relative-cdt",
    }
}

/// The parameter set of a preset scene.
pub fn params_from_scene(s: &SceneDescription) -> Params {
    let mut p = Params::new();
    let mut n = |k: &'static str, v: f64| {
        p.insert(k, Value::Number(v));
    };
    n("grain.diameter", s.grain_diameter);
    n("grain.density", s.material.density);
    n("grain.shear_modulus", s.material.shear_modulus);
    n("grain.poisson_ratio", s.material.poisson_ratio);
    n("grain.restitution", s.material.restitution);
    n("friction.grain_grain", s.friction_grain_grain);
    n("friction.grain_intruder", s.friction_grain_intruder);
    n("friction.grain_wall", s.friction_grain_wall);
    n("friction.rolling", s.rolling_friction);
    n("friction.rolling_wall", s.rolling_friction_wall);
    n("container.diameter", s.container_diameter);
    n("container.height", s.container_height);
    n("bed.height", s.bed_height);
    n("intruder.diameter", s.intruder_diameter);
    n("intruder.length", s.intruder_length);
    n("intruder.speed", s.intruder_speed);
    n("penetration.target_depth", s.target_depth);
    n("penetration.fdr_interval", s.fdr_interval);
    n("numerics.dt_fraction", s.dt_fraction);
    n(
        "numerics.penetration_dt_fraction",
        s.penetration_dt_fraction.unwrap_or(0.0),
    );
    n("numerics.skin_fraction", s.skin_fraction);
    n("preparation.immersion", s.immersion_target);
    n("preparation.settle_energy_ratio", s.settle_energy_ratio);
    n("preparation.settle_time_cap", s.settle_time_cap);
    n("preparation.packing_fraction", s.packing_fraction_target);
    p.insert("numerics.allow_unsafe_dt", Value::Text("false".into()));
    p.insert("grain.shape", Value::Text(s.grain_shape.name().into()));
    for (k, v) in size_distribution_params(s) {
        p.insert(k, v);
    }
    p.insert(
        "friction.rolling_model",
        Value::Text(rolling_name(s.rolling_model).into()),
    );
    p.insert(
        "preparation.protocol",
        Value::Text(s.protocol.name().into()),
    );
    p.insert("seed", Value::Integer(s.seed));
    insert_test_defaults(&mut p);
    p
}

/// Builds the kernel's scene from a resolved parameter set (the inverse of
/// [`params_from_scene`]). Panics only if `params` was not produced by this module.
pub fn scene_from_params(p: &Params) -> SceneDescription {
    let n = |k: &str| {
        p.get(k)
            .map(Value::as_f64)
            .unwrap_or_else(|| panic!("parameter {k} missing"))
    };
    let t = |k: &str| match p.get(k) {
        Some(Value::Text(s)) => s.clone(),
        _ => panic!("parameter {k} missing"),
    };
    SceneDescription {
        container_diameter: n("container.diameter"),
        container_height: n("container.height"),
        bed_height: n("bed.height"),
        intruder_diameter: n("intruder.diameter"),
        intruder_length: n("intruder.length"),
        grain_diameter: n("grain.diameter"),
        material: GrainMaterial {
            density: n("grain.density"),
            shear_modulus: n("grain.shear_modulus"),
            poisson_ratio: n("grain.poisson_ratio"),
            restitution: n("grain.restitution"),
        },
        friction_grain_grain: n("friction.grain_grain"),
        friction_grain_intruder: n("friction.grain_intruder"),
        friction_grain_wall: n("friction.grain_wall"),
        rolling_friction: n("friction.rolling"),
        rolling_friction_wall: n("friction.rolling_wall"),
        rolling_model: if t("friction.rolling_model") == "relative-cdt" {
            RollingModel::RelativeCdt
        } else {
            RollingModel::OwnSpin
        },
        intruder_speed: n("intruder.speed"),
        target_depth: n("penetration.target_depth"),
        dt_fraction: n("numerics.dt_fraction"),
        protocol: if t("preparation.protocol") == "insert" {
            Protocol::Insert
        } else {
            Protocol::Paper
        },
        immersion_target: n("preparation.immersion"),
        seed: match p.get("seed") {
            Some(Value::Integer(s)) => *s,
            _ => panic!("parameter seed missing"),
        },
        fdr_interval: n("penetration.fdr_interval"),
        settle_energy_ratio: n("preparation.settle_energy_ratio"),
        settle_time_cap: n("preparation.settle_time_cap"),
        skin_fraction: n("numerics.skin_fraction"),
        packing_fraction_target: n("preparation.packing_fraction"),
        packing_tolerance: crate::dem::scene::PACKING_TOLERANCE,
        grain_shape: GrainShape::from_name(&t("grain.shape")).unwrap_or(GrainShape::Sphere),
        size_distribution: size_distribution_of(p),
        penetration_dt_fraction: penetration_dt_of(p),
    }
    .with_mean_diameter()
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

fn list_text(values: &[f64]) -> String {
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

fn size_distribution_params(s: &SceneDescription) -> Vec<(&'static str, Value)> {
    let (kind, sd, min, max, diameters, fractions) = match &s.size_distribution {
        None | Some(SizeDistribution::Mono { .. }) => ("mono", 0.0, 0.0, 0.0, vec![], vec![]),
        Some(SizeDistribution::TruncatedGaussian { sd, min, max, .. }) => {
            ("gaussian", *sd, *min, *max, vec![], vec![])
        }
        Some(SizeDistribution::Discrete {
            diameters,
            fractions,
        }) => (
            "discrete",
            0.0,
            0.0,
            0.0,
            diameters.clone(),
            fractions.clone(),
        ),
    };
    vec![
        ("grain.size_distribution.kind", Value::Text(kind.into())),
        ("grain.size_distribution.sd", Value::Number(sd)),
        ("grain.size_distribution.min", Value::Number(min)),
        ("grain.size_distribution.max", Value::Number(max)),
        (
            "grain.size_distribution.diameters",
            Value::Text(list_text(&diameters)),
        ),
        (
            "grain.size_distribution.fractions",
            Value::Text(list_text(&fractions)),
        ),
    ]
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
