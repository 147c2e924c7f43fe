//! The pair pass: force, moment and history of every listed grain–grain pair, one writer per
//! pair, with a constant fast path when all grains are alike and a frictionless path when the
//! grain–grain μ is zero (no spring, no rotation of it, no moment; bitwise the general path's
//! state up to the sign of zeros).

use super::super::hertz_mindlin::{
    hertz_frictionless, hertz_mindlin, rotate_history, ContactProperties,
};
use super::super::parallel::{map_chunks, DisjointSlice, TrustedSlice};
use super::super::vec3::{self};
use super::*;

impl Simulation {
    /// Contact force and history of every listed pair, one writer per pair.
    pub(super) fn pair_pass<
        const UNIFORM: bool,
        const DIAGNOSE: bool,
        const CDT: bool,
        const ENERGY: bool,
        const FRICTIONLESS: bool,
    >(
        &mut self,
        k: &Precomputed,
        uniform: Option<UniformGrain>,
    ) -> PassStats {
        let dt = k.dt;
        let n_pairs = self.neighbours.len();
        let particles = &self.particles;
        let nl = &mut self.neighbours;
        // SAFETY: the pair members are below the particle count and the pairs below the
        // arrays' length (`check_indices`, run for this list by the step).
        let (first, second, p) = unsafe {
            (
                TrustedSlice::new(&nl.pair_first),
                TrustedSlice::new(&nl.pair_second),
                TrustedParticles::of(particles),
            )
        };
        let histories = DisjointSlice::new(&mut nl.history);
        let outputs = DisjointSlice::new(&mut self.pair_output);
        let overlaps = DisjointSlice::new(&mut self.pair_overlap);
        let rolling = DisjointSlice::new(&mut self.pair_rolling_torque);
        let slid = DisjointSlice::new(&mut self.pair_sliding);
        let dissipation = DisjointSlice::new(&mut self.pair_dissipation);
        let u = uniform.unwrap_or(UniformGrain {
            radius: 0.0,
            mass: 0.0,
            inertia: 0.0,
        });
        let uniform_reach = 2.0 * u.radius;
        let uniform_props = ContactProperties {
            effective_radius: 0.5 * u.radius,
            effective_mass: 0.5 * u.mass,
            effective_youngs: k.youngs_gg,
            effective_shear: k.shear_gg,
            damping_normal: k.damping_gg.0,
            damping_tangential: k.damping_gg.1,
            friction: k.grain_grain.sliding,
        };
        let uniform_inverse_radius = if u.radius > 0.0 { 1.0 / u.radius } else { 0.0 };
        let partial: Vec<PassStats> = map_chunks(n_pairs, |range| {
            let mut stats = PassStats::default();
            // The books' records are packed, contact after contact, from the chunk's first slot.
            let mut booked = range.start;
            for q in range {
                // SAFETY: each pair index is handled by exactly one chunk.
                let (history, pair_overlap) =
                    unsafe { (histories.get_unchecked(q), overlaps.get_unchecked(q)) };
                let i = first[q] as usize;
                let j = second[q] as usize;
                let d = vec3::sub(p.position[i], p.position[j]);
                let reach = if UNIFORM {
                    uniform_reach
                } else {
                    p.radius[i] + p.radius[j]
                };
                let dist2 = vec3::norm2(d);
                if dist2 >= reach * reach {
                    *pair_overlap = 0.0;
                    // SAFETY: as for the pair's history.
                    unsafe { outputs.get_unchecked(q).overlap = 0.0 };
                    if history[0] != 0.0 || history[1] != 0.0 || history[2] != 0.0 {
                        *history = vec3::ZERO;
                    }
                    continue;
                }
                let out = unsafe { outputs.get_unchecked(q) };
                let dist = dist2.sqrt();
                let overlap = reach - dist;
                let normal = vec3::scale(d, 1.0 / dist);
                let (ri, rj) = if UNIFORM {
                    (u.radius, u.radius)
                } else {
                    (p.radius[i], p.radius[j])
                };
                let lever_i = ri - 0.5 * overlap;
                let lever_j = rj - 0.5 * overlap;
                let wi = p.angular_velocity[i];
                let wj = p.angular_velocity[j];
                let spin_sum = vec3::add(vec3::scale(wi, lever_i), vec3::scale(wj, lever_j));
                let relative = vec3::sub(
                    vec3::sub(p.velocity[i], p.velocity[j]),
                    vec3::cross(spin_sum, normal),
                );
                if !FRICTIONLESS {
                    let twist = 0.5 * vec3::dot(vec3::add(wi, wj), normal) * dt;
                    rotate_history(history, normal, twist);
                }
                let spring_before2 = if ENERGY { vec3::norm2(*history) } else { 0.0 };
                let props = if UNIFORM {
                    uniform_props
                } else {
                    ContactProperties {
                        effective_radius: ri * rj / reach,
                        effective_mass: 1.0 / (1.0 / p.mass[i] + 1.0 / p.mass[j]),
                        ..uniform_props
                    }
                };
                let cf = if FRICTIONLESS {
                    // A spring left by a frictional preparation goes, as the general law's would.
                    if history[0] != 0.0 || history[1] != 0.0 || history[2] != 0.0 {
                        *history = vec3::ZERO;
                    }
                    hertz_frictionless(&props, normal, overlap, relative)
                } else {
                    hertz_mindlin(&props, normal, overlap, relative, history, dt)
                };
                out.force = vec3::axpy(cf.tangential_force, cf.normal_force, normal);
                out.moment = if FRICTIONLESS {
                    vec3::ZERO
                } else {
                    vec3::cross(normal, cf.tangential_force)
                };
                out.elastic_normal_force = cf.elastic_normal_force;
                out.overlap = overlap;
                *pair_overlap = overlap;
                if ENERGY {
                    // The centres drifted by dt·v (half-step velocities) into this step: the
                    // overlap before, to first order in dt·v_t/d (≈ 10⁻⁶ here).
                    let approach = vec3::dot(vec3::sub(p.velocity[i], p.velocity[j]), normal);
                    stats.energy.contact_stored(
                        &cf,
                        overlap,
                        overlap + dt * approach,
                        spring_before2,
                        *history,
                    );
                    // SAFETY: as for the pair's output.
                    unsafe {
                        *slid.get_unchecked(q) = cf.sliding;
                        *dissipation.get_unchecked(booked) = energy::PairDissipation::of(
                            out.moment,
                            normal,
                            *history,
                            cf.normal_force - cf.elastic_normal_force,
                            cf.sliding,
                        );
                    }
                    // The books' own contact test (`book_pair_dissipation`).
                    booked += usize::from(!(overlap <= 0.0));
                }
                if CDT {
                    let w_rel = vec3::sub(wi, wj);
                    let w_t = vec3::axpy(w_rel, -vec3::dot(w_rel, normal), normal);
                    let w_t_len = vec3::norm(w_t);
                    let torque_rolling = if w_t_len > 0.0 {
                        let inertia_eff = 1.0 / (1.0 / p.inertia[i] + 1.0 / p.inertia[j]);
                        let magnitude = (k.grain_grain.rolling
                            * cf.elastic_normal_force
                            * props.effective_radius)
                            .min(inertia_eff * w_t_len / dt);
                        vec3::scale(w_t, -magnitude / w_t_len)
                    } else {
                        vec3::ZERO
                    };
                    unsafe { *rolling.get_unchecked(q) = torque_rolling };
                }
                let overlap_fraction = if UNIFORM {
                    overlap * uniform_inverse_radius
                } else {
                    overlap / ri.min(rj)
                };
                stats.count(i, overlap_fraction, cf.sliding);
                if DIAGNOSE {
                    let inv_m = 1.0 / p.mass[i] + 1.0 / p.mass[j];
                    stats.stiffness(
                        dt * dt * cf.normal_stiffness * inv_m,
                        dt * dt
                            * cf.tangential_stiffness
                            * (inv_m
                                + lever_i * lever_i / p.inertia[i]
                                + lever_j * lever_j / p.inertia[j]),
                    );
                }
            }
            stats
        });
        PassStats::combine(partial)
    }
}

/// The particle arrays the pair pass reads, indexed without bounds checks.
pub(super) struct TrustedParticles<'a> {
    pub position: TrustedSlice<'a, Vec3>,
    pub velocity: TrustedSlice<'a, Vec3>,
    pub angular_velocity: TrustedSlice<'a, Vec3>,
    pub radius: TrustedSlice<'a, f64>,
    pub mass: TrustedSlice<'a, f64>,
    pub inertia: TrustedSlice<'a, f64>,
}

impl<'a> TrustedParticles<'a> {
    /// # Safety
    /// Every index used must be below `p.len()`.
    pub(super) unsafe fn of(p: &'a Particles) -> Self {
        TrustedParticles {
            position: TrustedSlice::new(&p.position),
            velocity: TrustedSlice::new(&p.velocity),
            angular_velocity: TrustedSlice::new(&p.angular_velocity),
            radius: TrustedSlice::new(&p.radius),
            mass: TrustedSlice::new(&p.mass),
            inertia: TrustedSlice::new(&p.inertia),
        }
    }
}
