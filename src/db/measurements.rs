//! Measurements beside a job's fits: its local-slope profile, its φ readings of the averaged
//! co-moving field and the sums behind them; pooled readings per parameter point; analysis
//! settings recorded on a campaign.

use super::rows::*;
use super::{Db, Result};
use rusqlite::{params, OptionalExtension, Transaction};

const INSERT_READING: &str = "INSERT OR REPLACE INTO phi_readings (subject, subject_kind, reading, estimator, width_d,
    strain_rate_threshold, configurations, all_configurations, phi_deg, error_deg, zone_cells, zone_connected, band_cells,
    band_r_m, band_z_m, frames, lode, misalignment_deg, inertial_number, regime_c_reached, window_h_min, window_h_max,
    converged, note)
    VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16, ?17, ?18, ?19, ?20, ?21, ?22, ?23, ?24)";

fn insert_readings(
    tx: &Transaction,
    subject: &str,
    kind: &str,
    rows: &[PhiReadingRow],
) -> rusqlite::Result<()> {
    tx.execute(
        "DELETE FROM phi_readings WHERE subject = ?1 AND subject_kind = ?2",
        params![subject, kind],
    )?;
    let mut stmt = tx.prepare(INSERT_READING)?;
    for r in rows {
        stmt.execute(params![
            subject,
            kind,
            r.reading,
            r.estimator,
            r.width_d,
            r.strain_rate_threshold,
            r.configurations,
            r.all_configurations,
            r.phi_deg,
            r.error_deg,
            r.zone_cells,
            r.zone_connected,
            r.band_cells,
            r.band_r_m,
            r.band_z_m,
            r.frames,
            r.lode,
            r.misalignment_deg,
            r.inertial_number,
            r.regime_c_reached,
            r.window_h_min,
            r.window_h_max,
            r.converged,
            r.note
        ])?;
    }
    Ok(())
}

/// The measurement rows of one finished job (inside `complete`'s transaction).
pub(super) fn insert_job_measurements(
    tx: &Transaction,
    key: &str,
    record: &ResultRecord,
) -> rusqlite::Result<()> {
    let mut slope = tx.prepare(
        "INSERT INTO slope_profiles (job_key, h_s, slope, stderr, points) VALUES (?1, ?2, ?3, ?4, ?5)",
    )?;
    for s in &record.slope_profile {
        slope.execute(params![key, s.h_s, s.slope, s.stderr, s.points])?;
    }
    let mut sums =
        tx.prepare("INSERT INTO comoving_fields (job_key, estimator, sums) VALUES (?1, ?2, ?3)")?;
    for (estimator, blob) in &record.comoving {
        sums.execute(params![key, estimator, blob])?;
    }
    insert_readings(tx, key, "job", &record.phi_readings)
}

impl Db {
    /// Replaces a finished job's measurement (slope profile, φ readings, co-moving sums), as
    /// `kphi analyse` measures it again from what is stored.
    pub fn replace_job_measurement(
        &mut self,
        job_key: &str,
        slope_profile: &[SlopeRow],
        readings: &[PhiReadingRow],
        comoving: &[(String, Vec<u8>)],
    ) -> Result<()> {
        self.write(|tx| {
            tx.execute("DELETE FROM slope_profiles WHERE job_key = ?1", [job_key])?;
            tx.execute("DELETE FROM comoving_fields WHERE job_key = ?1", [job_key])?;
            let mut slope = tx.prepare(
                "INSERT INTO slope_profiles (job_key, h_s, slope, stderr, points) VALUES (?1, ?2, ?3, ?4, ?5)",
            )?;
            for s in slope_profile {
                slope.execute(params![job_key, s.h_s, s.slope, s.stderr, s.points])?;
            }
            let mut sums = tx.prepare(
                "INSERT INTO comoving_fields (job_key, estimator, sums) VALUES (?1, ?2, ?3)",
            )?;
            for (estimator, blob) in comoving {
                sums.execute(params![job_key, estimator, blob])?;
            }
            insert_readings(tx, job_key, "job", readings)
        })
    }

    /// Replaces the pooled readings of a parameter point.
    pub fn store_point_readings(&mut self, point_key: &str, rows: &[PhiReadingRow]) -> Result<()> {
        self.write(|tx| insert_readings(tx, point_key, "point", rows))
    }

    /// The stored co-moving sums of a job: (estimator label, encoded configurations).
    pub fn comoving_sums(&self, job_key: &str) -> Result<Vec<(String, Vec<u8>)>> {
        let w = self.err();
        let mut stmt = self
            .conn
            .prepare(
                "SELECT estimator, sums FROM comoving_fields WHERE job_key = ?1 ORDER BY estimator",
            )
            .map_err(&w)?;
        let rows = stmt
            .query_map([job_key], |r| Ok((r.get(0)?, r.get(1)?)))
            .map_err(&w)?
            .collect::<rusqlite::Result<Vec<_>>>()
            .map_err(&w)?;
        Ok(rows)
    }

    /// A job's FDR as (h̃, h_s, p̃) and its fits' shared inputs, for re-analysis.
    pub fn fdr_with_hs(&self, job_key: &str) -> Result<Vec<(f64, Option<f64>, f64)>> {
        let w = self.err();
        let mut stmt = self
            .conn
            .prepare("SELECT h, h_s, p FROM fdr_samples WHERE job_key = ?1 ORDER BY sample")
            .map_err(&w)?;
        let rows = stmt
            .query_map([job_key], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)))
            .map_err(&w)?
            .collect::<rusqlite::Result<Vec<_>>>()
            .map_err(&w)?;
        Ok(rows)
    }

    /// A job's stored FDR as rows (depth, force, h̃, p̃, h_s; the force components left out),
    /// for measuring it again.
    pub fn fdr_rows(&self, job_key: &str) -> Result<Vec<FdrRow>> {
        let w = self.err();
        let mut stmt = self
            .conn
            .prepare(
                "SELECT depth_m, force_n, h, p, h_s FROM fdr_samples WHERE job_key = ?1 ORDER BY sample",
            )
            .map_err(&w)?;
        let rows = stmt
            .query_map([job_key], |r| {
                Ok(FdrRow {
                    depth_m: r.get(0)?,
                    force_n: r.get(1)?,
                    h: r.get(2)?,
                    p: r.get(3)?,
                    h_s: r.get(4)?,
                    ..Default::default()
                })
            })
            .map_err(&w)?
            .collect::<rusqlite::Result<Vec<_>>>()
            .map_err(&w)?;
        Ok(rows)
    }

    /// Done penetration jobs of a campaign with their parameters (JSON), for pooling.
    pub fn done_penetration_jobs(&self, campaign: Option<&str>) -> Result<Vec<(String, String)>> {
        let w = self.err();
        let mut stmt = self
            .conn
            .prepare(
                "SELECT job_key, params_json FROM jobs j WHERE kind = 'penetration' AND state = 'done'
                 AND (?1 IS NULL OR EXISTS (SELECT 1 FROM campaign_jobs c WHERE c.campaign = ?1 AND c.job_key = j.job_key))
                 ORDER BY job_key",
            )
            .map_err(&w)?;
        let rows = stmt
            .query_map([campaign], |r| Ok((r.get(0)?, r.get(1)?)))
            .map_err(&w)?
            .collect::<rusqlite::Result<Vec<_>>>()
            .map_err(&w)?;
        Ok(rows)
    }

    /// A job's stored readings (subject kind `job`).
    pub fn job_readings(&self, job_key: &str) -> Result<Vec<PhiReadingRow>> {
        self.readings(job_key, "job")
    }

    fn readings(&self, subject: &str, kind: &str) -> Result<Vec<PhiReadingRow>> {
        let w = self.err();
        let mut stmt = self
            .conn
            .prepare(
                "SELECT reading, estimator, width_d, strain_rate_threshold, configurations, all_configurations, phi_deg,
                        error_deg, zone_cells, zone_connected, band_cells, band_r_m, band_z_m, frames, lode,
                        misalignment_deg, inertial_number, regime_c_reached, window_h_min, window_h_max, converged, note
                 FROM phi_readings WHERE subject = ?1 AND subject_kind = ?2
                 ORDER BY estimator, reading, strain_rate_threshold, configurations",
            )
            .map_err(&w)?;
        let rows = stmt
            .query_map(params![subject, kind], |r| {
                Ok(PhiReadingRow {
                    reading: r.get(0)?,
                    estimator: r.get(1)?,
                    width_d: r.get(2)?,
                    strain_rate_threshold: r.get(3)?,
                    configurations: r.get(4)?,
                    all_configurations: r.get(5)?,
                    phi_deg: r.get(6)?,
                    error_deg: r.get(7)?,
                    zone_cells: r.get(8)?,
                    zone_connected: r.get(9)?,
                    band_cells: r.get(10)?,
                    band_r_m: r.get(11)?,
                    band_z_m: r.get(12)?,
                    frames: r.get(13)?,
                    lode: r.get(14)?,
                    misalignment_deg: r.get(15)?,
                    inertial_number: r.get(16)?,
                    regime_c_reached: r.get(17)?,
                    window_h_min: r.get(18)?,
                    window_h_max: r.get(19)?,
                    converged: r.get(20)?,
                    note: r.get(21)?,
                })
            })
            .map_err(&w)?
            .collect::<rusqlite::Result<Vec<_>>>()
            .map_err(&w)?;
        Ok(rows)
    }

    /// Records an analysis setting on a campaign (never part of a key).
    pub fn set_campaign_setting(&mut self, campaign: &str, key: &str, value: &str) -> Result<()> {
        self.write(|tx| {
            tx.execute(
                "INSERT OR REPLACE INTO campaign_settings (campaign, key, value) VALUES (?1, ?2, ?3)",
                params![campaign, key, value],
            )?;
            Ok(())
        })
    }

    /// The h_s offset (surface − intruder start)/R of a job, from its result and parameters.
    pub fn hs_offset(&self, job_key: &str) -> Result<Option<f64>> {
        self.conn
            .query_row(
                "SELECT (r.surface_height_m - r.intruder_start_m) / (0.5 * j.intruder_diameter)
                 FROM results r JOIN jobs j USING (job_key) WHERE r.job_key = ?1",
                [job_key],
                |r| r.get::<_, Option<f64>>(0),
            )
            .optional()
            .map(Option::flatten)
            .map_err(self.err())
    }
}

impl Db {
    /// The linear fit of `method` for a job (the fields a figure draws).
    pub fn linear_fit(&self, job_key: &str, method: &str) -> Result<Option<FitRow>> {
        self.conn
            .query_row(
                "SELECT k_phi, k_phi_stderr, p0, fit_h_min, fit_h_max, h_a, h_b, fit_hs_min, fit_hs_max, steady
                 FROM fits WHERE job_key = ?1 AND method = ?2",
                params![job_key, method],
                |r| {
                    Ok(FitRow {
                        method: method.to_string(),
                        k_phi: r.get(0)?,
                        k_phi_stderr: r.get(1)?,
                        p0: r.get(2)?,
                        fit_h_min: r.get(3)?,
                        fit_h_max: r.get(4)?,
                        h_a: r.get(5)?,
                        h_b: r.get(6)?,
                        fit_hs_min: r.get(7)?,
                        fit_hs_max: r.get(8)?,
                        steady: r.get(9)?,
                        ..Default::default()
                    })
                },
            )
            .optional()
            .map_err(self.err())
    }

    /// A job's local-slope profile, in h_s order.
    pub fn slope_profile(&self, job_key: &str) -> Result<Vec<SlopeRow>> {
        let w = self.err();
        let mut stmt = self
            .conn
            .prepare("SELECT h_s, slope, stderr, points FROM slope_profiles WHERE job_key = ?1 ORDER BY h_s")
            .map_err(&w)?;
        let rows = stmt
            .query_map([job_key], |r| {
                Ok(SlopeRow {
                    h_s: r.get(0)?,
                    slope: r.get(1)?,
                    stderr: r.get(2)?,
                    points: r.get(3)?,
                })
            })
            .map_err(&w)?
            .collect::<rusqlite::Result<Vec<_>>>()
            .map_err(&w)?;
        Ok(rows)
    }
}
