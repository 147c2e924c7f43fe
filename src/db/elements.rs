//! Triaxial element tests: storing a finished test (fenced like every result) and reading tests
//! back by campaign for reports and figures.

use super::rows::*;
use super::{Db, Result};
use rusqlite::params;

/// A stored element test with the campaign context of its job.
#[derive(Clone, Debug, PartialEq)]
pub struct StoredElementTest {
    pub job_key: String,
    pub study: String,
    /// The varied parameter(s) and value(s) of its campaign link (empty for a baseline).
    pub parameter: String,
    pub value: Option<String>,
    pub replica: i64,
    pub record: ElementTestRecord,
}

impl Db {
    /// Stores a finished element test; returns false (writing nothing) if the attempt no longer
    /// holds the lease.
    pub fn complete_element(
        &mut self,
        claim: &Claim,
        record: &ElementTestRecord,
        now: f64,
    ) -> Result<bool> {
        self.write(|tx| {
            let fenced = tx.execute(
                "UPDATE jobs SET state = 'done', lease_owner = NULL, heartbeat_at = NULL, last_error = NULL, updated_at = ?3
                 WHERE job_key = ?1 AND attempts = ?2 AND state = 'running' AND kind = 'triaxial'",
                params![claim.job_key, claim.attempt, now],
            )?;
            if fenced != 1 {
                return Ok(false);
            }
            let key = &claim.job_key;
            for table in ["element_samples", "element_stress_checks", "element_tests"] {
                tx.execute(&format!("DELETE FROM {table} WHERE job_key = ?1"), [key])?;
            }
            let r = record;
            tx.execute(
                "INSERT INTO element_tests (job_key, attempt, material_key, grains, confining_stress, inertial_number,
                    inertial_number_measured, stiffness_number, final_strain, dt, strain_rate, compression_steps,
                    compression_converged, relaxation_steps, relaxation_converged, shear_steps, psi_interior, psi_global,
                    phi_peak_deg, strain_at_peak, phi_cs_deg, phi_cs_error_deg, max_dilation, final_volumetric_strain,
                    q6_before, q6_after, q6_local_before, q6_local_after, coarse_over_wall_z, coarse_over_wall_x,
                    coarse_over_wall_y, max_overlap_fraction, max_stiffness_number, steps, particle_steps, wall_seconds)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16, ?17, ?18, ?19, ?20, ?21,
                    ?22, ?23, ?24, ?25, ?26, ?27, ?28, ?29, ?30, ?31, ?32, ?33, ?34, ?35, ?36)",
                params![
                    key,
                    claim.attempt,
                    r.material_key,
                    r.grains,
                    r.confining_stress,
                    r.inertial_number,
                    r.inertial_number_measured,
                    r.stiffness_number,
                    r.final_strain,
                    r.dt,
                    r.strain_rate,
                    r.compression_steps,
                    r.compression_converged,
                    r.relaxation_steps,
                    r.relaxation_converged,
                    r.shear_steps,
                    r.psi_interior,
                    r.psi_global,
                    r.phi_peak_deg,
                    r.strain_at_peak,
                    r.phi_cs_deg,
                    r.phi_cs_error_deg,
                    r.max_dilation,
                    r.final_volumetric_strain,
                    r.q6_before,
                    r.q6_after,
                    r.q6_local_before,
                    r.q6_local_after,
                    r.coarse_over_wall[0],
                    r.coarse_over_wall[1],
                    r.coarse_over_wall[2],
                    r.max_overlap_fraction,
                    r.max_stiffness_number,
                    r.steps,
                    r.particle_steps,
                    r.wall_seconds
                ],
            )?;
            {
                let mut stmt = tx.prepare(
                    "INSERT INTO element_samples (job_key, sample, axial_strain, volumetric_strain, sigma_axial, sigma_x,
                        sigma_y, phi_deg, packing_fraction, coordination, agitation)
                     VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11)",
                )?;
                for (i, s) in r.samples.iter().enumerate() {
                    stmt.execute(params![
                        key,
                        i as i64,
                        s.axial_strain,
                        s.volumetric_strain,
                        s.sigma_axial,
                        s.sigma_x,
                        s.sigma_y,
                        s.phi_deg,
                        s.packing_fraction,
                        s.coordination,
                        s.agitation
                    ])?;
                }
                let mut stmt = tx.prepare(
                    "INSERT INTO element_stress_checks (job_key, snapshot, axial_strain, wall_z, wall_x, wall_y,
                        coarse_z, coarse_x, coarse_y)
                     VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9)",
                )?;
                for (i, c) in r.stress_checks.iter().enumerate() {
                    stmt.execute(params![
                        key,
                        i as i64,
                        c.axial_strain,
                        c.wall[0],
                        c.wall[1],
                        c.wall[2],
                        c.coarse[0],
                        c.coarse[1],
                        c.coarse[2]
                    ])?;
                }
            }
            tx.execute(
                "UPDATE attempts SET outcome = 'done', ended_at = ?3, wall_seconds = ?4, steps = ?5, particle_steps = ?6
                 WHERE job_key = ?1 AND attempt = ?2",
                params![key, claim.attempt, now, r.wall_seconds, r.steps, r.particle_steps],
            )?;
            Ok(true)
        })
    }

    /// The element tests of a campaign (all campaigns when `None`), with their curves, in
    /// study, confining stress, inertial number and replica order.
    pub fn element_tests(&self, campaign: Option<&str>) -> Result<Vec<StoredElementTest>> {
        let mut stmt = self.conn.prepare(
            "SELECT e.job_key, min(cj.study), min(cj.replica), min(cj.parameter), min(cj.value), material_key, grains, confining_stress, inertial_number,
                inertial_number_measured, stiffness_number, final_strain, dt, strain_rate, compression_steps,
                compression_converged, relaxation_steps, relaxation_converged, shear_steps, psi_interior, psi_global,
                phi_peak_deg, strain_at_peak, phi_cs_deg, phi_cs_error_deg, max_dilation, final_volumetric_strain,
                q6_before, q6_after, q6_local_before, q6_local_after, coarse_over_wall_z, coarse_over_wall_x,
                coarse_over_wall_y, max_overlap_fraction, max_stiffness_number, steps, particle_steps, wall_seconds
             FROM element_tests e JOIN campaign_jobs cj ON cj.job_key = e.job_key
             WHERE ?1 IS NULL OR cj.campaign = ?1
             GROUP BY e.job_key
             ORDER BY min(cj.study), material_key, confining_stress, inertial_number DESC, min(cj.replica)",
        )
        .map_err(self.err())?;
        let rows = stmt
            .query_map([campaign], |row| {
                Ok(StoredElementTest {
                    job_key: row.get(0)?,
                    study: row.get(1)?,
                    replica: row.get(2)?,
                    parameter: row.get(3)?,
                    value: row.get(4)?,
                    record: ElementTestRecord {
                        material_key: row.get(5)?,
                        grains: row.get(6)?,
                        confining_stress: row.get(7)?,
                        inertial_number: row.get(8)?,
                        inertial_number_measured: row.get(9)?,
                        stiffness_number: row.get(10)?,
                        final_strain: row.get(11)?,
                        dt: row.get(12)?,
                        strain_rate: row.get(13)?,
                        compression_steps: row.get(14)?,
                        compression_converged: row.get(15)?,
                        relaxation_steps: row.get(16)?,
                        relaxation_converged: row.get(17)?,
                        shear_steps: row.get(18)?,
                        psi_interior: row.get(19)?,
                        psi_global: row.get(20)?,
                        phi_peak_deg: row.get(21)?,
                        strain_at_peak: row.get(22)?,
                        phi_cs_deg: row.get(23)?,
                        phi_cs_error_deg: row.get(24)?,
                        max_dilation: row.get(25)?,
                        final_volumetric_strain: row.get(26)?,
                        q6_before: row.get(27)?,
                        q6_after: row.get(28)?,
                        q6_local_before: row.get(29)?,
                        q6_local_after: row.get(30)?,
                        coarse_over_wall: [row.get(31)?, row.get(32)?, row.get(33)?],
                        max_overlap_fraction: row.get(34)?,
                        max_stiffness_number: row.get(35)?,
                        steps: row.get(36)?,
                        particle_steps: row.get(37)?,
                        wall_seconds: row.get(38)?,
                        samples: Vec::new(),
                        stress_checks: Vec::new(),
                    },
                })
            })
            .map_err(self.err())?
            .collect::<rusqlite::Result<Vec<_>>>()
            .map_err(self.err())?;
        let mut out = rows;
        let mut samples = self
            .conn
            .prepare(
                "SELECT axial_strain, volumetric_strain, sigma_axial, sigma_x, sigma_y, phi_deg, packing_fraction,
                    coordination, agitation FROM element_samples WHERE job_key = ?1 ORDER BY sample",
            )
            .map_err(self.err())?;
        for test in &mut out {
            test.record.samples = samples
                .query_map([&test.job_key], |row| {
                    Ok(ElementSampleRow {
                        axial_strain: row.get(0)?,
                        volumetric_strain: row.get(1)?,
                        sigma_axial: row.get(2)?,
                        sigma_x: row.get(3)?,
                        sigma_y: row.get(4)?,
                        phi_deg: row.get(5)?,
                        packing_fraction: row.get(6)?,
                        coordination: row.get(7)?,
                        agitation: row.get(8)?,
                    })
                })
                .map_err(self.err())?
                .collect::<rusqlite::Result<Vec<_>>>()
                .map_err(self.err())?;
        }
        Ok(out)
    }
}
