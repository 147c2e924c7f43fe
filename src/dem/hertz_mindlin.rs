//! Hertz–Mindlin contact with Tsuji-type damping and an incremental Coulomb-capped tangential
//! spring (paper eqs 2–3 in their general form):
//!
//! ```text
//! a    = √(R* δ)                     contact radius
//! F_el = 4/3 E* a δ                  Hertz (paper Table 1's k_n δ^{3/2})
//! S_n  = 2 E* a,   k_t = 8 G* a      normal and tangential stiffness
//! γ_n  = 2√(5/6) |β| √(S_n m*),  γ_t = 2√(5/6) |β| √(k_t m*),  β = ln e/√(ln²e + π²)
//! F_n  = max(F_el − γ_n v_n, 0)      v_n = relative normal velocity (< 0 approaching)
//! F_t^el ← rotate(F_t^el) − k_t v_t dt,  F_t = F_t^el − γ_t v_t,  |F_t| ≤ μ F_n
//! ```
//!
//! This reduces exactly to Table 1 for identical spheres (R* = d/4, m* = m/2, E* = E/(2(1−ν²)))
//! and for a grain on the rigid intruder (R* = d/2, m* = m, E* = E/(1−ν²)); the damping multiplies
//! δ^{1/4} (eq 3's δ_t^{1/4} is a typo for δ_n^{1/4}).
//!
//! **Clamp convention.** The total normal force is clamped at zero (no attraction in a
//! cohesionless medium). With the clamp the realised restitution is not the input: 0.397, 0.550,
//! 0.808, 0.9505 for e = 0.3, 0.5, 0.8, 0.95 (continuous time; see `restitution_with_clamp`).
//! The Coulomb cap applies to the **total** tangential force (spring + dashpot); on sliding the
//! spring is reset to the capped force. The history is the elastic tangential *force*
//! (incremental Mindlin), so a change of contact radius at fixed history does no spurious work.
//! It is rotated into the current contact plane every step (projected, length kept) and turned
//! about the normal by the pair's mean spin, so a rigidly rotating pair carries it along.

use super::vec3::{self, Vec3};

/// The realised restitution of this convention (F_n ≥ 0 clamp) for tabulated inputs, from an
/// integration of the continuous contact with rtol 1e-12 (precision-notes §2.3).
pub const RESTITUTION_WITH_CLAMP: [(f64, f64); 4] = [
    (0.3, 0.39714),
    (0.5, 0.55028),
    (0.8, 0.80810),
    (0.95, 0.95051),
];

/// Constant 2√(5/6).
pub const DAMPING_PREFACTOR: f64 = 1.825_741_858_350_553_8;

/// Inputs of one contact law evaluation. The damping prefactors fold the constants so that
/// γ_n = `damping_normal` · √(m* a) and γ_t = `damping_tangential` · √(m* a): one square root
/// serves both.
#[derive(Clone, Copy, Debug)]
pub struct ContactProperties {
    pub effective_radius: f64,
    pub effective_mass: f64,
    pub effective_youngs: f64,
    pub effective_shear: f64,
    /// 2√(5/6) |β| √(2 E*)
    pub damping_normal: f64,
    /// 2√(5/6) |β| √(8 G*)
    pub damping_tangential: f64,
    pub friction: f64,
}

impl ContactProperties {
    pub fn new(
        effective_radius: f64,
        effective_mass: f64,
        effective_youngs: f64,
        effective_shear: f64,
        damping_beta_abs: f64,
        friction: f64,
    ) -> Self {
        let (normal, tangential) =
            damping_prefactors(effective_youngs, effective_shear, damping_beta_abs);
        ContactProperties {
            effective_radius,
            effective_mass,
            effective_youngs,
            effective_shear,
            damping_normal: normal,
            damping_tangential: tangential,
            friction,
        }
    }
}

/// (2√(5/6)|β|√(2E*), 2√(5/6)|β|√(8G*)).
pub fn damping_prefactors(
    effective_youngs: f64,
    effective_shear: f64,
    damping_beta_abs: f64,
) -> (f64, f64) {
    (
        DAMPING_PREFACTOR * damping_beta_abs * (2.0 * effective_youngs).sqrt(),
        DAMPING_PREFACTOR * damping_beta_abs * (8.0 * effective_shear).sqrt(),
    )
}

/// Result of one contact evaluation: the force on grain i (the one the normal points to).
#[derive(Clone, Copy, Debug, Default)]
pub struct ContactForce {
    pub normal_force: f64,
    pub elastic_normal_force: f64,
    pub tangential_force: Vec3,
    /// Stiffnesses, for the time-step diagnostic.
    pub normal_stiffness: f64,
    pub tangential_stiffness: f64,
    pub sliding: bool,
}

/// Rotates the stored tangential force into the plane ⟂ `normal` (keeping its length) and
/// turns it about the normal by `twist_angle`.
#[inline(always)]
pub fn rotate_history(history: &mut Vec3, normal: Vec3, twist_angle: f64) {
    let length2 = vec3::norm2(*history);
    if length2 == 0.0 {
        return;
    }
    let mut projected = vec3::axpy(*history, -vec3::dot(*history, normal), normal);
    if twist_angle != 0.0 {
        projected = vec3::axpy(projected, twist_angle, vec3::cross(normal, projected));
    }
    let projected_length2 = vec3::norm2(projected);
    if projected_length2 > 0.0 {
        *history = vec3::scale(projected, (length2 / projected_length2).sqrt());
    } else {
        *history = vec3::ZERO;
    }
}

/// The normal half of the law, shared by [`hertz_mindlin`] and [`hertz_frictionless`] so that
/// both give the normal force bit for bit: (contact radius a, F_el, S_n, k_t, √(m* a), v_n, F_n).
#[inline(always)]
fn normal_law(
    props: &ContactProperties,
    normal: Vec3,
    overlap: f64,
    relative_velocity: Vec3,
) -> (f64, f64, f64, f64, f64, f64, f64) {
    let contact_radius = (props.effective_radius * overlap).sqrt();
    let elastic_normal_force = 4.0 / 3.0 * props.effective_youngs * contact_radius * overlap;
    let normal_stiffness = 2.0 * props.effective_youngs * contact_radius;
    let tangential_stiffness = 8.0 * props.effective_shear * contact_radius;
    let root_mass_radius = (props.effective_mass * contact_radius).sqrt();
    let gamma_n = props.damping_normal * root_mass_radius;
    let normal_velocity = vec3::dot(relative_velocity, normal);
    let normal_force = (elastic_normal_force - gamma_n * normal_velocity).max(0.0);
    (
        contact_radius,
        elastic_normal_force,
        normal_stiffness,
        tangential_stiffness,
        root_mass_radius,
        normal_velocity,
        normal_force,
    )
}

/// Evaluates the contact law. `relative_velocity` is the velocity of grain i's contact point
/// minus the partner's; `history` must already be rotated (see [`rotate_history`]).
#[inline(always)]
pub fn hertz_mindlin(
    props: &ContactProperties,
    normal: Vec3,
    overlap: f64,
    relative_velocity: Vec3,
    history: &mut Vec3,
    dt: f64,
) -> ContactForce {
    let (
        _,
        elastic_normal_force,
        normal_stiffness,
        tangential_stiffness,
        root_mass_radius,
        normal_velocity,
        normal_force,
    ) = normal_law(props, normal, overlap, relative_velocity);
    let gamma_t = props.damping_tangential * root_mass_radius;
    let tangential_velocity = vec3::axpy(relative_velocity, -normal_velocity, normal);

    let elastic = vec3::axpy(*history, -tangential_stiffness * dt, tangential_velocity);
    let mut tangential_force = vec3::axpy(elastic, -gamma_t, tangential_velocity);
    let cap = props.friction * normal_force;
    let magnitude2 = vec3::norm2(tangential_force);
    let sliding = magnitude2 > cap * cap;
    if sliding {
        let magnitude = magnitude2.sqrt();
        tangential_force = if magnitude > 0.0 {
            vec3::scale(tangential_force, cap / magnitude)
        } else {
            vec3::ZERO
        };
        *history = tangential_force;
    } else {
        *history = elastic;
    }
    ContactForce {
        normal_force,
        elastic_normal_force,
        tangential_force,
        normal_stiffness,
        tangential_stiffness,
        sliding,
    }
}

/// The law of a contact class with μ = 0: [`hertz_mindlin`]'s normal force bit for bit and no
/// tangential force (the general law's is ±0 there, its spring reset to ±0 every step), so the
/// caller skips the spring, its rotation and the moment. Such a contact counts as sliding, as in
/// the general law whenever the tangential velocity is not exactly zero.
#[inline(always)]
pub fn hertz_frictionless(
    props: &ContactProperties,
    normal: Vec3,
    overlap: f64,
    relative_velocity: Vec3,
) -> ContactForce {
    let (_, elastic_normal_force, normal_stiffness, tangential_stiffness, _, _, normal_force) =
        normal_law(props, normal, overlap, relative_velocity);
    ContactForce {
        normal_force,
        elastic_normal_force,
        tangential_force: vec3::ZERO,
        normal_stiffness,
        tangential_stiffness,
        sliding: true,
    }
}
