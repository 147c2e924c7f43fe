//! Running a [`SceneDescription`]: pour, settle, adjust the immersion, penetrate, record the FDR.
//!
//! The run is a resumable state machine ([`SceneRun`]): every field that shapes later steps —
//! kernel state, phase, RNG position, pour counters, the settle reference energy, the partial
//! FDR bin — is in its checkpoint, so a run restored in a new process continues bitwise
//! identically. Wall-clock time only decides *when* checkpoints and progress reports happen,
//! never what is computed.

use super::boundaries::{Intruder, Wall};
use super::checkpoint::CheckpointError;
use super::measure::BedMeasurement;
use super::params::{ContactParams, NumericsParams, SurfaceFriction};
use super::scene::{Protocol, SceneDescription, GRAVITY};
use super::simulation::{thread_cpu_seconds, EnergyBalance, KernelAbort, Simulation};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

mod diagnosis;
mod fdr;
mod legacy_state;
mod pour;
mod preparation;
mod state_file;

/// Lattice spacing of inserted grains, in diameters (jitter ±0.05 d keeps them apart).
const INSERT_SPACING: f64 = 1.15;
const INSERT_JITTER: f64 = 0.05;
const LAYERS_PER_BATCH: usize = 3;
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
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PackingSearch {
    /// 0: preparing with μ_prep; 1: re-settling with the job's μ; 2: accepted (or not controlled).
    pub stage: u8,
    pub mu_prep: f64,
    /// (μ_prep, ψ_core) of every finished try.
    pub tries: Vec<(f64, f64)>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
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
}

/// One FDR sample: averages over a depth interval of every step's intruder load.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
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

#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PhaseTiming {
    pub steps: u64,
    pub wall_seconds: f64,
    /// Grains × steps of the phase.
    pub particle_steps: u64,
    /// CPU time of the run's threads (its pool and the thread driving it) \[s\].
    pub cpu_seconds: f64,
    /// Wall time of the field frames taken in the phase (inside `wall_seconds`) \[s\].
    pub field_frame_seconds: f64,
}

impl PhaseTiming {
    /// Adds `other`'s counts and times to this one.
    pub fn add(&mut self, other: &PhaseTiming) {
        self.steps += other.steps;
        self.wall_seconds += other.wall_seconds;
        self.particle_steps += other.particle_steps;
        self.cpu_seconds += other.cpu_seconds;
        self.field_frame_seconds += other.field_frame_seconds;
    }
}

/// What the preparation produced.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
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
    /// The energy balance of the penetration (None when it resumed from a checkpoint written
    /// before the books existed).
    pub energy: Option<EnergyBalance>,
}

/// A run whose energy residual |R| exceeds this fraction of the intruder's work is flagged.
pub const ENERGY_RESIDUAL_WARNING: f64 = 0.01;

#[derive(Debug, thiserror::Error)]
pub enum RunFailure {
    #[error("numerical failure: {abort} — {context}")]
    Kernel {
        abort: KernelAbort,
        /// Where the run was and what to change (phase, depth, largest dt·ω, a remedy).
        context: String,
    },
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
    /// The disk (or quota) is full: no job can make progress until space is freed.
    pub fn is_storage_full(&self) -> bool {
        matches!(self, RunFailure::Checkpoint(CheckpointError::Io { source, .. })
            if crate::dem::checkpoint::is_storage_full(source))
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

impl<'a> RunControl<'a> {
    /// A control that runs to the end: no checkpoints, no step limit, no field frames.
    pub fn new(
        cancel: &'a AtomicBool,
        threads: &'a AtomicUsize,
        progress: &'a mut dyn FnMut(&Progress),
    ) -> RunControl<'a> {
        RunControl {
            cancel,
            threads,
            progress,
            checkpoint: None,
            stop_after_steps: None,
            on_checkpoint: None,
            stop_at_preparation_end: false,
            field_sampler: None,
        }
    }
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
    /// CPU clock of the run's threads when last read (not checkpointed: each process restarts it).
    cpu_mark: Option<f64>,
    particle_steps: u64,
    pub packing: PackingSearch,
    /// Frames returned by the [`FieldSampler`], in depth order.
    pub field_frames: Vec<Vec<u8>>,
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
            // One limit for every shape: clumps carry two to three times a sphere's load per
            // contact at the same bed stress and reach 0.4–0.5 r at G = 1 MPa.
            max_overlap_fraction: super::params::DEFAULT_MAX_OVERLAP_FRACTION,
            max_speed: 20.0 + 10.0 * scene.intruder_speed,
            spatial_sort_min_grains: super::params::DEFAULT_SPATIAL_SORT_MIN_GRAINS,
        };
        let mut sim = Simulation::new(contact, numerics);
        let container_radius = 0.5 * scene.container_diameter;
        for wall in Wall::cylindrical_container(container_radius) {
            sim.add_wall(wall);
        }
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
            cpu_mark: None,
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

    /// Per-phase steps, particle-steps, wall and CPU time so far (across restarts).
    pub fn timings(&self) -> &[(Phase, PhaseTiming)] {
        &self.timings
    }

    /// CPU seconds of the run's threads since the last call (0 on the first).
    fn cpu_since_mark(&mut self) -> f64 {
        let now = self.sim.pool_cpu_seconds().unwrap_or(0.0) + thread_cpu_seconds();
        let spent = self.cpu_mark.map_or(0.0, |mark| (now - mark).max(0.0));
        self.cpu_mark = Some(now);
        spent
    }

    fn add_wall_time(&mut self, seconds: f64) {
        let phase = self.phase;
        let cpu = self.cpu_since_mark();
        match self.timings.last_mut() {
            Some((p, t)) if *p == phase => {
                t.wall_seconds += seconds;
                t.cpu_seconds += cpu;
            }
            _ => self.timings.push((
                phase,
                PhaseTiming {
                    wall_seconds: seconds,
                    cpu_seconds: cpu,
                    ..PhaseTiming::default()
                },
            )),
        }
    }

    fn add_field_frame_time(&mut self, seconds: f64) {
        if let Some((_, t)) = self
            .timings
            .iter_mut()
            .rev()
            .find(|(p, _)| *p == Phase::Penetrate)
        {
            t.field_frame_seconds += seconds;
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
                let ratio = self.settle_kinetic() / self.kinetic_reference.max(f64::MIN_POSITIVE);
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
        self.cpu_since_mark();
        let mut steps_this_call = 0u64;
        // A bed run resumed from a checkpoint taken at the end of preparation (its runner died
        // before the bed was published) is already a bed: publish it, never run on into the
        // penetration (found by the random-kill test).
        if control.stop_at_preparation_end && matches!(self.phase, Phase::Penetrate | Phase::Lower)
        {
            if let Some((path, _)) = control.checkpoint {
                self.save(path)?;
                self.notify_checkpoint(control);
            }
            let bed = self
                .bed
                .clone()
                .ok_or_else(|| RunFailure::Preparation("no bed summary".into()))?;
            return Ok(RunStatus::BedReady(Box::new(bed)));
        }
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
            if let Err(abort) = self.sim.step() {
                return Err(RunFailure::Kernel {
                    context: self.failure_context(&abort),
                    abort,
                });
            }
            self.record_step();
            if let (Some(depth), Some(sampler)) = (sample_depth, control.field_sampler.as_mut()) {
                self.sim.record_boundary_contacts = false;
                let frame_clock = Instant::now();
                let frame = (sampler.sample)(&self.sim, depth);
                self.field_frames.push(frame);
                self.add_field_frame_time(frame_clock.elapsed().as_secs_f64());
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
        let fractions = [
            self.scene.dt_fraction,
            self.scene.penetration_dt_fraction.unwrap_or(0.0),
        ];
        if fractions
            .iter()
            .any(|f| *f > super::timestep::MAX_DT_FRACTION)
        {
            self.warnings.push(format!(
                "unsafe time step: preparation {} T_R, penetration {} T_R, above MAX_DT_FRACTION = {} (run for a convergence study; do not use its numbers as results)",
                self.scene.dt_fraction,
                self.scene.penetration_dt_fraction.unwrap_or(self.scene.dt_fraction),
                super::timestep::MAX_DT_FRACTION
            ));
        }
        let largest = self.sim.diagnostics.max_overlap_fraction;
        if largest > super::params::OVERLAP_WARNING_FRACTION {
            let stretched = super::params::HERTZ_STRETCHED_FRACTION;
            let [pairs, walls, intruder] = self.sim.overlap_histogram().classes(stretched);
            self.warnings.push(format!(
                "largest overlap {largest:.3} r (warning above {}, limit {}): Hertz theory is stretched; \
                 contacts beyond {stretched} r: {:.2} % grain–grain, {:.2} % grain–wall, {:.2} % grain–intruder \
                 (99.9th percentiles {:.3}, {:.3}, {:.3} r)",
                super::params::OVERLAP_WARNING_FRACTION,
                super::params::DEFAULT_MAX_OVERLAP_FRACTION,
                100.0 * pairs.above_warning,
                100.0 * walls.above_warning,
                100.0 * intruder.above_warning,
                pairs.p999,
                walls.p999,
                intruder.p999,
            ));
        }
        let warning = super::timestep::stiffness_warning(self.scene.material.restitution);
        if self.sim.diagnostics.max_stiffness_number > warning {
            self.warnings.push(format!(
                "largest dt·√(k/m*) over contacts reached {:.2} (warning above {warning:.2}, {} of the damped Verlet bound {:.2} at e = {}): the time step may be too coarse for the loaded contacts",
                self.sim.diagnostics.max_stiffness_number,
                super::timestep::STIFFNESS_WARNING_FRACTION,
                super::timestep::verlet_bound(self.scene.material.restitution),
                self.scene.material.restitution
            ));
        }
        let energy = self.sim.energy_balance();
        if let Some(b) = energy.filter(|b| b.relative_residual() > ENERGY_RESIDUAL_WARNING) {
            self.warnings.push(format!(
                "energy balance residual |R| = {:.2} % of the intruder's work (flagged above {} %): \
                 the integration lost track of {:.3e} J over the penetration; halve \
                 numerics.penetration_dt_fraction and compare",
                100.0 * b.relative_residual(),
                100.0 * ENERGY_RESIDUAL_WARNING,
                b.residual
            ));
        }
        let bed = self
            .bed
            .clone()
            .ok_or_else(|| RunFailure::Preparation("no bed summary".into()))?;
        Ok(RunStatus::Finished(Box::new(JobResult {
            energy,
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
        let cpu = self.cpu_since_mark();
        match self.timings.iter_mut().rev().find(|(p, _)| *p == ended) {
            Some((_, t)) => {
                t.wall_seconds += seconds;
                t.cpu_seconds += cpu;
            }
            None => self.timings.push((
                ended,
                PhaseTiming {
                    wall_seconds: seconds,
                    cpu_seconds: cpu,
                    ..PhaseTiming::default()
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
}
