//! Rigid clumps in the kernel: each clump is a body (centre of mass, velocity, orientation,
//! world-frame angular momentum, mass, principal moments) whose member spheres are ordinary
//! particles for contact detection and the pair pass. Members carry the clump's mass (so m* of a
//! contact uses clump masses, the LIGGGHTS convention) and their own radius (R*). Contacts within
//! a clump are excluded from the neighbour list. After the gather the members' forces and
//! torques are summed onto their body about its centre of mass; the body is kicked, drifted and
//! rotated ([`super::rigid_body::free_rotation`]), and the members are placed rigidly
//! (positions, velocities v + ω × arm, spins ω), so the neighbour-list displacement includes
//! rotation. Rolling resistance is per member contact with the lever R₀ = |x_c − x_com| (paper
//! eq 4's R₀), its total capped per body so it never reverses the body's spin.
//!
//! A scene without clumps has no `Clumps` and pays nothing for them.

use super::rigid_body::{angular_velocity, rotational_energy, Quaternion};
use super::vec3::{self, Vec3};

/// `body_of` value of a free sphere.
pub const NO_BODY: u32 = u32::MAX;

#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Clumps {
    /// Per particle: its body, or [`NO_BODY`].
    pub(in crate::dem) body_of: Vec<u32>,
    /// Per particle: member centre in the body frame (relative to the centre of mass).
    pub(in crate::dem) offset: Vec<Vec3>,
    /// Per particle: x_member − x_com in the world frame, as placed at the last drift.
    pub(in crate::dem) arm: Vec<Vec3>,
    /// Per particle: Σ μ_r F_n R₀ over the member's contacts in the last gather.
    pub(in crate::dem) rolling_capacity: Vec<f64>,
    /// Per body: first member index and member count (members are contiguous).
    pub(in crate::dem) first_member: Vec<u32>,
    pub(in crate::dem) member_count: Vec<u32>,
    pub(in crate::dem) position: Vec<Vec3>,
    pub(in crate::dem) velocity: Vec<Vec3>,
    pub(in crate::dem) orientation: Vec<Quaternion>,
    /// World-frame angular momentum.
    pub(in crate::dem) momentum: Vec<Vec3>,
    pub(in crate::dem) mass: Vec<f64>,
    /// Principal moments (body axes).
    pub(in crate::dem) inertia: Vec<[f64; 3]>,
    /// Total force and torque (about the centre of mass) of the last gather.
    pub(in crate::dem) force: Vec<Vec3>,
    pub(in crate::dem) torque: Vec<Vec3>,
}

/// Read access for code outside the kernel (per body unless named per particle).
impl Clumps {
    pub fn body_of(&self) -> &[u32] {
        &self.body_of
    }
    pub fn first_member(&self) -> &[u32] {
        &self.first_member
    }
    pub fn member_count(&self) -> &[u32] {
        &self.member_count
    }
    pub fn position(&self) -> &[Vec3] {
        &self.position
    }
    pub fn velocity(&self) -> &[Vec3] {
        &self.velocity
    }
    pub fn orientation(&self) -> &[Quaternion] {
        &self.orientation
    }
    pub fn momentum(&self) -> &[Vec3] {
        &self.momentum
    }
    pub fn mass(&self) -> &[f64] {
        &self.mass
    }
    pub fn inertia(&self) -> &[[f64; 3]] {
        &self.inertia
    }
}

impl Clumps {
    pub fn bodies(&self) -> usize {
        self.position.len()
    }

    pub fn angular_velocity(&self, body: usize) -> Vec3 {
        angular_velocity(
            self.orientation[body],
            self.momentum[body],
            self.inertia[body],
        )
    }

    /// Translational plus rotational kinetic energy of the bodies.
    pub fn kinetic_energy(&self) -> f64 {
        (0..self.bodies())
            .map(|b| {
                0.5 * self.mass[b] * vec3::norm2(self.velocity[b])
                    + rotational_energy(self.orientation[b], self.momentum[b], self.inertia[b])
            })
            .sum()
    }

    /// Keeps the particles with `keep[i]` (whole bodies only) and renumbers.
    pub fn retain(&mut self, keep: &[bool]) {
        let mut new_index = vec![u32::MAX; keep.len()];
        let mut next = 0u32;
        for (i, &k) in keep.iter().enumerate() {
            if k {
                new_index[i] = next;
                next += 1;
            }
        }
        let old = std::mem::take(self);
        for (i, &kept) in keep.iter().enumerate() {
            if kept {
                self.offset.push(old.offset[i]);
                self.arm.push(old.arm[i]);
                self.rolling_capacity.push(old.rolling_capacity[i]);
                self.body_of.push(NO_BODY);
            }
        }
        for b in 0..old.bodies() {
            let first = old.first_member[b] as usize;
            if !keep[first] {
                continue;
            }
            let body = self.position.len() as u32;
            self.first_member.push(new_index[first]);
            self.member_count.push(old.member_count[b]);
            for &m in &new_index[first..first + old.member_count[b] as usize] {
                self.body_of[m as usize] = body;
            }
            self.position.push(old.position[b]);
            self.velocity.push(old.velocity[b]);
            self.orientation.push(old.orientation[b]);
            self.momentum.push(old.momentum[b]);
            self.mass.push(old.mass[b]);
            self.inertia.push(old.inertia[b]);
            self.force.push(old.force[b]);
            self.torque.push(old.torque[b]);
        }
    }

    /// Extends a keep mask so that a body is kept only if all its members are.
    pub fn whole_bodies(&self, keep: &[bool]) -> Vec<bool> {
        let mut out = keep.to_vec();
        for b in 0..self.bodies() {
            let first = self.first_member[b] as usize;
            let members = first..first + self.member_count[b] as usize;
            let all = members.clone().all(|m| keep[m]);
            for m in members {
                out[m] = all;
            }
        }
        out
    }

    pub fn memory_bytes(&self) -> usize {
        let v3 = std::mem::size_of::<Vec3>();
        self.body_of.capacity() * 4
            + (self.offset.capacity() + self.arm.capacity()) * v3
            + self.rolling_capacity.capacity() * 8
            + (self.first_member.capacity() + self.member_count.capacity()) * 4
            + (self.position.capacity()
                + self.velocity.capacity()
                + self.momentum.capacity()
                + self.force.capacity()
                + self.torque.capacity())
                * v3
            + self.orientation.capacity() * 32
            + self.mass.capacity() * 8
            + self.inertia.capacity() * 24
    }
}

/// Rolling torque of a body from its members' capacity C = Σ μ_r F_n R₀: −min(C, limit) ω̂,
/// where `limit` is the torque that would just stop the spin along ω̂ within one step (the
/// sphere rule of `simulation.rs` with the body's moment about ω̂).
pub fn body_rolling_torque(
    capacity: f64,
    omega: Vec3,
    torque: Vec3,
    q: Quaternion,
    inertia: [f64; 3],
    dt: f64,
) -> Vec3 {
    let spin = vec3::norm(omega);
    if capacity <= 0.0 || spin == 0.0 {
        return vec3::ZERO;
    }
    let direction = vec3::scale(omega, 1.0 / spin);
    let body = q.rotate_inverse(direction);
    let moment = inertia[0] * body[0] * body[0]
        + inertia[1] * body[1] * body[1]
        + inertia[2] * body[2] * body[2];
    let limit = (moment / dt * spin + vec3::dot(torque, direction)).max(0.0);
    vec3::scale(direction, -capacity.min(limit))
}
