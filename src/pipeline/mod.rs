//! The real job executor: parameters → scene → DEM kernel (under `spawn_blocking`, polling a
//! cancel flag every step) → FDR in dimensionless form → automatic K_φ fit → a database record.
//! Checkpoints are written by the kernel's scene runner and registered in the database here.

pub mod convergence;
pub mod cost;
pub mod element;
mod fields;
pub mod measurement;
pub mod pool;
pub mod refit;

pub use fields::{
    analyse_field_frames, contact_snapshot, field_depths, field_estimators, record_field_frame,
    PHI_THRESHOLDS, PHI_WINDOWS,
};

use crate::analysis::fdr_fit::fit_steady_state;
use crate::analysis::field_frame::FieldFrame;
use crate::db::{BedRecord, FdrRow, FitRow, ResultRecord};
use crate::dem::penetration::{FieldSampler, JobResult, Phase, RunControl, RunStatus, SceneRun};
use crate::dem::scene::{SceneDescription, GRAVITY};
use crate::dem::Simulation;
use crate::sched::{Event, ExecContext, ExecFuture, ExecOutcome, Executor, JobProgress, JobTicket};
use crate::sweep::params::{bed_params_from_json, params_from_json, scene_from_params};
use std::sync::atomic::Ordering;
use std::time::Duration;

/// How often (wall time) a running job checkpoints, besides phase ends and cancellation.
pub const CHECKPOINT_INTERVAL: Duration = Duration::from_secs(180);

pub struct DemExecutor {
    pub checkpoint_interval: Duration,
    /// Keep the full coarse-grained grids of every frame in the database (summaries always).
    pub store_field_grids: bool,
    /// Also coarse-grain the co-moving frames at w = d/4, 0.67 d and d (for φ(w) convergence).
    /// An optional output: never part of a job key; a job run with it is bitwise the same run.
    pub field_sensitivity: bool,
}

impl Default for DemExecutor {
    fn default() -> Self {
        DemExecutor {
            checkpoint_interval: CHECKPOINT_INTERVAL,
            store_field_grids: false,
            field_sensitivity: false,
        }
    }
}

/// Converts a finished run into the stored record: p̃ = F/(ρ_g ψ_core g π R³), h̃ = h/R.
pub fn record_from_result(
    scene: &SceneDescription,
    result: &JobResult,
    wall_seconds: f64,
    store_field_grids: bool,
) -> ResultRecord {
    let radius = scene.intruder_radius();
    let psi = result.bed.measurement.psi_core;
    // h_s = h̃ + (settled surface − intruder start)/R: depth of the bottom below the surface.
    let h_s_offset = (result.bed.measurement.surface_height - result.bed.intruder_start) / radius;
    let scale = scene.material.density * psi * GRAVITY * std::f64::consts::PI * radius.powi(3);
    let fdr: Vec<FdrRow> = result
        .fdr
        .iter()
        .map(|s| FdrRow {
            depth_m: s.depth,
            force_n: s.force,
            h: s.depth / radius,
            p: s.force / scale,
            force_bottom_n: s.force_bottom,
            force_side_n: s.force_side,
            force_rim_n: s.force_rim,
            force_lateral_n: s.force_lateral,
            steps: s.steps as i64,
            h_s: Some(s.depth / radius + h_s_offset),
        })
        .collect();
    let h: Vec<f64> = fdr.iter().map(|r| r.h).collect();
    let p: Vec<f64> = fdr.iter().map(|r| r.p).collect();
    let mut fits = Vec::new();
    let steady = fit_steady_state(&h, &p, None);
    if let Some(fit) = &steady {
        let mut row = linear_fit_row(fit, Some(psi), scene.fdr_interval / radius);
        let h_s: Vec<f64> = h.iter().map(|x| x + h_s_offset).collect();
        row.fit_hs_min = Some(fit.h_min + h_s_offset);
        row.fit_hs_max = Some(fit.h_max + h_s_offset);
        row.steady = crate::analysis::slope_profile::steady_in(
            &h_s,
            &p,
            fit.h_min + h_s_offset,
            fit.h_max + h_s_offset,
        );
        fits.push(row);
    }
    // Regime C: from h_B when the regimes were found, else from the fallback fit's start.
    let regime_c_start = steady
        .as_ref()
        .map(|f| f.regimes.h_b.unwrap_or(f.h_min))
        .unwrap_or(0.8)
        * radius;
    let decoded: Vec<FieldFrame> = result
        .field_frames
        .iter()
        .filter_map(|bytes| FieldFrame::decode(bytes).ok())
        .collect();
    let (field_frames, phi_estimates) = analyse_field_frames(
        &decoded,
        regime_c_start,
        scene,
        store_field_grids,
        &result.field_frames,
    );
    if let (Some(auto), Some(phi)) = (
        fits.first_mut(),
        phi_estimates
            .iter()
            .find(|e| e.estimator == "paper" && e.threshold == 0.995 && e.window == 1),
    ) {
        auto.phi_deg = Some(phi.phi_deg);
        auto.phi_spread_deg = Some(phi.spread_deg);
        auto.k_theory = phi.k_theory;
    }
    let measurement = measurement::measure_job(scene, &decoded, &fdr);
    if let (Some(auto), Some(chosen)) = (
        fits.first(),
        measurement.chosen(&measurement::default_estimator_label(scene)),
    ) {
        if let Some(phi) = chosen.phi_deg {
            let mut row = auto.clone();
            row.method = "auto-mc".into();
            row.phi_deg = Some(phi);
            row.phi_spread_deg = chosen.error_deg;
            row.k_theory = crate::analysis::malt::k_of_phi_deg(phi).ok();
            fits.push(row);
        }
    }
    let seconds = |phase: Phase| {
        result
            .timings
            .iter()
            .filter(|(p, _)| *p == phase)
            .map(|(_, t)| t.wall_seconds)
            .sum::<f64>()
    };
    ResultRecord {
        grains: result.bed.measurement.grains as i64,
        surface_height_m: result.bed.measurement.surface_height,
        surface_footprint_m: result.bed.measurement.surface_height_footprint,
        intruder_start_m: result.bed.intruder_start,
        immersion_d: result.bed.immersion,
        psi_global: result.bed.measurement.psi_global,
        psi_core: psi,
        settle_converged: result.bed.settle_converged,
        kinetic_ratio: result.bed.kinetic_final
            / result.bed.kinetic_reference.max(f64::MIN_POSITIVE),
        adjustments: result.bed.adjustments as i64,
        steps: result.steps as i64,
        particle_steps: result.particle_steps as i64,
        wall_seconds,
        pour_seconds: seconds(Phase::Pour),
        settle_seconds: seconds(Phase::Settle),
        penetrate_seconds: seconds(Phase::Penetrate) + seconds(Phase::Lower),
        max_overlap_fraction: result.max_overlap_fraction,
        max_stiffness_number: result.max_stiffness_number,
        warnings: result.warnings.clone(),
        packing_target: (scene.packing_fraction_target > 0.0)
            .then_some(scene.packing_fraction_target),
        packing_tries: result.bed.packing_tries.clone(),
        fdr,
        fits,
        field_frames,
        phi_estimates,
        slope_profile: measurement.slope_profile,
        phi_readings: measurement.phi_readings,
        comoving: measurement.comoving,
    }
}

/// The stored row of the automatic linear fit; `dh` is the FDR interval in units of R.
pub fn linear_fit_row(
    fit: &crate::analysis::fdr_fit::SteadyFit,
    psi: Option<f64>,
    dh: f64,
) -> FitRow {
    FitRow {
        method: "auto".into(),
        k_phi: Some(fit.line.slope),
        k_phi_stderr: Some(fit.line.slope_stderr),
        k_phi_stderr_naive: Some(fit.line.slope_stderr_naive),
        p0: Some(fit.line.intercept),
        r2: Some(fit.line.r2),
        h_a: fit.regimes.h_a,
        h_b: fit.regimes.h_b,
        fit_h_min: Some(fit.h_min),
        fit_h_max: Some(fit.h_max),
        n_points: Some(fit.line.n as i64),
        correlation_length: Some(fit.line.tau_int * dh),
        psi_used: psi,
        ..Default::default()
    }
}

/// Both readings of the unified fit (eqs 12–16), started from the linear fit's slope: with K free
/// (methods `unified-printed`, `unified-plus-k`; H̃_ss = tan(π/4 + φ/2) from the stress φ when
/// given, else from φ(K)) and, when the stress φ is given, with K = K(φ) as well
/// (`…-tied`). Run by `kphi analyse`, not at job completion: a fit takes seconds and can land in
/// local minima on noisy small-scale curves, so it is an explicit, re-runnable step.
pub fn unified_fits(
    h: &[f64],
    p: &[f64],
    k_guess: Option<f64>,
    phi_stress_deg: Option<f64>,
) -> Vec<FitRow> {
    use crate::analysis::unified_fit::{fit_unified, Reading, Tie, UnifiedParams};
    let Some(&p_first) = p.first() else {
        return Vec::new();
    };
    let k = k_guess.filter(|k| *k > 1.5 && *k < 1500.0).unwrap_or(20.0);
    let phi_stress = phi_stress_deg.filter(|phi| *phi > 0.0 && *phi < 50.0);
    let mut ties = vec![(
        match phi_stress {
            Some(phi) => Tie::KFreeHss(phi),
            None => Tie::KFree,
        },
        "",
    )];
    if let Some(phi) = phi_stress {
        ties.push((Tie::Phi(phi), "-tied"));
    }
    let mut out = Vec::new();
    for (tie, suffix) in ties {
        for (reading, method) in [
            (Reading::Printed, "unified-printed"),
            (Reading::PlusK, "unified-plus-k"),
        ] {
            let start = UnifiedParams {
                h_a: 0.16,
                h_b: 0.61,
                k_a: 3.0 * k,
                k,
                delta: 0.05,
                h_ss: 1.6,
                p_start: p_first,
                reading,
                clamped: false,
            };
            if let Some(fit) = fit_unified(h, p, reading, tie, start) {
                let q = fit.params;
                let e = fit.errors;
                out.push(FitRow {
                    method: format!("{method}{suffix}"),
                    k_phi: Some(q.k),
                    k_phi_stderr: fit.k_stderr,
                    k_phi_stderr_naive: e.k,
                    h_a_stderr: Some(e.h_a),
                    h_b_stderr: Some(e.h_b),
                    k_a_stderr: Some(e.k_a),
                    delta_stderr: Some(e.delta),
                    p0_stderr: Some(e.p_start),
                    termination: Some(fit.termination.clone()),
                    p0: Some(q.p_start),
                    r2: Some(fit.r2),
                    h_a: Some(q.h_a),
                    h_b: Some(q.h_b),
                    fit_h_min: h.first().copied(),
                    fit_h_max: h.last().copied(),
                    n_points: Some(h.len() as i64),
                    k_a: Some(q.k_a),
                    delta: Some(q.delta),
                    h_ss: Some(q.h_ss),
                    rms_residual: Some(fit.rms_residual),
                    phi_deg: phi_stress.or_else(|| crate::analysis::malt::phi_of_k_deg(q.k).ok()),
                    k_theory: phi_stress
                        .and_then(|phi| crate::analysis::malt::k_of_phi_deg(phi).ok()),
                    ..Default::default()
                });
            }
        }
    }
    out
}

impl Executor for DemExecutor {
    fn execute(&self, ticket: JobTicket, context: ExecContext) -> ExecFuture {
        let interval = self.checkpoint_interval;
        let store_grids = self.store_field_grids;
        let sensitivity = self.field_sensitivity;
        Box::pin(async move {
            let blocking = tokio::task::spawn_blocking(move || {
                if ticket.kind == crate::db::JobKind::Triaxial {
                    element::run_element_job(&ticket, &context)
                } else {
                    run_blocking(ticket, context, interval, store_grids, sensitivity)
                }
            });
            match blocking.await {
                Ok(outcome) => outcome,
                Err(e) if e.is_panic() => ExecOutcome::Failed {
                    error: format!("kernel panicked: {e}"),
                    deterministic: false,
                },
                Err(e) => ExecOutcome::Failed {
                    error: format!("kernel task failed: {e}"),
                    deterministic: false,
                },
            }
        })
    }
}

fn run_blocking(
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
    let mut note = None;
    // A checkpoint that could not be used is news for the person at the terminal, not only for
    // `attempts.error`.
    let mut checkpoint_problem: Option<String> = None;
    let mut resumed_step = None;
    // Err((message, damaged)): a bed file that fails its checksum or cannot be parsed is
    // damaged, not the job — the scheduler moves it aside and prepares it again (bitwise the
    // same bed).
    let fresh = |note: &mut Option<String>| -> Result<SceneRun, (String, bool)> {
        use crate::dem::checkpoint::CheckpointError;
        use crate::dem::penetration::RunFailure;
        match (&ticket.bed_path, is_bed) {
            (Some(bed), false) => {
                let mut run = SceneRun::load(bed).map_err(|e| {
                    let damaged = matches!(
                        e,
                        RunFailure::Checkpoint(
                            CheckpointError::Checksum { .. }
                                | CheckpointError::BadMagic { .. }
                                | CheckpointError::Malformed(_)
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
    let started_run = match &ticket.resume_from {
        Some(path) => match SceneRun::load(path) {
            Ok(run) if run.scene == scene => {
                resumed_step = Some(run.sim.step_count as i64);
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
    let mut run = match started_run {
        Ok(r) => r,
        Err((error, true)) => {
            return ExecOutcome::BedDamaged {
                bed_path: ticket.bed_path.clone().unwrap_or_default(),
                error,
            }
        }
        Err((error, false)) => {
            return ExecOutcome::Failed {
                error,
                deterministic: false,
            }
        }
    };
    let particle_steps_before = run.particle_steps();
    let timings_before = run.timings().to_vec();
    let frames_before = run.field_frames.len();
    let load_seconds = started.elapsed().as_secs_f64();
    {
        let mut db = context.db.lock().unwrap_or_else(|p| p.into_inner());
        let _ = db.note_attempt(
            &ticket.job_key,
            ticket.attempt,
            resumed_step,
            note.as_deref(),
        );
    }
    if let Some(problem) = checkpoint_problem {
        let _ = context.events.send(Event::Log(format!(
            "{}: {problem}",
            &ticket.job_key[..12.min(ticket.job_key.len())]
        )));
    }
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
            depths: field_depths(&scene),
            sample: &mut sample,
        });
    }
    let outcome = run.run(&mut control);
    let wall = started.elapsed().as_secs_f64();
    let mut phases = cost::attempt_phases(
        &timings_before,
        run.timings(),
        run.field_frames.len().saturating_sub(frames_before),
        run.sim.particles.len(),
        sensitivity,
    );
    phases.insert(
        0,
        crate::db::CostItem {
            name: cost::LOAD.into(),
            wall_seconds: load_seconds,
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
            Some(run.sim.overlap_histogram()),
        );
        let mut db = context.db.lock().unwrap_or_else(|p| p.into_inner());
        let _ = db.record_attempt_cost(&ticket.job_key, ticket.attempt, &cost);
    };
    let remove_checkpoints = || {
        let _ = std::fs::remove_file(&ticket.checkpoint_path);
        if let Some(old) = &ticket.resume_from {
            let _ = std::fs::remove_file(old);
        }
    };
    match outcome {
        Ok(RunStatus::Finished(result)) => {
            if crate::failpoints::hit("analysis") {
                return ExecOutcome::Failed {
                    error: "failpoint analysis (KPHI_FAILPOINTS)".into(),
                    deterministic: true,
                };
            }
            let analysis_clock = std::time::Instant::now();
            let analysis_cpu = crate::dem::simulation::thread_cpu_seconds();
            let mut record = record_from_result(&scene, &result, wall, store_grids);
            record.particle_steps -= particle_steps_before as i64;
            let analysis = analysis_clock.elapsed().as_secs_f64();
            record.wall_seconds = wall + analysis;
            phases.push(crate::db::CostItem {
                name: cost::ANALYSIS.into(),
                steps: Some(result.field_frames.len() as i64),
                particle_steps: Some((result.field_frames.len() * run.sim.particles.len()) as i64),
                wall_seconds: analysis,
                cpu_seconds: Some(crate::dem::simulation::thread_cpu_seconds() - analysis_cpu),
            });
            record_cost(phases, wall + analysis);
            remove_checkpoints();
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
            let m = &bed.measurement;
            ExecOutcome::BedDone(Box::new(BedRecord {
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
                steps: run.sim.step_count as i64,
                particle_steps: (run.particle_steps() - particle_steps_before) as i64,
                wall_seconds: wall,
                warnings: run.warnings.clone(),
                packing_target: (scene.packing_fraction_target > 0.0)
                    .then_some(scene.packing_fraction_target),
                packing_tries: bed.packing_tries.clone(),
            }))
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
