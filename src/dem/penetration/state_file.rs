//! The run's checkpoint: kernel state plus every field of the state machine, so a run restored
//! in a new process continues bitwise identically. Format 4 is the serde form of [`RunState`]
//! (postcard), format 5 the same followed by [`AddedInFormat5`], format 6 followed by that and
//! [`AddedInFormat6`] (older files read as the total-energy settle criterion, the only one
//! there was); formats 1–3 are read by
//! [`super::legacy_state`].

use super::super::checkpoint::{self, KernelState, FIRST_SERDE_FORMAT};
use super::super::scene::SettleEnergy;
use super::super::simulation::{EnergyAccount, Simulation};
use super::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::borrow::Cow;
use std::path::Path;

/// Everything a run checkpoint holds, in the order it is written: borrowed when saving, owned
/// when loading. The CPU-clock mark is not in it (each process restarts it).
#[derive(Serialize, Deserialize)]
struct RunState<'a> {
    scene: Cow<'a, SceneDescription>,
    kernel: KernelState<'a>,
    phase: Phase,
    rng_seed: [u8; 32],
    rng_word_pos: u128,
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
    fdr: Cow<'a, [FdrSample]>,
    bed: Cow<'a, Option<BedSummary>>,
    warnings: Cow<'a, [String]>,
    timings: Cow<'a, [(Phase, PhaseTiming)]>,
    particle_steps: u64,
    packing: Cow<'a, PackingSearch>,
    field_frames: Cow<'a, [Vec<u8>]>,
}

/// What format 5 appended to the format-4 state: the energy books of the penetration.
#[derive(Serialize, Deserialize, Default)]
struct AddedInFormat5<'a> {
    energy: Cow<'a, Option<EnergyAccount>>,
}

/// What format 6 appended after format 5's additions: the scene's settle criterion.
#[derive(Serialize, Deserialize, Default)]
struct AddedInFormat6 {
    settle_energy: SettleEnergy,
}

impl SceneRun {
    /// Writes the whole run state atomically.
    pub fn save(&self, path: &Path) -> Result<(), RunFailure> {
        let state = RunState {
            scene: Cow::Borrowed(&self.scene),
            kernel: self.sim.kernel_state(),
            phase: self.phase,
            rng_seed: self.rng.get_seed(),
            rng_word_pos: self.rng.get_word_pos(),
            grains_target: self.grains_target,
            next_batch_step: self.next_batch_step,
            kinetic_reference: self.kinetic_reference,
            settle_start_step: self.settle_start_step,
            settle_converged: self.settle_converged,
            adjustments: self.adjustments,
            intruder_start: self.intruder_start,
            penetration_start_step: self.penetration_start_step,
            bin_index: self.bin_index,
            bin_sums: self.bin_sums,
            bin_steps: self.bin_steps,
            fdr: Cow::Borrowed(&self.fdr),
            bed: Cow::Borrowed(&self.bed),
            warnings: Cow::Borrowed(&self.warnings),
            timings: Cow::Borrowed(&self.timings),
            particle_steps: self.particle_steps,
            packing: Cow::Borrowed(&self.packing),
            field_frames: Cow::Borrowed(&self.field_frames),
        };
        let added = AddedInFormat5 {
            energy: Cow::Owned(self.sim.energy_account().cloned()),
        };
        let added_6 = AddedInFormat6 {
            settle_energy: self.scene.settle_energy,
        };
        let payload = checkpoint::encode(&(state, added, added_6));
        checkpoint::write_file(path, "scene-run", super::super::MODEL_VERSION, &payload)?;
        Ok(())
    }

    /// Restores a run from [`SceneRun::save`] (or a file of formats 1–3); refuses checkpoints
    /// of another kernel model.
    pub fn load(path: &Path) -> Result<SceneRun, RunFailure> {
        let (_, payload, format) = checkpoint::read_file(path, super::super::MODEL_VERSION)?;
        let mut run = if format >= 6 {
            let (state, added, added_6): (RunState, AddedInFormat5, AddedInFormat6) =
                checkpoint::decode(&payload)?;
            let mut run = SceneRun::from_state(state);
            run.sim.set_energy_account(added.energy.into_owned());
            run.scene.settle_energy = added_6.settle_energy;
            run
        } else if format == 5 {
            let (state, added): (RunState, AddedInFormat5) = checkpoint::decode(&payload)?;
            let mut run = SceneRun::from_state(state);
            run.sim.set_energy_account(added.energy.into_owned());
            run
        } else if format >= FIRST_SERDE_FORMAT {
            // Written before the energy books existed: a penetration resumed from it keeps no
            // books (its balance would miss the steps before the checkpoint).
            SceneRun::from_state(checkpoint::decode(&payload)?)
        } else {
            SceneRun::load_legacy(&payload, format)?
        };
        // The overlap limit is this build's, not the one the file was written under (beds
        // prepared under the old 0.3 r limit continue under today's).
        run.sim.numerics.max_overlap_fraction = super::super::params::DEFAULT_MAX_OVERLAP_FRACTION;
        Ok(run)
    }

    fn from_state(s: RunState<'_>) -> SceneRun {
        let mut rng = ChaCha8Rng::from_seed(s.rng_seed);
        rng.set_word_pos(s.rng_word_pos);
        SceneRun {
            scene: s.scene.into_owned(),
            sim: Simulation::from_kernel_state(s.kernel),
            phase: s.phase,
            rng,
            grains_target: s.grains_target,
            next_batch_step: s.next_batch_step,
            kinetic_reference: s.kinetic_reference,
            settle_start_step: s.settle_start_step,
            settle_converged: s.settle_converged,
            adjustments: s.adjustments,
            intruder_start: s.intruder_start,
            penetration_start_step: s.penetration_start_step,
            bin_index: s.bin_index,
            bin_sums: s.bin_sums,
            bin_steps: s.bin_steps,
            fdr: s.fdr.into_owned(),
            bed: s.bed.into_owned(),
            warnings: s.warnings.into_owned(),
            timings: s.timings.into_owned(),
            cpu_mark: None,
            particle_steps: s.particle_steps,
            packing: s.packing.into_owned(),
            field_frames: s.field_frames.into_owned(),
        }
    }
}
