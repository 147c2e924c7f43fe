//! The job life cycle: claims fenced by the attempt number, heartbeats, reaping, failure,
//! interruption, cancellation and retries.

use super::rows::*;
use super::states::{JobKey, JobKind, Liveness};
use super::{Db, Result};
use rusqlite::{params, OptionalExtension};

/// A job whose process died this many times in a row without a newer checkpoint fails.
pub const DEATHS_WITHOUT_PROGRESS: i64 = 3;

impl Db {
    /// Returns running jobs whose heartbeat is older than `grace` seconds to the queue (or to
    /// `failed` once `max_counted_failures` is reached), recording the attempt as `lost`.
    /// Leases held by an external engine (`lease_owner` starting with `external:`) are left alone.
    pub fn reap_stale(
        &mut self,
        now: f64,
        grace: f64,
        max_counted_failures: i64,
    ) -> Result<Vec<String>> {
        self.reap(now, grace, max_counted_failures, &|_| Liveness::Unknown)
    }

    /// Puts back running jobs whose runner is gone. A lease whose process `liveness` reports
    /// dead is reaped at once and its attempt recorded `lost` without counting against the job,
    /// unless the job died [`DEATHS_WITHOUT_PROGRESS`] times with no newer checkpoint, when it
    /// fails. A lease whose owner may be alive but has not heart-beaten within `grace` is
    /// reaped as before, counted (a live process that stopped working is evidence).
    /// `external:` leases are left to their own mechanism.
    pub fn reap(
        &mut self,
        now: f64,
        grace: f64,
        max_counted_failures: i64,
        liveness: &dyn Fn(&str) -> Liveness,
    ) -> Result<Vec<String>> {
        self.write(|tx| {
            #[allow(clippy::type_complexity)]
            let running: Vec<(String, i64, Option<String>, f64, i64, Option<i64>, Option<i64>)> = {
                let mut stmt = tx.prepare(
                    "SELECT j.job_key, j.attempts, j.lease_owner, COALESCE(j.heartbeat_at, 0), j.deaths_without_progress,
                            j.death_checkpoint_step, c.step
                     FROM jobs j LEFT JOIN checkpoints c ON c.job_key = j.job_key
                     WHERE j.state = 'running' AND (j.lease_owner IS NULL OR j.lease_owner NOT LIKE 'external:%')
                     ORDER BY j.job_key",
                )?;
                let rows = stmt.query_map([], |r| {
                    Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?, r.get(4)?, r.get(5)?, r.get(6)?))
                })?;
                rows.collect::<std::result::Result<_, _>>()?
            };
            let mut reaped = Vec::new();
            for (key, attempt, owner, heartbeat, deaths, death_step, step) in running {
                let dead = owner.as_deref().map(liveness) == Some(Liveness::Dead);
                if dead {
                    let progressed = step.is_some() && step > death_step;
                    let deaths = if progressed { 0 } else { deaths + 1 };
                    let give_up = deaths >= DEATHS_WITHOUT_PROGRESS;
                    tx.execute(
                        "UPDATE jobs SET deaths_without_progress = ?3, death_checkpoint_step = ?4,
                            state = CASE WHEN ?5 THEN 'failed' ELSE 'queued' END,
                            last_error = CASE WHEN ?5 THEN ?6 ELSE last_error END,
                            lease_owner = NULL, heartbeat_at = NULL, updated_at = ?2
                         WHERE job_key = ?1 AND state = 'running'",
                        params![
                            key,
                            now,
                            deaths,
                            step,
                            give_up,
                            format!("process died {deaths} times running this job without progress")
                        ],
                    )?;
                    tx.execute(
                        "UPDATE attempts SET outcome = 'lost', ended_at = ?3, error = 'its process died (not counted against the job)'
                         WHERE job_key = ?1 AND attempt = ?2 AND outcome = 'running'",
                        params![key, attempt, now],
                    )?;
                } else if heartbeat < now - grace {
                    tx.execute(
                        "UPDATE jobs SET counted_failures = counted_failures + 1,
                            state = CASE WHEN counted_failures + 1 >= ?3 THEN 'failed' ELSE 'queued' END,
                            last_error = CASE WHEN counted_failures + 1 >= ?3 THEN 'lease lost too often (worker stopped heart-beating)' ELSE last_error END,
                            lease_owner = NULL, heartbeat_at = NULL, updated_at = ?2
                         WHERE job_key = ?1 AND state = 'running'",
                        params![key, now, max_counted_failures],
                    )?;
                    tx.execute(
                        "UPDATE attempts SET outcome = 'lost', ended_at = ?3, error = 'no heartbeat within the grace period'
                         WHERE job_key = ?1 AND attempt = ?2 AND outcome = 'running'",
                        params![key, attempt, now],
                    )?;
                } else {
                    continue;
                }
                fail_dependants(tx, &key, now)?;
                reaped.push(key);
            }
            Ok(reaped)
        })
    }

    /// Atomically claims the queued job with the largest estimated cost (ties by key) whose
    /// estimated memory fits `memory_budget`, optionally within one campaign.
    pub fn claim(
        &mut self,
        worker: &str,
        now: f64,
        campaign: Option<&str>,
        memory_budget: i64,
    ) -> Result<Option<Claim>> {
        self.write(|tx| {
            let candidate: Option<(JobKey, String, f64, i64, JobKind, Option<String>)> = tx
                .query_row(
                    "SELECT job_key, params_json, estimated_cost, estimated_memory, kind, bed_key FROM jobs j
                     WHERE state = 'queued' AND estimated_memory <= ?2
                       AND (?1 IS NULL OR EXISTS (SELECT 1 FROM campaign_jobs c WHERE c.job_key = j.job_key AND c.campaign = ?1))
                       AND (j.bed_key IS NULL OR EXISTS (SELECT 1 FROM jobs b WHERE b.job_key = j.bed_key AND b.state = 'done'))
                     ORDER BY priority DESC, job_key LIMIT 1",
                    params![campaign, memory_budget],
                    |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?, r.get(4)?, r.get(5)?)),
                )
                .optional()?;
            let Some((job_key, params_json, estimated_cost, estimated_memory, kind, bed_key)) =
                candidate
            else {
                return Ok(None);
            };
            let changed = tx
                .execute(
                    "UPDATE jobs SET state = 'running', attempts = attempts + 1, lease_owner = ?2, heartbeat_at = ?3, updated_at = ?3
                     WHERE job_key = ?1 AND state = 'queued'",
                    params![job_key, worker, now],
                )?;
            if changed != 1 {
                return Ok(None);
            }
            let attempt: i64 = tx
                .query_row(
                    "SELECT attempts FROM jobs WHERE job_key = ?1",
                    [&job_key],
                    |r| r.get(0),
                )?;
            tx.execute(
                "INSERT INTO attempts (job_key, attempt, worker, started_at, estimated_cost, kernel_version) VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
                params![job_key, attempt, worker, now, estimated_cost, crate::dem::MODEL_VERSION],
            )?;
            Ok(Some(Claim {
                job_key,
                kind,
                bed_key,
                attempt,
                params_json,
                estimated_cost,
                estimated_memory,
            }))
        })
    }

    /// Renews a lease. False if the lease is no longer this attempt's (reaped, cancelled).
    pub fn heartbeat(&mut self, job_key: &str, attempt: i64, now: f64) -> Result<bool> {
        self.write(|tx| {
            let n = tx
                .execute(
                    "UPDATE jobs SET heartbeat_at = ?3 WHERE job_key = ?1 AND attempts = ?2 AND state = 'running'",
                    params![job_key, attempt, now],
                )?;
            Ok(n == 1)
        })
    }

    /// A bed whose file has gone missing is prepared again: back to `queued`.
    pub fn requeue_bed(&mut self, bed_key: &str, now: f64) -> Result<()> {
        self.write(|tx| {
            tx.execute("DELETE FROM beds WHERE bed_key = ?1", [bed_key])?;
            tx.execute(
                "UPDATE jobs SET state = 'queued', last_error = 'bed file missing; preparing again', updated_at = ?2 WHERE job_key = ?1 AND state = 'done'",
                params![bed_key, now],
            )?;
            Ok(())
        })
    }

    /// Records a failed attempt. A deterministic failure fails the job at once; others requeue
    /// it until `max_counted_failures`. Fenced like [`Db::complete`].
    pub fn fail(
        &mut self,
        claim: &Claim,
        error: &str,
        deterministic: bool,
        max_counted_failures: i64,
        wall_seconds: f64,
        now: f64,
    ) -> Result<bool> {
        self.write(|tx| {
            let fenced = tx
                .execute(
                    "UPDATE jobs SET counted_failures = counted_failures + 1,
                        state = CASE WHEN ?4 OR counted_failures + 1 >= ?5 THEN 'failed' ELSE 'queued' END,
                        last_error = ?3, lease_owner = NULL, heartbeat_at = NULL, updated_at = ?6
                     WHERE job_key = ?1 AND attempts = ?2 AND state = 'running'",
                    params![claim.job_key, claim.attempt, error, deterministic, max_counted_failures, now],
                )?;
            if fenced == 1 {
                tx.execute(
                    "UPDATE attempts SET outcome = 'failed', ended_at = ?3, error = ?4, wall_seconds = ?5 WHERE job_key = ?1 AND attempt = ?2",
                    params![claim.job_key, claim.attempt, now, error, wall_seconds],
                )?;
                fail_dependants(tx, &claim.job_key, now)?;
            }
            Ok(fenced == 1)
        })
    }

    /// Records a failed attempt whose cause is outside the job (a full disk): its error is kept,
    /// the job goes back to the queue and the failure is not counted against it.
    pub fn fail_uncounted(
        &mut self,
        claim: &Claim,
        error: &str,
        wall_seconds: f64,
        now: f64,
    ) -> Result<bool> {
        self.write(|tx| {
            let fenced = tx.execute(
                "UPDATE jobs SET state = 'queued', last_error = ?3, lease_owner = NULL, heartbeat_at = NULL, updated_at = ?4
                 WHERE job_key = ?1 AND attempts = ?2 AND state = 'running'",
                params![claim.job_key, claim.attempt, error, now],
            )?;
            if fenced == 1 {
                tx.execute(
                    "UPDATE attempts SET outcome = 'failed', ended_at = ?3, error = ?4, wall_seconds = ?5 WHERE job_key = ?1 AND attempt = ?2",
                    params![claim.job_key, claim.attempt, now, error, wall_seconds],
                )?;
            }
            Ok(fenced == 1)
        })
    }

    /// Returns an interrupted job to the queue without counting the attempt.
    pub fn interrupt(&mut self, claim: &Claim, wall_seconds: f64, now: f64) -> Result<bool> {
        self.write(|tx| {
            let fenced = tx
                .execute(
                    "UPDATE jobs SET state = 'queued', lease_owner = NULL, heartbeat_at = NULL, updated_at = ?3
                     WHERE job_key = ?1 AND attempts = ?2 AND state = 'running'",
                    params![claim.job_key, claim.attempt, now],
                )?;
            tx.execute(
                "UPDATE attempts SET outcome = 'interrupted', ended_at = ?3, wall_seconds = ?4 WHERE job_key = ?1 AND attempt = ?2 AND outcome = 'running'",
                params![claim.job_key, claim.attempt, now, wall_seconds],
            )?;
            Ok(fenced == 1)
        })
    }

    /// Records a checkpoint written by attempt `attempt`; ignored (false) if that attempt no
    /// longer holds the job, so a worker that lost its lease cannot redirect a resume.
    pub fn record_checkpoint(
        &mut self,
        job_key: &str,
        attempt: i64,
        path: &str,
        phase: &str,
        step: i64,
        now: f64,
    ) -> Result<bool> {
        let path = self.relative_file(path);
        self.write(|tx| {
            let n = tx
                .execute(
                    "INSERT OR REPLACE INTO checkpoints (job_key, path, phase, step, model_version, written_at)
                     SELECT ?1, ?2, ?3, ?4, ?5, ?6 WHERE EXISTS (SELECT 1 FROM jobs WHERE job_key = ?1 AND attempts = ?7 AND state = 'running')",
                    params![job_key, path, phase, step, crate::dem::MODEL_VERSION, now, attempt],
                )?;
            Ok(n == 1)
        })
    }

    pub fn note_attempt(
        &mut self,
        job_key: &str,
        attempt: i64,
        resumed_from_step: Option<i64>,
        note: Option<&str>,
    ) -> Result<()> {
        self.write(|tx| {
            tx.execute(
                "UPDATE attempts SET resumed_from_step = ?3, error = COALESCE(?4, error) WHERE job_key = ?1 AND attempt = ?2",
                params![job_key, attempt, resumed_from_step, note],
            )?;
            Ok(())
        })
    }

    /// Cancels queued (and marks running) jobs of a campaign or a job-key prefix.
    /// Cancels the queued and running jobs of a campaign, or the one job with exactly this key
    /// (resolve a prefix first with [`Db::keys_with_prefix`]).
    pub fn cancel(
        &mut self,
        campaign: Option<&str>,
        job_key: Option<&str>,
        now: f64,
    ) -> Result<usize> {
        self.write(|tx| {
            let n = tx
                .execute(
                    "UPDATE jobs SET state = 'cancelled', lease_owner = NULL, heartbeat_at = NULL, updated_at = ?3
                     WHERE state IN ('queued', 'running')
                       AND (?1 IS NULL OR job_key IN (SELECT job_key FROM campaign_jobs WHERE campaign = ?1))
                       AND (?2 IS NULL OR job_key = ?2)",
                    params![campaign, job_key, now],
                )?;
            Ok(n)
        })
    }

    /// Requeues failed (and cancelled, if asked) jobs, resetting their counted failures.
    pub fn retry(
        &mut self,
        campaign: Option<&str>,
        include_cancelled: bool,
        now: f64,
    ) -> Result<usize> {
        self.write(|tx| {
            let n = tx
                .execute(
                    "UPDATE jobs SET state = 'queued', counted_failures = 0, updated_at = ?2
                     WHERE (state = 'failed' OR (?3 AND state = 'cancelled'))
                       AND (?1 IS NULL OR job_key IN (SELECT job_key FROM campaign_jobs WHERE campaign = ?1))",
                    params![campaign, now, include_cancelled],
                )?;
            Ok(n)
        })
    }
}

/// When `bed_key` has just failed for good, its queued dependants fail with it.
pub(super) fn fail_dependants(
    tx: &rusqlite::Transaction,
    bed_key: &str,
    now: f64,
) -> rusqlite::Result<usize> {
    tx.execute(
        "UPDATE jobs SET state = 'failed', updated_at = ?2,
            last_error = 'its bed ' || ?1 || ' failed: ' || COALESCE((SELECT last_error FROM jobs WHERE job_key = ?1), '')
         WHERE bed_key = ?1 AND state = 'queued' AND EXISTS (SELECT 1 FROM jobs WHERE job_key = ?1 AND state = 'failed')",
        params![bed_key, now],
    )
}
