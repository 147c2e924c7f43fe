//! The triaxial element test: a box of grains between six frictionless plane walls, gravity off.
//! It gives an independent friction angle of the simulated material, to test MALT with something
//! other than the penetration run itself.
//!
//! Protocol (all walls are planes whose velocity enters each contact's relative velocity):
//! 1. **Gas.** Grains on a shuffled, jittered cubic lattice at packing fraction ≈ 0.3, at rest.
//! 2. **Isotropic compression** with the preparation friction μ_prep: each pair of opposite walls
//!    moves in at u = (ε̇_prep L/2)·clamp((σ₃ − σ̄)/σ₃, −1, 1), σ̄ the pair's mean stress (a
//!    velocity servo: the same speed for both walls, so the box cannot drift as a whole, and no
//!    wall momentum to overshoot σ₃ when the packing jams), until all six wall stresses
//!    are within [`STRESS_TOLERANCE`] of σ₃ and the grains are still (fluctuation number below
//!    [`STILL_NUMBER`]) for [`HOLD_STEPS`] steps.
//! 3. **Friction restored**: the job's μ and μ_r; the same servo relaxes the box again.
//! 4. **Shear**: the bottom and top walls move in at u = ε̇ L_z / 2 each (constant true strain
//!    rate, ε̇ = I √(σ₃/ρ)/d̄, the box centre at rest); each lateral pair is a mass servo,
//!    M u̇ = (σ₃ − σ̄) A (clamped to 5 ε̇ L), which follows a steadily moving wall without a
//!    steady stress error. The wall mass is one face's layer of grains, N^{2/3} m̄, so the
//!    wall–packing oscillation has the grains' own contact frequency. Wall stresses are averaged
//!    over every sample interval of axial strain.
//!
//! Strains: axial ε_a = (L_z0 − L_z)/L_z0 and volumetric ε_v = (V_0 − V)/V_0, both compression
//! positive (a dilatant sample has ε_v < 0), from the start of shear. Wall stresses are
//! compression positive: σ_w = (F_w · n_w)/A_w with F_w the wall's force on the grains and n_w its
//! inward normal. Walls are ordered x⁻, x⁺, y⁻, y⁺, z⁻ (bottom), z⁺ (top).
//!
//! The kernel's wall positions follow their velocities inside the step (after the drift, before
//! the forces), and the servo sets the velocities between steps from the fixed-order wall sums,
//! so the run is bitwise reproducible for any thread count. Element tests are short (minutes) and
//! are not checkpointed: an interrupted test reruns from its seed to the same bits.

use super::boundaries::{Wall, WallMaterial, WallShape};
use super::params::{ContactParams, NumericsParams, SurfaceFriction};
use super::simulation::{KernelAbort, Simulation};
use super::timestep::rayleigh_time;
use super::vec3::{self, Vec3};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Wall stresses count as "at σ₃" within this relative tolerance.
pub const STRESS_TOLERANCE: f64 = 0.01;
/// Grains count as still when √(ρ⟨v′²⟩/σ₃) is below this (the inertial number of their agitation).
pub const STILL_NUMBER: f64 = 1e-4;
/// Steps the box must stay at σ₃ and still before a preparation phase ends.
pub const HOLD_STEPS: u64 = 400;
/// The inertial number of the isotropic compression's wall speed limit.
pub const PREPARATION_INERTIAL_NUMBER: f64 = 1e-2;
/// The lateral walls may move at most this multiple of ε̇·L during shear.
const LATERAL_SPEED_FACTOR: f64 = 5.0;
/// Overlap limit of an element test, as for clump scenes. At G = 1 MPa a dense frictional box
/// under triaxial load carries σ₁ ≈ 3σ₃ and its force chains legitimately pass the penetration
/// scene's 0.3 r (Hertz is stretched there; the stored `max_overlap_fraction` says how far).
pub const MAX_OVERLAP_FRACTION: f64 = 0.5;
/// Initial packing fraction of the gas.
const GAS_PACKING: f64 = 0.3;

/// Wall indices.
pub const X_LO: usize = 0;
pub const X_HI: usize = 1;
pub const Y_LO: usize = 2;
pub const Y_HI: usize = 3;
pub const BOTTOM: usize = 4;
pub const TOP: usize = 5;

#[derive(Clone, Debug, PartialEq)]
pub struct TriaxialSpec {
    pub grains: usize,
    /// Mean grain diameter d̄ \[m\].
    pub diameter: f64,
    /// Diameters are uniform in d̄(1 ± spread); 0 = monodisperse.
    pub size_spread: f64,
    /// The job's grain material and grain–grain friction (walls are frictionless regardless).
    pub contact: ContactParams,
    /// Grain–grain sliding friction during the isotropic compression (sets the packing fraction).
    pub preparation_friction: f64,
    /// Confining stress σ₃ \[Pa\].
    pub confining_stress: f64,
    /// Inertial number of the shear, I = ε̇ d̄ / √(σ₃/ρ).
    pub inertial_number: f64,
    /// Axial strain at which the shear stops.
    pub final_axial_strain: f64,
    /// Wall stresses are averaged and reported every this much axial strain.
    pub sample_strain: f64,
    /// Time step as a fraction of the smallest grain's Rayleigh time.
    pub dt_fraction: f64,
    /// Longest preparation, in steps per phase, before it is reported unconverged.
    pub max_preparation_steps: u64,
    pub seed: u64,
}

/// Box extents from the wall planes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoxGeometry {
    pub lo: Vec3,
    pub hi: Vec3,
}

impl BoxGeometry {
    pub fn length(&self, axis: usize) -> f64 {
        self.hi[axis] - self.lo[axis]
    }
    pub fn volume(&self) -> f64 {
        self.length(0) * self.length(1) * self.length(2)
    }
    /// Area of the faces normal to `axis`.
    pub fn face_area(&self, axis: usize) -> f64 {
        self.volume() / self.length(axis)
    }
}

/// Wall stresses averaged over one sample interval of the shear.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TriaxialSample {
    pub step: u64,
    pub axial_strain: f64,
    pub volumetric_strain: f64,
    /// Mean of bottom and top wall stress \[Pa\].
    pub axial_stress: f64,
    /// Mean wall stress of the x and y walls \[Pa\].
    pub lateral_stress: [f64; 2],
    /// Grain volume over box volume.
    pub packing_fraction: f64,
    /// 2 × pair contacts / grains, at the sample's last step.
    pub coordination: f64,
    /// √(ρ⟨v′²⟩/σ₃) about the affine field, at the sample's last step.
    pub agitation: f64,
}

#[derive(Clone, Debug, PartialEq)]
pub struct PreparationReport {
    pub steps: u64,
    pub converged: bool,
    /// Largest relative deviation of a wall stress from σ₃ at the end.
    pub stress_deviation: f64,
    pub agitation: f64,
}

#[derive(Clone, Debug, PartialEq)]
pub struct TriaxialOutcome {
    pub dt: f64,
    pub strain_rate: f64,
    pub wall_mass: f64,
    pub compression: PreparationReport,
    pub relaxation: PreparationReport,
    /// Packing fraction of the grain centres at least 3 d̄ from every wall (centre counting, an
    /// unbiased estimate of the local fraction), and over the whole box, before shear.
    pub packing_interior: f64,
    pub packing_global: f64,
    pub box_before_shear: BoxGeometry,
    pub shear_steps: u64,
    pub samples: Vec<TriaxialSample>,
    pub max_overlap_fraction: f64,
    pub max_stiffness_number: f64,
}

/// What the run hands its caller along the way.
pub trait TriaxialObserver {
    /// Called after a shear step that recorded its boundary contacts, every
    /// `snapshot_strain` of axial strain, with that step's wall stresses (the caller
    /// coarse-grains it).
    fn snapshot(
        &mut self,
        _sim: &Simulation,
        _geometry: &BoxGeometry,
        _axial_strain: f64,
        _wall_stresses: &[f64; 6],
    ) {
    }
    /// Progress in [0, 1] of the current phase, with the steps run so far; returning false
    /// stops the run.
    fn progress(&mut self, _phase: &'static str, _fraction: f64, _steps: u64) -> bool {
        true
    }
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum TriaxialError {
    #[error("element test: {0}")]
    Kernel(KernelAbort),
    #[error("element test stopped by its caller")]
    Stopped,
    #[error("element test: {0}")]
    Invalid(String),
}

impl From<KernelAbort> for TriaxialError {
    fn from(abort: KernelAbort) -> Self {
        TriaxialError::Kernel(abort)
    }
}

/// The running test: the simulation and its wall servos.
pub struct Triaxial {
    pub sim: Simulation,
    spec: TriaxialSpec,
    wall_mass: f64,
    /// Inward speed of each wall along its normal.
    inward_speed: [f64; 6],
    strain_rate: f64,
    grain_volume: f64,
}

impl Triaxial {
    /// Builds the gas of grains between the six walls.
    pub fn new(spec: TriaxialSpec, threads: usize) -> Result<Triaxial, TriaxialError> {
        if spec.grains < 8 {
            return Err(TriaxialError::Invalid(format!(
                "{} grains; at least 8 are needed",
                spec.grains
            )));
        }
        if !(0.0..0.5).contains(&spec.size_spread) {
            return Err(TriaxialError::Invalid(format!(
                "size spread {} outside [0, 0.5)",
                spec.size_spread
            )));
        }
        let material = &spec.contact.material;
        let smallest_radius = 0.5 * spec.diameter * (1.0 - spec.size_spread);
        let dt = spec.dt_fraction
            * rayleigh_time(
                smallest_radius,
                material.density,
                material.shear_modulus,
                material.poisson_ratio,
            );
        let mut contact = spec.contact.clone();
        // Rolling resistance waits for the job's friction, like sliding.
        contact.grain_grain = SurfaceFriction {
            sliding: spec.preparation_friction,
            rolling: 0.0,
        };
        contact.grain_wall = SurfaceFriction {
            sliding: 0.0,
            rolling: 0.0,
        };
        let numerics = NumericsParams {
            dt,
            skin: 0.2 * spec.diameter,
            gravity: [0.0; 3],
            max_overlap_fraction: MAX_OVERLAP_FRACTION,
            max_speed: 10.0,
            spatial_sort_min_grains: super::params::DEFAULT_SPATIAL_SORT_MIN_GRAINS,
        };
        let mut sim = Simulation::new(contact, numerics);
        sim.set_threads(threads);

        let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);
        let largest = spec.diameter * (1.0 + spec.size_spread);
        let mean_volume = std::f64::consts::PI / 6.0 * spec.diameter.powi(3);
        let spacing = (mean_volume / GAS_PACKING).cbrt().max(1.05 * largest);
        let side = (spec.grains as f64).cbrt().ceil() as usize;
        let length = side as f64 * spacing;
        let lo = [0.0; 3];
        let hi = [length; 3];
        for axis in 0..3 {
            let mut normal = [0.0; 3];
            normal[axis] = 1.0;
            sim.add_wall(Wall::plane(lo, normal, WallMaterial::Frictionless));
            normal[axis] = -1.0;
            sim.add_wall(Wall::plane(hi, normal, WallMaterial::Frictionless));
        }
        let mut sites: Vec<[usize; 3]> = (0..side * side * side)
            .map(|s| [s % side, (s / side) % side, s / (side * side)])
            .collect();
        sites.shuffle(&mut rng);
        let mut grain_volume = 0.0;
        for site in sites.iter().take(spec.grains) {
            let diameter = spec.diameter * (1.0 + spec.size_spread * rng.gen_range(-1.0..=1.0));
            let room = 0.5 * (spacing - diameter);
            let mut position = [0.0; 3];
            for a in 0..3 {
                position[a] = (site[a] as f64 + 0.5) * spacing + room * rng.gen_range(-0.9..=0.9);
            }
            sim.add_sphere(position, [0.0; 3], 0.5 * diameter);
            grain_volume += std::f64::consts::PI / 6.0 * diameter.powi(3);
        }
        let mean_mass = sim.particles.total_mass() / spec.grains as f64;
        let wall_mass = mean_mass * (spec.grains as f64).powf(2.0 / 3.0);
        let strain_rate = spec.inertial_number * (spec.confining_stress / material.density).sqrt()
            / spec.diameter;
        Ok(Triaxial {
            sim,
            spec,
            wall_mass,
            inward_speed: [0.0; 6],
            strain_rate,
            grain_volume,
        })
    }

    pub fn geometry(&self) -> BoxGeometry {
        let mut lo = [0.0; 3];
        let mut hi = [0.0; 3];
        for axis in 0..3 {
            lo[axis] = plane_point(&self.sim.walls[2 * axis])[axis];
            hi[axis] = plane_point(&self.sim.walls[2 * axis + 1])[axis];
        }
        BoxGeometry { lo, hi }
    }

    /// Compression-positive stress on each wall from the last step's wall sums.
    pub fn wall_stresses(&self) -> [f64; 6] {
        let geometry = self.geometry();
        let totals = self.sim.wall_force_totals();
        let mut stress = [0.0; 6];
        for (w, s) in stress.iter_mut().enumerate() {
            let normal = plane_normal(&self.sim.walls[w]);
            *s = vec3::dot(totals[w], normal) / geometry.face_area(w / 2);
        }
        stress
    }

    /// √(ρ⟨v′²⟩/σ₃): the inertial number of the grains' agitation, v′ the velocity about the
    /// affine field the walls impose (each axis contracts at 2u/L about the box centre).
    pub fn agitation(&self) -> f64 {
        let g = self.geometry();
        let p = &self.sim.particles;
        let mut sum = 0.0;
        for (x, v) in p.position.iter().zip(&p.velocity) {
            for a in 0..3 {
                let rate = 2.0 * self.inward_speed[2 * a] / g.length(a);
                let affine = -rate * (x[a] - 0.5 * (g.lo[a] + g.hi[a]));
                sum += (v[a] - affine).powi(2);
            }
        }
        let mean_square = sum / p.len() as f64;
        (self.spec.contact.material.density * mean_square / self.spec.confining_stress).sqrt()
    }

    fn set_wall_speeds(&mut self) {
        for w in 0..6 {
            let normal = plane_normal(&self.sim.walls[w]);
            self.sim.walls[w].velocity = vec3::scale(normal, self.inward_speed[w]);
        }
    }

    /// One mass-servo update of the wall pair normal to `axis` towards σ₃: both walls move in at
    /// the same speed, driven by their mean stress, so the box cannot drift as a whole. The
    /// pair's speed is clamped to ±`limit`.
    fn servo_axis(&mut self, axis: usize, stresses: &[f64; 6], area: f64, limit: f64) {
        let dt = self.sim.numerics.dt;
        let stress = 0.5 * (stresses[2 * axis] + stresses[2 * axis + 1]);
        let speed = self.inward_speed[2 * axis]
            + dt * (self.spec.confining_stress - stress) * area / self.wall_mass;
        let speed = speed.clamp(-limit, limit);
        self.inward_speed[2 * axis] = speed;
        self.inward_speed[2 * axis + 1] = speed;
    }

    /// Servo all six walls until the box is at σ₃ and still (or the step cap).
    fn relax_isotropically(
        &mut self,
        phase: &'static str,
        observer: &mut dyn TriaxialObserver,
    ) -> Result<PreparationReport, TriaxialError> {
        let preparation_rate = PREPARATION_INERTIAL_NUMBER
            * (self.spec.confining_stress / self.spec.contact.material.density).sqrt()
            / self.spec.diameter;
        let mut held = 0u64;
        let mut steps = 0u64;
        let (mut deviation, mut agitation) = (f64::INFINITY, f64::INFINITY);
        while steps < self.spec.max_preparation_steps {
            self.sim.step()?;
            steps += 1;
            let geometry = self.geometry();
            let stresses = self.wall_stresses();
            deviation = stresses
                .iter()
                .map(|s| (s / self.spec.confining_stress - 1.0).abs())
                .fold(0.0, f64::max);
            for axis in 0..3 {
                // Each wall of the pair closes half the box's length at the preparation rate,
                // slowing in proportion to the stress error: a velocity servo, so a jamming
                // packing is never hit by a wall carrying momentum (the mass servo of the shear
                // overshot σ₃ by several times at 20 kPa and broke the overlap limit).
                let limit = 0.5 * preparation_rate * geometry.length(axis);
                let mean = 0.5 * (stresses[2 * axis] + stresses[2 * axis + 1]);
                let error = (self.spec.confining_stress - mean) / self.spec.confining_stress;
                let speed = limit * error.clamp(-1.0, 1.0);
                self.inward_speed[2 * axis] = speed;
                self.inward_speed[2 * axis + 1] = speed;
            }
            self.set_wall_speeds();
            if deviation < STRESS_TOLERANCE {
                if held.is_multiple_of(50) {
                    agitation = self.agitation();
                }
                held = if agitation < STILL_NUMBER {
                    held + 1
                } else {
                    0
                };
                if held >= HOLD_STEPS {
                    return Ok(PreparationReport {
                        steps,
                        converged: true,
                        stress_deviation: deviation,
                        agitation,
                    });
                }
            } else {
                held = 0;
                agitation = f64::INFINITY;
            }
            if steps.is_multiple_of(500)
                && !observer.progress(
                    phase,
                    steps as f64 / self.spec.max_preparation_steps as f64,
                    self.sim.step_count,
                )
            {
                return Err(TriaxialError::Stopped);
            }
        }
        Ok(PreparationReport {
            steps,
            converged: false,
            stress_deviation: deviation,
            agitation: self.agitation(),
        })
    }

    /// Centre-counting packing fraction of the region at least `margin` inside every wall.
    pub fn interior_packing(&self, margin: f64) -> f64 {
        let g = self.geometry();
        let p = &self.sim.particles;
        let mut volume = 0.0;
        for i in 0..p.len() {
            let x = p.position[i];
            if (0..3).all(|a| x[a] > g.lo[a] + margin && x[a] < g.hi[a] - margin) {
                volume += 4.0 / 3.0 * std::f64::consts::PI * p.radius[i].powi(3);
            }
        }
        let inner: f64 = (0..3)
            .map(|a| (g.length(a) - 2.0 * margin).max(0.0))
            .product();
        if inner > 0.0 {
            volume / inner
        } else {
            f64::NAN
        }
    }

    /// Runs preparation and shear to the final strain, snapshotting every `snapshot_strain`
    /// (0 = never).
    pub fn run(
        mut self,
        snapshot_strain: f64,
        observer: &mut dyn TriaxialObserver,
    ) -> Result<TriaxialOutcome, TriaxialError> {
        let compression = self.relax_isotropically("compress", observer)?;
        self.sim.contact.grain_grain = self.spec.contact.grain_grain;
        let relaxation = self.relax_isotropically("relax", observer)?;
        let packing_interior = self.interior_packing(3.0 * self.spec.diameter);
        let box_before_shear = self.geometry();
        let packing_global = self.grain_volume / box_before_shear.volume();

        let (height0, volume0) = (box_before_shear.length(2), box_before_shear.volume());
        let mut samples = Vec::new();
        let mut sums = [0.0; 6];
        let mut summed = 0u64;
        let mut next_sample = self.spec.sample_strain;
        let mut next_snapshot = if snapshot_strain > 0.0 {
            snapshot_strain
        } else {
            f64::INFINITY
        };
        let step_strain = self.strain_rate * self.sim.numerics.dt;
        let mut shear_steps = 0u64;
        loop {
            let geometry = self.geometry();
            let strain = (height0 - geometry.length(2)) / height0;
            if strain >= self.spec.final_axial_strain {
                break;
            }
            self.inward_speed[BOTTOM] = 0.5 * self.strain_rate * geometry.length(2);
            self.inward_speed[TOP] = self.inward_speed[BOTTOM];
            self.set_wall_speeds();
            // Record boundary contacts on the step that will cross the next snapshot strain.
            let snapshot_now = strain + step_strain * geometry.length(2) / height0 >= next_snapshot;
            self.sim.record_boundary_contacts = snapshot_now;
            self.sim.step()?;
            shear_steps += 1;
            let geometry = self.geometry();
            let stresses = self.wall_stresses();
            for w in 0..6 {
                sums[w] += stresses[w];
            }
            summed += 1;
            for axis in 0..2 {
                let limit = LATERAL_SPEED_FACTOR * self.strain_rate * geometry.length(axis);
                self.servo_axis(axis, &stresses, geometry.face_area(axis), limit);
            }
            let strain = (height0 - geometry.length(2)) / height0;
            if snapshot_now {
                observer.snapshot(&self.sim, &geometry, strain, &stresses);
                next_snapshot += snapshot_strain;
                self.sim.record_boundary_contacts = false;
            }
            if strain >= next_sample {
                let n = summed as f64;
                let pairs = self.sim.pair_contacts().count();
                samples.push(TriaxialSample {
                    step: self.sim.step_count,
                    axial_strain: strain,
                    volumetric_strain: (volume0 - geometry.volume()) / volume0,
                    axial_stress: 0.5 * (sums[BOTTOM] + sums[TOP]) / n,
                    lateral_stress: [
                        0.5 * (sums[X_LO] + sums[X_HI]) / n,
                        0.5 * (sums[Y_LO] + sums[Y_HI]) / n,
                    ],
                    packing_fraction: self.grain_volume / geometry.volume(),
                    coordination: 2.0 * pairs as f64 / self.sim.particles.len() as f64,
                    agitation: self.agitation(),
                });
                sums = [0.0; 6];
                summed = 0;
                next_sample += self.spec.sample_strain;
                if !observer.progress(
                    "shear",
                    strain / self.spec.final_axial_strain,
                    self.sim.step_count,
                ) {
                    return Err(TriaxialError::Stopped);
                }
            }
        }
        Ok(TriaxialOutcome {
            dt: self.sim.numerics.dt,
            strain_rate: self.strain_rate,
            wall_mass: self.wall_mass,
            compression,
            relaxation,
            packing_interior,
            packing_global,
            box_before_shear,
            shear_steps,
            samples,
            max_overlap_fraction: self.sim.diagnostics.max_overlap_fraction,
            max_stiffness_number: self.sim.diagnostics.max_stiffness_number,
        })
    }
}

fn plane_point(wall: &Wall) -> Vec3 {
    match &wall.shape {
        WallShape::Plane { point, .. } => *point,
        WallShape::CylinderInner { .. } => unreachable!("an element test has plane walls only"),
    }
}

fn plane_normal(wall: &Wall) -> Vec3 {
    match &wall.shape {
        WallShape::Plane { normal, .. } => *normal,
        WallShape::CylinderInner { .. } => unreachable!("an element test has plane walls only"),
    }
}

/// The stiffness number κ = (E / ((1 − ν²) σ₃))^{2/3}: typical overlap ∝ d/κ. Published rigid-grain
/// limits hold for κ → ∞.
pub fn stiffness_number(youngs_modulus: f64, poisson_ratio: f64, confining_stress: f64) -> f64 {
    (youngs_modulus / ((1.0 - poisson_ratio * poisson_ratio) * confining_stress)).powf(2.0 / 3.0)
}
