//! What callers read off a simulation: energies, grain count, volumes, wall and boundary
//! forces, pair contacts, memory, and the state a checkpoint carries besides the grains.

use super::super::clumps::NO_BODY;
use super::super::vec3::{self, Vec3};
use super::*;

impl Simulation {
    /// Grains as a physicist counts them: free spheres plus clumps.
    pub fn grain_count(&self) -> usize {
        match &self.clumps {
            None => self.particles.len(),
            Some(c) => {
                let members: usize = c.member_count.iter().map(|&m| m as usize).sum();
                self.particles.len() - members + c.bodies()
            }
        }
    }

    /// Kinetic energy of the grains (clumps as rigid bodies).
    pub fn kinetic_energy(&self) -> f64 {
        match &self.clumps {
            None => self.particles.kinetic_energy(),
            Some(c) => {
                let p = &self.particles;
                let free: f64 = (0..p.len())
                    .filter(|&i| c.body_of.get(i).copied().unwrap_or(NO_BODY) == NO_BODY)
                    .filter(|&i| p.mass[i].is_finite())
                    .map(|i| {
                        0.5 * p.mass[i] * vec3::norm2(p.velocity[i])
                            + 0.5 * p.inertia[i] * vec3::norm2(p.angular_velocity[i])
                    })
                    .sum();
                free + c.kinetic_energy()
            }
        }
    }

    /// Kinetic energy of the grains' centres of mass only (clumps as rigid bodies), without
    /// their spins.
    pub fn translational_kinetic_energy(&self) -> f64 {
        let p = &self.particles;
        let body_of = self.clumps.as_ref().map(|c| &c.body_of[..]);
        let free: f64 = (0..p.len())
            .filter(|&i| p.mass[i].is_finite())
            .filter(|&i| body_of.and_then(|b| b.get(i)).is_none_or(|&b| b == NO_BODY))
            .map(|i| 0.5 * p.mass[i] * vec3::norm2(p.velocity[i]))
            .sum();
        let bodies: f64 = self.clumps.as_ref().map_or(0.0, |c| {
            (0..c.bodies())
                .map(|b| 0.5 * c.mass[b] * vec3::norm2(c.velocity[b]))
                .sum()
        });
        free + bodies
    }

    /// Per particle: the share of its grain's volume it stands for (1 for a sphere; for a clump
    /// member V_clump / (members · V_sphere), so overlaps are not counted twice).
    pub fn volume_scale(&self) -> Option<Vec<f64>> {
        let c = self.clumps.as_ref()?;
        let p = &self.particles;
        let mut scale = vec![1.0; p.len()];
        for b in 0..c.bodies() {
            let first = c.first_member[b] as usize;
            let n = c.member_count[b] as usize;
            let spheres: f64 = (first..first + n)
                .map(|m| 4.0 / 3.0 * std::f64::consts::PI * p.radius[m].powi(3))
                .sum();
            let volume = c.mass[b] / self.contact.material.density;
            for s in scale.iter_mut().skip(first).take(n) {
                *s = volume / spheres;
            }
        }
        Some(scale)
    }

    /// Energy scale of lifting every grain by 100 of its radii: the kinetic-energy jump
    /// detector ignores anything below it.
    pub(super) fn weight_energy_scale(&self) -> f64 {
        let g = vec3::norm(self.numerics.gravity).max(1.0);
        let mut scale = 0.0;
        for i in 0..self.particles.len() {
            if self.particles.mass[i].is_finite() {
                scale += self.particles.mass[i] * g * 100.0 * self.particles.radius[i];
            }
        }
        scale.max(1e-300)
    }

    /// Hertz elastic energy (8/15) E* √R* δ^{5/2} over pairs and boundaries, at the current
    /// positions (tangential springs excluded; they vanish for μ = 0).
    pub fn elastic_energy(&self) -> f64 {
        let k = self.precomputed();
        let p = &self.particles;
        let mut total = 0.0;
        let nl = &self.neighbours;
        for q in 0..nl.len() {
            let (i, j) = (nl.pair_first[q] as usize, nl.pair_second[q] as usize);
            let reach = p.radius[i] + p.radius[j];
            let dist = vec3::norm(vec3::sub(p.position[i], p.position[j]));
            if dist < reach {
                let delta = reach - dist;
                let rstar = p.radius[i] * p.radius[j] / reach;
                total += 8.0 / 15.0 * k.youngs_gg * rstar.sqrt() * delta * delta * delta.sqrt();
            }
        }
        for i in 0..p.len() {
            let rigid = |delta: f64| {
                8.0 / 15.0 * k.youngs_rigid * p.radius[i].sqrt() * delta * delta * delta.sqrt()
            };
            for wall in &self.walls {
                if let Some(c) = wall.contact(p.position[i], p.radius[i]) {
                    total += rigid(c.overlap);
                }
            }
            if let Some(body) = &self.intruder {
                if let Some((c, _)) = body.contact(p.position[i], p.radius[i]) {
                    total += rigid(c.overlap);
                }
            }
        }
        total
    }

    /// Force each wall exerted on the grains in the last step, wall by wall.
    pub fn wall_force_totals(&self) -> Vec<Vec3> {
        self.wall_totals[..self.walls.len()].to_vec()
    }

    /// Boundary contacts of the last step, if it ran with `record_boundary_contacts` (grain order).
    pub fn boundary_contacts(&self) -> &[BoundaryContactRecord] {
        &self.boundary_contacts
    }

    /// Pair contact forces of the last step: (first, second, force on first, overlap).
    pub fn pair_contacts(&self) -> impl Iterator<Item = (usize, usize, Vec3, f64)> + '_ {
        (0..self.neighbours.len().min(self.pair_overlap.len())).filter_map(move |q| {
            let overlap = self.pair_overlap[q];
            (overlap > 0.0).then(|| {
                (
                    self.neighbours.pair_first[q] as usize,
                    self.neighbours.pair_second[q] as usize,
                    self.pair_output[q].force,
                    overlap,
                )
            })
        })
    }

    pub(crate) fn energy_check_state(&self) -> f64 {
        self.last_energy_check
    }

    pub(crate) fn set_energy_check_state(&mut self, value: f64) {
        self.last_energy_check = value;
    }

    pub(crate) fn wall_totals_raw(&self) -> [Vec3; MAX_WALLS] {
        self.wall_totals
    }

    pub(crate) fn set_wall_totals_raw(&mut self, totals: [Vec3; MAX_WALLS]) {
        self.wall_totals = totals;
    }

    pub(crate) fn after_load(&mut self) {
        self.refresh_uniformity();
    }

    /// Bytes held by the state arrays, neighbour list and per-pair buffers (capacities).
    pub fn memory_bytes(&self) -> usize {
        use std::mem::size_of;
        let p = &self.particles;
        let v3 = size_of::<Vec3>();
        let mut total = p.id.capacity() * 4
            + (p.position.capacity()
                + p.velocity.capacity()
                + p.angular_velocity.capacity()
                + p.force.capacity()
                + p.torque.capacity()
                + p.reference_position.capacity())
                * v3
            + (p.radius.capacity() + p.mass.capacity() + p.inertia.capacity()) * 8;
        for w in 0..self.walls.len() {
            total += self.wall_history[w].capacity() * v3;
        }
        total += self.intruder_history.capacity() * v3;
        let nl = &self.neighbours;
        total += (nl.pair_first.capacity()
            + nl.pair_second.capacity()
            + nl.row_start.capacity()
            + nl.transposed_start.capacity()
            + nl.transposed_pairs.capacity())
            * 4
            + nl.history.capacity() * v3;
        total += self.pair_output.capacity() * size_of::<PairOutput>()
            + self.pair_overlap.capacity() * 8
            + self.pair_rolling_torque.capacity() * v3;
        total += self.clumps.as_ref().map_or(0, |c| c.memory_bytes());
        total += self.pair_sliding.capacity()
            + self.pair_dissipation.capacity() * size_of::<super::energy::PairDissipation>()
            + self.member_dissipation.capacity() * size_of::<super::energy::DissipationWeights>();
        total
    }
}

/// Access for code outside the kernel. The state is read through these; what may be changed
/// from outside (initial velocities, the intruder's motion, numerics and contact settings
/// between runs) has its own method, so every mutation of a running simulation is visible here.
impl Simulation {
    pub fn particles(&self) -> &Particles {
        &self.particles
    }
    pub fn contact(&self) -> &ContactParams {
        &self.contact
    }
    pub fn contact_mut(&mut self) -> &mut ContactParams {
        &mut self.contact
    }
    pub fn numerics(&self) -> &NumericsParams {
        &self.numerics
    }
    pub fn numerics_mut(&mut self) -> &mut NumericsParams {
        &mut self.numerics
    }
    pub fn walls(&self) -> &[Wall] {
        &self.walls
    }
    pub fn intruder(&self) -> Option<&Intruder> {
        self.intruder.as_ref()
    }
    pub fn intruder_mut(&mut self) -> Option<&mut Intruder> {
        self.intruder.as_mut()
    }
    pub fn intruder_motion(&self) -> Option<&IntruderMotion> {
        self.intruder_motion.as_ref()
    }
    pub fn set_intruder_motion(&mut self, motion: Option<IntruderMotion>) {
        self.intruder_motion = motion;
    }
    pub fn neighbours(&self) -> &NeighbourList {
        &self.neighbours
    }
    /// Steps taken since the simulation was built (time = steps × dt).
    pub fn step_count(&self) -> u64 {
        self.step_count
    }
    pub fn intruder_load(&self) -> &IntruderLoad {
        &self.intruder_load
    }
    pub fn diagnostics(&self) -> &Diagnostics {
        &self.diagnostics
    }
    pub fn clumps(&self) -> Option<&Clumps> {
        self.clumps.as_ref()
    }
    /// Keep each step's boundary contacts (for stress coarse-graining).
    pub fn set_record_boundary_contacts(&mut self, record: bool) {
        self.record_boundary_contacts = record;
    }
    /// Sets grain `i`'s velocity (an initial condition; a clump member's is its body's).
    pub fn set_velocity(&mut self, i: usize, velocity: Vec3) {
        self.particles.velocity[i] = velocity;
    }
    pub fn set_angular_velocity(&mut self, i: usize, angular_velocity: Vec3) {
        self.particles.angular_velocity[i] = angular_velocity;
    }
    /// Moves the neighbour-list build counter (tests align it with the re-sort period, which
    /// counts builds).
    pub fn set_neighbour_builds(&mut self, builds: u64) {
        self.neighbours.builds = builds;
    }
}
