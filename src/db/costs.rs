//! Cost records of attempts (wall and CPU time, memory, per phase and per kernel section), and
//! the observations the cost model is fitted to.

use super::{Db, Result};
use rusqlite::params;
use rusqlite::types::Value;

/// One phase or kernel section of an attempt.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CostItem {
    pub name: String,
    pub steps: Option<i64>,
    pub particle_steps: Option<i64>,
    pub wall_seconds: f64,
    pub cpu_seconds: Option<f64>,
}

/// What one attempt cost, whatever its outcome.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct AttemptCost {
    pub threads: i64,
    pub wall_seconds: f64,
    pub cpu_seconds: Option<f64>,
    /// Bytes held by the kernel's own arrays at the end of the attempt.
    pub tracked_memory: Option<i64>,
    /// Peak resident set of the whole process so far (jobs share it) \[bytes\].
    pub peak_rss: Option<i64>,
    pub phases: Vec<CostItem>,
    pub sections: Vec<CostItem>,
    pub overlaps: Vec<OverlapRow>,
    pub stiffness: Vec<StiffnessRow>,
}

/// The sampled dt·ω distribution of one contact class and component in one attempt.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StiffnessRow {
    pub class: String,
    /// `normal` or `tangential`.
    pub component: String,
    pub samples: i64,
    pub median: f64,
    pub p99: f64,
    pub p999: f64,
    pub above_warning: f64,
}

/// The sampled overlap distribution of one contact class in one attempt (δ/r).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct OverlapRow {
    pub class: String,
    pub samples: i64,
    pub median: f64,
    pub p99: f64,
    pub p999: f64,
    pub stretched: f64,
}

/// A phase of a finished attempt that started from scratch (not from a checkpoint), with the
/// parameters of its job: what the cost model learns from.
#[derive(Clone, Debug, PartialEq)]
pub struct CostObservation {
    pub job_key: String,
    pub kind: String,
    pub params_json: String,
    pub threads: Option<i64>,
    pub phase: String,
    pub wall_seconds: f64,
    /// CPU time of the job's own threads in the phase (absent in records before it was kept).
    pub cpu_seconds: Option<f64>,
}

impl Db {
    /// Stores an attempt's cost. Not fenced by the lease: a stale attempt's cost was still spent.
    pub fn record_attempt_cost(
        &mut self,
        job_key: &str,
        attempt: i64,
        cost: &AttemptCost,
    ) -> Result<()> {
        self.write(|tx| {
            tx.execute(
                "UPDATE attempts SET cpu_seconds = ?3, threads = ?4, tracked_memory = ?5, peak_rss = ?6,
                    wall_seconds = COALESCE(wall_seconds, ?7)
                 WHERE job_key = ?1 AND attempt = ?2",
                params![
                    job_key,
                    attempt,
                    cost.cpu_seconds,
                    cost.threads,
                    cost.tracked_memory,
                    cost.peak_rss,
                    cost.wall_seconds
                ],
            )?;
            let mut insert = tx.prepare(
                "INSERT OR REPLACE INTO attempt_costs (job_key, attempt, scope, name, steps, particle_steps, wall_seconds, cpu_seconds)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8)",
            )?;
            for (scope, items) in [("phase", &cost.phases), ("section", &cost.sections)] {
                for item in items {
                    insert.execute(params![
                        job_key,
                        attempt,
                        scope,
                        item.name,
                        item.steps,
                        item.particle_steps,
                        item.wall_seconds,
                        item.cpu_seconds
                    ])?;
                }
            }
            let mut overlaps = tx.prepare(
                "INSERT OR REPLACE INTO attempt_overlaps (job_key, attempt, class, samples, median, p99, p999, stretched)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8)",
            )?;
            for o in &cost.overlaps {
                overlaps.execute(params![
                    job_key,
                    attempt,
                    o.class,
                    o.samples,
                    o.median,
                    o.p99,
                    o.p999,
                    o.stretched
                ])?;
            }
            let mut stiffness = tx.prepare(
                "INSERT OR REPLACE INTO attempt_stiffness (job_key, attempt, class, component, samples, median, p99, p999, above_warning)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9)",
            )?;
            for s in &cost.stiffness {
                stiffness.execute(params![
                    job_key,
                    attempt,
                    s.class,
                    s.component,
                    s.samples,
                    s.median,
                    s.p99,
                    s.p999,
                    s.above_warning
                ])?;
            }
            Ok(())
        })
    }

    /// Phase costs of the most recent `limit` finished attempts that ran from scratch.
    pub fn cost_observations(&self, limit: i64) -> Result<Vec<CostObservation>> {
        self.observations(
            "SELECT job_key, attempt, threads FROM attempts
             WHERE outcome = 'done' AND resumed_from_step IS NULL AND threads IS NOT NULL
             ORDER BY ended_at DESC LIMIT ?1",
            Value::Integer(limit),
        )
    }

    /// Phase costs of the finished from-scratch attempts of a campaign's jobs and beds.
    pub fn campaign_cost_observations(&self, campaign: &str) -> Result<Vec<CostObservation>> {
        self.observations(
            "SELECT a.job_key, a.attempt, a.threads FROM attempts a
             JOIN campaign_jobs l ON l.job_key = a.job_key AND l.campaign = ?1
             WHERE a.outcome = 'done' AND a.resumed_from_step IS NULL AND a.threads IS NOT NULL",
            Value::Text(campaign.to_string()),
        )
    }

    fn observations(&self, attempts_sql: &str, argument: Value) -> Result<Vec<CostObservation>> {
        let sql = format!(
            "SELECT j.job_key, j.kind, j.params_json, a.threads, c.name, c.wall_seconds, c.cpu_seconds
             FROM ({attempts_sql}) a
             JOIN jobs j ON j.job_key = a.job_key
             JOIN attempt_costs c ON c.job_key = a.job_key AND c.attempt = a.attempt AND c.scope = 'phase'
             ORDER BY a.job_key, c.name"
        );
        let mut stmt = self.conn.prepare(&sql).map_err(self.err())?;
        let rows = stmt
            .query_map([argument], |r| {
                Ok(CostObservation {
                    job_key: r.get(0)?,
                    kind: r.get(1)?,
                    params_json: r.get(2)?,
                    threads: r.get(3)?,
                    phase: r.get(4)?,
                    wall_seconds: r.get(5)?,
                    cpu_seconds: r.get(6)?,
                })
            })
            .map_err(self.err())?;
        rows.collect::<std::result::Result<_, _>>()
            .map_err(self.err())
    }

    /// Kind and parameters of the queued and running jobs (of one campaign, or all).
    pub fn pending_jobs(&self, campaign: Option<&str>) -> Result<Vec<(String, String, String)>> {
        let mut stmt = self
            .conn
            .prepare(
                "SELECT j.job_key, j.kind, j.params_json FROM jobs j
                 WHERE j.state IN ('queued', 'running')
                   AND (?1 IS NULL OR EXISTS (SELECT 1 FROM campaign_jobs c WHERE c.campaign = ?1 AND c.job_key = j.job_key))
                 ORDER BY j.job_key",
            )
            .map_err(self.err())?;
        let rows = stmt
            .query_map([campaign], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)))
            .map_err(self.err())?;
        rows.collect::<std::result::Result<_, _>>()
            .map_err(self.err())
    }

    /// Those of `keys` that are done (their result is stored).
    pub fn done_among(&self, keys: &[&str]) -> Result<std::collections::HashSet<String>> {
        let mut stmt = self
            .conn
            .prepare("SELECT 1 FROM jobs WHERE job_key = ?1 AND state = 'done'")
            .map_err(self.err())?;
        let mut done = std::collections::HashSet::new();
        for key in keys {
            if stmt.exists([key]).map_err(self.err())? {
                done.insert(key.to_string());
            }
        }
        Ok(done)
    }

    /// The finished penetration jobs of a campaign with what a convergence table needs.
    pub fn convergence_rows(&self, campaign: &str) -> Result<Vec<ConvergenceRow>> {
        let mut stmt = self
            .conn
            .prepare(
                "SELECT c.parameter, c.value, c.replica, c.job_key, j.params_json, fa.k_phi, fa.k_phi_stderr,
                        fm.phi_deg, fm.phi_spread_deg, r.wall_seconds, e.relative_residual
                 FROM campaign_jobs c
                 JOIN jobs j ON j.job_key = c.job_key AND j.kind = 'penetration' AND j.state = 'done'
                 LEFT JOIN fits fa ON fa.job_key = c.job_key AND fa.method = 'auto'
                 LEFT JOIN fits fm ON fm.job_key = c.job_key AND fm.method = 'auto-mc'
                 LEFT JOIN results r ON r.job_key = c.job_key
                 LEFT JOIN job_energy e ON e.job_key = c.job_key
                 WHERE c.campaign = ?1 AND c.study <> '(beds)'
                 ORDER BY c.parameter, c.value, c.replica",
            )
            .map_err(self.err())?;
        let rows = stmt
            .query_map([campaign], |r| {
                Ok(ConvergenceRow {
                    parameter: r.get(0)?,
                    value: r.get(1)?,
                    replica: r.get(2)?,
                    job_key: r.get(3)?,
                    params_json: r.get(4)?,
                    k_phi: r.get(5)?,
                    k_phi_stderr: r.get(6)?,
                    phi_deg: r.get(7)?,
                    phi_error_deg: r.get(8)?,
                    wall_seconds: r.get(9)?,
                    energy_residual: r.get(10)?,
                })
            })
            .map_err(self.err())?;
        rows.collect::<std::result::Result<_, _>>()
            .map_err(self.err())
    }
}

/// One finished job of a campaign, for the convergence tables.
#[derive(Clone, Debug, PartialEq)]
pub struct ConvergenceRow {
    /// The varied key ('' for a study's baseline) and its value as submitted.
    pub parameter: String,
    pub value: Option<String>,
    pub replica: i64,
    pub job_key: String,
    pub params_json: String,
    pub k_phi: Option<f64>,
    pub k_phi_stderr: Option<f64>,
    /// The averaged-field φ (method `auto-mc`) and its jackknife error.
    pub phi_deg: Option<f64>,
    pub phi_error_deg: Option<f64>,
    pub wall_seconds: Option<f64>,
    /// |R| / W_int of the penetration's energy balance (`job_energy`).
    pub energy_residual: Option<f64>,
}
