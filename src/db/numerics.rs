//! What `kphi report numerics` reads: per penetration job of a campaign, the numbers that say
//! whether its integration can be trusted (dt·ω and overlap distributions, energy residual).

use super::{Db, Result};

/// One penetration job of a campaign with its numerical diagnostics (the newest attempt's
/// sampled distributions).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct NumericsRow {
    pub job_key: String,
    /// The varied key ('' for a baseline) and its value as submitted.
    pub parameter: String,
    pub value: Option<String>,
    pub replica: i64,
    pub state: String,
    pub params_json: String,
    pub steps: Option<i64>,
    pub max_stiffness_number: Option<f64>,
    pub max_overlap_fraction: Option<f64>,
    /// 99.9th percentiles of dt·ω (grain–grain, normal and tangential) and of δ/r (grain–grain,
    /// grain–intruder).
    pub stiffness_normal_p999: Option<f64>,
    pub stiffness_tangential_p999: Option<f64>,
    pub overlap_pairs_p999: Option<f64>,
    pub overlap_intruder_p999: Option<f64>,
    pub energy_residual: Option<f64>,
    pub warnings: Option<String>,
    pub last_error: Option<String>,
}

impl Db {
    /// Every penetration job of `campaign` (once, whatever studies list it), in study order.
    pub fn numerics_rows(&self, campaign: &str) -> Result<Vec<NumericsRow>> {
        let mut stmt = self
            .conn
            .prepare(
                "WITH links AS (
                     SELECT job_key, MIN(parameter) AS parameter, MIN(value) AS value, MIN(replica) AS replica
                     FROM campaign_jobs WHERE campaign = ?1 AND study <> '(beds)' GROUP BY job_key),
                 latest AS (SELECT job_key, MAX(attempt) AS attempt FROM attempts GROUP BY job_key)
                 SELECT l.job_key, l.parameter, l.value, l.replica, j.state, j.params_json, r.steps,
                        r.max_stiffness_number, r.max_overlap_fraction,
                        (SELECT p999 FROM attempt_stiffness s WHERE s.job_key = l.job_key AND s.attempt = a.attempt
                            AND s.class = 'grain-grain' AND s.component = 'normal'),
                        (SELECT p999 FROM attempt_stiffness s WHERE s.job_key = l.job_key AND s.attempt = a.attempt
                            AND s.class = 'grain-grain' AND s.component = 'tangential'),
                        (SELECT p999 FROM attempt_overlaps o WHERE o.job_key = l.job_key AND o.attempt = a.attempt
                            AND o.class = 'grain-grain'),
                        (SELECT p999 FROM attempt_overlaps o WHERE o.job_key = l.job_key AND o.attempt = a.attempt
                            AND o.class = 'grain-intruder'),
                        e.relative_residual, r.warnings, j.last_error
                 FROM links l
                 JOIN jobs j ON j.job_key = l.job_key AND j.kind = 'penetration'
                 LEFT JOIN latest a ON a.job_key = l.job_key
                 LEFT JOIN results r ON r.job_key = l.job_key
                 LEFT JOIN job_energy e ON e.job_key = l.job_key
                 ORDER BY l.parameter, l.value, l.replica",
            )
            .map_err(self.err())?;
        let rows = stmt
            .query_map([campaign], |r| {
                Ok(NumericsRow {
                    job_key: r.get(0)?,
                    parameter: r.get(1)?,
                    value: r.get(2)?,
                    replica: r.get(3)?,
                    state: r.get(4)?,
                    params_json: r.get(5)?,
                    steps: r.get(6)?,
                    max_stiffness_number: r.get(7)?,
                    max_overlap_fraction: r.get(8)?,
                    stiffness_normal_p999: r.get(9)?,
                    stiffness_tangential_p999: r.get(10)?,
                    overlap_pairs_p999: r.get(11)?,
                    overlap_intruder_p999: r.get(12)?,
                    energy_residual: r.get(13)?,
                    warnings: r.get(14)?,
                    last_error: r.get(15)?,
                })
            })
            .map_err(self.err())?;
        rows.collect::<std::result::Result<_, _>>()
            .map_err(self.err())
    }
}
