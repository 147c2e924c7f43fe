//! The parameter table: every key a sweep file may set, once. A new parameter is one entry here
//! (its range, its place in the scene, the value that reproduces the behaviour from before it,
//! when it enters an identity) plus its field in the kernel's scene and its physics; the
//! conversions, the stored-JSON reader and the identities all follow from the entry
//! (ARCHITECTURE.md, "Identity rules").

use super::super::units::Dimension::{self, *};
use super::{penetration_dt_of, BedRole, Fixed, Home, InIdentity, Kind, ParamSpec, Value};
use crate::dem::params::RollingModel;
use crate::dem::scene::{Protocol, SceneDescription, SettleEnergy};
use crate::dem::shapes::GrainShape;
use crate::dem::size_distribution::SizeDistribution;

/// The largest time step a sweep can ask for at all, with `numerics.allow_unsafe_dt`.
pub const UNSAFE_DT_LIMIT: f64 = 0.5;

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

/// A number field of the scene (a path of field names).
macro_rules! number_at {
    ($($field:ident).+) => {
        Home::Scene {
            get: |s| Value::Number(s.$($field).+),
            set: |s, v| s.$($field).+ = v.as_f64(),
        }
    };
}

fn rolling_name(model: RollingModel) -> &'static str {
    match model {
        RollingModel::OwnSpin => "own-spin",
        RollingModel::RelativeCdt => "relative-cdt",
    }
}

/// One `grain.size_distribution.*` key's part of the scene's size distribution.
fn size_part(s: &SceneDescription, part: &str) -> Value {
    let (kind, sd, min, max, diameters, fractions) = match &s.size_distribution {
        None | Some(SizeDistribution::Mono { .. }) => ("mono", 0.0, 0.0, 0.0, &[][..], &[][..]),
        Some(SizeDistribution::TruncatedGaussian { sd, min, max, .. }) => {
            ("gaussian", *sd, *min, *max, &[][..], &[][..])
        }
        Some(SizeDistribution::Discrete {
            diameters,
            fractions,
        }) => ("discrete", 0.0, 0.0, 0.0, &diameters[..], &fractions[..]),
    };
    match part {
        "kind" => Value::Text(kind.into()),
        "sd" => Value::Number(sd),
        "min" => Value::Number(min),
        "max" => Value::Number(max),
        "diameters" => Value::Text(super::list_text(diameters)),
        "fractions" => Value::Text(super::list_text(fractions)),
        other => unreachable!("no size-distribution part {other}"),
    }
}

/// Every parameter of a job. Keys are the sweep-file names (dotted).
pub const PARAMS: &[ParamSpec] = &[
    ParamSpec::scene(
        "grain.diameter",
        number(Length, 0.0, 1.0, true, false),
        "grain diameter d",
        number_at!(grain_diameter),
    )
        .material(),
    ParamSpec::scene(
        "grain.density",
        number(Density, 0.0, 1e5, true, false),
        "grain density ρ_g",
        number_at!(material.density),
    )
        .material(),
    ParamSpec::scene(
        "grain.shear_modulus",
        number(Pressure, 0.0, 1e12, true, false),
        "grain shear modulus G",
        number_at!(material.shear_modulus),
    )
        .material(),
    ParamSpec::scene(
        "grain.poisson_ratio",
        number(Dimensionless, -1.0, 0.5, true, true),
        "Poisson ratio ν",
        number_at!(material.poisson_ratio),
    )
        .material(),
    ParamSpec::scene(
        "grain.restitution",
        number(Dimensionless, 0.0, 1.0, true, false),
        "coefficient of restitution e",
        number_at!(material.restitution),
    )
        .material(),
    ParamSpec::scene(
        "grain.shape",
        Kind::Choice(&["sphere", "dimer", "trimer"]),
        "grain shape: sphere, or rigid clumps of 2 or 3 spheres of diameter d in a line, centres d/2 apart",
        Home::Scene {
            get: |s| Value::Text(s.grain_shape.name().into()),
            set: |s, v| s.grain_shape = GrainShape::from_name(&v.display()).unwrap_or(GrainShape::Sphere),
        },
    )
        .material(),
    ParamSpec::scene(
        "grain.size_distribution.kind",
        Kind::Choice(&["mono", "gaussian", "discrete"]),
        "sphere diameters: all d, a truncated Gaussian of mean d, or a discrete list",
        Home::SizeDistribution { get: |s| size_part(s, "kind") },
    )
        .material()
        .since(Fixed::Text("mono")),
    ParamSpec::scene(
        "grain.size_distribution.sd",
        number(Length, 0.0, 1.0, false, false),
        "standard deviation of the Gaussian diameters (before truncation)",
        Home::SizeDistribution { get: |s| size_part(s, "sd") },
    )
        .material()
        .since(Fixed::Number(0.0)),
    ParamSpec::scene(
        "grain.size_distribution.min",
        number(Length, 0.0, 1.0, false, false),
        "lower cut-off of the Gaussian diameters",
        Home::SizeDistribution { get: |s| size_part(s, "min") },
    )
        .material()
        .since(Fixed::Number(0.0)),
    ParamSpec::scene(
        "grain.size_distribution.max",
        number(Length, 0.0, 1.0, false, false),
        "upper cut-off of the Gaussian diameters",
        Home::SizeDistribution { get: |s| size_part(s, "max") },
    )
        .material()
        .since(Fixed::Number(0.0)),
    ParamSpec::scene(
        "grain.size_distribution.diameters",
        Kind::List { dimension: Length },
        "discrete diameters, e.g. \"2 mm, 3 mm\"",
        Home::SizeDistribution { get: |s| size_part(s, "diameters") },
    )
        .material()
        .since(Fixed::Text("")),
    ParamSpec::scene(
        "grain.size_distribution.fractions",
        Kind::List { dimension: Dimensionless },
        "number fractions of the discrete diameters, summing to 1",
        Home::SizeDistribution { get: |s| size_part(s, "fractions") },
    )
        .material()
        .since(Fixed::Text("")),
    ParamSpec::scene(
        "friction.grain_grain",
        number(Dimensionless, 0.0, 10.0, false, false),
        "sliding friction μ between grains",
        number_at!(friction_grain_grain),
    )
        .material(),
    ParamSpec::scene(
        "friction.grain_intruder",
        number(Dimensionless, 0.0, 10.0, false, false),
        "sliding friction μ_gi grain–intruder",
        number_at!(friction_grain_intruder),
    )
        .bed(BedRole::WithIntruderStanding),
    ParamSpec::scene(
        "friction.grain_wall",
        number(Dimensionless, 0.0, 10.0, false, false),
        "sliding friction grain–container",
        number_at!(friction_grain_wall),
    ),
    ParamSpec::scene(
        "friction.rolling",
        number(Dimensionless, 0.0, 1.0, false, false),
        "rolling friction μ_r (grain–grain, grain–intruder)",
        number_at!(rolling_friction),
    )
        .material(),
    ParamSpec::scene(
        "friction.rolling_wall",
        number(Dimensionless, 0.0, 1.0, false, false),
        "rolling friction grain–container",
        number_at!(rolling_friction_wall),
    ),
    ParamSpec::scene(
        "friction.rolling_model",
        Kind::Choice(&["own-spin", "relative-cdt"]),
        "rolling law: paper eq 4 or LIGGGHTS cdt",
        Home::Scene {
            get: |s| Value::Text(rolling_name(s.rolling_model).into()),
            set: |s, v| s.rolling_model = if v.display() == "relative-cdt" { RollingModel::RelativeCdt } else { RollingModel::OwnSpin },
        },
    )
        .material(),
    ParamSpec::scene(
        "container.diameter",
        number(Length, 0.0, 10.0, true, false),
        "container inner diameter D",
        number_at!(container_diameter),
    ),
    ParamSpec::scene(
        "container.height",
        number(Length, 0.0, 10.0, true, false),
        "container side-wall height",
        number_at!(container_height),
    ),
    ParamSpec::scene(
        "bed.height",
        number(Length, 0.0, 10.0, true, false),
        "target bed height H",
        number_at!(bed_height),
    ),
    ParamSpec::scene(
        "intruder.diameter",
        number(Length, 0.0, 10.0, true, false),
        "intruder diameter D₁ = 2R",
        number_at!(intruder_diameter),
    )
        .bed(BedRole::WithIntruderStanding),
    ParamSpec::scene(
        "intruder.length",
        number(Length, 0.0, 10.0, true, false),
        "intruder length",
        number_at!(intruder_length),
    )
        .bed(BedRole::WithIntruderStanding),
    ParamSpec::scene(
        "intruder.speed",
        number(Speed, 0.0, 10.0, true, false),
        "penetration speed v",
        number_at!(intruder_speed),
    )
        .bed(BedRole::Not),
    ParamSpec::scene(
        "penetration.target_depth",
        number(Length, 0.0, 10.0, true, false),
        "final displacement h of the intruder",
        number_at!(target_depth),
    )
        .bed(BedRole::Not),
    ParamSpec::scene(
        "penetration.fdr_interval",
        number(Length, 0.0, 1.0, true, false),
        "depth interval of FDR averages",
        number_at!(fdr_interval),
    )
        .bed(BedRole::Not),
    ParamSpec::scene(
        "numerics.dt_fraction",
        number(Dimensionless, 0.0, UNSAFE_DT_LIMIT, true, false),
        "time step / Rayleigh time (above MAX_DT_FRACTION = 0.3 only with numerics.allow_unsafe_dt)",
        number_at!(dt_fraction),
    )
        .element_too(),
    ParamSpec::scene(
        "numerics.penetration_dt_fraction",
        number(Dimensionless, 0.0, UNSAFE_DT_LIMIT, false, false),
        "time step of lowering and penetration / Rayleigh time; 0 = numerics.dt_fraction (the bed is prepared at that, so one bed serves several)",
        Home::Scene {
            get: |s| Value::Number(s.penetration_dt_fraction.unwrap_or(0.0)),
            // Set with numerics.dt_fraction in mind: `scene_from_params` applies `penetration_dt_of`.
            set: |s, v| s.penetration_dt_fraction = Some(v.as_f64()),
        },
    )
        .since(Fixed::Number(0.0))
        .identity(InIdentity::OmittedWhen(|p| penetration_dt_of(p).is_none()))
        .bed(BedRole::Not),
    ParamSpec::scene(
        "numerics.allow_unsafe_dt",
        Kind::Choice(&["false", "true"]),
        "accept time steps above MAX_DT_FRACTION (for convergence studies; flagged in every output)",
        Home::Job,
    )
        .since(Fixed::Text("false"))
        .identity(InIdentity::Never)
        .bed(BedRole::Not),
    ParamSpec::scene(
        "numerics.on_blowup",
        Kind::Choice(&["fail", "halve-dt"]),
        "what a numerical blow-up in the penetration (NaN, energy jump, or an abort with dt·ω above the damped Verlet bound) does: fail, or also queue the job again at half its penetration time step (a derived job)",
        Home::Job,
    )
        .since(Fixed::Text("fail"))
        .identity(InIdentity::Never)
        .bed(BedRole::Not),
    ParamSpec::scene(
        "numerics.skin_fraction",
        number(Dimensionless, 0.0, 1.0, true, false),
        "Verlet skin / grain diameter",
        number_at!(skin_fraction),
    ),
    ParamSpec::scene(
        "preparation.protocol",
        Kind::Choice(&["paper", "insert"]),
        "intruder standing during pouring (paper) or lowered after (insert)",
        Home::Scene {
            get: |s| Value::Text(s.protocol.name().into()),
            set: |s, v| s.protocol = if v.display() == "insert" { Protocol::Insert } else { Protocol::Paper },
        },
    ),
    ParamSpec::scene(
        "preparation.immersion",
        number(Dimensionless, 1.5, 3.5, false, false),
        "intruder bottom below the surface, in grain diameters",
        number_at!(immersion_target),
    )
        .bed(BedRole::WithIntruderStanding),
    ParamSpec::scene(
        "preparation.settle_energy_ratio",
        number(Dimensionless, 0.0, 1.0, true, true),
        "settled when KE < ratio × KE after pouring",
        number_at!(settle_energy_ratio),
    ),
    ParamSpec::scene(
        "preparation.settle_energy",
        Kind::Choice(&["total", "translational"]),
        "the kinetic energy the settle criterion reads: total, or translational only (grains still spinning in place do not hold settling at its cap)",
        Home::Scene {
            get: |s| Value::Text(s.settle_energy.name().into()),
            set: |s, v| s.settle_energy = if v.display() == "translational" { SettleEnergy::Translational } else { SettleEnergy::Total },
        },
    )
        .since(Fixed::Text("total"))
        .identity(InIdentity::OmittedWhen(|p| p.get("preparation.settle_energy").is_none_or(|v| v.display() == "total"))),
    ParamSpec::scene(
        "preparation.packing_fraction",
        number(Dimensionless, 0.0, 0.66, false, false),
        "target ψ_core of the bed, 0 = not controlled (else 0.50–0.66)",
        number_at!(packing_fraction_target),
    ),
    ParamSpec::scene(
        "preparation.settle_time_cap",
        number(Time, 0.0, 100.0, true, false),
        "simulated-time cap of each settling stage",
        number_at!(settle_time_cap),
    ),
    ParamSpec::element(
        "test",
        Kind::Choice(&["penetration", "triaxial"]),
        "what the job runs: the penetration scene, or a triaxial element test of its grains",
        Fixed::Text("penetration"),
    ),
    ParamSpec::element(
        "triaxial.grains",
        Kind::Integer { low: 100, high: 1_000_000, },
        "grains in the element test's box",
        Fixed::Integer(2000),
    ),
    ParamSpec::element(
        "triaxial.confining_stress",
        number(Pressure, 0.0, 1e9, true, false),
        "confining stress σ₃ of the lateral walls",
        Fixed::Number(5000.0),
    ),
    ParamSpec::element(
        "triaxial.inertial_number",
        number(Dimensionless, 0.0, 0.1, true, false),
        "inertial number I = ε̇ d / √(σ₃/ρ) of the axial compression",
        Fixed::Number(1e-3),
    ),
    ParamSpec::element(
        "triaxial.final_strain",
        number(Dimensionless, 0.0, 0.5, true, false),
        "axial strain at which the test ends",
        Fixed::Number(0.3),
    ),
    ParamSpec::element(
        "triaxial.preparation_friction",
        number(Dimensionless, 0.0, 2.0, false, false),
        "grain–grain friction during the isotropic compression (sets the packing fraction)",
        Fixed::Number(0.0),
    ),
    ParamSpec::element(
        "triaxial.size_spread",
        number(Dimensionless, 0.0, 0.3, false, false),
        "diameters uniform in d(1 ± spread) (keeps monodisperse boxes from crystallising)",
        Fixed::Number(0.05),
    ),
    ParamSpec::scene(
        "seed",
        Kind::Integer { low: 0, high: u64::MAX, },
        "seed of the ChaCha8 RNG that places the grains",
        Home::Scene {
            get: |s| Value::Integer(s.seed),
            set: |s, v| if let Value::Integer(seed) = v { s.seed = *seed },
        },
    )
        .element_too(),
];
