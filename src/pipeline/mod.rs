//! The real job executor: parameters → scene → DEM kernel (under `spawn_blocking`, polling a
//! cancel flag every step) → FDR in dimensionless form → automatic K_φ fit → a database record.
//! Checkpoints are written by the kernel's scene runner and registered in the database here.

pub mod refit;

use crate::analysis::coarse_grain::{
    coarse_grain, Contact, Estimator, FieldGrid, Grain, RingGrid, Snapshot,
};
use crate::analysis::fdr_fit::fit_steady_state;
use crate::analysis::field_frame::FieldFrame;
use crate::analysis::friction_angle::{frame_phi, friction_angle, FrameGeometry, RuleSet};
use crate::db::{BedRecord, FdrRow, FieldFrameRow, FieldSummaryRow, FitRow, PhiRow, ResultRecord};
use crate::dem::measure::measure_bed;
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
}

impl Default for DemExecutor {
    fn default() -> Self {
        DemExecutor {
            checkpoint_interval: CHECKPOINT_INTERVAL,
            store_field_grids: false,
        }
    }
}

/// Depths at which fields are recorded: h̃ = 0.2, 0.3, … up to the target depth.
pub fn field_depths(scene: &SceneDescription) -> Vec<f64> {
    let radius = scene.intruder_radius();
    (0..)
        .map(|k| (0.2 + 0.1 * k as f64) * radius)
        .take_while(|h| *h <= scene.target_depth * (1.0 + 1e-9))
        .collect()
}

/// Every this-many frames also carry the width-sensitivity estimators (`gauss` at d/4 and d;
/// the one at d costs six times the rest of a frame).
pub const SENSITIVITY_EVERY_FRAMES: usize = 3;

/// The estimators of frame `index` (0 at h̃ = 0.2): `paper` (eq 9) and `gauss` at w = d/2 on
/// every frame, `gauss` at d/4 and d on every [`SENSITIVITY_EVERY_FRAMES`]-th.
pub fn field_estimators(scene: &SceneDescription, index: usize) -> Vec<Estimator> {
    let d = scene.grain_diameter;
    let mut estimators = vec![
        Estimator::Paper { grain_diameter: d },
        Estimator::Gauss { width: 0.5 * d },
    ];
    if index.is_multiple_of(SENSITIVITY_EVERY_FRAMES) {
        estimators.push(Estimator::Gauss { width: 0.25 * d });
        estimators.push(Estimator::Gauss { width: d });
    }
    estimators
}

/// The index of the frame recorded at intruder displacement `depth` (frames every 0.1 R from
/// 0.2 R), from the depth itself so that it survives a restart.
pub fn field_frame_index(scene: &SceneDescription, depth: f64) -> usize {
    ((depth / scene.intruder_radius() - 0.2) / 0.1)
        .round()
        .max(0.0) as usize
}

/// The kernel's state as the coarse-graining sees it: grains, pair contacts (force on the first
/// grain, acting at the middle of the overlap) and boundary contacts of the last step (which
/// must have run with `record_boundary_contacts`).
pub fn contact_snapshot(sim: &Simulation) -> Snapshot {
    let p = &sim.particles;
    let grains = (0..p.len())
        .map(|i| Grain {
            position: p.position[i],
            velocity: p.velocity[i],
            mass: if p.mass[i].is_finite() {
                p.mass[i]
            } else {
                0.0
            },
            radius: p.radius[i],
        })
        .collect();
    let mut contacts: Vec<Contact> = sim
        .pair_contacts()
        .map(|(i, j, force, overlap)| {
            let (xi, xj) = (p.position[i], p.position[j]);
            let d = [xj[0] - xi[0], xj[1] - xi[1], xj[2] - xi[2]];
            let dist = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            let to_point = (p.radius[i] - 0.5 * overlap) / dist;
            Contact {
                grain: i as u32,
                other: Some(j as u32),
                point: [
                    xi[0] + to_point * d[0],
                    xi[1] + to_point * d[1],
                    xi[2] + to_point * d[2],
                ],
                force,
            }
        })
        .collect();
    contacts.extend(sim.boundary_contacts().iter().map(|b| Contact {
        grain: b.grain as u32,
        other: None,
        point: b.point,
        force: b.force,
    }));
    Snapshot { grains, contacts }
}

/// Coarse-grains the current state of a penetration run into one frame.
pub fn record_field_frame(sim: &Simulation, scene: &SceneDescription, depth: f64) -> FieldFrame {
    let d = scene.grain_diameter;
    let container_radius = 0.5 * scene.container_diameter;
    let (bottom, radius, length) = sim
        .intruder
        .as_ref()
        .map(|b| (b.bottom_centre[2], b.radius, b.length))
        .unwrap_or((f64::INFINITY, 0.0, 0.0));
    let scale = sim.volume_scale();
    let bed = measure_bed(
        &sim.particles,
        container_radius,
        radius,
        Some(bottom),
        d,
        scale.as_deref(),
    );
    let spacing = 0.5 * d;
    let grid = RingGrid {
        dr: spacing,
        dz: spacing,
        n_r: (container_radius / spacing).ceil() as usize,
        n_z: ((scene.bed_height + 3.0 * d) / spacing).ceil() as usize,
        z0: 0.0,
        azimuth_spacing: d,
    };
    let snapshot = contact_snapshot(sim);
    let fields = field_estimators(scene, field_frame_index(scene, depth))
        .into_iter()
        .map(|e| coarse_grain(&snapshot, &grid, e, d))
        .collect();
    FieldFrame {
        geometry: FrameGeometry {
            depth,
            surface_height: bed.surface_height,
            intruder_bottom: bottom,
            intruder_radius: radius,
            intruder_length: length,
            container_radius,
            grain_diameter: d,
            lithostatic_gradient: scene.material.density * bed.psi_core.max(0.5) * GRAVITY,
        },
        fields,
    }
}

/// Thresholds and averaging windows of the φ sensitivity table.
pub const PHI_THRESHOLDS: [f64; 3] = [0.995, 0.99, 0.98];
pub const PHI_WINDOWS: [i64; 2] = [1, 3];

/// Frame summaries and φ estimates from the recorded frames; regime C starts at
/// `regime_c_start` (m of intruder displacement).
pub fn analyse_field_frames(
    frames: &[FieldFrame],
    regime_c_start: f64,
    scene: &SceneDescription,
    store_grids: bool,
    encoded: &[Vec<u8>],
) -> (Vec<FieldFrameRow>, Vec<PhiRow>) {
    let radius = scene.intruder_radius();
    let d = scene.grain_diameter;
    let rules = RuleSet::default();
    let rows = frames
        .iter()
        .enumerate()
        .map(|(index, frame)| FieldFrameRow {
            frame: index as i64,
            depth_m: frame.geometry.depth,
            h: frame.geometry.depth / radius,
            surface_m: frame.geometry.surface_height,
            intruder_bottom_m: frame.geometry.intruder_bottom,
            grid: store_grids.then(|| encoded[index].clone()),
            summaries: frame
                .fields
                .iter()
                .map(|field| {
                    let phi = frame_phi(field, &frame.geometry, &rules);
                    FieldSummaryRow {
                        estimator: field.estimator.label(d),
                        kappa_max: phi.map(|f| f.kappa_max),
                        sin_phi: phi.map(|f| f.sin_phi),
                        phi_deg: phi.map(|f| f.phi_deg),
                        cells_yielding: phi.map(|f| f.cells_yielding as i64),
                        cells_admissible: phi.map(|f| f.cells_admissible as i64),
                        max_speed: field
                            .cells
                            .iter()
                            .map(|c| c.velocity.iter().map(|v| v * v).sum::<f64>().sqrt())
                            .reduce(f64::max),
                    }
                })
                .collect(),
        })
        .collect();
    let mut estimates = Vec::new();
    // Estimators in order of first appearance; each series holds the frames that carry it.
    let mut labels: Vec<String> = Vec::new();
    for frame in frames {
        for field in &frame.fields {
            let label = field.estimator.label(d);
            if !labels.contains(&label) {
                labels.push(label);
            }
        }
    }
    for label in &labels {
        let series: Vec<(&FieldGrid, FrameGeometry)> = frames
            .iter()
            .filter_map(|f| {
                f.fields
                    .iter()
                    .find(|g| g.estimator.label(d) == *label)
                    .map(|g| (g, f.geometry))
            })
            .collect();
        for threshold in PHI_THRESHOLDS {
            for window in PHI_WINDOWS {
                let rules = RuleSet {
                    threshold,
                    ..RuleSet::default()
                };
                if let Some(e) = friction_angle(&series, regime_c_start, window as usize, &rules) {
                    estimates.push(PhiRow {
                        estimator: label.clone(),
                        threshold,
                        window,
                        phi_deg: e.phi_deg,
                        spread_deg: e.spread_deg,
                        frames: e.frames.len() as i64,
                        k_theory: crate::analysis::malt::k_of_phi_deg(e.phi_deg).ok(),
                        regime_c_start_h: regime_c_start / radius,
                    });
                }
            }
        }
    }
    (rows, estimates)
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
        })
        .collect();
    let h: Vec<f64> = fdr.iter().map(|r| r.h).collect();
    let p: Vec<f64> = fdr.iter().map(|r| r.p).collect();
    let mut fits = Vec::new();
    let steady = fit_steady_state(&h, &p, None);
    if let Some(fit) = &steady {
        fits.push(linear_fit_row(fit, Some(psi), scene.fdr_interval / radius));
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
                out.push(FitRow {
                    method: format!("{method}{suffix}"),
                    k_phi: Some(q.k),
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
        Box::pin(async move {
            let blocking = tokio::task::spawn_blocking(move || {
                run_blocking(ticket, context, interval, store_grids)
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
    let mut resumed_step = None;
    let fresh = |note: &mut Option<String>| -> Result<SceneRun, String> {
        match (&ticket.bed_path, is_bed) {
            (Some(bed), false) => {
                let mut run = SceneRun::load(bed)
                    .map_err(|e| format!("cannot load the prepared bed: {e}"))?;
                run.adopt_scene(scene.clone())?;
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
                fresh(&mut note)
            }
            Err(e) => {
                note = Some(format!("{e}; restarted"));
                fresh(&mut note)
            }
        },
        None => fresh(&mut note),
    };
    let mut run = match started_run {
        Ok(r) => r,
        Err(e) => {
            return ExecOutcome::Failed {
                error: e,
                deterministic: false,
            }
        }
    };
    let particle_steps_before = run.particle_steps();
    {
        let mut db = context.db.lock().unwrap_or_else(|p| p.into_inner());
        let _ = db.note_attempt(
            &ticket.job_key,
            ticket.attempt,
            resumed_step,
            note.as_deref(),
        );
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
        let mut db = db.lock().unwrap_or_else(|p| p.into_inner());
        if let Ok(now) = clock.now(&db) {
            let _ = db.record_checkpoint(&key, attempt, &path_text, phase, step as i64, now);
        }
    };
    control.on_checkpoint = Some(&mut register);
    let field_scene = scene.clone();
    let mut sample =
        move |sim: &Simulation, depth: f64| record_field_frame(sim, &field_scene, depth).encode();
    if !is_bed {
        control.field_sampler = Some(FieldSampler {
            depths: field_depths(&scene),
            sample: &mut sample,
        });
    }
    let outcome = run.run(&mut control);
    let wall = started.elapsed().as_secs_f64();
    let remove_checkpoints = || {
        let _ = std::fs::remove_file(&ticket.checkpoint_path);
        if let Some(old) = &ticket.resume_from {
            let _ = std::fs::remove_file(old);
        }
    };
    match outcome {
        Ok(RunStatus::Finished(result)) => {
            let mut record = record_from_result(&scene, &result, wall, store_grids);
            record.particle_steps -= particle_steps_before as i64;
            remove_checkpoints();
            ExecOutcome::Done(Box::new(record))
        }
        Ok(RunStatus::BedReady(bed)) => {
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
            if context.cancel.load(Ordering::Relaxed) {
                ExecOutcome::Interrupted
            } else {
                ExecOutcome::Failed {
                    error: "run stopped without being cancelled".into(),
                    deterministic: false,
                }
            }
        }
        Err(failure) => ExecOutcome::Failed {
            error: failure.to_string(),
            deterministic: failure.is_deterministic(),
        },
    }
}
