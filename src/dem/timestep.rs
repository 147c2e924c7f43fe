//! Time-step criteria: the Rayleigh time, the Hertz collision time and the documented bound.
//!
//! T_R = π r (ρ/G)^½ / (0.1631 ν + 0.8766) with r the smallest grain **radius** — the paper's
//! π d (ρ/G)^½ / (0.3262 ν + 1.7532) is the same number. The Rayleigh time ignores load while Hertz
//! stiffness grows as F^{1/3}; the kernel therefore also records dt·√(k/m*) over live contacts
//! and warns when it nears the (damped) Verlet limit.

/// Default time step as a fraction of T_R (paper: "about 20 % of the Rayleigh time").
pub const DEFAULT_DT_FRACTION: f64 = 0.2;

/// Largest accepted fraction of T_R. Justified by `tests/kernel_stability.rs`, which loads a bed
/// under the moving intruder at this fraction and checks bounded energy and overlaps; at 0.4
/// (twice the default) the grain–intruder tangential mode reaches ω·dt ≈ 1.3–1.8, close to the
/// Verlet limit, and LIGGGHTS loses 40 % of the steady force on the 3 mm bed.
pub const MAX_DT_FRACTION: f64 = 0.3;

/// The kernel warns when the largest dt·√(k/m*) over contacts passes this fraction of the
/// damped Verlet bound [`verlet_bound`] (1.03 at e = 0.8, 0.61 at e = 0.05). Set from data:
/// dt·ω is linear in dt, and the Table 2 scene reaches 0.72–0.75 at 0.2 T_R (the `reduced` runs
/// of the README; a fixed 0.7 warned in every scene and so told nothing) and 1.3–1.8 at 0.4 T_R
/// (the grain–intruder tangential mode, `../shared/reference/precision-notes.md` §2.1; the
/// setting that loses 40 % of the steady force in LIGGGHTS). 0.55 of the bound separates the two
/// (`tests/stiffness_warning.rs` runs both).
pub const STIFFNESS_WARNING_FRACTION: f64 = 0.55;

/// The largest dt·√(k/m*) of a loaded penetration run per unit of the dt fraction (dt / T_R):
/// measured 0.74–0.78 at 0.2 T_R (Table 2 at `quick` and `reduced` scale, μ_gg = 1.5, μ_r =
/// 0.05), 0.33–0.39 at 0.1 T_R and 1.35–1.36 at 0.4 T_R (README "Numerics"); dt·ω is linear in
/// dt, and 3.9 is the largest ratio seen. It predicts the warning before the run.
pub const LOADED_STIFFNESS_PER_DT_FRACTION: f64 = 3.9;

/// The dt·√(k/m*) a loaded penetration run at `dt_fraction` is expected to reach.
pub fn expected_loaded_stiffness(dt_fraction: f64) -> f64 {
    LOADED_STIFFNESS_PER_DT_FRACTION * dt_fraction
}

/// Damping ratio ζ = γ/(2√(k m*)) of the kernel's Hertz–Mindlin damping for restitution `e`:
/// γ = 2√(5/6) β √(S m*), so ζ = √(5/6) |β| with β = ln e / √(ln² e + π²).
pub fn damping_ratio(restitution: f64) -> f64 {
    if restitution >= 1.0 {
        return 0.0;
    }
    let ln_e = restitution.max(1e-300).ln();
    (5.0f64 / 6.0).sqrt() * ln_e.abs() / (ln_e * ln_e + std::f64::consts::PI.powi(2)).sqrt()
}

/// Stability bound of velocity Verlet for a damped oscillator: dt·ω < 2(√(1 + ζ²) − ζ).
pub fn verlet_bound(restitution: f64) -> f64 {
    let zeta = damping_ratio(restitution);
    2.0 * ((1.0 + zeta * zeta).sqrt() - zeta)
}

/// The dt·√(k/m*) above which a run is warned about its time step.
pub fn stiffness_warning(restitution: f64) -> f64 {
    STIFFNESS_WARNING_FRACTION * verlet_bound(restitution)
}

/// Rayleigh time of a sphere of radius `radius`.
pub fn rayleigh_time(radius: f64, density: f64, shear_modulus: f64, poisson_ratio: f64) -> f64 {
    std::f64::consts::PI * radius * (density / shear_modulus).sqrt()
        / (0.1631 * poisson_ratio + 0.8766)
}

/// Hertz collision time t_c = 2.868 (m*²/(R* E*² v))^{1/5} for an elastic impact at speed `v`.
pub fn hertz_collision_time(
    effective_mass: f64,
    effective_radius: f64,
    effective_youngs: f64,
    speed: f64,
) -> f64 {
    2.868
        * (effective_mass * effective_mass
            / (effective_radius * effective_youngs * effective_youngs * speed))
            .powf(0.2)
}

/// Maximum elastic overlap δ_max = (15 m* v² / (16 E* √R*))^{2/5}.
pub fn hertz_max_overlap(
    effective_mass: f64,
    effective_radius: f64,
    effective_youngs: f64,
    speed: f64,
) -> f64 {
    (15.0 * effective_mass * speed * speed / (16.0 * effective_youngs * effective_radius.sqrt()))
        .powf(0.4)
}
