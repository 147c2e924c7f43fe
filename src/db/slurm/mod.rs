//! The database side of Slurm dispatch: which queued jobs can go, recording a manifest and its
//! attempts under `external:slurm:` leases, the rows a compute node's scratch database is built
//! from, and ingesting the result file a task sends home (a SQLite file written by the same
//! migrations) in one transaction fenced by the attempt number.

use super::leases::fail_dependants;
use super::states::{JobKind, JobState};
use super::{Db, DbError, Result};
use rusqlite::types::Value;
use rusqlite::{params, OptionalExtension};
use std::path::Path;

/// One row as column → value (integers, reals, text, null; blobs are refused).
mod ingest;

pub type RowJson = serde_json::Map<String, serde_json::Value>;

/// Prefix of every lease a Slurm task holds.
pub const SLURM_LEASE_PREFIX: &str = "external:slurm:";

/// Tables whose rows belong to one job (`job_key`), copied from a result file when it is done.
const JOB_TABLES: &[&str] = &[
    "results",
    "fdr_samples",
    "fits",
    "field_frames",
    "field_summaries",
    "phi_estimates",
    "slope_profiles",
    "comoving_fields",
    "element_tests",
    "element_samples",
    "element_stress_checks",
    "job_energy",
];
/// Tables keyed by (job_key, attempt): what the attempt cost, whatever its outcome.
const ATTEMPT_TABLES: &[&str] = &["attempt_costs", "attempt_overlaps", "attempt_stiffness"];
/// Tables with a `job_key` that a result file never brings home, and why: identity and
/// campaign links stay the main database's, a checkpoint stays in the work directory, and the
/// dispatch record is the main database's own bookkeeping.
const NOT_COPIED: &[&str] = &["jobs", "campaign_jobs", "checkpoints", "slurm_dispatch"];
/// Columns of `results` that measure the machine, not the trajectory (left out when a second
/// result of a job is compared with the first).
const TIMING_COLUMNS: &[&str] = &[
    "attempt",
    "wall_seconds",
    "pour_seconds",
    "settle_seconds",
    "penetrate_seconds",
];

/// Columns of `beds` that say where and when, not what.
const MACHINE_BED_COLUMNS: &[&str] = &["path", "wall_seconds", "created_at"];

/// A queued job `kphi slurm submit` may hand to the cluster, with what it needs of its bed.
#[derive(Clone, Debug)]
pub struct DispatchCandidate {
    pub job_key: String,
    pub kind: JobKind,
    pub params_json: String,
    pub bed_key: Option<String>,
    /// The bed's state, when the job starts from one.
    pub bed_state: Option<JobState>,
    /// The prepared bed's file (usable from here), when the bed is done.
    pub bed_path: Option<String>,
    pub estimated_cost: f64,
    pub estimated_memory: i64,
    pub attempts: i64,
}

/// A dispatched attempt not yet closed by `collect` or reconciliation.
#[derive(Clone, Debug, PartialEq)]
pub struct DispatchedAttempt {
    pub job_key: String,
    pub attempt: i64,
    pub manifest_id: String,
    pub task: i64,
    pub array_id: Option<String>,
    pub work_dir: String,
    pub state: JobState,
    pub time_limit_s: f64,
    pub mem_bytes: i64,
    /// Already closed as lost or interrupted without a result: a record arriving late is still
    /// taken (stored if nobody ran the job since, compared if it is done).
    pub closed: bool,
}

/// A result file to ingest, as its completion record describes it.
#[derive(Clone, Debug)]
pub struct ResultFile<'a> {
    pub path: &'a Path,
    pub job_key: &'a str,
    pub attempt: i64,
    pub checksum: &'a str,
    /// Where a bed job's file now lies beside this database.
    pub home_bed_path: Option<&'a str>,
    /// Written by this very binary on this CPU level (else a differing duplicate only warns).
    pub same_build: bool,
}

/// How a job's scratch database says its attempt ended.
#[derive(Clone, Debug, PartialEq)]
pub struct ScratchOutcome {
    pub state: JobState,
    pub attempt: i64,
    pub last_error: Option<String>,
}

/// What ingesting one result file did.
#[derive(Clone, Debug, PartialEq)]
pub enum IngestReport {
    /// Stored under its attempt; the job's new state.
    Stored(JobState),
    /// The job was already done: the second result is bitwise the first.
    DuplicateEqual,
    /// The job was already done and the second result differs (the columns that differ).
    DuplicateDiffers(Vec<String>),
    /// As `DuplicateDiffers`, but the second result came from another binary or CPU level, so
    /// a difference is no evidence against determinism (a warning).
    OtherBuildDiffers(Vec<String>),
    /// This attempt was collected before: nothing changed.
    AlreadyCollected,
    /// The job no longer runs under this attempt (requeued, re-dispatched): the file is ignored.
    Stale,
}

fn json_of(value: Value) -> std::result::Result<serde_json::Value, String> {
    Ok(match value {
        Value::Null => serde_json::Value::Null,
        Value::Integer(i) => i.into(),
        Value::Real(x) => serde_json::Number::from_f64(x)
            .map(serde_json::Value::Number)
            .ok_or_else(|| format!("non-finite value {x}"))?,
        Value::Text(s) => s.into(),
        Value::Blob(_) => return Err("blob column".into()),
    })
}

fn value_of(json: &serde_json::Value) -> std::result::Result<Value, String> {
    Ok(match json {
        serde_json::Value::Null => Value::Null,
        serde_json::Value::Bool(b) => Value::Integer(*b as i64),
        serde_json::Value::Number(n) => match n.as_i64() {
            Some(i) => Value::Integer(i),
            None => Value::Real(n.as_f64().ok_or("number out of range")?),
        },
        serde_json::Value::String(s) => Value::Text(s.clone()),
        other => return Err(format!("unsupported value {other}")),
    })
}

pub(super) fn columns_of(
    conn: &rusqlite::Connection,
    schema: &str,
    table: &str,
) -> rusqlite::Result<Vec<String>> {
    let mut stmt = conn.prepare(&format!(
        "SELECT name FROM pragma_table_info(?1, '{schema}')"
    ))?;
    let names = stmt.query_map([table], |r| r.get::<_, String>(0))?;
    names.collect()
}

pub(super) fn quoted(columns: &[String]) -> String {
    columns
        .iter()
        .map(|c| format!("\"{c}\""))
        .collect::<Vec<_>>()
        .join(", ")
}

impl Db {
    /// Queued jobs (of one campaign, or of `only`'s keys) in claim order, with their beds.
    pub fn dispatch_candidates(
        &self,
        campaign: Option<&str>,
        only: Option<&[String]>,
    ) -> Result<Vec<DispatchCandidate>> {
        let mut stmt = self
            .conn
            .prepare(
                "SELECT j.job_key, j.kind, j.params_json, j.bed_key, b.state, d.path,
                        j.estimated_cost, j.estimated_memory, j.attempts
                 FROM jobs j LEFT JOIN jobs b ON b.job_key = j.bed_key
                             LEFT JOIN beds d ON d.bed_key = j.bed_key
                 WHERE j.state = 'queued'
                   AND (?1 IS NULL OR EXISTS (SELECT 1 FROM campaign_jobs c WHERE c.job_key = j.job_key AND c.campaign = ?1))
                 ORDER BY j.priority DESC, j.job_key",
            )
            .map_err(self.err())?;
        let rows = stmt
            .query_map([campaign], |r| {
                Ok(DispatchCandidate {
                    job_key: r.get(0)?,
                    kind: r.get(1)?,
                    params_json: r.get(2)?,
                    bed_key: r.get(3)?,
                    bed_state: r.get(4)?,
                    bed_path: r.get(5)?,
                    estimated_cost: r.get(6)?,
                    estimated_memory: r.get(7)?,
                    attempts: r.get(8)?,
                })
            })
            .map_err(self.err())?;
        let mut all: Vec<DispatchCandidate> = rows
            .collect::<std::result::Result<_, _>>()
            .map_err(self.err())?;
        if let Some(keys) = only {
            all.retain(|c| keys.contains(&c.job_key));
        }
        for c in &mut all {
            c.bed_path = c.bed_path.take().map(|p| self.resolve_file(&p));
        }
        Ok(all)
    }

    /// One row of `table` whose `key_column` is `key`, as JSON (the manifest carries the job
    /// rows a task rebuilds its scratch database from).
    pub fn row_json(&self, table: &str, key_column: &str, key: &str) -> Result<Option<RowJson>> {
        let columns = columns_of(&self.conn, "main", table).map_err(self.err())?;
        if !columns.iter().any(|c| c == key_column) {
            return Err(DbError::Query(format!(
                "table {table} has no column {key_column}"
            )));
        }
        let sql = format!(
            "SELECT {} FROM \"{table}\" WHERE \"{key_column}\" = ?1",
            quoted(&columns)
        );
        let row: Option<Vec<Value>> = self
            .conn
            .query_row(&sql, [key], |r| {
                (0..columns.len()).map(|i| r.get::<_, Value>(i)).collect()
            })
            .optional()
            .map_err(self.err())?;
        let Some(values) = row else { return Ok(None) };
        let mut map = RowJson::new();
        for (column, value) in columns.iter().zip(values) {
            let json =
                json_of(value).map_err(|e| DbError::Query(format!("{table}.{column}: {e}")))?;
            map.insert(column.clone(), json);
        }
        Ok(Some(map))
    }

    /// Inserts (or replaces) one row given as JSON; every column must exist in `table`.
    pub fn insert_row_json(&mut self, table: &str, row: &RowJson) -> Result<()> {
        let known = columns_of(&self.conn, "main", table).map_err(self.err())?;
        let mut columns = Vec::new();
        let mut values = Vec::new();
        for (column, json) in row {
            if !known.contains(column) {
                return Err(DbError::Query(format!(
                    "table {table} has no column {column}"
                )));
            }
            columns.push(column.clone());
            values.push(
                value_of(json).map_err(|e| DbError::Query(format!("{table}.{column}: {e}")))?,
            );
        }
        let sql = format!(
            "INSERT OR REPLACE INTO \"{table}\" ({}) VALUES ({})",
            quoted(&columns),
            (1..=columns.len())
                .map(|i| format!("?{i}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
        self.write(|tx| {
            tx.execute(&sql, rusqlite::params_from_iter(values.iter()))?;
            Ok(())
        })
    }

    /// Records a manifest and dispatches its jobs in one transaction: each job must still be
    /// queued at `attempt − 1`; it becomes `running` at `attempt` under a pending lease
    /// (`external:slurm:pending:<manifest>_<task>`) until [`Db::set_array_id`]. Nothing is
    /// written when any job moved meanwhile (the error names it).
    #[allow(clippy::too_many_arguments)]
    pub fn record_manifest(
        &mut self,
        manifest_id: &str,
        campaign: Option<&str>,
        work_dir: &str,
        manifest_path: &str,
        binary_hash: &str,
        depends_on: Option<&str>,
        tasks: i64,
        jobs: &[(String, i64, i64, f64, i64)],
        now: f64,
    ) -> Result<()> {
        let moved = self.write(|tx| {
            for (key, attempt, _, _, _) in jobs {
                let ok: Option<i64> = tx
                    .query_row(
                        "SELECT 1 FROM jobs WHERE job_key = ?1 AND state = 'queued' AND attempts = ?2",
                        params![key, attempt - 1],
                        |r| r.get(0),
                    )
                    .optional()?;
                if ok.is_none() {
                    return Ok(Some(key.clone()));
                }
            }
            tx.execute(
                "INSERT INTO slurm_manifests (manifest_id, campaign, work_dir, manifest, binary_hash, tasks, depends_on, created_at)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8)",
                params![manifest_id, campaign, work_dir, manifest_path, binary_hash, tasks, depends_on, now],
            )?;
            for (key, attempt, task, time_limit, mem) in jobs {
                let owner = format!("{SLURM_LEASE_PREFIX}pending:{manifest_id}_{task}");
                tx.execute(
                    "UPDATE jobs SET state = 'running', attempts = ?2, lease_owner = ?3, heartbeat_at = ?4, updated_at = ?4
                     WHERE job_key = ?1",
                    params![key, attempt, owner, now],
                )?;
                tx.execute(
                    "INSERT INTO attempts (job_key, attempt, worker, started_at, estimated_cost, kernel_version)
                     SELECT job_key, ?2, ?3, ?4, estimated_cost, ?5 FROM jobs WHERE job_key = ?1",
                    params![key, attempt, owner, now, crate::dem::MODEL_VERSION],
                )?;
                tx.execute(
                    "INSERT INTO slurm_dispatch (job_key, attempt, manifest_id, task, time_limit_s, mem_bytes)
                     VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
                    params![key, attempt, manifest_id, task, time_limit, mem],
                )?;
            }
            Ok(None)
        })?;
        match moved {
            Some(key) => Err(DbError::Query(format!(
                "job {key} is no longer queued (another runner took it); nothing was submitted"
            ))),
            None => Ok(()),
        }
    }

    /// sbatch accepted the manifest's array: its jobs' leases name their array tasks.
    pub fn set_array_id(&mut self, manifest_id: &str, array_id: &str, now: f64) -> Result<()> {
        self.write(|tx| {
            tx.execute(
                "UPDATE slurm_manifests SET array_id = ?2, submitted_at = ?3 WHERE manifest_id = ?1",
                params![manifest_id, array_id, now],
            )?;
            let owner = format!("'{SLURM_LEASE_PREFIX}' || ?2 || '_' || d.task");
            tx.execute(
                &format!(
                    "UPDATE jobs SET lease_owner = (SELECT {owner} FROM slurm_dispatch d
                         WHERE d.job_key = jobs.job_key AND d.attempt = jobs.attempts AND d.manifest_id = ?1)
                     WHERE state = 'running' AND job_key IN
                         (SELECT job_key FROM slurm_dispatch WHERE manifest_id = ?1 AND attempt = jobs.attempts)"
                ),
                params![manifest_id, array_id],
            )?;
            tx.execute(
                &format!(
                    "UPDATE attempts SET worker = (SELECT {owner} FROM slurm_dispatch d
                         WHERE d.job_key = attempts.job_key AND d.attempt = attempts.attempt)
                     WHERE EXISTS (SELECT 1 FROM slurm_dispatch d WHERE d.manifest_id = ?1
                         AND d.job_key = attempts.job_key AND d.attempt = attempts.attempt)"
                ),
                params![manifest_id, array_id],
            )?;
            Ok(())
        })
    }

    /// Manifests of a campaign (or all) with their array ids: (manifest id, array id, work dir,
    /// manifest path).
    pub fn slurm_manifests(
        &self,
        campaign: Option<&str>,
    ) -> Result<Vec<(String, Option<String>, String, String)>> {
        let mut stmt = self
            .conn
            .prepare(
                "SELECT manifest_id, array_id, work_dir, manifest FROM slurm_manifests
                 WHERE ?1 IS NULL OR campaign = ?1 ORDER BY created_at, manifest_id",
            )
            .map_err(self.err())?;
        let rows = stmt
            .query_map([campaign], |r| {
                Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?))
            })
            .map_err(self.err())?;
        rows.collect::<std::result::Result<_, _>>()
            .map_err(self.err())
    }

    /// Dispatched attempts not yet collected or reconciled.
    pub fn open_dispatches(&self, campaign: Option<&str>) -> Result<Vec<DispatchedAttempt>> {
        let mut stmt = self
            .conn
            .prepare(
                "SELECT d.job_key, d.attempt, d.manifest_id, d.task, m.array_id, m.work_dir, j.state,
                        d.time_limit_s, d.mem_bytes, d.collected IS NOT NULL
                 FROM slurm_dispatch d JOIN slurm_manifests m ON m.manifest_id = d.manifest_id
                      JOIN jobs j ON j.job_key = d.job_key
                 WHERE (d.collected IS NULL OR (d.collected IN ('lost', 'interrupted') AND d.result_checksum IS NULL))
                   AND (?1 IS NULL OR m.campaign = ?1)
                 ORDER BY d.manifest_id, d.task, d.job_key",
            )
            .map_err(self.err())?;
        let rows = stmt
            .query_map([campaign], |r| {
                Ok(DispatchedAttempt {
                    job_key: r.get(0)?,
                    attempt: r.get(1)?,
                    manifest_id: r.get(2)?,
                    task: r.get(3)?,
                    array_id: r.get(4)?,
                    work_dir: r.get(5)?,
                    state: r.get(6)?,
                    time_limit_s: r.get(7)?,
                    mem_bytes: r.get(8)?,
                    closed: r.get(9)?,
                })
            })
            .map_err(self.err())?;
        rows.collect::<std::result::Result<_, _>>()
            .map_err(self.err())
    }

    /// The dispatches of a job, newest first: (attempt, time limit, memory, how it was
    /// collected, the Slurm state).
    pub fn dispatch_history(
        &self,
        job_key: &str,
    ) -> Result<Vec<(i64, f64, i64, Option<String>, Option<String>)>> {
        let mut stmt = self
            .conn
            .prepare(
                "SELECT attempt, time_limit_s, mem_bytes, collected, slurm_state FROM slurm_dispatch
                 WHERE job_key = ?1 ORDER BY attempt DESC",
            )
            .map_err(self.err())?;
        let rows = stmt
            .query_map([job_key], |r| {
                Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?, r.get(4)?))
            })
            .map_err(self.err())?;
        rows.collect::<std::result::Result<_, _>>()
            .map_err(self.err())
    }

    /// A dispatched attempt whose task is gone without a completion record (or never reached
    /// the queue): the job goes back to `queued` and the attempt is `lost` — `interrupted` when
    /// the task was cancelled (scancel, preemption), which is no fault of the job. With `death`
    /// (the task hit its time or memory limit) it counts towards the deaths without progress.
    pub fn close_lost_dispatch(
        &mut self,
        job_key: &str,
        attempt: i64,
        slurm_state: &str,
        death: bool,
        now: f64,
    ) -> Result<bool> {
        let outcome =
            if slurm_state.starts_with("CANCELLED") || slurm_state.starts_with("PREEMPTED") {
                "interrupted"
            } else {
                "lost"
            };
        self.write(|tx| {
            let n = tx.execute(
                "UPDATE jobs SET lease_owner = NULL, heartbeat_at = NULL, updated_at = ?3,
                    deaths_without_progress = deaths_without_progress + ?4,
                    state = CASE WHEN deaths_without_progress + ?4 >= ?5 THEN 'failed' ELSE 'queued' END,
                    last_error = CASE WHEN deaths_without_progress + ?4 >= ?5
                        THEN 'its Slurm task ended ' || ?6 || ' ' || (deaths_without_progress + ?4) || ' times' ELSE last_error END
                 WHERE job_key = ?1 AND attempts = ?2 AND state = 'running' AND lease_owner LIKE 'external:slurm:%'",
                params![job_key, attempt, now, death as i64, super::leases::DEATHS_WITHOUT_PROGRESS, slurm_state],
            )?;
            tx.execute(
                "UPDATE attempts SET outcome = ?5, ended_at = ?3, error = 'Slurm task ended ' || ?4 || ' without a completion record'
                 WHERE job_key = ?1 AND attempt = ?2 AND outcome = 'running'",
                params![job_key, attempt, now, slurm_state, outcome],
            )?;
            tx.execute(
                "UPDATE slurm_dispatch SET collected = ?5, slurm_state = ?3, collected_at = ?4
                 WHERE job_key = ?1 AND attempt = ?2 AND collected IS NULL",
                params![job_key, attempt, slurm_state, now, outcome],
            )?;
            if n == 1 {
                fail_dependants(tx, job_key, now)?;
            }
            Ok(n == 1)
        })
    }

    /// Jobs of a campaign to hand to the cluster again: failed ones whose last attempt ran
    /// there (requeued here, their failures reset), and queued ones whose last dispatch ended
    /// lost or interrupted.
    pub fn requeue_for_resubmit(
        &mut self,
        campaign: Option<&str>,
        failed: bool,
        lost: bool,
        interrupted: bool,
        now: f64,
    ) -> Result<Vec<String>> {
        self.write(|tx| {
            let last = "SELECT collected FROM slurm_dispatch d WHERE d.job_key = j.job_key ORDER BY d.attempt DESC LIMIT 1";
            let in_campaign = "(?1 IS NULL OR EXISTS (SELECT 1 FROM campaign_jobs c WHERE c.job_key = j.job_key AND c.campaign = ?1))";
            let mut stmt = tx.prepare(&format!(
                "SELECT j.job_key, j.state, ({last}) FROM jobs j
                 WHERE {in_campaign} AND j.state IN ('failed', 'queued') AND ({last}) IS NOT NULL
                 ORDER BY j.job_key"
            ))?;
            let rows: Vec<(String, String, String)> = stmt
                .query_map([campaign], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)))?
                .collect::<rusqlite::Result<_>>()?;
            let mut keys = Vec::new();
            for (key, state, collected) in rows {
                let take = match (state.as_str(), collected.as_str()) {
                    ("failed", _) => failed,
                    ("queued", "lost") => lost,
                    ("queued", "interrupted") => interrupted,
                    _ => false,
                };
                if !take {
                    continue;
                }
                if state == "failed" {
                    tx.execute(
                        "UPDATE jobs SET state = 'queued', counted_failures = 0, deaths_without_progress = 0, updated_at = ?2 WHERE job_key = ?1",
                        params![key, now],
                    )?;
                }
                keys.push(key);
            }
            Ok(keys)
        })
    }

    /// sbatch refused a manifest: its jobs go back to the queue, their attempts `interrupted`.
    pub fn abandon_manifest(&mut self, manifest_id: &str, why: &str, now: f64) -> Result<usize> {
        self.write(|tx| {
            tx.execute(
                "UPDATE attempts SET outcome = 'interrupted', ended_at = ?2, error = ?3
                 WHERE outcome = 'running' AND EXISTS (SELECT 1 FROM slurm_dispatch d WHERE d.manifest_id = ?1
                     AND d.job_key = attempts.job_key AND d.attempt = attempts.attempt)",
                params![manifest_id, now, why],
            )?;
            let n = tx.execute(
                "UPDATE jobs SET state = 'queued', lease_owner = NULL, heartbeat_at = NULL, updated_at = ?2
                 WHERE state = 'running' AND EXISTS (SELECT 1 FROM slurm_dispatch d WHERE d.manifest_id = ?1
                     AND d.job_key = jobs.job_key AND d.attempt = jobs.attempts)",
                params![manifest_id, now],
            )?;
            tx.execute(
                "UPDATE slurm_dispatch SET collected = 'interrupted', slurm_state = 'NOT_SUBMITTED', collected_at = ?2
                 WHERE manifest_id = ?1 AND collected IS NULL",
                params![manifest_id, now],
            )?;
            // An empty array id: never submitted (reconciliation stops looking for it).
            tx.execute(
                "UPDATE slurm_manifests SET array_id = '' WHERE manifest_id = ?1",
                [manifest_id],
            )?;
            Ok(n)
        })
    }

    /// How a scratch database's job ended (read by the task after its run).
    pub fn scratch_outcome(&self, job_key: &str) -> Result<ScratchOutcome> {
        self.conn
            .query_row(
                "SELECT state, attempts, last_error FROM jobs WHERE job_key = ?1",
                [job_key],
                |r| {
                    Ok(ScratchOutcome {
                        state: r.get(0)?,
                        attempt: r.get(1)?,
                        last_error: r.get(2)?,
                    })
                },
            )
            .map_err(self.err())
    }

    /// A compact copy of this database at `dest` (which must not exist): the result file.
    pub fn copy_into(&self, dest: &Path) -> Result<()> {
        self.conn
            .execute("VACUUM INTO ?1", [dest.display().to_string()])
            .map_err(self.err())?;
        Ok(())
    }

    /// A scratch job that cannot start (its bed is missing or damaged) fails at its attempt,
    /// with the reason, as a started one would.
    pub fn fail_unstarted(
        &mut self,
        job_key: &str,
        attempt: i64,
        error: &str,
        model_version: &str,
    ) -> Result<()> {
        self.write(|tx| {
            tx.execute(
                "UPDATE jobs SET state = 'failed', attempts = ?2, last_error = ?3, counted_failures = counted_failures + 1 WHERE job_key = ?1",
                params![job_key, attempt, error],
            )?;
            tx.execute(
                "INSERT OR REPLACE INTO attempts (job_key, attempt, worker, started_at, ended_at, outcome, error, wall_seconds, kernel_version)
                 VALUES (?1, ?2, 'slurm task', 0, 0, 'failed', ?3, 0, ?4)",
                params![job_key, attempt, error, model_version],
            )?;
            Ok(())
        })
    }
}
