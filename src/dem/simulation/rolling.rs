//! Rolling resistance, paper eq 4: each contact c of grain i contributes a torque
//! M_c = −μ_r F_n,c R₀,c ω̂_i against the grain's *own* spin ω_i, with R₀,c = r_i − δ_c/2 for a
//! pair and r_i − δ_c for a boundary (the lever from the contact to the centre; for a clump
//! member |x_c − x_com|, the clump's centre of mass). The paper (and EDEM's standard model,
//! whose wording it matches) applies M at full strength whatever ω is, which reverses a slow
//! spin within one step and makes a grain at rest jitter.
//!
//! The guard, per grain and not per contact: with capacity C = Σ_c μ_r F_n,c R₀,c and the other
//! torques T, the spin after the next kick is ω' = ω + (dt/I)(T + M). The torque that brings
//! ω' to zero is M* = −(T + (I/dt) ω). If |M*| ≤ C the grain is held at rest (the static hold:
//! rolling resistance is a friction, so it can balance any torque up to C). Otherwise M opposes
//! ω with magnitude min(C, (I/dt)|ω| + T·ω̂), the second term keeping the spin from reversing
//! within the step; a grain at rest with |M*| > C is resisted along −M̂*.
//! LIGGGHTS' relative-spin `cdt` model is the alternative (`RollingModel::RelativeCdt`, summed
//! per pair in the pair pass and per boundary contact in the gather).

use super::super::vec3::{self, Vec3};

/// The own-spin rolling torque of one grain (see the module text): `torque` is the sum of the
/// other torques T, `spin` the grain's ω, `inertia_over_dt` I/dt and `capacity` C > 0.
#[inline(always)]
pub(super) fn own_spin_torque(
    torque: Vec3,
    spin: Vec3,
    inertia_over_dt: f64,
    capacity: f64,
) -> Vec3 {
    // Torque that would bring the spin to rest by the next force evaluation.
    let needed = vec3::scale(vec3::axpy(torque, inertia_over_dt, spin), -1.0);
    let needed_len = vec3::norm(needed);
    let speed = vec3::norm(spin);
    if needed_len <= capacity {
        needed
    } else if speed > 0.0 {
        let spin_dir = vec3::scale(spin, 1.0 / speed);
        let limit = (inertia_over_dt * speed + vec3::dot(torque, spin_dir)).max(0.0);
        vec3::scale(spin_dir, -capacity.min(limit))
    } else {
        vec3::scale(needed, capacity / needed_len)
    }
}
