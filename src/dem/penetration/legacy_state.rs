//! Readers of run checkpoints of formats 1–3 (the scene and the state machine written field by
//! field, floats by position); format 4 is serde ([`super::state_file`]). Unknown codes are
//! errors here too: a file these readers cannot place is damaged, not a default.

use super::super::checkpoint::legacy::{self, StateReader};
use super::super::checkpoint::CheckpointError;
use super::super::measure::BedMeasurement;
use super::super::params::RollingModel;
use super::super::scene::{Protocol, SceneDescription};
use super::super::shapes::GrainShape;
use super::super::size_distribution::SizeDistribution;
use super::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn phase_of(r: &mut StateReader) -> Result<Phase, CheckpointError> {
    let position = r.position();
    match r.u8()? {
        0 => Ok(Phase::Pour),
        1 => Ok(Phase::Settle),
        2 => Ok(Phase::Lower),
        3 => Ok(Phase::Penetrate),
        4 => Ok(Phase::Done),
        _ => Err(CheckpointError::Malformed(position)),
    }
}

impl SceneRun {
    /// Reads a run checkpoint's payload of format 1–3.
    pub(super) fn load_legacy(payload: &[u8], format: u32) -> Result<SceneRun, RunFailure> {
        let mut r = StateReader::new(payload, format);
        let scene = read_scene(&mut r)?;
        let sim = legacy::load_simulation(&mut r)?;
        let phase = phase_of(&mut r)?;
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
            let p = phase_of(&mut r)?;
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

fn read_pairs(r: &mut StateReader) -> Result<Vec<(f64, f64)>, CheckpointError> {
    let n = r.u64()? as usize;
    (0..n).map(|_| Ok((r.f64()?, r.f64()?))).collect()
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
        settle_energy: super::super::scene::SettleEnergy::Total,
        skin_fraction: v[22],
        packing_fraction_target: v[23],
        packing_tolerance: v[24],
        rolling_model: match r.u8()? {
            0 => RollingModel::OwnSpin,
            1 => RollingModel::RelativeCdt,
            _ => return Err(CheckpointError::Malformed(r.position())),
        },
        protocol: match r.u8()? {
            0 => Protocol::Paper,
            1 => Protocol::Insert,
            _ => return Err(CheckpointError::Malformed(r.position())),
        },
        seed: r.u64()?,
        grain_shape: GrainShape::Sphere,
        size_distribution: None,
        penetration_dt_fraction: None,
    })
    .and_then(|mut scene| {
        if r.format >= 2 {
            scene.grain_shape = match r.u8()? {
                0 => GrainShape::Sphere,
                1 => GrainShape::Dimer,
                2 => GrainShape::Trimer,
                _ => return Err(CheckpointError::Malformed(r.position())),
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
                0 => None,
                _ => return Err(CheckpointError::Malformed(r.position())),
            };
        }
        if r.format >= 3 {
            let fraction = r.f64()?;
            scene.penetration_dt_fraction = (fraction > 0.0).then_some(fraction);
        }
        Ok(scene)
    })
}

#[cfg(test)]
mod tests {
    //! Formats 1 and 2 differ from 3 only by sections they lack, so a format-3 file of today's
    //! kernel model, cut back to their layout, is one of them (no build of the current model
    //! wrote format 1; see `checkpoint::legacy`).
    use super::*;

    fn fixture_payload() -> Vec<u8> {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/data/codecs/sphere-run-format3.ckpt");
        let (_, payload, format) =
            super::super::super::checkpoint::read_file(&path, super::super::super::MODEL_VERSION)
                .unwrap();
        assert_eq!(format, 3);
        payload
    }

    #[test]
    fn formats_1_and_2_read_the_same_run_as_format_3() {
        let v3 = fixture_payload();
        let mut r = StateReader::new(&v3, 3);
        let scene = read_scene(&mut r).unwrap();
        let scene_end = r.position();
        legacy::load_simulation(&mut r).unwrap();
        let sim_end = r.position();
        // A sphere scene without a size distribution: shape and distribution tag (2 bytes) and
        // the penetration dt (8) end the scene; no clumps: the clump flag (0) ends the kernel.
        assert!(scene.size_distribution.is_none() && scene.grain_shape == GrainShape::Sphere);
        assert_eq!(v3[sim_end - 1], 0);
        let v2 = [&v3[..scene_end - 8], &v3[scene_end..]].concat();
        let v1 = [
            &v3[..scene_end - 10],
            &v3[scene_end..sim_end - 1],
            &v3[sim_end..],
        ]
        .concat();
        let reference = SceneRun::load_legacy(&v3, 3).unwrap();
        for (format, payload) in [(2, v2), (1, v1)] {
            let run = SceneRun::load_legacy(&payload, format).unwrap();
            assert_eq!(run.scene, reference.scene, "format {format}");
            assert_eq!(run.sim.encode_state(), reference.sim.encode_state());
            assert_eq!(run.fdr, reference.fdr);
            assert_eq!(run.field_frames, reference.field_frames);
            assert_eq!(run.phase, reference.phase);
        }
        // An unknown phase code is an error, not the last phase.
        let mut bad = v3.clone();
        bad[sim_end] = 9;
        assert!(SceneRun::load_legacy(&bad, 3).is_err());
    }
}
