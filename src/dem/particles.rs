//! Spherical grains as a structure of arrays (f64), addressed by index; `id` is the persistent
//! identity that survives any reordering and keys checkpoints and tests.

use super::vec3::Vec3;

#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Particles {
    pub(in crate::dem) id: Vec<u32>,
    pub(in crate::dem) position: Vec<Vec3>,
    pub(in crate::dem) velocity: Vec<Vec3>,
    pub(in crate::dem) angular_velocity: Vec<Vec3>,
    pub(in crate::dem) force: Vec<Vec3>,
    pub(in crate::dem) torque: Vec<Vec3>,
    pub(in crate::dem) radius: Vec<f64>,
    pub(in crate::dem) mass: Vec<f64>,
    /// Moment of inertia about the centre (solid sphere: 2/5 m r²).
    pub(in crate::dem) inertia: Vec<f64>,
    /// Position at the last neighbour-list build, for the half-skin rebuild rule.
    pub(in crate::dem) reference_position: Vec<Vec3>,
}

/// Read access for code outside the kernel: the arrays change only through the kernel's own
/// methods (stepping, `Simulation::set_velocity`, adding and removing grains), so their lengths
/// always agree.
impl Particles {
    pub fn id(&self) -> &[u32] {
        &self.id
    }
    pub fn position(&self) -> &[Vec3] {
        &self.position
    }
    pub fn velocity(&self) -> &[Vec3] {
        &self.velocity
    }
    pub fn angular_velocity(&self) -> &[Vec3] {
        &self.angular_velocity
    }
    pub fn force(&self) -> &[Vec3] {
        &self.force
    }
    pub fn torque(&self) -> &[Vec3] {
        &self.torque
    }
    pub fn radius(&self) -> &[f64] {
        &self.radius
    }
    pub fn mass(&self) -> &[f64] {
        &self.mass
    }
    pub fn inertia(&self) -> &[f64] {
        &self.inertia
    }
    pub fn reference_position(&self) -> &[Vec3] {
        &self.reference_position
    }
}

impl Particles {
    pub fn len(&self) -> usize {
        self.id.len()
    }
    pub fn is_empty(&self) -> bool {
        self.id.is_empty()
    }

    /// Adds a solid sphere at rest unless velocities are given; returns its index.
    pub fn push_sphere(
        &mut self,
        position: Vec3,
        velocity: Vec3,
        radius: f64,
        density: f64,
    ) -> usize {
        let mass = density * 4.0 / 3.0 * std::f64::consts::PI * radius * radius * radius;
        let next_id = self.id.last().map_or(0, |&last| last + 1);
        self.id.push(next_id);
        self.position.push(position);
        self.velocity.push(velocity);
        self.angular_velocity.push([0.0; 3]);
        self.force.push([0.0; 3]);
        self.torque.push([0.0; 3]);
        self.radius.push(radius);
        self.mass.push(mass);
        self.inertia.push(0.4 * mass * radius * radius);
        // NaN forces a neighbour rebuild on the next step.
        self.reference_position.push([f64::NAN; 3]);
        self.id.len() - 1
    }

    /// Removes the grains whose index is flagged, keeping the order of the rest.
    pub fn retain(&mut self, keep: &[bool]) {
        fn filter<T: Clone>(values: &mut Vec<T>, keep: &[bool]) {
            let mut index = 0;
            values.retain(|_| {
                let k = keep[index];
                index += 1;
                k
            });
        }
        filter(&mut self.id, keep);
        filter(&mut self.position, keep);
        filter(&mut self.velocity, keep);
        filter(&mut self.angular_velocity, keep);
        filter(&mut self.force, keep);
        filter(&mut self.torque, keep);
        filter(&mut self.radius, keep);
        filter(&mut self.mass, keep);
        filter(&mut self.inertia, keep);
        filter(&mut self.reference_position, keep);
        for r in self.reference_position.iter_mut() {
            *r = [f64::NAN; 3];
        }
    }

    /// Reorders every array: the grain at old index i moves to `new_index[i]`.
    pub fn permute(&mut self, new_index: &[u32]) {
        fn apply<T: Copy>(values: &mut Vec<T>, new_index: &[u32]) {
            let mut out = values.clone();
            for (old, &new) in new_index.iter().enumerate() {
                out[new as usize] = values[old];
            }
            *values = out;
        }
        apply(&mut self.id, new_index);
        apply(&mut self.position, new_index);
        apply(&mut self.velocity, new_index);
        apply(&mut self.angular_velocity, new_index);
        apply(&mut self.force, new_index);
        apply(&mut self.torque, new_index);
        apply(&mut self.radius, new_index);
        apply(&mut self.mass, new_index);
        apply(&mut self.inertia, new_index);
        apply(&mut self.reference_position, new_index);
    }

    pub fn smallest_radius(&self) -> f64 {
        self.radius.iter().cloned().fold(f64::INFINITY, f64::min)
    }
    pub fn largest_radius(&self) -> f64 {
        self.radius.iter().cloned().fold(0.0, f64::max)
    }

    /// Translational plus rotational kinetic energy, summed serially in index order.
    pub fn kinetic_energy(&self) -> f64 {
        let mut total = 0.0;
        for i in 0..self.len() {
            if !self.mass[i].is_finite() {
                continue;
            }
            let v = self.velocity[i];
            let w = self.angular_velocity[i];
            total += 0.5 * self.mass[i] * (v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
                + 0.5 * self.inertia[i] * (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]);
        }
        total
    }

    /// Mass of the movable grains.
    pub fn total_mass(&self) -> f64 {
        self.mass.iter().filter(|m| m.is_finite()).sum()
    }
}
