//! Storing what a finished attempt produced: results, FDR samples, fits, field frames, beds.

use super::rows::*;
use super::{Db, Result};
use rusqlite::params;

impl Db {
    /// Stores a finished job's results, fenced by the attempt: returns false (and writes
    /// nothing) if this attempt no longer holds the lease.
    pub fn complete(&mut self, claim: &Claim, record: &ResultRecord, now: f64) -> Result<bool> {
        self.write(|tx| {
            let fenced = tx
                .execute(
                    "UPDATE jobs SET state = 'done', lease_owner = NULL, heartbeat_at = NULL, last_error = NULL, updated_at = ?3
                     WHERE job_key = ?1 AND attempts = ?2 AND state = 'running'",
                    params![claim.job_key, claim.attempt, now],
                )?;
            if fenced != 1 {
                return Ok(false);
            }
            let key = &claim.job_key;
            tx.execute("DELETE FROM fdr_samples WHERE job_key = ?1", [key])?;
            for table in [
                "fits",
                "field_frames",
                "field_summaries",
                "phi_estimates",
                "slope_profiles",
                "comoving_fields",
                "job_energy",
            ] {
                tx.execute(&format!("DELETE FROM {table} WHERE job_key = ?1"), [key])?;
            }
            if let Some(e) = &record.energy {
                tx.execute(
                    "INSERT INTO job_energy (job_key, steps, intruder_work_j, wall_work_j, gravity_work_j, kinetic_change_j,
                        elastic_change_j, normal_damping_j, tangential_damping_j, sliding_j, rolling_j, stiffness_change_j,
                        residual_j, relative_residual)
                     VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14)",
                    params![
                        key,
                        e.steps,
                        e.intruder_work_j,
                        e.wall_work_j,
                        e.gravity_work_j,
                        e.kinetic_change_j,
                        e.elastic_change_j,
                        e.normal_damping_j,
                        e.tangential_damping_j,
                        e.sliding_j,
                        e.rolling_j,
                        e.stiffness_change_j,
                        e.residual_j,
                        e.relative_residual
                    ],
                )?;
            }
            super::measurements::insert_job_measurements(tx, key, record)?;
            tx.execute(
                "INSERT OR REPLACE INTO results (job_key, attempt, grains, surface_height_m, surface_footprint_m, intruder_start_m, immersion_d,
                    psi_global, psi_core, settle_converged, kinetic_ratio, adjustments, steps, particle_steps, wall_seconds, pour_seconds,
                    settle_seconds, penetrate_seconds, max_overlap_fraction, max_stiffness_number, warnings, packing_target, packing_tries)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16, ?17, ?18, ?19, ?20, ?21, ?22, ?23)",
                params![
                    key,
                    claim.attempt,
                    record.grains,
                    record.surface_height_m,
                    record.surface_footprint_m,
                    record.intruder_start_m,
                    record.immersion_d,
                    record.psi_global,
                    record.psi_core,
                    record.settle_converged,
                    record.kinetic_ratio,
                    record.adjustments,
                    record.steps,
                    record.particle_steps,
                    record.wall_seconds,
                    record.pour_seconds,
                    record.settle_seconds,
                    record.penetrate_seconds,
                    record.max_overlap_fraction,
                    record.max_stiffness_number,
                    serde_json::to_string(&record.warnings).unwrap(),
                    record.packing_target,
                    serde_json::to_string(&record.packing_tries).unwrap()
                ],
            )?;
            {
                let mut stmt = tx
                    .prepare(
                        "INSERT INTO fdr_samples (job_key, sample, depth_m, force_n, h, p, force_bottom_n, force_side_n, force_rim_n, force_lateral_n, steps, h_s)
                         VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12)",
                    )?;
                for (i, s) in record.fdr.iter().enumerate() {
                    stmt.execute(params![
                        key,
                        i as i64,
                        s.depth_m,
                        s.force_n,
                        s.h,
                        s.p,
                        s.force_bottom_n,
                        s.force_side_n,
                        s.force_rim_n,
                        s.force_lateral_n,
                        s.steps,
                        s.h_s
                    ])?;
                }
            }
            for f in &record.fits {
                insert_fit(tx, key, f)?;
            }
            for frame in &record.field_frames {
                tx.execute(
                    "INSERT INTO field_frames (job_key, frame, depth_m, h, surface_m, intruder_bottom_m, grid)
                     VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)",
                    params![
                        key,
                        frame.frame,
                        frame.depth_m,
                        frame.h,
                        frame.surface_m,
                        frame.intruder_bottom_m,
                        frame.grid
                    ],
                )?;
                for s in &frame.summaries {
                    tx.execute(
                        "INSERT INTO field_summaries (job_key, frame, estimator, kappa_max, sin_phi, phi_deg, cells_yielding, cells_admissible, max_speed)
                         VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9)",
                        params![
                            key,
                            frame.frame,
                            s.estimator,
                            s.kappa_max,
                            s.sin_phi,
                            s.phi_deg,
                            s.cells_yielding,
                            s.cells_admissible,
                            s.max_speed
                        ],
                    )?;
                }
            }
            for e in &record.phi_estimates {
                tx.execute(
                    "INSERT INTO phi_estimates (job_key, estimator, threshold, window, phi_deg, spread_deg, frames, k_theory, regime_c_start_h)
                     VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9)",
                    params![
                        key,
                        e.estimator,
                        e.threshold,
                        e.window,
                        e.phi_deg,
                        e.spread_deg,
                        e.frames,
                        e.k_theory,
                        e.regime_c_start_h
                    ],
                )?;
            }
            tx.execute(
                "UPDATE attempts SET outcome = 'done', ended_at = ?3, wall_seconds = ?4, steps = ?5, particle_steps = ?6
                 WHERE job_key = ?1 AND attempt = ?2",
                params![key, claim.attempt, now, record.wall_seconds, record.steps, record.particle_steps],
            )?;

            tx.execute("DELETE FROM checkpoints WHERE job_key = ?1", [key])?;
            crate::failpoints::hit("result-before-commit");
            Ok(true)
        })
    }

    /// Stores a prepared bed, fenced like [`Db::complete`].
    pub fn complete_bed(&mut self, claim: &Claim, bed: &BedRecord, now: f64) -> Result<bool> {
        let stored_path = self.relative_file(&bed.path);
        self.write(|tx| {
            let fenced = tx
                .execute(
                    "UPDATE jobs SET state = 'done', lease_owner = NULL, heartbeat_at = NULL, last_error = NULL, updated_at = ?3
                     WHERE job_key = ?1 AND attempts = ?2 AND state = 'running' AND kind = 'bed'",
                    params![claim.job_key, claim.attempt, now],
                )?;
            if fenced != 1 {
                return Ok(false);
            }
            tx.execute(
                "INSERT OR REPLACE INTO beds (bed_key, path, grains, surface_height_m, intruder_start_m, immersion_d, psi_global, psi_core,
                    settle_converged, kinetic_ratio, adjustments, steps, particle_steps, wall_seconds, warnings, created_at, packing_target, packing_tries)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16, ?17, ?18)",
                params![
                    claim.job_key,
                    stored_path,
                    bed.grains,
                    bed.surface_height_m,
                    bed.intruder_start_m,
                    bed.immersion_d,
                    bed.psi_global,
                    bed.psi_core,
                    bed.settle_converged,
                    bed.kinetic_ratio,
                    bed.adjustments,
                    bed.steps,
                    bed.particle_steps,
                    bed.wall_seconds,
                    serde_json::to_string(&bed.warnings).unwrap(),
                    now,
                    bed.packing_target,
                    serde_json::to_string(&bed.packing_tries).unwrap()
                ],
            )?;
            tx.execute(
                "UPDATE attempts SET outcome = 'done', ended_at = ?3, wall_seconds = ?4, steps = ?5, particle_steps = ?6 WHERE job_key = ?1 AND attempt = ?2",
                params![claim.job_key, claim.attempt, now, bed.wall_seconds, bed.steps, bed.particle_steps],
            )?;
            tx.execute(
                "DELETE FROM checkpoints WHERE job_key = ?1",
                [&claim.job_key],
            )?;
            crate::failpoints::hit("bed-before-commit");
            Ok(true)
        })
    }

    pub fn store_fit(&mut self, job_key: &str, fit: &FitRow) -> Result<()> {
        self.write(|tx| {
            tx.execute(
                "DELETE FROM fits WHERE job_key = ?1 AND method = ?2",
                params![job_key, fit.method],
            )?;
            insert_fit(tx, job_key, fit)?;
            Ok(())
        })
    }
}

fn insert_fit(tx: &rusqlite::Transaction, key: &str, f: &FitRow) -> rusqlite::Result<usize> {
    tx.execute(
        "INSERT INTO fits (job_key, method, k_phi, k_phi_stderr, k_phi_stderr_naive, p0, r2, h_a, h_b, fit_h_min, fit_h_max, n_points,
            correlation_length, phi_deg, phi_spread_deg, k_theory, psi_used, k_a, delta, h_ss, rms_residual, fit_hs_min, fit_hs_max, steady,
            h_a_stderr, h_b_stderr, k_a_stderr, delta_stderr, p0_stderr, termination)
         VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16, ?17, ?18, ?19, ?20, ?21, ?22, ?23, ?24,
            ?25, ?26, ?27, ?28, ?29, ?30)",
        params![
            key,
            f.method,
            f.k_phi,
            f.k_phi_stderr,
            f.k_phi_stderr_naive,
            f.p0,
            f.r2,
            f.h_a,
            f.h_b,
            f.fit_h_min,
            f.fit_h_max,
            f.n_points,
            f.correlation_length,
            f.phi_deg,
            f.phi_spread_deg,
            f.k_theory,
            f.psi_used,
            f.k_a,
            f.delta,
            f.h_ss,
            f.rms_residual,
            f.fit_hs_min,
            f.fit_hs_max,
            f.steady,
            f.h_a_stderr,
            f.h_b_stderr,
            f.k_a_stderr,
            f.delta_stderr,
            f.p0_stderr,
            f.termination
        ],
    )
}
