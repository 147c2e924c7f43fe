//! The run's checkpoint: kernel state plus every field of the state machine, so a run restored
//! in a new process continues bitwise identically.

use super::super::checkpoint::{self, CheckpointError, StateReader, StateWriter};
use super::super::measure::BedMeasurement;
use super::super::params::RollingModel;
use super::super::scene::{Protocol, SceneDescription};
use super::super::shapes::GrainShape;
use super::super::simulation::Simulation;
use super::super::size_distribution::SizeDistribution;
use super::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::path::Path;

impl SceneRun {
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
        // Optional trailing section (absent before cost records): the rest of each phase timing.
        w.u64(self.timings.len() as u64);
        for (_, t) in &self.timings {
            w.u64(t.particle_steps);
            w.f64(t.cpu_seconds);
            w.f64(t.field_frame_seconds);
        }
        checkpoint::write_file(path, "scene-run", super::super::MODEL_VERSION, &w.bytes)?;
        Ok(())
    }

    /// Restores a run from [`SceneRun::save`]; refuses checkpoints of another kernel model.
    pub fn load(path: &Path) -> Result<SceneRun, RunFailure> {
        let (_, payload, format) = checkpoint::read_file(path, super::super::MODEL_VERSION)?;
        let mut r = StateReader::new(&payload);
        r.format = format;
        let scene = read_scene(&mut r)?;
        let mut sim = Simulation::load_state(&mut r)?;
        // The overlap limit is this build's, not the one the file was written under (beds
        // prepared under the old 0.3 r limit continue under today's).
        sim.numerics.max_overlap_fraction = super::super::params::DEFAULT_MAX_OVERLAP_FRACTION;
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
            cpu_mark: None,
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
                    ..PhaseTiming::default()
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
        if !r.at_end() {
            let position = r.position();
            let n = r.u64()? as usize;
            if n != run.timings.len() {
                // As many cost records as phase timings, or the file is not one we wrote.
                return Err(RunFailure::Checkpoint(CheckpointError::Malformed(position)));
            }
            for (_, t) in run.timings.iter_mut() {
                t.particle_steps = r.u64()?;
                t.cpu_seconds = r.f64()?;
                t.field_frame_seconds = r.f64()?;
            }
        }
        Ok(run)
    }
}

pub(super) fn write_pairs(w: &mut StateWriter, pairs: &[(f64, f64)]) {
    w.u64(pairs.len() as u64);
    for (a, b) in pairs {
        w.f64(*a);
        w.f64(*b);
    }
}

pub(super) fn read_pairs(r: &mut StateReader) -> Result<Vec<(f64, f64)>, CheckpointError> {
    let n = r.u64()? as usize;
    (0..n).map(|_| Ok((r.f64()?, r.f64()?))).collect()
}

pub(super) fn write_scene(w: &mut StateWriter, s: &SceneDescription) {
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
    // Format 3: the penetration's own time step (0 = the preparation's).
    w.f64(s.penetration_dt_fraction.unwrap_or(0.0));
}

pub(super) fn read_scene(r: &mut StateReader) -> Result<SceneDescription, CheckpointError> {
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
        material: super::super::params::GrainMaterial {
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
        penetration_dt_fraction: None,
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
        if r.format >= 3 {
            let fraction = r.f64()?;
            scene.penetration_dt_fraction = (fraction > 0.0).then_some(fraction);
        }
        Ok(scene)
    })
}
