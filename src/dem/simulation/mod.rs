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

use super::boundaries::{Intruder, IntruderLoad, Wall, WallShape};
use super::clumps::Clumps;
use super::hertz_mindlin::damping_prefactors;
use super::neighbours::NeighbourList;
use super::params::{ContactParams, NumericsParams, RollingModel, SurfaceFriction};
use super::particles::Particles;
use super::vec3::{self, Vec3};
pub use cost::{thread_cpu_seconds, SectionSeconds};
pub use energy::{EnergyAccount, EnergyBalance, EnergySnapshot, EnergyTerms};
pub use overlaps::{OverlapHistogram, OverlapSummary, StiffnessHistograms, CONTACT_CLASSES};
use pass_stats::PassStats;
use std::time::Instant;

mod cost;
mod energy;
mod gather;
#[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
mod gather_simd;
mod grain_set;
mod integrator;
mod observables;
mod overlaps;
mod pair_contacts;
#[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
mod pair_simd;
mod pass_stats;
mod rolling;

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
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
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

/// One cache line per pair: the gather reads a grain's transposed pairs at scattered places,
/// and each such visit then costs one line, not the two or three a 56-byte record and a
/// separate overlap array straddled.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[repr(C, align(64))]
pub(crate) struct PairOutput {
    /// Force on the pair's first grain.
    pub force: Vec3,
    /// n × F_t (torques follow with each grain's lever).
    pub moment: Vec3,
    pub elastic_normal_force: f64,
    /// The pair's overlap, 0 when apart (as `pair_overlap`; the gather reads it here).
    pub overlap: f64,
}

/// The prescribed motion of the intruder: position = start + velocity·(step − start_step)·dt.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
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
    pub(in crate::dem) particles: Particles,
    pub(in crate::dem) contact: ContactParams,
    pub(in crate::dem) numerics: NumericsParams,
    pub(in crate::dem) walls: Vec<Wall>,
    /// Tangential history per wall and grain.
    pub(in crate::dem) wall_history: Vec<Vec<Vec3>>,
    pub(in crate::dem) intruder: Option<Intruder>,
    pub(in crate::dem) intruder_motion: Option<IntruderMotion>,
    pub(in crate::dem) intruder_history: Vec<Vec3>,
    pub(in crate::dem) neighbours: NeighbourList,
    pair_output: Vec<PairOutput>,
    /// Overlap of each listed pair in the last step (0 when apart). Kept apart from the forces so
    /// passes over non-touching pairs read 8 bytes, not a cache line.
    pair_overlap: Vec<f64>,
    pair_rolling_torque: Vec<Vec3>,
    /// (builds, grains, pairs, array addresses) of the neighbour list last checked by
    /// `NeighbourList::check_indices`.
    checked_list: Option<(u64, usize, usize, usize, usize)>,
    pub(in crate::dem) step_count: u64,
    pub(in crate::dem) intruder_load: IntruderLoad,
    /// Force of each wall on the grains in the last step.
    wall_totals: [Vec3; MAX_WALLS],
    pub(in crate::dem) diagnostics: Diagnostics,
    last_energy_check: f64,
    /// All grains share radius, mass and inertia (finite): the pair pass uses constants.
    uniform_grains: Option<UniformGrain>,
    pool: Option<rayon::ThreadPool>,
    threads: usize,
    /// When set, each step keeps its boundary contacts (for stress coarse-graining); off in
    /// ordinary steps so they pay nothing for it.
    pub(in crate::dem) record_boundary_contacts: bool,
    boundary_contacts: Vec<BoundaryContactRecord>,
    /// Rigid clumps, if the scene has any (see `clumps.rs`).
    pub(in crate::dem) clumps: Option<Clumps>,
    section_seconds: SectionSeconds,
    retired_pool_cpu_seconds: f64,
    overlap_histogram: OverlapHistogram,
    stiffness_histograms: StiffnessHistograms,
    /// The energy books, when a run has opened them (see `energy.rs`).
    energy: Option<EnergyAccount>,
    /// Whether each listed pair slid in the last step, while the books are open (see
    /// `energy.rs`).
    pair_sliding: Vec<bool>,
    /// Each listed contact's dissipative forces in the last step, while the books are open.
    pair_dissipation: Vec<energy::PairDissipation>,
    /// Each clump member's dissipation weights, booked after its body's kick.
    member_dissipation: Vec<energy::DissipationWeights>,
    /// Frictionless contact classes take their own path (see `pair_contacts.rs`).
    specialise_contacts: bool,
    /// Identical frictional grains take the four-wide pair pass (bitwise the scalar one's);
    /// off only to compare the two.
    vector_pair_pass: bool,
    /// Whether the gather sums pairs with lane blends (`gather_simd`) instead of a branch.
    vector_gather: bool,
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
            checked_list: None,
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
            section_seconds: SectionSeconds::default(),
            retired_pool_cpu_seconds: 0.0,
            overlap_histogram: OverlapHistogram::default(),
            stiffness_histograms: StiffnessHistograms::default(),
            energy: None,
            pair_sliding: Vec::new(),
            pair_dissipation: Vec::new(),
            member_dissipation: Vec::new(),
            specialise_contacts: true,
            vector_pair_pass: true,
            vector_gather: true,
        }
    }

    /// Runs the step loop on its own pool of `threads` threads (0 = rayon's global pool).
    /// Results never depend on it; a change takes effect at the next step.
    pub fn set_threads(&mut self, threads: usize) {
        if threads == self.threads {
            return;
        }
        self.retire_pool();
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
        let started = Instant::now();
        let inside_before = self.section_seconds.inside_step();
        let pool = self.pool.take();
        let result = match &pool {
            // One thread: step on the caller's thread, no hand-off (bitwise the same passes).
            Some(_) if self.threads == 1 => super::parallel::run_sequential(|| self.step_inner()),
            Some(p) => p.install(|| self.step_inner()),
            None => self.step_inner(),
        };
        self.pool = pool;
        // Handing the step to the pool thread and back (a wake-up each way; long when the
        // machine is oversubscribed).
        self.section_seconds.dispatch += (started.elapsed().as_secs_f64()
            - (self.section_seconds.inside_step() - inside_before))
            .max(0.0);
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
        let t0 = Instant::now();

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

        let t1 = Instant::now();
        self.section_seconds.drift += (t1 - t0).as_secs_f64();

        // 2. The intruder follows its prescribed path.
        if let (Some(intruder), Some(motion)) = (&mut self.intruder, &self.intruder_motion) {
            let elapsed = (step + 1 - motion.start_step) as f64 * dt;
            intruder.bottom_centre = vec3::axpy(motion.start, elapsed, intruder.velocity);
        }

        // Moving plane walls (element tests) advance with their velocity; fixed walls are untouched.
        for wall in self.walls.iter_mut() {
            if let WallShape::Plane { point, .. } = &mut wall.shape {
                if wall.velocity != vec3::ZERO {
                    *point = vec3::axpy(*point, dt, wall.velocity);
                }
            }
        }

        // 3. Neighbour list.
        let half_skin = 0.5 * self.numerics.skin;
        if max_displacement2 > half_skin * half_skin || self.neighbours.row_start.len() != n + 1 {
            // Order decays slowly as grains move; re-sorting at every rebuild costs more than it
            // saves (measured: −8 % on the settled 38 000-grain bench bed).
            if n >= self.numerics.spatial_sort_min_grains
                && self.clumps.is_none()
                && self.neighbours.builds.is_multiple_of(SORT_EVERY_REBUILDS)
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

        // The force passes index without bounds checks: check the list once per build.
        let list_identity = (
            self.neighbours.builds,
            n,
            self.neighbours.len(),
            self.neighbours.pair_second.as_ptr() as usize,
            self.neighbours.transposed_pairs.as_ptr() as usize,
        );
        if self.checked_list != Some(list_identity) {
            self.neighbours.check_indices(n);
            self.checked_list = Some(list_identity);
        }

        let t2 = Instant::now();
        self.section_seconds.neighbours += (t2 - t1).as_secs_f64();

        // 4–5. Pair pass, gather (boundaries, rolling, second half kick).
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
        let diagnose = step.is_multiple_of(DIAGNOSTIC_INTERVAL);
        let (pair_stats, sums, body_terms) = if self.energy.is_some() {
            self.pair_sliding.resize(n_pairs, false);
            self.pair_dissipation
                .resize(n_pairs, energy::PairDissipation::default());
            if self.pair_dissipation.capacity() > n_pairs + n_pairs / 8 + 64 {
                self.pair_sliding.shrink_to(n_pairs + n_pairs / 16);
                self.pair_dissipation.shrink_to(n_pairs + n_pairs / 16);
            }
            if self.clumps.is_some() {
                self.member_dissipation
                    .resize(n, energy::DissipationWeights::default());
            }
            self.force_passes::<true>(&k, diagnose, cdt, t2)
        } else {
            self.force_passes::<false>(&k, diagnose, cdt, t2)
        };
        let t4 = Instant::now();
        if diagnose {
            self.sample_overlaps();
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
        if self.energy.is_some() {
            let mut booked = stats.energy;
            booked.terms.add(&body_terms);
            self.book_step(booked);
        }
        if stats.max_overlap_fraction > self.numerics.max_overlap_fraction {
            return Err(KernelAbort::Overlap {
                step: self.step_count,
                particle_id: self.particles.id[stats.max_overlap_particle],
                overlap_fraction: stats.max_overlap_fraction,
            });
        }
        if self.step_count.is_multiple_of(256) {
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
        self.section_seconds.checks += t4.elapsed().as_secs_f64();
        Ok(())
    }
}

impl Simulation {
    /// Pair pass, gather and the clumps' kick, specialised for the scene's needs; records their
    /// section times from `started`. Returns the pair statistics, the gather sums and what the
    /// clumps dissipated (booked only when `ENERGY`).
    fn force_passes<const ENERGY: bool>(
        &mut self,
        k: &Precomputed,
        diagnose: bool,
        cdt: bool,
        started: Instant,
    ) -> (PassStats, GatherSums, EnergyTerms) {
        let frictionless = self.specialise_contacts && k.grain_grain.sliding == 0.0;
        let pair_stats = if frictionless {
            self.pair_pass_for::<ENERGY, true>(k, diagnose, cdt)
        } else {
            self.pair_pass_for::<ENERGY, false>(k, diagnose, cdt)
        };
        let pairs_done = Instant::now();
        self.section_seconds.pairs += (pairs_done - started).as_secs_f64();
        let sums = match (diagnose, self.clumps.is_some()) {
            (true, false) => self.gather::<true, false, ENERGY>(k),
            (false, false) => self.gather::<false, false, ENERGY>(k),
            (true, true) => self.gather::<true, true, ENERGY>(k),
            (false, true) => self.gather::<false, true, ENERGY>(k),
        };
        let mut body_terms = EnergyTerms::default();
        if self.clumps.is_some() {
            body_terms.rolling = self.kick_bodies(k);
        }
        let kicked = Instant::now();
        self.section_seconds.gather += (kicked - pairs_done).as_secs_f64();
        if ENERGY {
            self.book_members(k.dt, &mut body_terms);
            body_terms.add(&self.book_pair_dissipation(k.dt));
            self.section_seconds.books += kicked.elapsed().as_secs_f64();
        }
        (pair_stats, sums, body_terms)
    }
}

impl Simulation {
    fn pair_pass_for<const ENERGY: bool, const FRICTIONLESS: bool>(
        &mut self,
        k: &Precomputed,
        diagnose: bool,
        cdt: bool,
    ) -> PassStats {
        #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
        if self.vector_pair_pass_applies(FRICTIONLESS) {
            return match (diagnose, cdt) {
                (false, false) => self.pair_pass_equal_grains::<false, false, ENERGY>(k),
                (true, false) => self.pair_pass_equal_grains::<true, false, ENERGY>(k),
                (false, true) => self.pair_pass_equal_grains::<false, true, ENERGY>(k),
                (true, true) => self.pair_pass_equal_grains::<true, true, ENERGY>(k),
            };
        }
        let u = self.uniform_grains;
        match (u.is_some(), diagnose, cdt) {
            (true, false, false) => {
                self.pair_pass::<true, false, false, ENERGY, FRICTIONLESS>(k, u)
            }
            (true, true, false) => self.pair_pass::<true, true, false, ENERGY, FRICTIONLESS>(k, u),
            (false, false, false) => {
                self.pair_pass::<false, false, false, ENERGY, FRICTIONLESS>(k, None)
            }
            (false, true, false) => {
                self.pair_pass::<false, true, false, ENERGY, FRICTIONLESS>(k, None)
            }
            (_, true, true) => self.pair_pass::<false, true, true, ENERGY, FRICTIONLESS>(k, u),
            (_, false, true) => self.pair_pass::<false, false, true, ENERGY, FRICTIONLESS>(k, u),
        }
    }

    /// Whether a contact class with μ = 0 takes its frictionless path (default; off only to
    /// compare it with the general path).
    pub fn set_contact_specialisation(&mut self, on: bool) {
        self.specialise_contacts = on;
    }

    /// Whether identical frictional grains take the four-wide pair pass (default, when the
    /// build has AVX2; off only to compare it with the scalar pass, which it equals bit for bit).
    pub fn set_vector_pair_pass(&mut self, on: bool) {
        self.vector_pair_pass = on;
    }

    /// Whether the gather sums each grain's pairs without a branch per pair (default, when the
    /// build has AVX2; off only to compare it with the scalar loop, which it equals bit for bit).
    pub fn set_vector_gather(&mut self, on: bool) {
        self.vector_gather = on;
    }
}
