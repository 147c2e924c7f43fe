//! One penetration or bed attempt on the blocking pool: resume from its checkpoint, start from
//! its prepared bed, or start fresh; run the kernel with checkpoints registered in the database
//! and field frames sampled; then turn what the run returned into the scheduler's outcome, with
//! the attempt's cost recorded whatever the outcome.

use super::{cost, field_depths, record_field_frame, record_from_result};
use crate::db::BedRecord;
use crate::dem::penetration::{
    BedSummary, FieldSampler, JobResult, RunControl, RunFailure, RunStatus, SceneRun,
};
use crate::dem::scene::SceneDescription;
use crate::dem::Simulation;
use crate::sched::{Event, ExecContext, ExecOutcome, JobProgress, JobTicket};
use crate::sweep::params::{bed_params_from_json, params_from_json, scene_from_params};
use std::sync::atomic::Ordering;
use std::time::Duration;

/// How an attempt began.
struct Start {
    run: SceneRun,
    /// For the attempt row: where the run came from, or why its checkpoint was not used.
    note: Option<String>,
    /// A checkpoint that could not be used: news for the person at the terminal too.
    checkpoint_problem: Option<String>,
    resumed_step: Option<i64>,
}

/// The run an attempt continues: its own checkpoint when that matches the job, else its
/// prepared bed (penetration jobs), else a fresh scene. A bed file that fails its checksum or
/// cannot be parsed is damaged, not the job: the scheduler moves it aside and prepares it again
/// (bitwise the same bed).
fn start_run(
    ticket: &JobTicket,
    scene: &SceneDescription,
    is_bed: bool,
) -> Result<Start, ExecOutcome> {
    let mut note = None;
    let mut checkpoint_problem = None;
    let mut resumed_step = None;
    let fresh = |note: &mut Option<String>| -> Result<SceneRun, (String, bool)> {
        use crate::dem::checkpoint::CheckpointError;
        match (&ticket.bed_path, is_bed) {
            (Some(bed), false) => {
                let mut run = SceneRun::load(bed).map_err(|e| {
                    let damaged = matches!(
                        e,
                        RunFailure::Checkpoint(
                            CheckpointError::Checksum { .. }
                                | CheckpointError::BadMagic { .. }
                                | CheckpointError::Malformed(_)
                                | CheckpointError::Decode(_)
                        )
                    );
                    (format!("cannot load the prepared bed: {e}"), damaged)
                })?;
                run.adopt_scene(scene.clone()).map_err(|e| (e, false))?;
                *note = note
                    .take()
                    .or(Some(format!("started from bed {}", bed.display())));
                Ok(run)
            }
            _ => Ok(SceneRun::new(scene.clone())),
        }
    };
    let started = match &ticket.resume_from {
        Some(path) => match SceneRun::load(path) {
            Ok(run) if run.scene == *scene => {
                resumed_step = Some(run.sim.step_count() as i64);
                Ok(run)
            }
            Ok(_) => {
                note = Some("checkpoint parameters differ from the job's; restarted".to_string());
                checkpoint_problem = note.clone();
                fresh(&mut note)
            }
            Err(e) => {
                note = Some(format!("{e}; restarted"));
                checkpoint_problem = note.clone();
                fresh(&mut note)
            }
        },
        None => fresh(&mut note),
    };
    match started {
        Ok(run) => Ok(Start {
            run,
            note,
            checkpoint_problem,
            resumed_step,
        }),
        Err((error, true)) => Err(ExecOutcome::BedDamaged {
            bed_path: ticket.bed_path.clone().unwrap_or_default(),
            error,
        }),
        Err((error, false)) => Err(ExecOutcome::Failed {
            error,
            deterministic: false,
        }),
    }
}

/// What a run had done before this attempt (so the attempt's cost counts only its own work).
struct Before {
    particle_steps: u64,
    timings: Vec<(
        crate::dem::penetration::Phase,
        crate::dem::penetration::PhaseTiming,
    )>,
    frames: usize,
    load_seconds: f64,
}

pub(super) fn run_blocking(
    ticket: JobTicket,
    context: ExecContext,
    interval: Duration,
    store_grids: bool,
    sensitivity: bool,
) -> ExecOutcome {
    let is_bed = ticket.kind == "bed";
    let params = match if is_bed {
        bed_params_from_json(&ticket.params_json)
    } else {
        params_from_json(&ticket.params_json)
    } {
        Ok(p) => p,
        Err(e) => {
            return ExecOutcome::Failed {
                error: e,
                deterministic: true,
            }
        }
    };
    let scene = scene_from_params(&params);
    let started = std::time::Instant::now();
    let start = match start_run(&ticket, &scene, is_bed) {
        Ok(start) => start,
        Err(outcome) => return outcome,
    };
    let mut run = start.run;
    let before = Before {
        particle_steps: run.particle_steps(),
        timings: run.timings().to_vec(),
        frames: run.field_frames.len(),
        load_seconds: started.elapsed().as_secs_f64(),
    };
    {
        let mut db = context.db.lock().unwrap_or_else(|p| p.into_inner());
        let _ = db.note_attempt(
            &ticket.job_key,
            ticket.attempt,
            start.resumed_step,
            start.note.as_deref(),
        );
    }
    if let Some(problem) = start.checkpoint_problem {
        let _ = context.events.send(Event::Log(format!(
            "{}: {problem}",
            &ticket.job_key[..12.min(ticket.job_key.len())]
        )));
    }
    let outcome = run_with_control(
        &ticket,
        &context,
        &scene,
        &mut run,
        interval,
        is_bed,
        sensitivity,
    );
    let wall = started.elapsed().as_secs_f64();
    finish(
        outcome,
        &ticket,
        &context,
        &scene,
        &run,
        &before,
        wall,
        store_grids,
        sensitivity,
    )
}

/// Runs the kernel with progress events, checkpoints registered in the database and (for a
/// penetration job) field frames sampled.
fn run_with_control(
    ticket: &JobTicket,
    context: &ExecContext,
    scene: &SceneDescription,
    run: &mut SceneRun,
    interval: Duration,
    is_bed: bool,
    sensitivity: bool,
) -> Result<RunStatus, RunFailure> {
    let events = context.events.clone();
    let key = ticket.job_key.clone();
    let mut progress = |p: &crate::dem::penetration::Progress| {
        let _ = events.send(Event::Progress {
            job_key: key.clone(),
            progress: JobProgress {
                phase: p.phase.name().to_string(),
                phase_fraction: p.phase_fraction,
                depth: p.depth,
                target_depth: p.target_depth,
                grains: p.grains,
                particle_steps_per_second: p.particle_steps_per_second,
            },
        });
    };
    let mut control = RunControl {
        checkpoint: Some((&ticket.checkpoint_path, interval)),
        stop_at_preparation_end: is_bed,
        ..RunControl::new(&context.cancel, &context.threads, &mut progress)
    };
    let db = context.db.clone();
    let clock = context.clock.clone();
    let key = ticket.job_key.clone();
    let attempt = ticket.attempt;
    let path_text = ticket.checkpoint_path.display().to_string();
    let mut register = move |phase: &str, step: u64| {
        crate::failpoints::hit("checkpoint-before-row");
        let mut db = db.lock().unwrap_or_else(|p| p.into_inner());
        if let Ok(now) = clock.now(&db) {
            let _ = db.record_checkpoint(&key, attempt, &path_text, phase, step as i64, now);
        }
    };
    control.on_checkpoint = Some(&mut register);
    let field_scene = scene.clone();
    let mut sample = move |sim: &Simulation, depth: f64| {
        record_field_frame(sim, &field_scene, depth, sensitivity).encode()
    };
    if !is_bed {
        control.field_sampler = Some(FieldSampler {
            depths: field_depths(scene),
            sample: &mut sample,
        });
    }
    run.run(&mut control)
}

/// The scheduler's outcome for what the run returned, with the attempt's cost recorded.
#[allow(clippy::too_many_arguments)]
fn finish(
    outcome: Result<RunStatus, RunFailure>,
    ticket: &JobTicket,
    context: &ExecContext,
    scene: &SceneDescription,
    run: &SceneRun,
    before: &Before,
    wall: f64,
    store_grids: bool,
    sensitivity: bool,
) -> ExecOutcome {
    let mut phases = cost::attempt_phases(
        &before.timings,
        run.timings(),
        run.field_frames.len().saturating_sub(before.frames),
        run.sim.particles().len(),
        sensitivity,
    );
    phases.insert(
        0,
        crate::db::CostItem {
            name: cost::LOAD.into(),
            wall_seconds: before.load_seconds,
            ..Default::default()
        },
    );
    let record_cost = |phases: Vec<crate::db::CostItem>, wall: f64| {
        let cost = cost::attempt_cost(
            phases,
            &run.sim.section_seconds(),
            wall,
            context.threads.load(Ordering::Relaxed),
            Some(run.sim.tracked_bytes()),
            Some(cost::ContactSamples {
                overlaps: run.sim.overlap_histogram(),
                stiffness: run.sim.stiffness_histograms(),
                stiffness_warning: crate::dem::timestep::stiffness_warning(
                    scene.material.restitution,
                ),
            }),
        );
        let mut db = context.db.lock().unwrap_or_else(|p| p.into_inner());
        let _ = db.record_attempt_cost(&ticket.job_key, ticket.attempt, &cost);
    };
    match outcome {
        Ok(RunStatus::Finished(result)) => {
            if crate::failpoints::hit("analysis") {
                return ExecOutcome::Failed {
                    error: "failpoint analysis (KPHI_FAILPOINTS)".into(),
                    deterministic: true,
                };
            }
            let (record, analysis) =
                analyse_finished(scene, &result, run, before, wall, store_grids);
            phases.push(analysis);
            record_cost(phases, record.wall_seconds);
            let _ = std::fs::remove_file(&ticket.checkpoint_path);
            if let Some(old) = &ticket.resume_from {
                let _ = std::fs::remove_file(old);
            }
            ExecOutcome::Done(Box::new(record))
        }
        Ok(RunStatus::BedReady(bed)) => {
            crate::failpoints::hit("bed-before-publish");
            // The checkpoint written at the end of preparation is the bed.
            if let Some(parent) = ticket.bed_output.parent() {
                let _ = std::fs::create_dir_all(parent);
            }
            if let Err(e) = std::fs::rename(&ticket.checkpoint_path, &ticket.bed_output) {
                return ExecOutcome::Failed {
                    error: format!("storing the bed at {}: {e}", ticket.bed_output.display()),
                    deterministic: false,
                };
            }
            if let Some(old) = &ticket.resume_from {
                let _ = std::fs::remove_file(old);
            }
            record_cost(phases, wall);
            ExecOutcome::BedDone(Box::new(bed_record(ticket, scene, run, &bed, before, wall)))
        }
        Ok(RunStatus::Interrupted) => {
            record_cost(phases, wall);
            if context.cancel.load(Ordering::Relaxed) {
                ExecOutcome::Interrupted
            } else {
                ExecOutcome::Failed {
                    error: "run stopped without being cancelled".into(),
                    deterministic: false,
                }
            }
        }
        Err(failure) if ticket.kind == crate::db::JobKind::Penetration && run.blew_up(&failure) => {
            record_cost(phases, wall);
            ExecOutcome::BlowUp {
                halved: halved_job(&ticket.params_json, scene, &failure),
                error: failure.to_string(),
            }
        }
        Err(failure) if failure.is_storage_full() => {
            record_cost(phases, wall);
            ExecOutcome::StorageFull {
                error: format!("disk full: {failure}"),
            }
        }
        Err(failure) => {
            record_cost(phases, wall);
            ExecOutcome::Failed {
                error: failure.to_string(),
                deterministic: failure.is_deterministic(),
            }
        }
    }
}

/// The job at half the penetration time step of one that blew up (the bed, prepared at
/// `numerics.dt_fraction`, is shared: the penetration step is not part of the bed's key). At
/// most two halvings below the sweep's step are derived (see `Db::derive_job`).
fn halved_job(
    params_json: &str,
    scene: &SceneDescription,
    failure: &RunFailure,
) -> Option<crate::db::DerivedJob> {
    let mut params = params_from_json(params_json).ok()?;
    let step = scene.penetration_dt_fraction.unwrap_or(scene.dt_fraction);
    let halved = step / 2.0;
    params.insert(
        "numerics.penetration_dt_fraction",
        crate::sweep::params::Value::Number(halved),
    );
    let (job_key, params_json) = crate::sweep::canonical_identity(&params);
    let abort = match failure {
        RunFailure::Kernel { abort, .. } => abort.to_string(),
        other => other.to_string(),
    };
    Some(crate::db::DerivedJob {
        job_key,
        params_json,
        reason: format!(
            "halve-dt: penetration step {step} → {halved} T_R after a blow-up ({abort})"
        ),
    })
}

/// The stored record of a finished run, and the cost item of its analysis.
fn analyse_finished(
    scene: &SceneDescription,
    result: &JobResult,
    run: &SceneRun,
    before: &Before,
    wall: f64,
    store_grids: bool,
) -> (crate::db::ResultRecord, crate::db::CostItem) {
    let analysis_clock = std::time::Instant::now();
    let analysis_cpu = crate::dem::simulation::thread_cpu_seconds();
    let mut record = record_from_result(scene, result, wall, store_grids);
    record.particle_steps -= before.particle_steps as i64;
    let analysis = analysis_clock.elapsed().as_secs_f64();
    record.wall_seconds = wall + analysis;
    let item = crate::db::CostItem {
        name: cost::ANALYSIS.into(),
        steps: Some(result.field_frames.len() as i64),
        particle_steps: Some((result.field_frames.len() * run.sim.particles().len()) as i64),
        wall_seconds: analysis,
        cpu_seconds: Some(crate::dem::simulation::thread_cpu_seconds() - analysis_cpu),
    };
    (record, item)
}

fn bed_record(
    ticket: &JobTicket,
    scene: &SceneDescription,
    run: &SceneRun,
    bed: &BedSummary,
    before: &Before,
    wall: f64,
) -> BedRecord {
    let m = &bed.measurement;
    BedRecord {
        path: ticket.bed_output.display().to_string(),
        grains: m.grains as i64,
        surface_height_m: m.surface_height,
        intruder_start_m: bed.intruder_start,
        immersion_d: bed.immersion,
        psi_global: m.psi_global,
        psi_core: m.psi_core,
        settle_converged: bed.settle_converged,
        kinetic_ratio: bed.kinetic_final / bed.kinetic_reference.max(f64::MIN_POSITIVE),
        adjustments: bed.adjustments as i64,
        steps: run.sim.step_count() as i64,
        particle_steps: (run.particle_steps() - before.particle_steps) as i64,
        wall_seconds: wall,
        warnings: run.warnings.clone(),
        packing_target: (scene.packing_fraction_target > 0.0)
            .then_some(scene.packing_fraction_target),
        packing_tries: bed.packing_tries.clone(),
    }
}
