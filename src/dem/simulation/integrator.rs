//! Velocity Verlet: the first half kick and drift of spheres, and the kick/drift/free rotation
//! of rigid clumps with rigid placement of their members.

use super::super::clumps::body_rolling_torque;
use super::super::parallel::{map_chunks, DisjointSlice};
use super::super::params::RollingModel;
use super::super::rigid_body::{angular_velocity, free_rotation_with_spin};
use super::super::vec3::{self};
use super::*;

impl Simulation {
    /// First half kick and drift; returns (max displacement², max speed², its index, first
    /// non-finite index or usize::MAX).
    pub(super) fn kick_and_drift(&mut self, k: &Precomputed) -> (f64, f64, usize, usize) {
        let dt = k.dt;
        let n = self.particles.len();
        let p = &mut self.particles;
        let positions = DisjointSlice::new(&mut p.position);
        let velocities = DisjointSlice::new(&mut p.velocity);
        let spins = DisjointSlice::new(&mut p.angular_velocity);
        let (force, torque, mass, inertia, reference) = (
            &p.force,
            &p.torque,
            &p.mass,
            &p.inertia,
            &p.reference_position,
        );
        let gravity = k.gravity;
        // Every grain's index below is below n: the per-grain loads skip their checks.
        assert!(positions.len() == n && velocities.len() == n && spins.len() == n);
        let partial: Vec<(f64, f64, usize, usize)> = map_chunks(n, |range| {
            let mut max_d2 = 0.0f64;
            let mut max_v2 = 0.0f64;
            let mut max_v_index = usize::MAX;
            let mut bad = usize::MAX;
            for i in range {
                // SAFETY: index i belongs to this chunk only, and is below n (checked above).
                let (x, v, w) = unsafe {
                    (
                        positions.get_unchecked(i),
                        velocities.get_unchecked(i),
                        spins.get_unchecked(i),
                    )
                };
                let half_dt_over_m = 0.5 * dt / mass[i];
                let half_dt_over_i = 0.5 * dt / inertia[i];
                let half_dt_gravity = if mass[i].is_finite() { 0.5 * dt } else { 0.0 };
                for a in 0..3 {
                    v[a] += half_dt_over_m * force[i][a] + half_dt_gravity * gravity[a];
                    w[a] += half_dt_over_i * torque[i][a];
                    x[a] += dt * v[a];
                }
                let d2 = vec3::norm2(vec3::sub(*x, reference[i]));
                let v2 = vec3::norm2(*v);
                if !(x[0].is_finite()
                    && x[1].is_finite()
                    && x[2].is_finite()
                    && v2.is_finite()
                    && vec3::norm2(*w).is_finite())
                {
                    bad = bad.min(i);
                }
                // A NaN reference (fresh grain) forces a rebuild.
                if d2.is_nan() {
                    max_d2 = f64::INFINITY;
                } else if d2 > max_d2 {
                    max_d2 = d2;
                }
                if v2 > max_v2 {
                    max_v2 = v2;
                    max_v_index = i;
                }
            }
            (max_d2, max_v2, max_v_index, bad)
        });
        let mut result = (0.0f64, 0.0f64, usize::MAX, usize::MAX);
        for (d2, v2, vi, bad) in partial {
            result.0 = result.0.max(d2);
            if v2 > result.1 {
                result.1 = v2;
                result.2 = vi;
            }
            result.3 = result.3.min(bad);
        }
        result
    }

    /// First half kick, drift and free rotation of every clump, then rigid placement of its
    /// members. Returns the largest member displacement² since the last neighbour build.
    pub(super) fn drift_bodies(&mut self, k: &Precomputed) -> f64 {
        let dt = k.dt;
        let gravity = k.gravity;
        let Some(c) = self.clumps.as_mut() else {
            return 0.0;
        };
        let p = &mut self.particles;
        let positions = DisjointSlice::new(&mut p.position);
        let velocities = DisjointSlice::new(&mut p.velocity);
        let spins = DisjointSlice::new(&mut p.angular_velocity);
        let arms = DisjointSlice::new(&mut c.arm);
        let reference = &p.reference_position;
        let bodies = c.position.len();
        let (first, count, offset) = (&c.first_member, &c.member_count, &c.offset);
        let (mass, inertia, force, torque) = (&c.mass, &c.inertia, &c.force, &c.torque);
        let body_x = DisjointSlice::new(&mut c.position);
        let body_v = DisjointSlice::new(&mut c.velocity);
        let body_q = DisjointSlice::new(&mut c.orientation);
        let body_l = DisjointSlice::new(&mut c.momentum);
        let partial: Vec<f64> = map_chunks(bodies, |range| {
            let mut max_d2 = 0.0f64;
            for b in range {
                // SAFETY: body b and its members belong to this chunk only.
                let (x, v, q, l) =
                    unsafe { (body_x.get(b), body_v.get(b), body_q.get(b), body_l.get(b)) };
                for a in 0..3 {
                    v[a] += 0.5 * dt * (force[b][a] / mass[b] + gravity[a]);
                    l[a] += 0.5 * dt * torque[b][a];
                    x[a] += dt * v[a];
                }
                let (turned, omega) = free_rotation_with_spin(*q, *l, inertia[b], dt);
                *q = turned;
                let start = first[b] as usize;
                for m in start..start + count[b] as usize {
                    let arm = q.rotate(offset[m]);
                    unsafe {
                        *arms.get(m) = arm;
                        *positions.get(m) = vec3::add(*x, arm);
                        *velocities.get(m) = vec3::add(*v, vec3::cross(omega, arm));
                        *spins.get(m) = omega;
                    }
                    let d2 = vec3::norm2(vec3::sub(vec3::add(*x, arm), reference[m]));
                    max_d2 = if d2.is_nan() {
                        f64::INFINITY
                    } else {
                        max_d2.max(d2)
                    };
                }
            }
            max_d2
        });
        partial.into_iter().fold(0.0, f64::max)
    }

    /// Sums the members' forces and torques onto each clump (about its centre of mass), adds
    /// the rolling resistance, and applies the second half kick; members follow rigidly.
    /// Returns the energy the rolling resistance took from the clumps this step (−M · Ω dt).
    pub(super) fn kick_bodies(&mut self, k: &Precomputed) -> f64 {
        let dt = k.dt;
        let gravity = k.gravity;
        let Some(c) = self.clumps.as_mut() else {
            return 0.0;
        };
        let p = &mut self.particles;
        let velocities = DisjointSlice::new(&mut p.velocity);
        let spins = DisjointSlice::new(&mut p.angular_velocity);
        let (member_force, member_torque) = (&p.force, &p.torque);
        let bodies = c.position.len();
        let (first, count, arm, capacity) = (
            &c.first_member,
            &c.member_count,
            &c.arm,
            &c.rolling_capacity,
        );
        let (mass, inertia, orientation) = (&c.mass, &c.inertia, &c.orientation);
        let body_v = DisjointSlice::new(&mut c.velocity);
        let body_l = DisjointSlice::new(&mut c.momentum);
        let body_f = DisjointSlice::new(&mut c.force);
        let body_t = DisjointSlice::new(&mut c.torque);
        let own_spin = k.rolling_model == RollingModel::OwnSpin;
        let dissipated: Vec<f64> = map_chunks(bodies, |range| {
            let mut dissipated = 0.0;
            for b in range {
                // SAFETY: body b and its members belong to this chunk only.
                let (v, l, f, t) =
                    unsafe { (body_v.get(b), body_l.get(b), body_f.get(b), body_t.get(b)) };
                let start = first[b] as usize;
                let members = start..start + count[b] as usize;
                let mut total_force = vec3::ZERO;
                let mut total_torque = vec3::ZERO;
                let mut rolling = 0.0;
                let mut body_rolling = vec3::ZERO;
                for m in members.clone() {
                    vec3::add_assign(&mut total_force, member_force[m]);
                    vec3::add_assign(&mut total_torque, member_torque[m]);
                    vec3::add_assign(&mut total_torque, vec3::cross(arm[m], member_force[m]));
                    rolling += capacity[m];
                }
                if own_spin {
                    let omega = angular_velocity(orientation[b], *l, inertia[b]);
                    let resist = body_rolling_torque(
                        rolling,
                        omega,
                        total_torque,
                        orientation[b],
                        inertia[b],
                        dt,
                    );
                    vec3::add_assign(&mut total_torque, resist);
                    body_rolling = resist;
                }
                *f = total_force;
                *t = total_torque;
                for a in 0..3 {
                    v[a] += 0.5 * dt * (total_force[a] / mass[b] + gravity[a]);
                    l[a] += 0.5 * dt * total_torque[a];
                }
                let omega = angular_velocity(orientation[b], *l, inertia[b]);
                // Weighted by the spin the kick leaves (see `energy.rs`).
                dissipated -= vec3::dot(body_rolling, omega) * dt;
                for m in members {
                    unsafe {
                        *velocities.get(m) = vec3::add(*v, vec3::cross(omega, arm[m]));
                        *spins.get(m) = omega;
                    }
                }
            }
            dissipated
        });
        dissipated.iter().sum()
    }
}
