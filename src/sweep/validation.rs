//! Cross-checks of one resolved parameter point (geometry, time step, spill, speed): errors name
//! the file, the keys and the values.

use super::params::Params;
use super::*;
use crate::dem::scene::{self, GRAVITY};
use crate::dem::timestep;
use std::collections::BTreeMap;

/// A point to check and expand: the resolved parameters plus where each came from.
#[derive(Clone)]
pub(super) struct Point {
    pub(super) params: Params,
    pub(super) origin: BTreeMap<&'static str, (usize, String)>,
    pub(super) preset_span: usize,
}

impl Point {
    pub(super) fn apply(&mut self, s: &Setting) {
        self.params.insert(s.key, s.value.clone());
        self.origin.insert(s.key, (s.span, s.raw.clone()));
    }
    pub(super) fn num(&self, key: &str) -> f64 {
        self.params[key].as_f64()
    }
    /// Where to point an error about `keys`: the latest one set in the file, else the preset.
    pub(super) fn blame(&self, keys: &[&str]) -> (usize, String, String) {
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

/// Consistency of an element-test point: spheres of one mean size (the box draws its own
/// spread), and a strain rate whose test ends in a bounded number of steps.
pub(super) fn check_triaxial_point(
    ctx: &Ctx,
    point: &Point,
    context: &str,
    force: bool,
) -> Result<Vec<String>, SweepError> {
    let fail = |keys: &[&str], message: String| {
        let (span, key, raw) = point.blame(keys);
        ctx.error(span, &key, &raw, format!("{message}{context}"))
    };
    if point.params["grain.shape"].display() != "sphere" {
        return Err(fail(
            &["grain.shape", "test"],
            "the triaxial element test builds boxes of spheres only; set grain.shape = \"sphere\""
                .into(),
        ));
    }
    if point.params["grain.size_distribution.kind"].display() != "mono" {
        return Err(fail(
            &["grain.size_distribution.kind", "test"],
            "the triaxial element test draws diameters uniformly in d(1 ± triaxial.size_spread); set grain.size_distribution.kind = \"mono\"".into(),
        ));
    }
    let mut warnings = check_time_step(ctx, point, context)?;
    let steps = triaxial_shear_steps(&point.params);
    let cost = steps * point.num("triaxial.grains");
    if !force && !(cost <= COST_CEILING) {
        return Err(fail(
            &["triaxial.inertial_number", "numerics.dt_fraction", "test"],
            cost_message(cost),
        ));
    }
    if steps > 2e7 {
        warnings.push(format!(
            "the element test's shear takes {:.1e} steps (I = {}, final strain {})",
            steps,
            point.num("triaxial.inertial_number"),
            point.num("triaxial.final_strain")
        ));
    }
    Ok(warnings)
}

/// Steps of an element test's shear: final strain / (ε̇ dt), ε̇ = I √(σ₃/ρ)/d, dt from the
/// smallest grain's Rayleigh time.
pub fn triaxial_shear_steps(p: &Params) -> f64 {
    let n = |k: &str| p[k].as_f64();
    let d = n("grain.diameter");
    let spread = n("triaxial.size_spread");
    let dt = n("numerics.dt_fraction")
        * timestep::rayleigh_time(
            0.5 * d * (1.0 - spread),
            n("grain.density"),
            n("grain.shear_modulus"),
            n("grain.poisson_ratio"),
        );
    let rate = n("triaxial.inertial_number")
        * (n("triaxial.confining_stress") / n("grain.density")).sqrt()
        / d;
    n("triaxial.final_strain") / (rate * dt)
}

/// Physical consistency of one resolved point. Errors are fatal (and name the point);
/// warnings are returned without the point, so the caller can count repeats.
/// Jobs estimated above this many particle-steps (about four months on two cores at 10⁷ a
/// second) are refused unless `--force`: values inside every range can still make a job that
/// never finishes (a time step of 10⁻³⁰⁰ T_R, a speed of 10⁻³⁰⁰ m/s).
pub const COST_CEILING: f64 = 1e14;

fn cost_message(cost: f64) -> String {
    format!(
        "the job is estimated at {cost:.1e} particle-steps ({:.1e} days at 10⁷ a second), above the ceiling of {COST_CEILING:.0e}; a value is far off, or pass --force",
        cost / 1e7 / 86_400.0
    )
}

/// Time steps above `MAX_DT_FRACTION` only with `numerics.allow_unsafe_dt = true`, and then
/// with a warning; the penetration's own step is checked like the preparation's.
fn check_time_step(ctx: &Ctx, point: &Point, context: &str) -> Result<Vec<String>, SweepError> {
    let allowed = point.params["numerics.allow_unsafe_dt"].display() == "true";
    let mut warnings = Vec::new();
    for key in ["numerics.dt_fraction", "numerics.penetration_dt_fraction"] {
        let fraction = point.num(key);
        if fraction <= timestep::MAX_DT_FRACTION {
            continue;
        }
        if !allowed {
            let (span, k, raw) = point.blame(&[key]);
            return Err(ctx.error(
                span,
                &k,
                &raw,
                format!(
                    "{key} = {fraction} is above the largest accepted time step, {} T_R (stability of the loaded bed; at 0.4 an established code loses 40 % of the steady force); set numerics.allow_unsafe_dt = true to run it anyway, for a convergence study{context}",
                    timestep::MAX_DT_FRACTION
                ),
            ));
        }
        warnings.push(format!(
            "{key} = {fraction} is above MAX_DT_FRACTION = {} T_R: allowed by numerics.allow_unsafe_dt, and flagged in the job's warnings",
            timestep::MAX_DT_FRACTION
        ));
    }
    // The time step is a fraction of the Rayleigh time, which knows nothing of the damping: a
    // heavily damped material has a lower Verlet bound, and at e = 0.05 the default 0.2 T_R
    // left a bed that never settled (README "Numerics", stiff and extreme cases).
    let restitution = point.num("grain.restitution");
    let penetration = point.num("numerics.penetration_dt_fraction");
    let (key, fraction) = if penetration > point.num("numerics.dt_fraction") {
        ("numerics.penetration_dt_fraction", penetration)
    } else {
        ("numerics.dt_fraction", point.num("numerics.dt_fraction"))
    };
    let expected = timestep::expected_loaded_stiffness(fraction);
    let threshold = timestep::stiffness_warning(restitution);
    if expected > threshold && fraction <= timestep::MAX_DT_FRACTION {
        warnings.push(format!(
            "at e = {restitution} the damped Verlet bound is {:.2}: a step of {fraction} T_R is expected to reach dt·ω ≈ {expected:.2} on loaded contacts, above the warning at {threshold:.2}; {key} ≤ {:.2} keeps it below",
            timestep::verlet_bound(restitution),
            (threshold / timestep::LOADED_STIFFNESS_PER_DT_FRACTION * 100.0).floor() / 100.0
        ));
    }
    Ok(warnings)
}

pub(super) fn check_point(
    ctx: &Ctx,
    point: &Point,
    context: &str,
    force: bool,
) -> Result<Vec<String>, SweepError> {
    let mut warnings = check_time_step(ctx, point, context)?;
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
    let cost = scene.estimated_grains() as f64
        * (scene.preparation_steps() as f64 + scene.penetration_steps() as f64);
    if !force && !(cost <= COST_CEILING) {
        return Err(fail(
            &[
                "numerics.dt_fraction",
                "intruder.speed",
                "penetration.target_depth",
            ],
            cost_message(cost),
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

pub(super) fn base_point(ctx: &Ctx, preset: &str, preset_span: usize) -> Result<Point, SweepError> {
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
