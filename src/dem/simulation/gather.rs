//! The gather pass: each grain sums its pairs (as first and as second member), its wall and
//! intruder contacts and its rolling torque, then takes the second half kick.

use super::super::boundaries::WallMaterial;
use super::super::clumps::NO_BODY;
use super::super::hertz_mindlin::{hertz_mindlin, rotate_history, ContactProperties};
use super::super::parallel::{map_chunks, DisjointSlice, TrustedSlice};
use super::super::params::{RollingModel, SurfaceFriction};
use super::super::vec3::{self, Vec3};
use super::*;

const FRICTIONLESS: SurfaceFriction = SurfaceFriction {
    sliding: 0.0,
    rolling: 0.0,
};

impl Simulation {
    /// Per grain: its pair forces in CSR then transposed order, walls, intruder, rolling torque,
    /// second half kick. Returns chunk-ordered boundary sums and diagnostics.
    pub(super) fn gather<const DIAGNOSE: bool, const CLUMPS: bool, const ENERGY: bool>(
        &mut self,
        k: &Precomputed,
    ) -> GatherSums {
        let dt = k.dt;
        let (body_of, arms, capacities) = match &mut self.clumps {
            Some(c) if CLUMPS => (
                &c.body_of[..],
                &c.arm[..],
                DisjointSlice::new(&mut c.rolling_capacity[..]),
            ),
            _ => (&[][..], &[][..], DisjointSlice::new(&mut [][..])),
        };
        let n = self.particles.len();
        let use_cdt = k.rolling_model == RollingModel::RelativeCdt;
        let p = &mut self.particles;
        let nl = &self.neighbours;
        // SAFETY: the step checked this list (`check_indices`) and sized the per-pair buffers
        // to its pairs (the CDT torques when `use_cdt`, the only case they are read).
        let (outputs, rolling_pairs) = unsafe {
            (
                TrustedSlice::new(&self.pair_output),
                TrustedSlice::new(&self.pair_rolling_torque),
            )
        };
        let (pair_first, pair_second, row_start, transposed_start, transposed_pairs) = unsafe {
            (
                TrustedSlice::new(&nl.pair_first),
                TrustedSlice::new(&nl.pair_second),
                TrustedSlice::new(&nl.row_start),
                TrustedSlice::new(&nl.transposed_start),
                TrustedSlice::new(&nl.transposed_pairs),
            )
        };
        let forces = DisjointSlice::new(&mut p.force);
        let torques = DisjointSlice::new(&mut p.torque);
        let velocities = DisjointSlice::new(&mut p.velocity);
        let spins = DisjointSlice::new(&mut p.angular_velocity);
        let (position, radius, mass, inertia) = (&p.position, &p.radius, &p.mass, &p.inertia);
        let walls = &self.walls;
        let wall_histories: Vec<DisjointSlice<Vec3>> = self
            .wall_history
            .iter_mut()
            .map(|h| DisjointSlice::new(h.as_mut_slice()))
            .collect();
        let intruder = self.intruder.as_ref();
        let intruder_histories = DisjointSlice::new(&mut self.intruder_history);
        let record = self.record_boundary_contacts;
        let member_weights = DisjointSlice::new(&mut self.member_dissipation[..]);
        let vector_gather = self.vector_gather;
        // Every grain's index below is below n: its own entries skip their checks.
        assert!(
            forces.len() == n
                && torques.len() == n
                && velocities.len() == n
                && spins.len() == n
                && intruder_histories.len() == n
                && wall_histories
                    .iter()
                    .take(walls.len())
                    .all(|h| h.len() == n)
        );
        let partial: Vec<(GatherSums, Vec<BoundaryContactRecord>)> = map_chunks(n, |range| {
            let mut sums = GatherSums::default();
            let mut records = Vec::new();
            for i in range {
                // SAFETY: grain i is handled by exactly one chunk.
                let (v, w) = unsafe { (velocities.get_unchecked(i), spins.get_unchecked(i)) };
                let r = radius[i];
                let member = CLUMPS && body_of[i] != NO_BODY;
                // Rolling lever of a clump member: R₀ = |x_c − x_com| (paper eq 4).
                let member_lever =
                    |to_contact: Vec3| -> f64 { vec3::norm(vec3::add(arms[i], to_contact)) };
                let mut force = vec3::ZERO;
                let mut torque = vec3::ZERO;
                let mut rolling_capacity = 0.0;
                let mut cdt_torque = vec3::ZERO;
                let mut weights = energy::DissipationWeights::default();
                // Grain i is the first member of its CSR row's pairs and the second member
                // of its transposed pairs; the pair's force and CDT torque act on the second
                // member with the opposite sign (an exact negation, so the sum is unchanged).
                // A macro, not a closure: a closure called from both loops below was not
                // inlined once it grew, and every accumulator then went through memory. The
                // pairs' dissipation is booked by its own pass after the kick
                // (`book_pair_dissipation`), each contact once, not here twice.
                macro_rules! pair_term {
                    ($q:expr, $i_is_first:expr) => {{
                        let q: usize = $q;
                        let i_is_first: bool = $i_is_first;
                        let out = &outputs[q];
                        let overlap = out.overlap;
                        if overlap > 0.0 {
                            let sign = if i_is_first { 1.0 } else { -1.0 };
                            let lever = r - 0.5 * overlap;
                            vec3::add_assign(&mut force, vec3::scale(out.force, sign));
                            torque = vec3::axpy(torque, -lever, out.moment);
                            let rolling_lever = if member {
                                let j = if i_is_first {
                                    pair_second[q]
                                } else {
                                    pair_first[q]
                                } as usize;
                                let towards = vec3::sub(position[j], position[i]);
                                member_lever(vec3::scale(towards, lever / vec3::norm(towards)))
                            } else {
                                lever
                            };
                            rolling_capacity +=
                                k.grain_grain.rolling * out.elastic_normal_force * rolling_lever;
                            if use_cdt {
                                vec3::add_assign(
                                    &mut cdt_torque,
                                    vec3::scale(rolling_pairs[q], sign),
                                );
                            }
                        }
                    }};
                }
                let row = row_start[i] as usize..row_start[i + 1] as usize;
                let transposed = transposed_start[i] as usize..transposed_start[i + 1] as usize;
                #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
                let summed = vector_gather && !member;
                #[cfg(not(all(target_arch = "x86_64", target_feature = "avx2")))]
                let summed = {
                    let _ = vector_gather;
                    false
                };
                #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
                if summed {
                    let rolling = k.grain_grain.rolling;
                    // SAFETY: as for the scalar loops below (the list was checked).
                    let sums = unsafe {
                        if use_cdt {
                            super::gather_simd::sum_pairs::<true>(
                                r,
                                rolling,
                                outputs,
                                rolling_pairs,
                                row.clone(),
                                transposed_pairs,
                                transposed.clone(),
                            )
                        } else {
                            super::gather_simd::sum_pairs::<false>(
                                r,
                                rolling,
                                outputs,
                                rolling_pairs,
                                row.clone(),
                                transposed_pairs,
                                transposed.clone(),
                            )
                        }
                    };
                    force = sums.force;
                    torque = sums.torque;
                    rolling_capacity = sums.rolling_capacity;
                    cdt_torque = sums.cdt_torque;
                }
                if !summed {
                    for q in row {
                        pair_term!(q, true);
                    }
                    for t in transposed {
                        pair_term!(transposed_pairs[t] as usize, false);
                    }
                }
                let x = position[i];
                // A fixed grain feels no boundary (its m* would be infinite).
                let movable = mass[i].is_finite();
                // One boundary contact: returns the force on the grain.
                let mut boundary = |normal: Vec3,
                                    overlap: f64,
                                    surface_velocity: Vec3,
                                    surface: SurfaceFriction,
                                    history: &mut Vec3,
                                    stats: &mut PassStats,
                                    is_intruder: bool|
                 -> Vec3 {
                    let lever = r - overlap;
                    let contact_velocity = vec3::sub(
                        vec3::sub(*v, vec3::scale(vec3::cross(*w, normal), lever)),
                        surface_velocity,
                    );
                    rotate_history(history, normal, 0.5 * vec3::dot(*w, normal) * dt);
                    let spring_before2 = if ENERGY { vec3::norm2(*history) } else { 0.0 };
                    let props = ContactProperties {
                        effective_radius: r,
                        effective_mass: mass[i],
                        effective_youngs: k.youngs_rigid,
                        effective_shear: k.shear_rigid,
                        damping_normal: k.damping_rigid.0,
                        damping_tangential: k.damping_rigid.1,
                        friction: surface.sliding,
                    };
                    let cf = hertz_mindlin(&props, normal, overlap, contact_velocity, history, dt);
                    let f = vec3::axpy(cf.tangential_force, cf.normal_force, normal);
                    if ENERGY {
                        // The centre drifted by dt·v against a surface moving at its velocity
                        // (exact for planes, to O(dt²) on curved parts).
                        let previous_overlap =
                            overlap + dt * vec3::dot(vec3::sub(*v, surface_velocity), normal);
                        stats.energy.contact_stored(
                            &cf,
                            overlap,
                            previous_overlap,
                            spring_before2,
                            *history,
                        );
                        let dissipation = energy::ContactDissipation::of(&cf, normal, *history);
                        weights.add_contact(&dissipation, 1.0, lever);
                        energy::book_surface_velocity(
                            &dissipation,
                            surface_velocity,
                            dt,
                            &mut stats.energy.terms,
                        );
                        // The moving surface's work on the grain.
                        let work = vec3::dot(f, surface_velocity) * dt;
                        if is_intruder {
                            stats.energy.terms.intruder_work += work;
                        } else {
                            stats.energy.terms.wall_work += work;
                        }
                    }
                    torque = vec3::axpy(torque, -lever, vec3::cross(normal, cf.tangential_force));
                    let rolling_lever = if member {
                        member_lever(vec3::scale(normal, -lever))
                    } else {
                        lever
                    };
                    rolling_capacity += surface.rolling * cf.elastic_normal_force * rolling_lever;
                    if use_cdt {
                        let w_t = vec3::axpy(*w, -vec3::dot(*w, normal), normal);
                        let w_t_len = vec3::norm(w_t);
                        if w_t_len > 0.0 {
                            let magnitude = (surface.rolling * cf.elastic_normal_force * r)
                                .min(inertia[i] * w_t_len / dt);
                            cdt_torque = vec3::axpy(cdt_torque, -magnitude / w_t_len, w_t);
                        }
                    }
                    stats.count(i, overlap / r, cf.sliding);
                    if DIAGNOSE {
                        stats.stiffness(
                            dt * dt * cf.normal_stiffness / mass[i],
                            dt * dt
                                * cf.tangential_stiffness
                                * (1.0 / mass[i] + lever * lever / inertia[i]),
                        );
                    }
                    vec3::add_assign(&mut force, f);
                    f
                };
                for (wi, wall) in walls.iter().enumerate() {
                    let history = unsafe { wall_histories[wi].get_unchecked(i) };
                    match wall.contact(x, r).filter(|_| movable) {
                        Some(contact) => {
                            let surface = match wall.material {
                                WallMaterial::Container => k.grain_wall,
                                WallMaterial::IntruderLike => k.grain_intruder,
                                WallMaterial::Frictionless => FRICTIONLESS,
                            };
                            let f = boundary(
                                contact.normal,
                                contact.overlap,
                                wall.velocity,
                                surface,
                                history,
                                &mut sums.stats,
                                false,
                            );
                            vec3::add_assign(&mut sums.walls[wi], f);
                            if record {
                                records.push(BoundaryContactRecord {
                                    grain: i,
                                    point: vec3::axpy(x, -(r - contact.overlap), contact.normal),
                                    force: f,
                                    wall: Some(wi),
                                });
                            }
                        }
                        None => *history = vec3::ZERO,
                    }
                }
                if let Some(body) = intruder {
                    let history = unsafe { intruder_histories.get_unchecked(i) };
                    match body.contact(x, r).filter(|_| movable) {
                        Some((contact, part)) => {
                            let f = boundary(
                                contact.normal,
                                contact.overlap,
                                body.velocity,
                                k.grain_intruder,
                                history,
                                &mut sums.stats,
                                true,
                            );
                            let contact_point =
                                vec3::axpy(x, -(r - contact.overlap), contact.normal);
                            let on_intruder = vec3::scale(f, -1.0);
                            vec3::add_assign(&mut sums.intruder_force, on_intruder);
                            vec3::add_assign(
                                &mut sums.intruder_torque,
                                vec3::cross(
                                    vec3::sub(contact_point, body.bottom_centre),
                                    on_intruder,
                                ),
                            );
                            let slot = part as usize - 1;
                            vec3::add_assign(&mut sums.parts[slot], on_intruder);
                            sums.part_counts[slot] += 1;
                            if record {
                                records.push(BoundaryContactRecord {
                                    grain: i,
                                    point: contact_point,
                                    force: f,
                                    wall: None,
                                });
                            }
                        }
                        None => *history = vec3::ZERO,
                    }
                }
                // Rolling resistance.
                let inertia_over_dt = inertia[i] / dt;
                let mut rolling_applied = vec3::ZERO;
                match k.rolling_model {
                    _ if !movable => {}
                    // A member hands its capacity to its body (see `kick_bodies`).
                    RollingModel::OwnSpin if member => unsafe {
                        *capacities.get(i) = rolling_capacity;
                    },
                    RollingModel::OwnSpin => {
                        if rolling_capacity > 0.0 {
                            let rolling_torque = super::rolling::own_spin_torque(
                                torque,
                                *w,
                                inertia_over_dt,
                                rolling_capacity,
                            );
                            vec3::add_assign(&mut torque, rolling_torque);
                            rolling_applied = rolling_torque;
                        }
                    }
                    RollingModel::RelativeCdt => {
                        vec3::add_assign(&mut torque, cdt_torque);
                        rolling_applied = cdt_torque;
                    }
                }
                unsafe {
                    *forces.get_unchecked(i) = force;
                    *torques.get_unchecked(i) = torque;
                }
                if ENERGY {
                    weights.add_rolling(rolling_applied);
                }
                if member {
                    // A member's velocity and spin at the end of the step are its body's, not
                    // known here: its books wait for the body's kick.
                    if ENERGY {
                        unsafe { *member_weights.get(i) = weights };
                    }
                    continue;
                }
                let half_dt_over_m = 0.5 * dt / mass[i];
                let half_dt_over_i = 0.5 * dt / inertia[i];
                let half_dt_gravity = if movable { 0.5 * dt } else { 0.0 };
                for a in 0..3 {
                    v[a] += half_dt_over_m * force[a] + half_dt_gravity * k.gravity[a];
                    w[a] += half_dt_over_i * torque[a];
                }
                // Every dissipative force and torque (a static rolling hold included) is
                // weighted by the velocity and spin the kick leaves: exact (see `energy.rs`).
                if ENERGY {
                    weights.book(*v, *w, dt, &mut sums.stats.energy.terms);
                }
            }
            (sums, records)
        });
        let mut total = GatherSums::default();
        self.boundary_contacts.clear();
        for (s, records) in partial {
            self.boundary_contacts.extend_from_slice(&records);
            for wi in 0..MAX_WALLS {
                vec3::add_assign(&mut total.walls[wi], s.walls[wi]);
            }
            vec3::add_assign(&mut total.intruder_force, s.intruder_force);
            vec3::add_assign(&mut total.intruder_torque, s.intruder_torque);
            for part in 0..4 {
                vec3::add_assign(&mut total.parts[part], s.parts[part]);
                total.part_counts[part] += s.part_counts[part];
            }
            total.stats = PassStats::combine([total.stats, s.stats]);
        }
        total
    }
}
