//! Derived jobs: a penetration job that blew up under the policy `numerics.on_blowup =
//! "halve-dt"` is failed, and a copy at half its penetration time step is queued in its place —
//! its own key, `derived_from` and the reason recorded, linked to every study of its parent so
//! it stands in for it in the study views (`fig7_points.derived_from` flags it).

use super::rows::DerivedJob;
use super::slurm::{columns_of, quoted};
use super::{Db, Result};
use rusqlite::params;

impl Db {
    /// Queues `job` in place of `parent`, which has just failed: a copy of the parent's row with
    /// the derived key and parameters, twice its estimated cost, `derived_from` and the reason,
    /// and the parent's study links. Only where the parent's policy is `halve-dt` and the parent
    /// is not itself derived twice (at most two halvings); a job of that key already in the
    /// database is linked, not replaced. True when something was queued or linked.
    pub fn derive_job(&mut self, parent: &str, job: &DerivedJob, now: f64) -> Result<bool> {
        let columns = columns_of(&self.conn, "main", "jobs").map_err(self.err())?;
        let value = |column: &str| -> String {
            match column {
                "job_key" => "?2".into(),
                "params_json" => "?3".into(),
                "derived_reason" => "?4".into(),
                "created_at" | "updated_at" => "?5".into(),
                "derived_from" => "?1".into(),
                "state" => "'queued'".into(),
                "attempts" | "counted_failures" | "deaths_without_progress" => "0".into(),
                "lease_owner" | "heartbeat_at" | "last_error" | "death_checkpoint_step" => {
                    "NULL".into()
                }
                "estimated_cost" => "2 * estimated_cost".into(),
                other => format!("\"{other}\""),
            }
        };
        let sql = format!(
            "INSERT OR IGNORE INTO jobs ({}) SELECT {} FROM jobs
             WHERE job_key = ?1 AND on_blowup = 'halve-dt' AND kind = 'penetration'
               AND (derived_from IS NULL OR (SELECT p.derived_from FROM jobs p WHERE p.job_key = jobs.derived_from) IS NULL)",
            quoted(&columns),
            columns.iter().map(|c| value(c)).collect::<Vec<_>>().join(", ")
        );
        self.write(|tx| {
            let allowed: bool = tx.query_row(
                "SELECT on_blowup = 'halve-dt' AND (derived_from IS NULL OR (SELECT p.derived_from FROM jobs p WHERE p.job_key = jobs.derived_from) IS NULL)
                 FROM jobs WHERE job_key = ?1",
                [parent],
                |r| r.get(0),
            )?;
            if !allowed {
                return Ok(false);
            }
            tx.execute(&sql, params![parent, job.job_key, job.params_json, job.reason, now])?;
            tx.execute(
                "INSERT OR IGNORE INTO campaign_jobs (campaign, job_key, study, parameter, value, replica)
                 SELECT campaign, ?2, study, parameter, value, replica FROM campaign_jobs WHERE job_key = ?1",
                params![parent, job.job_key],
            )?;
            Ok(true)
        })
    }
}
