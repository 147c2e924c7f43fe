//! Time-step criteria: the Rayleigh time, the Hertz collision time and the documented bound.
//!
//! T_R = π r (ρ/G)^½ / (0.1631 ν + 0.8766) with r the smallest grain **radius** — the paper's
//! π d (ρ/G)^½ / (0.3262 ν + 1.7532) is the same number. The Rayleigh time ignores load while Hertz
//! stiffness grows as F^{1/3}; the kernel therefore also records dt·√(k/m*) over live contacts
//! and warns when it nears the Verlet limit of 2.

/// Default time step as a fraction of T_R (paper: "about 20 % of the Rayleigh time").
pub const DEFAULT_DT_FRACTION: f64 = 0.2;

/// Largest accepted fraction of T_R. Justified by `tests/kernel_stability.rs`, which loads a bed
/// under the moving intruder at this fraction and checks bounded energy and overlaps; at 0.4
/// (twice the default) the grain–intruder tangential mode reaches ω·dt ≈ 1.3–1.8, close to the
/// Verlet limit, and LIGGGHTS loses 40 % of the steady force on the 3 mm bed.
pub const MAX_DT_FRACTION: f64 = 0.3;

/// Above this value of max dt·√(k/m*) the kernel warns (Verlet limit is 2, less with damping).
pub const STIFFNESS_WARNING: f64 = 0.7;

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
