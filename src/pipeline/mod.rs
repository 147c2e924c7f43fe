//! The real job executor: parameters → scene → DEM kernel (under `spawn_blocking`, polling a
//! cancel flag every step) → FDR in dimensionless form → automatic K_φ fit → a database record.
//! Checkpoints are written by the kernel's scene runner and registered in the database here.

mod attempt;
pub mod budget;
pub mod campaign_source;
pub mod convergence;
pub mod cost;
pub mod cost_model;
pub mod element;
mod fields;
pub mod k_window;
pub mod measurement;
pub mod pool;
pub mod refit;

pub use fields::{
    analyse_field_frames, contact_snapshot, field_depths, field_estimators, record_field_frame,
    PHI_THRESHOLDS, PHI_WINDOWS,
};

use crate::analysis::fdr_fit::fit_steady_state;
use crate::analysis::field_frame::FieldFrame;
use crate::db::{EnergyRow, FdrRow, FitRow, ResultRecord};
use crate::dem::penetration::{JobResult, Phase};
use crate::dem::scene::{SceneDescription, GRAVITY};
use crate::sched::{ExecContext, ExecFuture, ExecOutcome, Executor, JobTicket};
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
    let fit_start_depth = steady.as_ref().map(|f| f.h_min * radius);
    let measurement = measurement::measure_job(scene, &decoded, &fdr, fit_start_depth);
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
    let energy = result.energy.map(|b| EnergyRow {
        steps: b.steps as i64,
        intruder_work_j: b.terms.intruder_work,
        wall_work_j: b.terms.wall_work,
        gravity_work_j: b.gravity_work,
        kinetic_change_j: b.kinetic_change,
        elastic_change_j: b.elastic_change,
        normal_damping_j: b.terms.normal_damping,
        tangential_damping_j: b.terms.tangential_damping,
        sliding_j: b.terms.sliding,
        rolling_j: b.terms.rolling,
        stiffness_change_j: b.terms.stiffness_change,
        residual_j: b.residual,
        relative_residual: Some(b.relative_residual()).filter(|r| r.is_finite()),
    });
    ResultRecord {
        energy,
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
                    attempt::run_blocking(ticket, context, interval, store_grids, sensitivity)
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
