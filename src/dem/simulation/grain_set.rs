//! Building and editing the grain set: spheres, clumps, fixed grains, removal, the uniform-grain
//! fast path and the spatial re-sort.

use super::super::clumps::{Clumps, NO_BODY};
use super::super::rigid_body::Quaternion;
use super::super::shapes::{mass_properties, GrainShape};
use super::super::vec3::{self, Vec3};
use super::*;

impl Simulation {
    /// Adds a solid sphere. Returns the index.
    pub fn add_sphere(&mut self, position: Vec3, velocity: Vec3, radius: f64) -> usize {
        let index =
            self.particles
                .push_sphere(position, velocity, radius, self.contact.material.density);
        for w in 0..self.walls.len() {
            self.wall_history[w].push([0.0; 3]);
        }
        self.intruder_history.push([0.0; 3]);
        if let Some(c) = &mut self.clumps {
            c.body_of.push(NO_BODY);
            c.offset.push(vec3::ZERO);
            c.arm.push(vec3::ZERO);
            c.rolling_capacity.push(0.0);
        }
        self.extend_uniformity(index);
        index
    }

    /// Adds a rigid clump of `shape` with member radius `radius`, centre of mass `position` and
    /// orientation `orientation` (body z = the clump's axis), at rest. Returns the body index.
    pub fn add_clump(
        &mut self,
        position: Vec3,
        orientation: Quaternion,
        shape: GrainShape,
        radius: f64,
    ) -> usize {
        let props = mass_properties(shape, radius, self.contact.material.density);
        let clumps = self.clumps.get_or_insert_with(Clumps::default);
        // Members of earlier free spheres get no body.
        while clumps.body_of.len() < self.particles.len() {
            clumps.body_of.push(NO_BODY);
            clumps.offset.push(vec3::ZERO);
            clumps.arm.push(vec3::ZERO);
            clumps.rolling_capacity.push(0.0);
        }
        let body = clumps.position.len();
        let first = self.particles.len();
        let offsets = shape.member_offsets(radius);
        for &z in &offsets {
            let offset = [0.0, 0.0, z - props.centre];
            let arm = orientation.rotate(offset);
            let index = self.particles.push_sphere(
                vec3::add(position, arm),
                [0.0; 3],
                radius,
                self.contact.material.density,
            );
            // m* of a member's contacts uses the clump's mass; its inertia only bounds the
            // relative-cdt rolling torque.
            self.particles.mass[index] = props.mass;
            self.particles.inertia[index] = props.inertia[0];
            clumps.body_of.push(body as u32);
            clumps.offset.push(offset);
            clumps.arm.push(arm);
            clumps.rolling_capacity.push(0.0);
            for w in 0..self.walls.len() {
                self.wall_history[w].push([0.0; 3]);
            }
            self.intruder_history.push([0.0; 3]);
        }
        clumps.first_member.push(first as u32);
        clumps.member_count.push(offsets.len() as u32);
        clumps.position.push(position);
        clumps.velocity.push(vec3::ZERO);
        clumps.orientation.push(orientation);
        clumps.momentum.push(vec3::ZERO);
        clumps.mass.push(props.mass);
        clumps.inertia.push(props.inertia);
        clumps.force.push(vec3::ZERO);
        clumps.torque.push(vec3::ZERO);
        for index in first..self.particles.len() {
            self.extend_uniformity(index);
        }
        body
    }

    /// Sets a clump's velocity and (world-frame) angular velocity; its members follow.
    pub fn set_clump_motion(&mut self, body: usize, velocity: Vec3, omega: Vec3) {
        let Some(c) = self.clumps.as_mut() else {
            return;
        };
        let q = c.orientation[body];
        let w = q.rotate_inverse(omega);
        let i = c.inertia[body];
        c.velocity[body] = velocity;
        c.momentum[body] = q.rotate([i[0] * w[0], i[1] * w[1], i[2] * w[2]]);
        let start = c.first_member[body] as usize;
        for m in start..start + c.member_count[body] as usize {
            self.particles.velocity[m] = vec3::add(velocity, vec3::cross(omega, c.arm[m]));
            self.particles.angular_velocity[m] = omega;
        }
    }

    /// Makes grain `index` immovable (infinite mass and inertia, at rest): a fixed sphere for
    /// tests and anchors. Gravity does not act on it; its partners see m* = their own mass.
    pub fn fix_particle(&mut self, index: usize) {
        self.particles.mass[index] = f64::INFINITY;
        self.particles.inertia[index] = f64::INFINITY;
        self.particles.velocity[index] = [0.0; 3];
        self.particles.angular_velocity[index] = [0.0; 3];
        self.refresh_uniformity();
    }

    /// Removes flagged grains (`keep[i] == false`; a clump goes when any member is flagged),
    /// keeping histories of the rest.
    pub fn retain_particles(&mut self, keep: &[bool]) {
        let keep_whole;
        let keep = match &mut self.clumps {
            Some(c) => {
                keep_whole = c.whole_bodies(keep);
                c.retain(&keep_whole);
                &keep_whole[..]
            }
            None => keep,
        };
        let mut new_index = Vec::with_capacity(keep.len());
        let mut next = 0u32;
        for &k in keep {
            new_index.push(if k {
                next += 1;
                Some(next - 1)
            } else {
                None
            });
        }
        self.neighbours.remap(&new_index);
        self.particles.retain(keep);
        fn filter<T: Clone>(values: &mut Vec<T>, keep: &[bool]) {
            let mut index = 0;
            values.retain(|_| {
                index += 1;
                keep[index - 1]
            });
        }
        for w in 0..self.walls.len() {
            filter(&mut self.wall_history[w], keep);
        }
        filter(&mut self.intruder_history, keep);
        self.refresh_uniformity();
    }

    /// [`Self::refresh_uniformity`] after grain `index` was appended to grains it already held
    /// for: the same answer without rescanning them — a rescan per added grain made pouring
    /// quadratic in the grain count (the 2.9 × 10⁶ grains of `paper-fig2` took hours to place).
    fn extend_uniformity(&mut self, index: usize) {
        let p = &self.particles;
        let added = UniformGrain {
            radius: p.radius[index],
            mass: p.mass[index],
            inertia: p.inertia[index],
        };
        self.uniform_grains = match (index, self.uniform_grains) {
            (0, _) => added.mass.is_finite().then_some(added),
            (_, Some(first))
                if added.radius == first.radius
                    && added.mass == first.mass
                    && added.inertia == first.inertia =>
            {
                Some(first)
            }
            _ => None,
        };
    }

    /// Whether all grains are identical (decides the pair pass's fast path).
    pub(super) fn refresh_uniformity(&mut self) {
        let p = &self.particles;
        self.uniform_grains = match p.len() {
            0 => None,
            _ => {
                let first = UniformGrain {
                    radius: p.radius[0],
                    mass: p.mass[0],
                    inertia: p.inertia[0],
                };
                let same = first.mass.is_finite()
                    && (0..p.len()).all(|i| {
                        p.radius[i] == first.radius
                            && p.mass[i] == first.mass
                            && p.inertia[i] == first.inertia
                    });
                same.then_some(first)
            }
        };
    }

    /// Reorders the grains into linked-cell order (only the order changes, never a value).
    pub(super) fn sort_spatially(&mut self) {
        let new_index = super::super::neighbours::spatial_order(
            &self.particles.position,
            &self.particles.radius,
            self.numerics.skin,
        );
        if new_index.iter().enumerate().all(|(i, &k)| k as usize == i) {
            return;
        }
        self.particles.permute(&new_index);
        self.diagnostics.spatial_sorts += 1;
        let reorder = |values: &mut Vec<Vec3>| {
            let mut out = values.clone();
            for (old, &new) in new_index.iter().enumerate() {
                out[new as usize] = values[old];
            }
            *values = out;
        };
        for h in self.wall_history.iter_mut() {
            reorder(h);
        }
        reorder(&mut self.intruder_history);
        self.neighbours.permute(&new_index);
    }
}

#[cfg(test)]
mod tests {
    use super::super::super::params::{
        ContactParams, GrainMaterial, NumericsParams, RollingModel, SurfaceFriction,
    };
    use super::*;

    fn empty() -> Simulation {
        let friction = SurfaceFriction {
            sliding: 0.5,
            rolling: 0.01,
        };
        let contact = ContactParams {
            material: GrainMaterial {
                density: 2500.0,
                shear_modulus: 1.0e6,
                poisson_ratio: 0.3,
                restitution: 0.8,
            },
            grain_grain: friction,
            grain_intruder: friction,
            grain_wall: friction,
            rolling_model: RollingModel::OwnSpin,
        };
        let numerics = NumericsParams {
            dt: 1e-5,
            skin: 1e-4,
            gravity: [0.0, 0.0, -9.81],
            max_overlap_fraction: 0.8,
            max_speed: 50.0,
            spatial_sort_min_grains: usize::MAX,
        };
        Simulation::new(contact, numerics)
    }

    /// The uniformity kept up as grains are added equals a rescan of all of them, in every case
    /// the fast path's choice depends on: equal spheres, a different radius, a fixed grain,
    /// clumps after spheres and spheres after clumps.
    #[test]
    fn uniformity_kept_while_adding_equals_a_rescan() {
        let check = |sim: &mut Simulation, expect_uniform: bool| {
            let kept = sim.uniform_grains;
            sim.refresh_uniformity();
            assert_eq!(
                kept,
                sim.uniform_grains,
                "after {} grains",
                sim.particles.len()
            );
            assert_eq!(kept.is_some(), expect_uniform);
        };
        let mut sim = empty();
        for k in 0..5 {
            sim.add_sphere([0.01 * k as f64, 0.0, 0.0], [0.0; 3], 1e-3);
            check(&mut sim, true);
        }
        sim.add_sphere([0.1, 0.0, 0.0], [0.0; 3], 1.1e-3);
        check(&mut sim, false);
        sim.add_sphere([0.2, 0.0, 0.0], [0.0; 3], 1e-3);
        check(&mut sim, false);

        let mut fixed_first = empty();
        fixed_first.add_sphere([0.0; 3], [0.0; 3], 1e-3);
        fixed_first.fix_particle(0);
        check(&mut fixed_first, false);
        fixed_first.add_sphere([0.01, 0.0, 0.0], [0.0; 3], 1e-3);
        check(&mut fixed_first, false);

        let mut mixed = empty();
        mixed.add_sphere([0.0; 3], [0.0; 3], 1e-3);
        let identity = Quaternion {
            w: 1.0,
            x: 0.0,
            y: 0.0,
            z: 0.0,
        };
        mixed.add_clump([0.01, 0.0, 0.0], identity, GrainShape::Dimer, 1e-3);
        check(&mut mixed, false);

        let mut clumps = empty();
        for k in 0..3 {
            clumps.add_clump(
                [0.01 * k as f64, 0.0, 0.0],
                identity,
                GrainShape::Trimer,
                1e-3,
            );
            check(&mut clumps, true);
        }
        clumps.add_sphere([0.1, 0.0, 0.0], [0.0; 3], 1e-3);
        check(&mut clumps, false);
    }
}
