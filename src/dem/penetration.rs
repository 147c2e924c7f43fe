//! Running a [`SceneDescription`]: pour, settle, adjust the immersion, penetrate, record the FDR.
//!
//! The run is a resumable state machine ([`SceneRun`]): every field that shapes later steps —
//! kernel state, phase, RNG position, pour counters, the settle reference energy, the partial
//! FDR bin — is in its checkpoint, so a run restored in a new process continues bitwise
//! identically. Wall-clock time only decides *when* checkpoints and progress reports happen,
//! never what is computed.

use super::boundaries::{Intruder, Wall, WallMaterial, WallShape};
use super::checkpoint::{self, CheckpointError, StateReader, StateWriter};
use super::measure::{check_immersion, measure_bed, BedMeasurement};
use super::params::{ContactParams, NumericsParams, RollingModel, SurfaceFriction};
use super::rigid_body::Quaternion;
use super::scene::{Protocol, SceneDescription, GRAVITY};
use super::shapes::GrainShape;
use super::simulation::{KernelAbort, Simulation};
use super::size_distribution::SizeDistribution;
use super::vec3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

/// Lattice spacing of inserted grains, in diameters (jitter ±0.05 d keeps them apart).
const INSERT_SPACING: f64 = 1.15;
const INSERT_JITTER: f64 = 0.05;
const LAYERS_PER_BATCH: usize = 3;
/// Overlap guard of clump scenes (spheres: `DEFAULT_MAX_OVERLAP_FRACTION`).
pub const CLUMP_MAX_OVERLAP_FRACTION: f64 = 0.5;
/// Immersion band (in d) outside which the grain count is adjusted before the final check.
const IMMERSION_ADJUST_BAND: (f64, f64) = (2.0, 3.0);
const MAX_ADJUSTMENTS: u32 = 3;
const SETTLE_CHECK_INTERVAL: u64 = 100;
/// Preparations the μ_prep search may use, the two ends included.
pub const MAX_PACKING_TRIES: usize = 6;
/// The loose end of the μ_prep search (the dense end is μ_prep = 0).
pub const PACKING_FRICTION_MAX: f64 = 1.0;

/// State of the μ_prep search (protocol `friction-tuned`): pour and settle with μ_prep, restore
/// the job's μ, settle again, measure ψ_core; the first two tries are the ends of
/// [0, PACKING_FRICTION_MAX], then regula falsi inside the bracket.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PackingSearch {
    /// 0: preparing with μ_prep; 1: re-settling with the job's μ; 2: accepted (or not controlled).
    pub stage: u8,
    pub mu_prep: f64,
    /// (μ_prep, ψ_core) of every finished try.
    pub tries: Vec<(f64, f64)>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    Pour,
    Settle,
    Lower,
    Penetrate,
    Done,
}

impl Phase {
    pub fn name(&self) -> &'static str {
        match self {
            Phase::Pour => "pour",
            Phase::Settle => "settle",
            Phase::Lower => "lower",
            Phase::Penetrate => "penetrate",
            Phase::Done => "done",
        }
    }
    fn code(&self) -> u8 {
        *self as u8
    }
    fn from_code(c: u8) -> Phase {
        [
            Phase::Pour,
            Phase::Settle,
            Phase::Lower,
            Phase::Penetrate,
            Phase::Done,
        ][c.min(4) as usize]
    }
}

/// One FDR sample: averages over a depth interval of every step's intruder load.
#[derive(Clone, Debug, PartialEq)]
pub struct FdrSample {
    /// Centre of the depth interval: intruder displacement since the start of penetration \[m\].
    pub depth: f64,
    /// Mean vertical force on the intruder (positive = resisting) \[N\].
    pub force: f64,
    pub force_bottom: f64,
    pub force_side: f64,
    pub force_rim: f64,
    /// Mean magnitude of the horizontal force \[N\].
    pub force_lateral: f64,
    pub steps: u32,
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct PhaseTiming {
    pub steps: u64,
    pub wall_seconds: f64,
}

/// What the preparation produced.
#[derive(Clone, Debug, PartialEq)]
pub struct BedSummary {
    pub measurement: BedMeasurement,
    /// Intruder bottom at the start of penetration \[m above the floor\].
    pub intruder_start: f64,
    /// Immersion of the intruder bottom below the surface, in grain diameters.
    pub immersion: f64,
    pub kinetic_reference: f64,
    pub kinetic_final: f64,
    pub settle_converged: bool,
    pub adjustments: u32,
    /// (μ_prep, ψ_core) of each preparation of the packing-fraction search (empty if none).
    pub packing_tries: Vec<(f64, f64)>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct JobResult {
    pub fdr: Vec<FdrSample>,
    /// Field frames recorded by the run's [`FieldSampler`] (opaque to the kernel).
    pub field_frames: Vec<Vec<u8>>,
    pub bed: BedSummary,
    pub warnings: Vec<String>,
    pub timings: Vec<(Phase, PhaseTiming)>,
    pub particle_steps: u64,
    pub steps: u64,
    pub max_overlap_fraction: f64,
    pub max_stiffness_number: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum RunFailure {
    #[error("numerical failure: {0}")]
    Kernel(KernelAbort),
    #[error("preparation failed: {0}")]
    Preparation(String),
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
}

impl RunFailure {
    /// Deterministic failures fail again with the same inputs; they are never retried.
    pub fn is_deterministic(&self) -> bool {
        !matches!(self, RunFailure::Checkpoint(CheckpointError::Io { .. }))
    }
}

pub enum RunStatus {
    Finished(Box<JobResult>),
    /// Cancelled; the state was checkpointed if a path was given.
    Interrupted,
    /// Preparation ended (`stop_at_preparation_end`); the bed was checkpointed.
    BedReady(Box<BedSummary>),
}

/// A progress report, sent about once a second.
#[derive(Clone, Debug)]
pub struct Progress {
    pub phase: Phase,
    /// Progress of the current phase in [0, 1] (pour: grains inserted; settle: log of energy
    /// ratio; penetrate: depth / target).
    pub phase_fraction: f64,
    pub depth: f64,
    pub target_depth: f64,
    pub grains: usize,
    pub step: u64,
    pub particle_steps_per_second: f64,
}

/// Records coarse-grained fields during penetration: after the first step whose depth reaches
/// each of `depths` (ascending, m), with that step's boundary contacts kept, `sample` is called
/// with the simulation and the depth and returns an opaque frame that the run keeps (and
/// checkpoints) in order. The kernel does not interpret frames.
pub struct FieldSampler<'a> {
    pub depths: Vec<f64>,
    pub sample: &'a mut dyn FnMut(&Simulation, f64) -> Vec<u8>,
}

pub struct RunControl<'a> {
    pub cancel: &'a AtomicBool,
    /// Rayon threads for the next steps (0 = global pool); read at every step boundary.
    pub threads: &'a AtomicUsize,
    pub progress: &'a mut dyn FnMut(&Progress),
    /// Where and how often (wall time) to checkpoint; also written at phase ends and on cancel.
    pub checkpoint: Option<(&'a Path, Duration)>,
    /// Stop (as if cancelled, with a checkpoint) after this many steps — for tests and slices.
    pub stop_after_steps: Option<u64>,
    /// Called after every checkpoint written, with the phase and step.
    pub on_checkpoint: Option<&'a mut dyn FnMut(&str, u64)>,
    /// Stop (with a checkpoint at the checkpoint path) when preparation ends: a shared bed.
    pub stop_at_preparation_end: bool,
    pub field_sampler: Option<FieldSampler<'a>>,
}

pub struct SceneRun {
    pub scene: SceneDescription,
    pub sim: Simulation,
    pub phase: Phase,
    rng: ChaCha8Rng,
    grains_target: usize,
    next_batch_step: u64,
    kinetic_reference: f64,
    settle_start_step: u64,
    settle_converged: bool,
    adjustments: u32,
    intruder_start: f64,
    penetration_start_step: u64,
    bin_index: u64,
    bin_sums: [f64; 5],
    bin_steps: u32,
    pub fdr: Vec<FdrSample>,
    pub bed: Option<BedSummary>,
    pub warnings: Vec<String>,
    timings: Vec<(Phase, PhaseTiming)>,
    particle_steps: u64,
    pub packing: PackingSearch,
    /// Frames returned by the [`FieldSampler`], in depth order.
    pub field_frames: Vec<Vec<u8>>,
}

/// A uniformly random orientation (Shoemake 1992), from the scene's RNG.
fn random_orientation(rng: &mut ChaCha8Rng) -> Quaternion {
    let u1: f64 = rng.gen();
    let u2: f64 = rng.gen();
    let u3: f64 = rng.gen();
    let tau = 2.0 * std::f64::consts::PI;
    let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
    Quaternion {
        w: b * (tau * u3).cos(),
        x: a * (tau * u2).sin(),
        y: a * (tau * u2).cos(),
        z: b * (tau * u3).sin(),
    }
}

fn seed_bytes(seed: u64) -> [u8; 32] {
    let mut bytes = [0u8; 32];
    bytes[..8].copy_from_slice(&seed.to_le_bytes());
    bytes
}

impl SceneRun {
    pub fn new(scene: SceneDescription) -> SceneRun {
        let contact = ContactParams {
            material: scene.material.clone(),
            grain_grain: SurfaceFriction {
                sliding: scene.friction_grain_grain,
                rolling: scene.rolling_friction,
            },
            grain_intruder: SurfaceFriction {
                sliding: scene.friction_grain_intruder,
                rolling: scene.rolling_friction,
            },
            grain_wall: SurfaceFriction {
                sliding: scene.friction_grain_wall,
                rolling: scene.rolling_friction_wall,
            },
            rolling_model: scene.rolling_model,
        };
        let numerics = NumericsParams {
            dt: scene.dt(),
            skin: scene.skin_fraction * scene.grain_diameter,
            gravity: [0.0, 0.0, -GRAVITY],
            // Clumps carry two to three times a sphere's load per contact at the same bed
            // stress (fewer, heavier grains; jammed ones cannot roll away): at the paper's soft
            // G = 1 MPa their loaded contacts pass 0.3 r, so their guard is 0.5 r.
            max_overlap_fraction: if scene.grain_shape == GrainShape::Sphere {
                super::params::DEFAULT_MAX_OVERLAP_FRACTION
            } else {
                CLUMP_MAX_OVERLAP_FRACTION
            },
            max_speed: 20.0 + 10.0 * scene.intruder_speed,
            spatial_sort_min_grains: super::params::DEFAULT_SPATIAL_SORT_MIN_GRAINS,
        };
        let mut sim = Simulation::new(contact, numerics);
        let container_radius = 0.5 * scene.container_diameter;
        sim.add_wall(Wall::plane(
            [0.0; 3],
            [0.0, 0.0, 1.0],
            WallMaterial::Container,
        ));
        sim.add_wall(Wall {
            shape: WallShape::CylinderInner {
                axis_xy: [0.0, 0.0],
                radius: container_radius,
            },
            material: WallMaterial::Container,
        });
        let intruder_start = scene.bed_height - scene.immersion_target * scene.grain_diameter;
        if scene.protocol == Protocol::Paper {
            sim.set_intruder(Intruder {
                bottom_centre: [0.0, 0.0, intruder_start],
                radius: scene.intruder_radius(),
                length: scene.intruder_length,
                velocity: [0.0; 3],
            });
        }
        let grains_target = scene.estimated_grains();
        let rng = ChaCha8Rng::from_seed(seed_bytes(scene.seed));
        let packing = if scene.packing_fraction_target > 0.0 {
            sim.contact.grain_grain.sliding = 0.0;
            PackingSearch {
                stage: 0,
                mu_prep: 0.0,
                tries: Vec::new(),
            }
        } else {
            PackingSearch {
                stage: 2,
                mu_prep: scene.friction_grain_grain,
                tries: Vec::new(),
            }
        };
        SceneRun {
            scene,
            sim,
            phase: Phase::Pour,
            rng,
            grains_target,
            next_batch_step: 0,
            kinetic_reference: 0.0,
            settle_start_step: 0,
            settle_converged: false,
            adjustments: 0,
            intruder_start,
            penetration_start_step: 0,
            bin_index: 0,
            bin_sums: [0.0; 5],
            bin_steps: 0,
            fdr: Vec::new(),
            bed: None,
            warnings: Vec::new(),
            timings: Vec::new(),
            particle_steps: 0,
            packing,
            field_frames: Vec::new(),
        }
    }

    /// Particle-steps computed so far by this run (across restarts).
    pub fn particle_steps(&self) -> u64 {
        self.particle_steps
    }

    pub fn grains_target(&self) -> usize {
        self.grains_target
    }

    /// Layers per batch: 3 for spheres; fewer for clumps, so that a batch is no taller (and its
    /// top layer falls no faster) than a batch of spheres.
    fn layers_per_batch(&self) -> usize {
        let ratio = self.scene.grain_extent() / self.scene.grain_diameter;
        ((LAYERS_PER_BATCH as f64 / ratio + 1e-9).floor() as usize).clamp(1, LAYERS_PER_BATCH)
    }

    fn batch_interval_steps(&self) -> u64 {
        let d = self.scene.grain_diameter;
        let extent = self.scene.grain_extent();
        let fall = self.layers_per_batch() as f64 * INSERT_SPACING * extent + 1.5 * d;
        ((2.0 * fall / GRAVITY).sqrt() / self.sim.numerics.dt).ceil() as u64
    }

    fn highest_grain(&self) -> f64 {
        self.sim
            .particles
            .position
            .iter()
            .map(|p| p[2])
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// Inserts up to one batch of grains on a jittered lattice above everything present.
    /// Returns false if the container is too full to take a batch now.
    fn insert_batch(&mut self) -> bool {
        let scene = &self.scene;
        let d = scene.grain_diameter;
        // Lattice sites one grain extent (largest diameter, or a clump's length) apart.
        let extent = scene.grain_extent();
        let r = 0.5 * extent;
        // A clump reaches (extent − d)/2 further from its centre than a sphere.
        let reach = 0.5 * (extent - d);
        let spacing = INSERT_SPACING * extent;
        let layers = self.layers_per_batch();
        let inner = if self.sim.intruder.is_some() {
            scene.intruder_radius() + 0.6 * d + reach
        } else {
            0.0
        };
        let outer = 0.5 * scene.container_diameter - 0.6 * d - reach;
        let highest = self.highest_grain();
        let bottom = if highest.is_finite() {
            highest + 1.5 * d + reach
        } else {
            r + 0.5 * d
        };
        let top = bottom + (layers - 1) as f64 * spacing;
        if top + r > scene.container_height {
            return false;
        }
        let across = (outer / spacing).floor() as i64;
        let mut sites = Vec::new();
        for layer in 0..layers {
            // Offset alternate layers by half a spacing.
            let shift = if layer % 2 == 1 { 0.5 * spacing } else { 0.0 };
            for iy in -across - 1..=across {
                for ix in -across - 1..=across {
                    let x = ix as f64 * spacing + shift;
                    let y = iy as f64 * spacing + shift;
                    let rho = (x * x + y * y).sqrt();
                    if rho >= inner && rho <= outer {
                        sites.push([x, y, bottom + layer as f64 * spacing]);
                    }
                }
            }
        }
        let remaining = self.grains_target.saturating_sub(self.sim.grain_count());
        // Fisher–Yates with the scene's named RNG, then the first `remaining` sites.
        for k in (1..sites.len()).rev() {
            let j = self.rng.gen_range(0..=k);
            sites.swap(k, j);
        }
        sites.truncate(remaining);
        // Insert in lattice order (bottom first), jittered.
        sites.sort_by(|a, b| (a[2], a[1], a[0]).partial_cmp(&(b[2], b[1], b[0])).unwrap());
        for site in sites {
            let jitter = [
                self.rng.gen_range(-INSERT_JITTER..INSERT_JITTER) * d,
                self.rng.gen_range(-INSERT_JITTER..INSERT_JITTER) * d,
                self.rng.gen_range(-INSERT_JITTER..INSERT_JITTER) * d,
            ];
            let mut p = vec3::add(site, jitter);
            let rho = (p[0] * p[0] + p[1] * p[1]).sqrt();
            if rho > outer {
                p[0] *= outer / rho;
                p[1] *= outer / rho;
            }
            match (self.scene.grain_shape, &self.scene.size_distribution) {
                (GrainShape::Sphere, None) => {
                    self.sim.add_sphere(p, [0.0; 3], 0.5 * d);
                }
                (GrainShape::Sphere, Some(sizes)) => {
                    let diameter = sizes.sample(&mut self.rng);
                    self.sim.add_sphere(p, [0.0; 3], 0.5 * diameter);
                }
                (shape, _) => {
                    let q = random_orientation(&mut self.rng);
                    self.sim.add_clump(p, q, shape, 0.5 * d);
                }
            }
        }
        self.sim.invalidate_neighbours();
        true
    }

    fn measure(&self) -> BedMeasurement {
        let scale = self.sim.volume_scale();
        let mut m = measure_bed(
            &self.sim.particles,
            0.5 * self.scene.container_diameter,
            self.scene.intruder_radius(),
            self.sim.intruder.as_ref().map(|b| b.bottom_centre[2]),
            self.scene.grain_diameter,
            scale.as_deref(),
        );
        m.grains = self.sim.grain_count();
        m
    }

    /// Checks that no grain is outside the container or resting on the intruder's top.
    fn check_containment(&self) -> Result<(), RunFailure> {
        let container_radius = 0.5 * self.scene.container_diameter;
        let mut outside = 0usize;
        let mut on_top = 0usize;
        for (i, p) in self.sim.particles.position.iter().enumerate() {
            let rho = (p[0] * p[0] + p[1] * p[1]).sqrt();
            if rho > container_radius || p[2] < 0.0 || p[2] > self.scene.container_height {
                outside += 1;
            }
            if let Some(body) = &self.sim.intruder {
                if rho < body.radius + self.sim.particles.radius[i]
                    && p[2] > body.bottom_centre[2] + body.length
                {
                    on_top += 1;
                }
            }
        }
        if outside + on_top > 0 {
            return Err(RunFailure::Preparation(format!(
                "{outside} grains ended outside the container and {on_top} on the intruder's top"
            )));
        }
        Ok(())
    }

    fn record_step(&mut self) {
        self.particle_steps += self.sim.particles.len() as u64;
        let phase = self.phase;
        match self.timings.last_mut() {
            Some((p, t)) if *p == phase => t.steps += 1,
            _ => self.timings.push((
                phase,
                PhaseTiming {
                    steps: 1,
                    wall_seconds: 0.0,
                },
            )),
        }
    }

    fn add_wall_time(&mut self, seconds: f64) {
        let phase = self.phase;
        match self.timings.last_mut() {
            Some((p, t)) if *p == phase => t.wall_seconds += seconds,
            _ => self.timings.push((
                phase,
                PhaseTiming {
                    steps: 0,
                    wall_seconds: seconds,
                },
            )),
        }
    }

    fn flush_bin(&mut self) {
        if self.bin_steps == 0 {
            return;
        }
        let n = self.bin_steps as f64;
        self.fdr.push(FdrSample {
            depth: (self.bin_index as f64 + 0.5) * self.scene.fdr_interval,
            force: self.bin_sums[0] / n,
            force_bottom: self.bin_sums[1] / n,
            force_side: self.bin_sums[2] / n,
            force_rim: self.bin_sums[3] / n,
            force_lateral: self.bin_sums[4] / n,
            steps: self.bin_steps,
        });
        self.bin_sums = [0.0; 5];
        self.bin_steps = 0;
    }

    /// The depth reached in penetration so far \[m\].
    pub fn depth(&self) -> f64 {
        if self.phase == Phase::Penetrate || self.phase == Phase::Done {
            (self.sim.step_count - self.penetration_start_step) as f64
                * self.sim.numerics.dt
                * self.scene.intruder_speed
        } else {
            0.0
        }
    }

    fn begin_penetration(&mut self) {
        let speed = self.scene.intruder_speed;
        if let Some(body) = &mut self.sim.intruder {
            body.velocity = [0.0, 0.0, -speed];
            self.intruder_start = body.bottom_centre[2];
        }
        self.sim.start_intruder_motion();
        self.penetration_start_step = self.sim.step_count;
        self.phase = Phase::Penetrate;
    }

    /// Phase logic executed before each step.
    fn before_step(&mut self) -> Result<(), RunFailure> {
        match self.phase {
            Phase::Pour => {
                if self.sim.step_count >= self.next_batch_step {
                    if self.sim.grain_count() < self.grains_target {
                        if self.insert_batch() {
                            self.next_batch_step =
                                self.sim.step_count + self.batch_interval_steps();
                        } else {
                            self.next_batch_step =
                                self.sim.step_count + self.batch_interval_steps() / 4 + 1;
                            if self.sim.step_count
                                > 50 * self.batch_interval_steps()
                                    * (self.grains_target as u64 / 100 + 1)
                            {
                                return Err(RunFailure::Preparation(
                                    "the container is too short to pour the bed in layers".into(),
                                ));
                            }
                        }
                    } else {
                        if self.kinetic_reference == 0.0 {
                            self.kinetic_reference =
                                self.sim.kinetic_energy().max(f64::MIN_POSITIVE);
                        }
                        self.settle_start_step = self.sim.step_count;
                        self.phase = Phase::Settle;
                    }
                }
            }
            Phase::Settle => {
                let elapsed = self.sim.step_count - self.settle_start_step;
                if elapsed % SETTLE_CHECK_INTERVAL == 0 && elapsed > 0 {
                    let kinetic = self.sim.kinetic_energy();
                    let converged =
                        kinetic < self.scene.settle_energy_ratio * self.kinetic_reference;
                    let capped =
                        elapsed as f64 * self.sim.numerics.dt >= self.scene.settle_time_cap;
                    if converged || capped {
                        self.settle_converged = converged;
                        if capped && !converged {
                            self.warnings.push(format!(
                                "settling stopped at the {:.2} s cap with kinetic energy {:.2e} of its post-pour value (criterion {:.0e})",
                                self.scene.settle_time_cap,
                                kinetic / self.kinetic_reference,
                                self.scene.settle_energy_ratio
                            ));
                        }
                        self.finish_settling(kinetic)?;
                    }
                }
            }
            Phase::Lower => match &self.sim.intruder {
                None => self.place_intruder_for_insertion(),
                Some(body) => {
                    if body.bottom_centre[2] <= self.intruder_start {
                        self.begin_penetration();
                    }
                }
            },
            Phase::Penetrate | Phase::Done => {}
        }
        Ok(())
    }

    /// The next μ_prep, or an error when the target cannot be reached.
    fn next_packing_try(&self, target: f64) -> Result<f64, RunFailure> {
        let tries = &self.packing.tries;
        if tries.len() == 1 {
            return Ok(PACKING_FRICTION_MAX);
        }
        let psi_dense = tries[0].1;
        let psi_loose = tries[1].1;
        let describe = || {
            tries
                .iter()
                .map(|(m, p)| format!("μ_prep {m:.4} → ψ {p:.4}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        if target > psi_dense + self.scene.packing_tolerance
            || target < psi_loose - self.scene.packing_tolerance
        {
            return Err(RunFailure::Preparation(format!(
                "packing fraction {target} is outside the reachable range [{psi_loose:.4}, {psi_dense:.4}] (μ_prep {PACKING_FRICTION_MAX} to 0; tries: {})",
                describe()
            )));
        }
        if tries.len() >= MAX_PACKING_TRIES {
            let best = tries
                .iter()
                .min_by(|a, b| {
                    (a.1 - target)
                        .abs()
                        .partial_cmp(&(b.1 - target).abs())
                        .unwrap()
                })
                .unwrap();
            return Err(RunFailure::Preparation(format!(
                "packing fraction {target} ± {} not reached in {MAX_PACKING_TRIES} preparations; closest ψ {:.4} at μ_prep {:.4} (tries: {})",
                self.scene.packing_tolerance,
                best.1,
                best.0,
                describe()
            )));
        }
        // Tightest bracket: the loosest try denser than the target and the densest looser one.
        // ψ(μ_prep) is steep near 0 and flat above ~0.5, roughly linear in s = √μ_prep: regula
        // falsi in s, with a bisection step whenever the last two tries fell on the same side.
        let above = tries
            .iter()
            .filter(|t| t.1 > target)
            .min_by(|a, b| a.1.partial_cmp(&b.1).unwrap())
            .copied()
            .unwrap_or(tries[0]);
        let below = tries
            .iter()
            .filter(|t| t.1 < target)
            .max_by(|a, b| a.1.partial_cmp(&b.1).unwrap())
            .copied()
            .unwrap_or(tries[1]);
        let (s_above, s_below) = (above.0.sqrt(), below.0.sqrt());
        let n = tries.len();
        let same_side = n >= 4 && (tries[n - 1].1 > target) == (tries[n - 2].1 > target);
        let s = if same_side {
            0.5 * (s_above + s_below)
        } else {
            let t = s_above + (target - above.1) * (s_below - s_above) / (below.1 - above.1);
            if t.is_finite() {
                t
            } else {
                0.5 * (s_above + s_below)
            }
        };
        let (lo, hi) = (s_above.min(s_below), s_above.max(s_below));
        Ok(s.clamp(lo + 0.02 * (hi - lo), hi - 0.02 * (hi - lo))
            .powi(2))
    }

    /// Starts a fresh preparation with pour friction `mu_prep`, keeping the search record,
    /// warnings and cost accounting.
    fn restart_preparation(&mut self, mu_prep: f64) {
        let mut fresh = SceneRun::new(self.scene.clone());
        fresh.sim.set_threads(self.sim.threads());
        fresh.sim.contact.grain_grain.sliding = mu_prep;
        fresh.packing = PackingSearch {
            stage: 0,
            mu_prep,
            tries: std::mem::take(&mut self.packing.tries),
        };
        fresh.warnings = std::mem::take(&mut self.warnings);
        fresh.timings = std::mem::take(&mut self.timings);
        fresh.particle_steps = self.particle_steps;
        *self = fresh;
    }

    fn finish_settling(&mut self, kinetic: f64) -> Result<(), RunFailure> {
        let d = self.scene.grain_diameter;
        let m = self.measure();
        if self.packing.stage == 0 {
            // Poured and settled with μ_prep: restore the job's friction and settle again.
            self.sim.contact.grain_grain.sliding = self.scene.friction_grain_grain;
            self.packing.stage = 1;
            self.settle_start_step = self.sim.step_count;
            self.phase = Phase::Settle;
            return Ok(());
        }
        if self.packing.stage == 1 {
            let target = self.scene.packing_fraction_target;
            self.packing.tries.push((self.packing.mu_prep, m.psi_core));
            if (m.psi_core - target).abs() <= self.scene.packing_tolerance {
                self.packing.stage = 2;
            } else {
                let next = self.next_packing_try(target)?;
                self.restart_preparation(next);
                return Ok(());
            }
        }
        match self.scene.protocol {
            Protocol::Paper => {
                let immersion = (m.surface_height - self.intruder_start) / d;
                let target = self.scene.immersion_target;
                if !(IMMERSION_ADJUST_BAND.0..=IMMERSION_ADJUST_BAND.1).contains(&immersion)
                    && self.adjustments < MAX_ADJUSTMENTS
                {
                    self.adjustments += 1;
                    if immersion < IMMERSION_ADJUST_BAND.0 {
                        let area = std::f64::consts::PI
                            * (0.25 * self.scene.container_diameter.powi(2)
                                - self.scene.intruder_radius().powi(2));
                        let grain_volume = self.scene.mean_grain_volume();
                        let extra = ((target - immersion) * d * area * m.psi_global.max(0.5)
                            / grain_volume)
                            .ceil() as usize;
                        self.grains_target = self.sim.grain_count() + extra.max(1);
                        self.next_batch_step = self.sim.step_count;
                        self.phase = Phase::Pour;
                    } else {
                        let cut = self.intruder_start + target * d;
                        let keep: Vec<bool> = self
                            .sim
                            .particles
                            .position
                            .iter()
                            .map(|p| p[2] <= cut)
                            .collect();
                        self.sim.retain_particles(&keep);
                        self.sim.invalidate_neighbours();
                        self.grains_target = self.sim.grain_count();
                        self.settle_start_step = self.sim.step_count;
                        self.phase = Phase::Settle;
                    }
                    return Ok(());
                }
                self.check_containment()?;
                let immersion = check_immersion(m.surface_height, self.intruder_start, d)
                    .map_err(RunFailure::Preparation)?;
                self.bed = Some(self.bed_summary(m, immersion, kinetic));
                self.begin_penetration();
            }
            Protocol::Insert => {
                // The intruder is placed at the first step of the Lower phase, from the job's own
                // scene: a shared bed ends here and is independent of the intruder.
                self.check_containment()?;
                self.bed = Some(self.bed_summary(m, self.scene.immersion_target, kinetic));
                self.phase = Phase::Lower;
            }
        }
        Ok(())
    }

    /// Protocol `insert`: places the intruder half a grain above the settled surface, moving
    /// down at a quarter of the penetration speed towards the start immersion.
    fn place_intruder_for_insertion(&mut self) {
        let d = self.scene.grain_diameter;
        let m = self.measure();
        self.intruder_start = m.surface_height - self.scene.immersion_target * d;
        self.sim.set_intruder(Intruder {
            bottom_centre: [0.0, 0.0, m.surface_height + 0.5 * d],
            radius: self.scene.intruder_radius(),
            length: self.scene.intruder_length,
            velocity: [0.0, 0.0, -0.25 * self.scene.intruder_speed],
        });
        self.sim.start_intruder_motion();
        if let Some(bed) = &mut self.bed {
            bed.measurement = m;
            bed.intruder_start = self.intruder_start;
        }
    }

    /// Continues a prepared bed (a checkpoint taken when preparation ended) as the job
    /// `scene`, which may differ from the bed's only in what does not shape the bed (speed,
    /// target depth, FDR interval; and for protocol `insert` the intruder and its friction).
    pub fn adopt_scene(&mut self, scene: SceneDescription) -> Result<(), String> {
        let at_start = self.phase == Phase::Lower && self.sim.intruder.is_none()
            || self.phase == Phase::Penetrate && self.sim.step_count == self.penetration_start_step;
        if !at_start {
            return Err(format!(
                "the bed checkpoint is in phase {}, not at the end of preparation",
                self.phase.name()
            ));
        }
        self.scene = scene;
        self.sim.numerics.max_speed = 20.0 + 10.0 * self.scene.intruder_speed;
        match self.phase {
            Phase::Penetrate => {
                self.sim.contact.grain_intruder.sliding = self.scene.friction_grain_intruder;
                self.begin_penetration();
            }
            _ => {
                self.sim.intruder = None;
                self.sim.intruder_motion = None;
                self.sim.contact.grain_intruder.sliding = self.scene.friction_grain_intruder;
            }
        }
        Ok(())
    }

    fn bed_summary(&self, measurement: BedMeasurement, immersion: f64, kinetic: f64) -> BedSummary {
        BedSummary {
            measurement,
            intruder_start: self.intruder_start,
            immersion,
            kinetic_reference: self.kinetic_reference,
            kinetic_final: kinetic,
            settle_converged: self.settle_converged,
            adjustments: self.adjustments,
            packing_tries: self.packing.tries.clone(),
        }
    }

    fn after_step(&mut self) {
        if self.phase != Phase::Penetrate {
            return;
        }
        let depth = self.depth();
        let bin = (depth / self.scene.fdr_interval * (1.0 - 1e-12)).floor() as u64;
        if bin != self.bin_index {
            self.flush_bin();
            self.bin_index = bin;
        }
        let load = &self.sim.intruder_load;
        let lateral = (load.total_force[0].powi(2) + load.total_force[1].powi(2)).sqrt();
        self.bin_sums[0] += load.total_force[2];
        self.bin_sums[1] += load.bottom_force[2];
        self.bin_sums[2] += load.side_force[2];
        self.bin_sums[3] += load.rim_force[2];
        self.bin_sums[4] += lateral;
        self.bin_steps += 1;
        if self.sim.step_count - self.penetration_start_step >= self.scene.penetration_steps() {
            self.flush_bin();
            self.phase = Phase::Done;
        }
    }

    /// The next sampling depth, if the coming step reaches it.
    fn field_depth_due(&self, control: &RunControl) -> Option<f64> {
        let sampler = control.field_sampler.as_ref()?;
        if self.phase != Phase::Penetrate {
            return None;
        }
        let next = *sampler.depths.get(self.field_frames.len())?;
        let depth_after = (self.sim.step_count + 1 - self.penetration_start_step) as f64
            * self.sim.numerics.dt
            * self.scene.intruder_speed;
        (depth_after >= next).then_some(depth_after)
    }

    fn progress(&self, rate: f64) -> Progress {
        let phase_fraction = match self.phase {
            Phase::Pour => self.sim.particles.len() as f64 / self.grains_target.max(1) as f64,
            Phase::Settle => {
                let ratio =
                    self.sim.kinetic_energy() / self.kinetic_reference.max(f64::MIN_POSITIVE);
                (ratio.max(1e-300).log10() / self.scene.settle_energy_ratio.log10()).clamp(0.0, 1.0)
            }
            Phase::Lower => 0.0,
            Phase::Penetrate | Phase::Done => (self.depth() / self.scene.target_depth).min(1.0),
        };
        Progress {
            phase: self.phase,
            phase_fraction,
            depth: self.depth(),
            target_depth: self.scene.target_depth,
            grains: self.sim.particles.len(),
            step: self.sim.step_count,
            particle_steps_per_second: rate,
        }
    }

    /// Advances until done, cancelled or failed.
    pub fn run(&mut self, control: &mut RunControl) -> Result<RunStatus, RunFailure> {
        let mut last_report = Instant::now();
        let mut last_checkpoint = Instant::now();
        let mut window_start = Instant::now();
        let mut window_particle_steps = 0u64;
        let mut phase_clock = Instant::now();
        let mut steps_this_call = 0u64;
        while self.phase != Phase::Done {
            if control.cancel.load(Ordering::Relaxed)
                || control
                    .stop_after_steps
                    .is_some_and(|limit| steps_this_call >= limit)
            {
                self.add_wall_time(phase_clock.elapsed().as_secs_f64());
                if let Some((path, _)) = control.checkpoint {
                    self.save(path)?;
                    self.notify_checkpoint(control);
                }
                return Ok(RunStatus::Interrupted);
            }
            let threads = control.threads.load(Ordering::Relaxed);
            if threads != self.sim.threads() {
                self.sim.set_threads(threads);
            }
            let phase_before = self.phase;
            self.before_step()?;
            if self.phase != phase_before {
                self.phase_ended(phase_before, &mut phase_clock, control)?;
                if control.stop_at_preparation_end
                    && matches!(self.phase, Phase::Penetrate | Phase::Lower)
                {
                    let bed = self
                        .bed
                        .clone()
                        .ok_or_else(|| RunFailure::Preparation("no bed summary".into()))?;
                    return Ok(RunStatus::BedReady(Box::new(bed)));
                }
            }
            let sample_depth = self.field_depth_due(control);
            self.sim.record_boundary_contacts = sample_depth.is_some();
            self.sim.step().map_err(RunFailure::Kernel)?;
            self.record_step();
            if let (Some(depth), Some(sampler)) = (sample_depth, control.field_sampler.as_mut()) {
                self.sim.record_boundary_contacts = false;
                let frame = (sampler.sample)(&self.sim, depth);
                self.field_frames.push(frame);
            }
            let phase_before = self.phase;
            self.after_step();
            if self.phase != phase_before {
                self.phase_ended(phase_before, &mut phase_clock, control)?;
            }
            steps_this_call += 1;
            window_particle_steps += self.sim.particles.len() as u64;
            if last_report.elapsed() >= Duration::from_secs(1) {
                let rate = window_particle_steps as f64 / window_start.elapsed().as_secs_f64();
                (control.progress)(&self.progress(rate));
                last_report = Instant::now();
                window_start = Instant::now();
                window_particle_steps = 0;
            }
            if let Some((path, every)) = control.checkpoint {
                if last_checkpoint.elapsed() >= every {
                    self.add_wall_time(phase_clock.elapsed().as_secs_f64());
                    phase_clock = Instant::now();
                    self.save(path)?;
                    self.notify_checkpoint(control);
                    last_checkpoint = Instant::now();
                }
            }
        }
        let speed = self.scene.intruder_speed;
        let critical = self.scene.critical_speed();
        if speed > critical {
            self.warnings.push(format!(
                "intruder speed {:.2} cm/s exceeds the quasi-static limit v_c = √(2gd)/10 = {:.2} cm/s",
                speed * 100.0,
                critical * 100.0
            ));
        }
        if self.sim.diagnostics.max_stiffness_number > super::timestep::STIFFNESS_WARNING {
            self.warnings.push(format!(
                "largest dt·√(k/m*) over contacts reached {:.2} (warning above {}; Verlet limit 2)",
                self.sim.diagnostics.max_stiffness_number,
                super::timestep::STIFFNESS_WARNING
            ));
        }
        let bed = self
            .bed
            .clone()
            .ok_or_else(|| RunFailure::Preparation("no bed summary".into()))?;
        Ok(RunStatus::Finished(Box::new(JobResult {
            fdr: self.fdr.clone(),
            field_frames: self.field_frames.clone(),
            bed,
            warnings: self.warnings.clone(),
            timings: self.timings.clone(),
            particle_steps: self.particle_steps,
            steps: self.sim.step_count,
            max_overlap_fraction: self.sim.diagnostics.max_overlap_fraction,
            max_stiffness_number: self.sim.diagnostics.max_stiffness_number,
        })))
    }

    fn phase_ended(
        &mut self,
        ended: Phase,
        clock: &mut Instant,
        control: &mut RunControl,
    ) -> Result<(), RunFailure> {
        let seconds = clock.elapsed().as_secs_f64();
        match self.timings.iter_mut().rev().find(|(p, _)| *p == ended) {
            Some((_, t)) => t.wall_seconds += seconds,
            None => self.timings.push((
                ended,
                PhaseTiming {
                    steps: 0,
                    wall_seconds: seconds,
                },
            )),
        }
        *clock = Instant::now();
        if let Some((path, _)) = control.checkpoint {
            if self.phase != Phase::Done {
                self.save(path)?;
                self.notify_checkpoint(control);
            }
        }
        Ok(())
    }

    fn notify_checkpoint(&self, control: &mut RunControl) {
        let phase = self.phase.name();
        let step = self.sim.step_count;
        if let Some(callback) = control.on_checkpoint.as_mut() {
            callback(phase, step);
        }
    }

    /// Writes the whole run state atomically.
    pub fn save(&self, path: &Path) -> Result<(), RunFailure> {
        let mut w = StateWriter::default();
        write_scene(&mut w, &self.scene);
        self.sim.save_state(&mut w);
        w.u8(self.phase.code());
        w.bytes.extend_from_slice(&self.rng.get_seed());
        let word = self.rng.get_word_pos();
        w.u64(word as u64);
        w.u64((word >> 64) as u64);
        w.u64(self.grains_target as u64);
        w.u64(self.next_batch_step);
        w.f64(self.kinetic_reference);
        w.u64(self.settle_start_step);
        w.bool(self.settle_converged);
        w.u32(self.adjustments);
        w.f64(self.intruder_start);
        w.u64(self.penetration_start_step);
        w.u64(self.bin_index);
        for x in self.bin_sums {
            w.f64(x);
        }
        w.u32(self.bin_steps);
        w.u64(self.fdr.len() as u64);
        for s in &self.fdr {
            for x in [
                s.depth,
                s.force,
                s.force_bottom,
                s.force_side,
                s.force_rim,
                s.force_lateral,
            ] {
                w.f64(x);
            }
            w.u32(s.steps);
        }
        w.bool(self.bed.is_some());
        if let Some(b) = &self.bed {
            let m = &b.measurement;
            w.f64(m.surface_height);
            w.bool(m.surface_height_footprint.is_some());
            w.f64(m.surface_height_footprint.unwrap_or(0.0));
            w.f64(m.psi_global);
            w.f64(m.psi_core);
            w.u64(m.grains as u64);
            for x in [
                b.intruder_start,
                b.immersion,
                b.kinetic_reference,
                b.kinetic_final,
            ] {
                w.f64(x);
            }
            w.bool(b.settle_converged);
            w.u32(b.adjustments);
        }
        w.u64(self.warnings.len() as u64);
        for s in &self.warnings {
            w.str(s);
        }
        w.u64(self.timings.len() as u64);
        for (p, t) in &self.timings {
            w.u8(p.code());
            w.u64(t.steps);
            w.f64(t.wall_seconds);
        }
        w.u64(self.particle_steps);
        w.u8(self.packing.stage);
        w.f64(self.packing.mu_prep);
        write_pairs(&mut w, &self.packing.tries);
        if let Some(b) = &self.bed {
            write_pairs(&mut w, &b.packing_tries);
        }
        // Optional trailing section (absent in checkpoints written before field sampling).
        w.u64(self.field_frames.len() as u64);
        for frame in &self.field_frames {
            w.u8s(frame);
        }
        checkpoint::write_file(path, "scene-run", super::MODEL_VERSION, &w.bytes)?;
        Ok(())
    }

    /// Restores a run from [`SceneRun::save`]; refuses checkpoints of another kernel model.
    pub fn load(path: &Path) -> Result<SceneRun, RunFailure> {
        let (_, payload, format) = checkpoint::read_file(path, super::MODEL_VERSION)?;
        let mut r = StateReader::new(&payload);
        r.format = format;
        let scene = read_scene(&mut r)?;
        let sim = Simulation::load_state(&mut r)?;
        let phase = Phase::from_code(r.u8()?);
        let mut seed = [0u8; 32];
        for b in seed.iter_mut() {
            *b = r.u8()?;
        }
        let low = r.u64()? as u128;
        let high = r.u64()? as u128;
        let mut rng = ChaCha8Rng::from_seed(seed);
        rng.set_word_pos(low | (high << 64));
        let mut run = SceneRun {
            scene,
            sim,
            phase,
            rng,
            grains_target: r.u64()? as usize,
            next_batch_step: r.u64()?,
            kinetic_reference: r.f64()?,
            settle_start_step: r.u64()?,
            settle_converged: r.bool()?,
            adjustments: r.u32()?,
            intruder_start: r.f64()?,
            penetration_start_step: r.u64()?,
            bin_index: r.u64()?,
            bin_sums: [r.f64()?, r.f64()?, r.f64()?, r.f64()?, r.f64()?],
            bin_steps: r.u32()?,
            fdr: Vec::new(),
            bed: None,
            warnings: Vec::new(),
            timings: Vec::new(),
            particle_steps: 0,
            packing: PackingSearch::default(),
            field_frames: Vec::new(),
        };
        let n = r.u64()? as usize;
        for _ in 0..n {
            run.fdr.push(FdrSample {
                depth: r.f64()?,
                force: r.f64()?,
                force_bottom: r.f64()?,
                force_side: r.f64()?,
                force_rim: r.f64()?,
                force_lateral: r.f64()?,
                steps: r.u32()?,
            });
        }
        if r.bool()? {
            let surface_height = r.f64()?;
            let has_footprint = r.bool()?;
            let footprint = r.f64()?;
            let measurement = BedMeasurement {
                surface_height,
                surface_height_footprint: has_footprint.then_some(footprint),
                psi_global: r.f64()?,
                psi_core: r.f64()?,
                grains: r.u64()? as usize,
            };
            run.bed = Some(BedSummary {
                measurement,
                intruder_start: r.f64()?,
                immersion: r.f64()?,
                kinetic_reference: r.f64()?,
                kinetic_final: r.f64()?,
                settle_converged: r.bool()?,
                adjustments: r.u32()?,
                packing_tries: Vec::new(),
            });
        }
        let n = r.u64()? as usize;
        for _ in 0..n {
            run.warnings.push(r.str()?);
        }
        let n = r.u64()? as usize;
        for _ in 0..n {
            let p = Phase::from_code(r.u8()?);
            run.timings.push((
                p,
                PhaseTiming {
                    steps: r.u64()?,
                    wall_seconds: r.f64()?,
                },
            ));
        }
        run.particle_steps = r.u64()?;
        run.packing = PackingSearch {
            stage: r.u8()?,
            mu_prep: r.f64()?,
            tries: read_pairs(&mut r)?,
        };
        if let Some(b) = &mut run.bed {
            b.packing_tries = read_pairs(&mut r)?;
        }
        if !r.at_end() {
            let n = r.u64()? as usize;
            for _ in 0..n {
                run.field_frames.push(r.u8s()?);
            }
        }
        Ok(run)
    }
}

fn write_pairs(w: &mut StateWriter, pairs: &[(f64, f64)]) {
    w.u64(pairs.len() as u64);
    for (a, b) in pairs {
        w.f64(*a);
        w.f64(*b);
    }
}

fn read_pairs(r: &mut StateReader) -> Result<Vec<(f64, f64)>, CheckpointError> {
    let n = r.u64()? as usize;
    (0..n).map(|_| Ok((r.f64()?, r.f64()?))).collect()
}

fn write_scene(w: &mut StateWriter, s: &SceneDescription) {
    for x in [
        s.container_diameter,
        s.container_height,
        s.bed_height,
        s.intruder_diameter,
        s.intruder_length,
        s.grain_diameter,
        s.material.density,
        s.material.shear_modulus,
        s.material.poisson_ratio,
        s.material.restitution,
        s.friction_grain_grain,
        s.friction_grain_intruder,
        s.friction_grain_wall,
        s.rolling_friction,
        s.rolling_friction_wall,
        s.intruder_speed,
        s.target_depth,
        s.dt_fraction,
        s.immersion_target,
        s.fdr_interval,
        s.settle_energy_ratio,
        s.settle_time_cap,
        s.skin_fraction,
        s.packing_fraction_target,
        s.packing_tolerance,
    ] {
        w.f64(x);
    }
    w.u8((s.rolling_model == RollingModel::RelativeCdt) as u8);
    w.u8((s.protocol == Protocol::Insert) as u8);
    w.u64(s.seed);
    // Format 2: shape and size distribution.
    w.u8(match s.grain_shape {
        GrainShape::Sphere => 0,
        GrainShape::Dimer => 1,
        GrainShape::Trimer => 2,
    });
    match &s.size_distribution {
        None => w.u8(0),
        Some(SizeDistribution::Mono { diameter }) => {
            w.u8(1);
            w.f64(*diameter);
        }
        Some(SizeDistribution::TruncatedGaussian { mean, sd, min, max }) => {
            w.u8(2);
            for x in [*mean, *sd, *min, *max] {
                w.f64(x);
            }
        }
        Some(SizeDistribution::Discrete {
            diameters,
            fractions,
        }) => {
            w.u8(3);
            w.f64s(diameters);
            w.f64s(fractions);
        }
    }
}

fn read_scene(r: &mut StateReader) -> Result<SceneDescription, CheckpointError> {
    let mut v = [0.0; 25];
    for x in v.iter_mut() {
        *x = r.f64()?;
    }
    Ok(SceneDescription {
        container_diameter: v[0],
        container_height: v[1],
        bed_height: v[2],
        intruder_diameter: v[3],
        intruder_length: v[4],
        grain_diameter: v[5],
        material: super::params::GrainMaterial {
            density: v[6],
            shear_modulus: v[7],
            poisson_ratio: v[8],
            restitution: v[9],
        },
        friction_grain_grain: v[10],
        friction_grain_intruder: v[11],
        friction_grain_wall: v[12],
        rolling_friction: v[13],
        rolling_friction_wall: v[14],
        intruder_speed: v[15],
        target_depth: v[16],
        dt_fraction: v[17],
        immersion_target: v[18],
        fdr_interval: v[19],
        settle_energy_ratio: v[20],
        settle_time_cap: v[21],
        skin_fraction: v[22],
        packing_fraction_target: v[23],
        packing_tolerance: v[24],
        rolling_model: if r.u8()? == 1 {
            RollingModel::RelativeCdt
        } else {
            RollingModel::OwnSpin
        },
        protocol: if r.u8()? == 1 {
            Protocol::Insert
        } else {
            Protocol::Paper
        },
        seed: r.u64()?,
        grain_shape: GrainShape::Sphere,
        size_distribution: None,
    })
    .and_then(|mut scene| {
        if r.format >= 2 {
            scene.grain_shape = match r.u8()? {
                1 => GrainShape::Dimer,
                2 => GrainShape::Trimer,
                _ => GrainShape::Sphere,
            };
            scene.size_distribution = match r.u8()? {
                1 => Some(SizeDistribution::Mono { diameter: r.f64()? }),
                2 => Some(SizeDistribution::TruncatedGaussian {
                    mean: r.f64()?,
                    sd: r.f64()?,
                    min: r.f64()?,
                    max: r.f64()?,
                }),
                3 => Some(SizeDistribution::Discrete {
                    diameters: r.f64s()?,
                    fractions: r.f64s()?,
                }),
                _ => None,
            };
        }
        Ok(scene)
    })
}
