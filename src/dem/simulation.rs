//! The time-stepping core: velocity Verlet for translation and rotation, the pair pass, the
//! per-grain gather (pairs, walls, intruder, rolling resistance) and the typed aborts.
//!
//! One step:
//! 1. half kick + drift (parallel per grain); largest displacement since the last build;
//! 2. the intruder moves to start + v·(steps since start)·dt (time is step × dt, never summed);
//! 3. neighbour rebuild when the largest displacement exceeds half the skin;
//! 4. pair pass (parallel per pair, one writer per pair): force and history of each contact;
//! 5. gather (parallel per grain): its pairs in CSR order, then its transposed pairs, then walls,
//!    the intruder and the rolling torque, then the second half kick;
//! 6. fixed-chunk reductions for the intruder load and the diagnostics.
//!
//! Every sum over grains is in a fixed order, so states are bitwise identical for any number
//! of threads.

use super::boundaries::{Intruder, IntruderLoad, Wall, WallMaterial};
use super::clumps::{body_rolling_torque, Clumps, NO_BODY};
use super::hertz_mindlin::{damping_prefactors, hertz_mindlin, rotate_history, ContactProperties};
use super::neighbours::NeighbourList;
use super::parallel::{DisjointSlice, REDUCTION_CHUNK};
use super::params::{ContactParams, NumericsParams, RollingModel, SurfaceFriction};
use super::particles::Particles;
use super::rigid_body::{angular_velocity, free_rotation_with_spin, Quaternion};
use super::shapes::{mass_properties, GrainShape};
use super::vec3::{self, Vec3};
use rayon::prelude::*;

/// Why a run stopped early. The step loop never panics on bad numbers; it returns one of these.
#[derive(Clone, Debug, PartialEq)]
pub enum KernelAbort {
    NonFinite {
        step: u64,
        particle_id: u32,
    },
    Overlap {
        step: u64,
        particle_id: u32,
        overlap_fraction: f64,
    },
    Speed {
        step: u64,
        particle_id: u32,
        speed: f64,
    },
    EnergyJump {
        step: u64,
        kinetic_before: f64,
        kinetic_after: f64,
    },
}

impl std::fmt::Display for KernelAbort {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            KernelAbort::NonFinite { step, particle_id } => {
                write!(f, "non-finite state at step {step}, grain {particle_id}")
            }
            KernelAbort::Overlap { step, particle_id, overlap_fraction } => write!(
                f,
                "overlap {:.3} of the radius at step {step}, grain {particle_id} (limit set by max_overlap_fraction)",
                overlap_fraction
            ),
            KernelAbort::Speed { step, particle_id, speed } => {
                write!(f, "grain {particle_id} reached {speed:.3e} m/s at step {step}")
            }
            KernelAbort::EnergyJump { step, kinetic_before, kinetic_after } => write!(
                f,
                "kinetic energy jumped from {kinetic_before:.3e} J to {kinetic_after:.3e} J by step {step}"
            ),
        }
    }
}

/// Running maxima and last-step counts, for reports and warnings.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Diagnostics {
    /// Largest overlap / smaller radius seen so far.
    pub max_overlap_fraction: f64,
    /// Largest dt·√(k/m_eff) over contacts seen so far (normal and tangential–rotational).
    pub max_stiffness_number: f64,
    pub contacts_last_step: u64,
    pub sliding_last_step: u64,
    /// Spatial re-sorts of the grains so far.
    pub spatial_sorts: u64,
}

#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct PairOutput {
    /// Force on the pair's first grain.
    pub force: Vec3,
    /// n × F_t (torques follow with each grain's lever).
    pub moment: Vec3,
    pub elastic_normal_force: f64,
}

/// The prescribed motion of the intruder: position = start + velocity·(step − start_step)·dt.
#[derive(Clone, Debug, PartialEq)]
pub struct IntruderMotion {
    pub start: Vec3,
    pub start_step: u64,
}

/// Most walls a simulation may have (a closed box needs 6, the penetration scene 2).
pub const MAX_WALLS: usize = 8;

/// Re-sort grains into cell order on every this-many neighbour rebuilds (when enabled).
const SORT_EVERY_REBUILDS: u64 = 20;

/// The stiffness diagnostic (dt·√(k/m*)) is sampled on every this-many steps: it costs several
/// divisions per contact and only feeds a warning.
const DIAGNOSTIC_INTERVAL: u64 = 8;

pub struct Simulation {
    pub particles: Particles,
    pub contact: ContactParams,
    pub numerics: NumericsParams,
    pub walls: Vec<Wall>,
    /// Tangential history per wall and grain.
    pub wall_history: Vec<Vec<Vec3>>,
    pub intruder: Option<Intruder>,
    pub intruder_motion: Option<IntruderMotion>,
    pub intruder_history: Vec<Vec3>,
    pub neighbours: NeighbourList,
    pair_output: Vec<PairOutput>,
    /// Overlap of each listed pair in the last step (0 when apart). Kept apart from the forces so
    /// passes over non-touching pairs read 8 bytes, not a cache line.
    pair_overlap: Vec<f64>,
    pair_rolling_torque: Vec<Vec3>,
    pub step_count: u64,
    pub intruder_load: IntruderLoad,
    /// Force of each wall on the grains in the last step.
    wall_totals: [Vec3; MAX_WALLS],
    pub diagnostics: Diagnostics,
    last_energy_check: f64,
    /// All grains share radius, mass and inertia (finite): the pair pass uses constants.
    uniform_grains: Option<UniformGrain>,
    pool: Option<rayon::ThreadPool>,
    threads: usize,
    /// When set, each step keeps its boundary contacts (for stress coarse-graining); off in
    /// ordinary steps so they pay nothing for it.
    pub record_boundary_contacts: bool,
    boundary_contacts: Vec<BoundaryContactRecord>,
    /// Rigid clumps, if the scene has any (see `clumps.rs`).
    pub clumps: Option<Clumps>,
}

/// One grain–boundary contact of the last recorded step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoundaryContactRecord {
    pub grain: usize,
    /// Where the force acts: on the boundary surface, `r − δ` from the grain centre.
    pub point: Vec3,
    /// Force of the boundary on the grain \[N\].
    pub force: Vec3,
    /// Index of the wall, or `None` for the intruder.
    pub wall: Option<usize>,
}

#[derive(Clone, Copy, Debug, PartialEq)]
struct UniformGrain {
    radius: f64,
    mass: f64,
    inertia: f64,
}

struct Precomputed {
    dt: f64,
    gravity: Vec3,
    youngs_gg: f64,
    shear_gg: f64,
    youngs_rigid: f64,
    shear_rigid: f64,
    damping_gg: (f64, f64),
    damping_rigid: (f64, f64),
    grain_grain: SurfaceFriction,
    grain_intruder: SurfaceFriction,
    grain_wall: SurfaceFriction,
    rolling_model: RollingModel,
}

/// Per-chunk sums of the gather pass, combined in chunk order.
#[derive(Clone, Copy, Default)]
struct GatherSums {
    walls: [Vec3; MAX_WALLS],
    intruder_force: Vec3,
    intruder_torque: Vec3,
    /// bottom, side, rim, top
    parts: [Vec3; 4],
    part_counts: [u32; 4],
    stats: PassStats,
}

impl Simulation {
    pub fn new(contact: ContactParams, numerics: NumericsParams) -> Simulation {
        Simulation {
            particles: Particles::default(),
            contact,
            numerics,
            walls: Vec::new(),
            wall_history: Vec::new(),
            intruder: None,
            intruder_motion: None,
            intruder_history: Vec::new(),
            neighbours: NeighbourList::default(),
            pair_output: Vec::new(),
            pair_overlap: Vec::new(),
            pair_rolling_torque: Vec::new(),
            step_count: 0,
            intruder_load: IntruderLoad::default(),
            wall_totals: [[0.0; 3]; MAX_WALLS],
            diagnostics: Diagnostics::default(),
            last_energy_check: 0.0,
            uniform_grains: None,
            pool: None,
            threads: 0,
            record_boundary_contacts: false,
            boundary_contacts: Vec::new(),
            clumps: None,
        }
    }

    /// Runs the step loop on its own pool of `threads` threads (0 = rayon's global pool).
    /// Results never depend on it; a change takes effect at the next step.
    pub fn set_threads(&mut self, threads: usize) {
        if threads == self.threads {
            return;
        }
        self.threads = threads;
        self.pool = if threads == 0 {
            None
        } else {
            Some(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .expect("rayon pool"),
            )
        };
    }
    pub fn threads(&self) -> usize {
        self.threads
    }

    pub fn time(&self) -> f64 {
        self.step_count as f64 * self.numerics.dt
    }

    /// Adds a wall (at most [`MAX_WALLS`]).
    pub fn add_wall(&mut self, wall: Wall) {
        assert!(self.walls.len() < MAX_WALLS, "at most {MAX_WALLS} walls");
        self.walls.push(wall);
        self.wall_history.push(vec![[0.0; 3]; self.particles.len()]);
    }

    pub fn set_intruder(&mut self, intruder: Intruder) {
        self.intruder = Some(intruder);
    }

    /// Starts moving the intruder at its current velocity from its current position.
    pub fn start_intruder_motion(&mut self) {
        if let Some(intruder) = &self.intruder {
            self.intruder_motion = Some(IntruderMotion {
                start: intruder.bottom_centre,
                start_step: self.step_count,
            });
        }
    }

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
        self.refresh_uniformity();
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
        self.refresh_uniformity();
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

    /// Whether all grains are identical (decides the pair pass's fast path).
    fn refresh_uniformity(&mut self) {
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

    fn precomputed(&self) -> Precomputed {
        let m = &self.contact.material;
        let beta = m.damping_beta().abs();
        let (youngs_gg, shear_gg) = (
            m.effective_youngs_grain_grain(),
            m.effective_shear_grain_grain(),
        );
        let (youngs_rigid, shear_rigid) = (
            m.effective_youngs_grain_rigid(),
            m.effective_shear_grain_rigid(),
        );
        Precomputed {
            dt: self.numerics.dt,
            gravity: self.numerics.gravity,
            youngs_gg,
            shear_gg,
            youngs_rigid,
            shear_rigid,
            damping_gg: damping_prefactors(youngs_gg, shear_gg, beta),
            damping_rigid: damping_prefactors(youngs_rigid, shear_rigid, beta),
            grain_grain: self.contact.grain_grain,
            grain_intruder: self.contact.grain_intruder,
            grain_wall: self.contact.grain_wall,
            rolling_model: self.contact.rolling_model,
        }
    }

    /// Advances one step. On an abort the state is left as it was when the problem was found.
    pub fn step(&mut self) -> Result<(), KernelAbort> {
        let pool = self.pool.take();
        let result = match &pool {
            Some(p) => p.install(|| self.step_inner()),
            None => self.step_inner(),
        };
        self.pool = pool;
        result
    }

    /// Forces the next step to rebuild the neighbour list (after adding or removing grains).
    pub fn invalidate_neighbours(&mut self) {
        for r in self.particles.reference_position.iter_mut() {
            *r = [f64::NAN; 3];
        }
    }

    fn step_inner(&mut self) -> Result<(), KernelAbort> {
        let k = self.precomputed();
        let dt = k.dt;
        let step = self.step_count;
        let n = self.particles.len();

        // 1. Half kick + drift.
        let (mut max_displacement2, worst_speed2, worst_speed_index, non_finite) =
            self.kick_and_drift(&k);
        // Clump members were moved as free spheres above; place them rigidly instead.
        if self.clumps.is_some() {
            max_displacement2 = max_displacement2.max(self.drift_bodies(&k));
        }
        if non_finite != usize::MAX {
            return Err(KernelAbort::NonFinite {
                step,
                particle_id: self.particles.id[non_finite],
            });
        }
        if worst_speed2 > self.numerics.max_speed * self.numerics.max_speed {
            return Err(KernelAbort::Speed {
                step,
                particle_id: self.particles.id[worst_speed_index],
                speed: worst_speed2.sqrt(),
            });
        }

        // 2. The intruder follows its prescribed path.
        if let (Some(intruder), Some(motion)) = (&mut self.intruder, &self.intruder_motion) {
            let elapsed = (step + 1 - motion.start_step) as f64 * dt;
            intruder.bottom_centre = vec3::axpy(motion.start, elapsed, intruder.velocity);
        }

        // 3. Neighbour list.
        let half_skin = 0.5 * self.numerics.skin;
        if max_displacement2 > half_skin * half_skin || self.neighbours.row_start.len() != n + 1 {
            // Order decays slowly as grains move; re-sorting at every rebuild costs more than it
            // saves (measured: −8 % on the settled 38 000-grain bench bed).
            if n >= self.numerics.spatial_sort_min_grains
                && self.clumps.is_none()
                && self.neighbours.builds % SORT_EVERY_REBUILDS == 0
            {
                self.sort_spatially();
            }
            self.neighbours.rebuild(
                &self.particles.position,
                &self.particles.radius,
                self.numerics.skin,
                self.clumps.as_ref().map(|c| &c.body_of[..]),
            );
            self.particles
                .reference_position
                .clone_from(&self.particles.position);
        }

        // 4. Pair pass.
        let n_pairs = self.neighbours.len();
        self.pair_output.resize(n_pairs, PairOutput::default());
        self.pair_overlap.resize(n_pairs, 0.0);
        // Growth by doubling would leave up to 2× slack in the largest per-pair buffers.
        if self.pair_output.capacity() > n_pairs + n_pairs / 8 + 64 {
            self.pair_output.shrink_to(n_pairs + n_pairs / 16);
            self.pair_overlap.shrink_to(n_pairs + n_pairs / 16);
        }
        let cdt = k.rolling_model == RollingModel::RelativeCdt;
        if cdt {
            self.pair_rolling_torque.resize(n_pairs, [0.0; 3]);
        }
        let diagnose = step % DIAGNOSTIC_INTERVAL == 0;
        let pair_stats = match (self.uniform_grains, diagnose, cdt) {
            (Some(u), false, false) => self.pair_pass::<true, false, false>(&k, Some(u)),
            (Some(u), true, false) => self.pair_pass::<true, true, false>(&k, Some(u)),
            (None, false, false) => self.pair_pass::<false, false, false>(&k, None),
            (None, true, false) => self.pair_pass::<false, true, false>(&k, None),
            (u, d, true) => {
                if d {
                    self.pair_pass::<false, true, true>(&k, u)
                } else {
                    self.pair_pass::<false, false, true>(&k, u)
                }
            }
        };

        // 5. Gather, boundaries, rolling, second half kick.
        let sums = match (diagnose, self.clumps.is_some()) {
            (true, false) => self.gather::<true, false>(&k),
            (false, false) => self.gather::<false, false>(&k),
            (true, true) => self.gather::<true, true>(&k),
            (false, true) => self.gather::<false, true>(&k),
        };
        if self.clumps.is_some() {
            self.kick_bodies(&k);
        }

        // 6. Totals.
        self.wall_totals = sums.walls;
        if self.intruder.is_some() {
            self.intruder_load = IntruderLoad {
                total_force: sums.intruder_force,
                total_torque: sums.intruder_torque,
                bottom_force: sums.parts[0],
                side_force: sums.parts[1],
                rim_force: sums.parts[2],
                top_force: sums.parts[3],
                contacts: sums.part_counts.iter().sum(),
                contacts_per_part: sums.part_counts,
            };
        }
        let stats = PassStats::combine([pair_stats, sums.stats]);
        self.diagnostics.contacts_last_step = stats.contacts;
        self.diagnostics.sliding_last_step = stats.sliding;
        self.diagnostics.max_stiffness_number = self
            .diagnostics
            .max_stiffness_number
            .max(stats.max_stiffness2.sqrt());
        self.diagnostics.max_overlap_fraction = self
            .diagnostics
            .max_overlap_fraction
            .max(stats.max_overlap_fraction);
        self.step_count += 1;
        if stats.max_overlap_fraction > self.numerics.max_overlap_fraction {
            return Err(KernelAbort::Overlap {
                step: self.step_count,
                particle_id: self.particles.id[stats.max_overlap_particle],
                overlap_fraction: stats.max_overlap_fraction,
            });
        }
        if self.step_count % 256 == 0 {
            let kinetic = self.kinetic_energy();
            let floor = self.weight_energy_scale();
            if kinetic > 100.0 * self.last_energy_check.max(floor) {
                return Err(KernelAbort::EnergyJump {
                    step: self.step_count,
                    kinetic_before: self.last_energy_check,
                    kinetic_after: kinetic,
                });
            }
            self.last_energy_check = kinetic;
        }
        Ok(())
    }

    /// Reorders the grains into linked-cell order (only the order changes, never a value).
    fn sort_spatially(&mut self) {
        let new_index = super::neighbours::spatial_order(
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

    /// First half kick and drift; returns (max displacement², max speed², its index, first
    /// non-finite index or usize::MAX).
    fn kick_and_drift(&mut self, k: &Precomputed) -> (f64, f64, usize, usize) {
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
        let chunks = n.div_ceil(REDUCTION_CHUNK);
        let partial: Vec<(f64, f64, usize, usize)> = (0..chunks)
            .into_par_iter()
            .map(|c| {
                let mut max_d2 = 0.0f64;
                let mut max_v2 = 0.0f64;
                let mut max_v_index = usize::MAX;
                let mut bad = usize::MAX;
                for i in c * REDUCTION_CHUNK..((c + 1) * REDUCTION_CHUNK).min(n) {
                    // SAFETY: index i belongs to this chunk only.
                    let (x, v, w) = unsafe { (positions.get(i), velocities.get(i), spins.get(i)) };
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
            })
            .collect();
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

    /// Contact force and history of every listed pair, one writer per pair.
    fn pair_pass<const UNIFORM: bool, const DIAGNOSE: bool, const CDT: bool>(
        &mut self,
        k: &Precomputed,
        uniform: Option<UniformGrain>,
    ) -> PassStats {
        let dt = k.dt;
        let n_pairs = self.neighbours.len();
        let p = &self.particles;
        let nl = &mut self.neighbours;
        let (first, second) = (&nl.pair_first, &nl.pair_second);
        let histories = DisjointSlice::new(&mut nl.history);
        let outputs = DisjointSlice::new(&mut self.pair_output);
        let overlaps = DisjointSlice::new(&mut self.pair_overlap);
        let rolling = DisjointSlice::new(&mut self.pair_rolling_torque);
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
        let chunks = n_pairs.div_ceil(REDUCTION_CHUNK);
        let partial: Vec<PassStats> = (0..chunks)
            .into_par_iter()
            .map(|c| {
                let mut stats = PassStats::default();
                for q in c * REDUCTION_CHUNK..((c + 1) * REDUCTION_CHUNK).min(n_pairs) {
                    // SAFETY: each pair index is handled by exactly one chunk.
                    let (history, pair_overlap) = unsafe { (histories.get(q), overlaps.get(q)) };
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
                        if history[0] != 0.0 || history[1] != 0.0 || history[2] != 0.0 {
                            *history = vec3::ZERO;
                        }
                        continue;
                    }
                    let out = unsafe { outputs.get(q) };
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
                    let twist = 0.5 * vec3::dot(vec3::add(wi, wj), normal) * dt;
                    rotate_history(history, normal, twist);
                    let props = if UNIFORM {
                        uniform_props
                    } else {
                        ContactProperties {
                            effective_radius: ri * rj / reach,
                            effective_mass: 1.0 / (1.0 / p.mass[i] + 1.0 / p.mass[j]),
                            ..uniform_props
                        }
                    };
                    let cf = hertz_mindlin(&props, normal, overlap, relative, history, dt);
                    out.force = vec3::axpy(cf.tangential_force, cf.normal_force, normal);
                    out.moment = vec3::cross(normal, cf.tangential_force);
                    out.elastic_normal_force = cf.elastic_normal_force;
                    *pair_overlap = overlap;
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
                        unsafe { *rolling.get(q) = torque_rolling };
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
            })
            .collect();
        PassStats::combine(partial)
    }

    /// Per grain: its pair forces in CSR then transposed order, walls, intruder, rolling torque,
    /// second half kick. Returns chunk-ordered boundary sums and diagnostics.
    fn gather<const DIAGNOSE: bool, const CLUMPS: bool>(&mut self, k: &Precomputed) -> GatherSums {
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
        let outputs = &self.pair_output;
        let overlaps = &self.pair_overlap;
        let rolling_pairs = &self.pair_rolling_torque;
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
        let chunks = n.div_ceil(REDUCTION_CHUNK);
        let record = self.record_boundary_contacts;
        let partial: Vec<(GatherSums, Vec<BoundaryContactRecord>)> = (0..chunks)
            .into_par_iter()
            .map(|c| {
                let mut sums = GatherSums::default();
                let mut records = Vec::new();
                for i in c * REDUCTION_CHUNK..((c + 1) * REDUCTION_CHUNK).min(n) {
                    // SAFETY: grain i is handled by exactly one chunk.
                    let (v, w) = unsafe { (velocities.get(i), spins.get(i)) };
                    let r = radius[i];
                    let member = CLUMPS && body_of[i] != NO_BODY;
                    // Rolling lever of a clump member: R₀ = |x_c − x_com| (paper eq 4).
                    let member_lever =
                        |to_contact: Vec3| -> f64 { vec3::norm(vec3::add(arms[i], to_contact)) };
                    let mut force = vec3::ZERO;
                    let mut torque = vec3::ZERO;
                    let mut rolling_capacity = 0.0;
                    let mut cdt_torque = vec3::ZERO;
                    for q in nl.row_start[i] as usize..nl.row_start[i + 1] as usize {
                        let overlap = overlaps[q];
                        if overlap > 0.0 {
                            let out = &outputs[q];
                            let lever = r - 0.5 * overlap;
                            vec3::add_assign(&mut force, out.force);
                            torque = vec3::axpy(torque, -lever, out.moment);
                            let rolling_lever = if member {
                                let j = nl.pair_second[q] as usize;
                                let towards = vec3::sub(position[j], position[i]);
                                member_lever(vec3::scale(towards, lever / vec3::norm(towards)))
                            } else {
                                lever
                            };
                            rolling_capacity +=
                                k.grain_grain.rolling * out.elastic_normal_force * rolling_lever;
                            if use_cdt {
                                vec3::add_assign(&mut cdt_torque, rolling_pairs[q]);
                            }
                        }
                    }
                    for t in nl.transposed_start[i] as usize..nl.transposed_start[i + 1] as usize {
                        let q = nl.transposed_pairs[t] as usize;
                        let overlap = overlaps[q];
                        if overlap > 0.0 {
                            let out = &outputs[q];
                            let lever = r - 0.5 * overlap;
                            vec3::sub_assign(&mut force, out.force);
                            torque = vec3::axpy(torque, -lever, out.moment);
                            let rolling_lever = if member {
                                let j = nl.pair_first[q] as usize;
                                let towards = vec3::sub(position[j], position[i]);
                                member_lever(vec3::scale(towards, lever / vec3::norm(towards)))
                            } else {
                                lever
                            };
                            rolling_capacity +=
                                k.grain_grain.rolling * out.elastic_normal_force * rolling_lever;
                            if use_cdt {
                                vec3::sub_assign(&mut cdt_torque, rolling_pairs[q]);
                            }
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
                                        stats: &mut PassStats|
                     -> Vec3 {
                        let lever = r - overlap;
                        let contact_velocity = vec3::sub(
                            vec3::sub(*v, vec3::scale(vec3::cross(*w, normal), lever)),
                            surface_velocity,
                        );
                        rotate_history(history, normal, 0.5 * vec3::dot(*w, normal) * dt);
                        let props = ContactProperties {
                            effective_radius: r,
                            effective_mass: mass[i],
                            effective_youngs: k.youngs_rigid,
                            effective_shear: k.shear_rigid,
                            damping_normal: k.damping_rigid.0,
                            damping_tangential: k.damping_rigid.1,
                            friction: surface.sliding,
                        };
                        let cf =
                            hertz_mindlin(&props, normal, overlap, contact_velocity, history, dt);
                        let f = vec3::axpy(cf.tangential_force, cf.normal_force, normal);
                        torque =
                            vec3::axpy(torque, -lever, vec3::cross(normal, cf.tangential_force));
                        let rolling_lever = if member {
                            member_lever(vec3::scale(normal, -lever))
                        } else {
                            lever
                        };
                        rolling_capacity +=
                            surface.rolling * cf.elastic_normal_force * rolling_lever;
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
                        let history = unsafe { wall_histories[wi].get(i) };
                        match wall.contact(x, r).filter(|_| movable) {
                            Some(contact) => {
                                let surface = match wall.material {
                                    WallMaterial::Container => k.grain_wall,
                                    WallMaterial::IntruderLike => k.grain_intruder,
                                };
                                let f = boundary(
                                    contact.normal,
                                    contact.overlap,
                                    vec3::ZERO,
                                    surface,
                                    history,
                                    &mut sums.stats,
                                );
                                vec3::add_assign(&mut sums.walls[wi], f);
                                if record {
                                    records.push(BoundaryContactRecord {
                                        grain: i,
                                        point: vec3::axpy(
                                            x,
                                            -(r - contact.overlap),
                                            contact.normal,
                                        ),
                                        force: f,
                                        wall: Some(wi),
                                    });
                                }
                            }
                            None => *history = vec3::ZERO,
                        }
                    }
                    if let Some(body) = intruder {
                        let history = unsafe { intruder_histories.get(i) };
                        match body.contact(x, r).filter(|_| movable) {
                            Some((contact, part)) => {
                                let f = boundary(
                                    contact.normal,
                                    contact.overlap,
                                    body.velocity,
                                    k.grain_intruder,
                                    history,
                                    &mut sums.stats,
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
                    match k.rolling_model {
                        _ if !movable => {}
                        // A member hands its capacity to its body (see `kick_bodies`).
                        RollingModel::OwnSpin if member => unsafe {
                            *capacities.get(i) = rolling_capacity;
                        },
                        RollingModel::OwnSpin => {
                            if rolling_capacity > 0.0 {
                                // Torque that would bring the spin to rest by the next force evaluation.
                                let needed =
                                    vec3::scale(vec3::axpy(torque, inertia_over_dt, *w), -1.0);
                                let needed_len = vec3::norm(needed);
                                let spin = vec3::norm(*w);
                                let rolling_torque = if needed_len <= rolling_capacity {
                                    needed
                                } else if spin > 0.0 {
                                    let spin_dir = vec3::scale(*w, 1.0 / spin);
                                    let limit = (inertia_over_dt * spin
                                        + vec3::dot(torque, spin_dir))
                                    .max(0.0);
                                    vec3::scale(spin_dir, -rolling_capacity.min(limit))
                                } else {
                                    vec3::scale(needed, rolling_capacity / needed_len)
                                };
                                vec3::add_assign(&mut torque, rolling_torque);
                            }
                        }
                        RollingModel::RelativeCdt => vec3::add_assign(&mut torque, cdt_torque),
                    }
                    unsafe {
                        *forces.get(i) = force;
                        *torques.get(i) = torque;
                    }
                    if member {
                        continue;
                    }
                    let half_dt_over_m = 0.5 * dt / mass[i];
                    let half_dt_over_i = 0.5 * dt / inertia[i];
                    let half_dt_gravity = if movable { 0.5 * dt } else { 0.0 };
                    for a in 0..3 {
                        v[a] += half_dt_over_m * force[a] + half_dt_gravity * k.gravity[a];
                        w[a] += half_dt_over_i * torque[a];
                    }
                }
                (sums, records)
            })
            .collect();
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

    /// First half kick, drift and free rotation of every clump, then rigid placement of its
    /// members. Returns the largest member displacement² since the last neighbour build.
    fn drift_bodies(&mut self, k: &Precomputed) -> f64 {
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
        let chunks = bodies.div_ceil(REDUCTION_CHUNK);
        let partial: Vec<f64> = (0..chunks)
            .into_par_iter()
            .map(|chunk| {
                let mut max_d2 = 0.0f64;
                for b in chunk * REDUCTION_CHUNK..((chunk + 1) * REDUCTION_CHUNK).min(bodies) {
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
            })
            .collect();
        partial.into_iter().fold(0.0, f64::max)
    }

    /// Sums the members' forces and torques onto each clump (about its centre of mass), adds
    /// the rolling resistance, and applies the second half kick; members follow rigidly.
    fn kick_bodies(&mut self, k: &Precomputed) {
        let dt = k.dt;
        let gravity = k.gravity;
        let Some(c) = self.clumps.as_mut() else {
            return;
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
        (0..bodies.div_ceil(REDUCTION_CHUNK))
            .into_par_iter()
            .for_each(|chunk| {
                for b in chunk * REDUCTION_CHUNK..((chunk + 1) * REDUCTION_CHUNK).min(bodies) {
                    // SAFETY: body b and its members belong to this chunk only.
                    let (v, l, f, t) =
                        unsafe { (body_v.get(b), body_l.get(b), body_f.get(b), body_t.get(b)) };
                    let start = first[b] as usize;
                    let members = start..start + count[b] as usize;
                    let mut total_force = vec3::ZERO;
                    let mut total_torque = vec3::ZERO;
                    let mut rolling = 0.0;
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
                    }
                    *f = total_force;
                    *t = total_torque;
                    for a in 0..3 {
                        v[a] += 0.5 * dt * (total_force[a] / mass[b] + gravity[a]);
                        l[a] += 0.5 * dt * total_torque[a];
                    }
                    let omega = angular_velocity(orientation[b], *l, inertia[b]);
                    for m in members {
                        unsafe {
                            *velocities.get(m) = vec3::add(*v, vec3::cross(omega, arm[m]));
                            *spins.get(m) = omega;
                        }
                    }
                }
            });
    }

    /// Energy scale of lifting every grain by 100 of its radii: the kinetic-energy jump
    /// detector ignores anything below it.
    fn weight_energy_scale(&self) -> f64 {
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
        total
    }
}

#[derive(Clone, Copy, Debug)]
struct PassStats {
    max_overlap_fraction: f64,
    max_overlap_particle: usize,
    max_stiffness2: f64,
    contacts: u64,
    sliding: u64,
}

impl Default for PassStats {
    fn default() -> Self {
        PassStats {
            max_overlap_fraction: 0.0,
            max_overlap_particle: 0,
            max_stiffness2: 0.0,
            contacts: 0,
            sliding: 0,
        }
    }
}

impl PassStats {
    #[inline(always)]
    fn count(&mut self, particle: usize, overlap_fraction: f64, sliding: bool) {
        if overlap_fraction > self.max_overlap_fraction {
            self.max_overlap_fraction = overlap_fraction;
            self.max_overlap_particle = particle;
        }
        self.contacts += 1;
        self.sliding += sliding as u64;
    }
    #[inline(always)]
    fn stiffness(&mut self, normal2: f64, tangential2: f64) {
        self.max_stiffness2 = self.max_stiffness2.max(normal2).max(tangential2);
    }
    fn combine(parts: impl IntoIterator<Item = PassStats>) -> PassStats {
        let mut total = PassStats::default();
        for p in parts {
            if p.max_overlap_fraction > total.max_overlap_fraction {
                total.max_overlap_fraction = p.max_overlap_fraction;
                total.max_overlap_particle = p.max_overlap_particle;
            }
            total.max_stiffness2 = total.max_stiffness2.max(p.max_stiffness2);
            total.contacts += p.contacts;
            total.sliding += p.sliding;
        }
        total
    }
}
