//! Ingesting a task's result file: attach it, check its schema, job identity, parameters and
//! attempt, then copy its rows in one transaction fenced by the attempt — or, when the job is
//! done already, compare them with the stored ones (a duplicate, bitwise equal or not).

use super::*;

/// What the main database and the attached file say of the job.
struct Attached {
    state: JobState,
    attempt: i64,
    kind: JobKind,
    lease_owner: Option<String>,
    /// How the job ended in the task's scratch database.
    scratch_state: JobState,
}

impl Db {
    /// Ingests one task's result file for (`job_key`, `attempt`), fenced by the attempt: see
    /// [`IngestReport`]. `home_bed_path` is where a bed job's file now lies beside this
    /// database. The file's schema, job identity and parameters must match this database's.
    pub fn ingest_result(&mut self, file: &ResultFile, now: f64) -> Result<IngestReport> {
        let bed_path = file.home_bed_path.map(|p| self.relative_file(p));
        self.conn
            .execute("ATTACH DATABASE ?1 AS r", [file.path.display().to_string()])
            .map_err(self.err())?;
        let outcome = self.ingest_attached(file, bed_path.as_deref(), now);
        let detached = self
            .conn
            .execute("DETACH DATABASE r", [])
            .map_err(self.err());
        let report = outcome?;
        detached?;
        Ok(report)
    }

    fn ingest_attached(
        &mut self,
        file: &ResultFile,
        bed_path: Option<&str>,
        now: f64,
    ) -> Result<IngestReport> {
        let Some(found) = self.attached_identity(file)? else {
            return Ok(IngestReport::AlreadyCollected);
        };
        let columns = self.copied_columns()?;
        let columns = |t: &str| columns.get(t).cloned().unwrap_or_default();
        // Ours to store: still running under this dispatch's lease, or given up as lost and
        // untouched since (queued at this very attempt).
        let fenced = found.attempt == file.attempt
            && match found.state {
                JobState::Running => found
                    .lease_owner
                    .as_deref()
                    .is_some_and(|o| o.starts_with(SLURM_LEASE_PREFIX)),
                JobState::Queued => true,
                _ => false,
            };
        if fenced {
            return self.store_attached(file, &found, bed_path, &columns, now);
        }
        if found.state == JobState::Done && found.scratch_state == JobState::Done {
            return self.record_duplicate(file, found.kind, &columns, now);
        }
        self.write(|tx| {
            tx.execute(
                "UPDATE slurm_dispatch SET collected = 'stale', result_checksum = ?3, collected_at = ?4 WHERE job_key = ?1 AND attempt = ?2",
                params![file.job_key, file.attempt, file.checksum, now],
            )?;
            Ok(())
        })?;
        Ok(IngestReport::Stale)
    }

    /// The attached file's schema, job, parameters and attempt checked against ours; `None` when
    /// this attempt was ingested before.
    fn attached_identity(&self, file: &ResultFile) -> Result<Option<Attached>> {
        let (job_key, attempt) = (file.job_key, file.attempt);
        let refuse =
            |what: String| DbError::Query(format!("result file for {job_key}.{attempt}: {what}"));
        let theirs: i64 = self
            .conn
            .query_row("PRAGMA r.user_version", [], |r| r.get(0))
            .map_err(self.err())?;
        if theirs != self.schema_version()? {
            return Err(refuse(format!(
                "schema version {theirs}, this database has {}",
                self.schema_version()?
            )));
        }
        let scratch: Option<(JobState, i64, String, String)> = self
            .conn
            .query_row(
                "SELECT state, attempts, params_json, model_version FROM r.jobs WHERE job_key = ?1",
                [job_key],
                |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?)),
            )
            .optional()
            .map_err(self.err())?;
        let Some((scratch_state, scratch_attempt, scratch_params, scratch_model)) = scratch else {
            return Err(refuse("it holds no row for this job".into()));
        };
        let ours: (JobState, i64, String, String, JobKind, Option<String>) = self
            .conn
            .query_row(
                "SELECT state, attempts, params_json, model_version, kind, lease_owner FROM jobs WHERE job_key = ?1",
                [job_key],
                |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?, r.get(4)?, r.get(5)?)),
            )
            .optional()
            .map_err(self.err())?
            .ok_or_else(|| refuse("no such job in this database".into()))?;
        if scratch_params != ours.2 || scratch_model != ours.3 {
            return Err(refuse(
                "its parameters or kernel model differ from the job's".into(),
            ));
        }
        if scratch_attempt != attempt {
            return Err(refuse(format!("it ran attempt {scratch_attempt}")));
        }
        let ingested: Option<Option<String>> = self
            .conn
            .query_row(
                "SELECT result_checksum FROM slurm_dispatch WHERE job_key = ?1 AND attempt = ?2",
                params![job_key, attempt],
                |r| r.get(0),
            )
            .optional()
            .map_err(self.err())?;
        match ingested {
            None => {
                return Err(refuse(
                    "this attempt was never dispatched from this database".into(),
                ))
            }
            Some(Some(_)) => return Ok(None),
            Some(None) => {}
        }
        Ok(Some(Attached {
            state: ours.0,
            attempt: ours.1,
            kind: ours.4,
            lease_owner: ours.5,
            scratch_state,
        }))
    }

    /// The columns of every table a result file brings home (this database's own, in order).
    fn copied_columns(&self) -> Result<std::collections::HashMap<String, Vec<String>>> {
        JOB_TABLES
            .iter()
            .chain(ATTEMPT_TABLES)
            .chain(["attempts", "beds", "phi_readings"].iter())
            .map(|t| Ok((t.to_string(), columns_of(&self.conn, "main", t)?)))
            .collect::<rusqlite::Result<_>>()
            .map_err(self.err())
    }

    /// A second result of a done job: compared, and recorded on its attempt.
    fn record_duplicate(
        &mut self,
        file: &ResultFile,
        kind: JobKind,
        columns: &dyn Fn(&str) -> Vec<String>,
        now: f64,
    ) -> Result<IngestReport> {
        let (job_key, attempt, checksum) = (file.job_key, file.attempt, file.checksum);
        let differs = self.compare_with_attached(job_key, kind, columns)?;
        let (collected, note) = if differs.is_empty() {
            ("duplicate", "duplicate, bitwise equal".to_string())
        } else if file.same_build {
            (
                "determinism-error",
                format!(
                    "determinism error: a second result differs in {}",
                    differs.join(", ")
                ),
            )
        } else {
            (
                "duplicate-differs",
                format!(
                    "a second result from another binary or CPU level differs in {} (a warning, not a determinism error)",
                    differs.join(", ")
                ),
            )
        };
        self.write(|tx| {
            tx.execute(
                "UPDATE attempts SET outcome = 'done', error = ?3, ended_at = COALESCE(ended_at, ?4) WHERE job_key = ?1 AND attempt = ?2",
                params![job_key, attempt, note, now],
            )?;
            tx.execute(
                "UPDATE slurm_dispatch SET collected = ?3, result_checksum = ?4, collected_at = ?5 WHERE job_key = ?1 AND attempt = ?2",
                params![job_key, attempt, collected, checksum, now],
            )?;
            Ok(())
        })?;
        Ok(if differs.is_empty() {
            IngestReport::DuplicateEqual
        } else if file.same_build {
            IngestReport::DuplicateDiffers(differs)
        } else {
            IngestReport::OtherBuildDiffers(differs)
        })
    }

    /// Copies the attached result's rows for its attempt, in one transaction.
    fn store_attached(
        &mut self,
        file: &ResultFile,
        found: &Attached,
        bed_path: Option<&str>,
        columns: &dyn Fn(&str) -> Vec<String>,
        now: f64,
    ) -> Result<IngestReport> {
        let (job_key, attempt, checksum) = (file.job_key, file.attempt, file.checksum);
        let (kind, scratch_state) = (found.kind, found.scratch_state);
        self.write(|tx| {
            let copy = |table: &str, filter: &str, args: &[&dyn rusqlite::ToSql]| -> rusqlite::Result<()> {
                let cols = quoted(&columns(table));
                tx.execute(&format!("DELETE FROM main.\"{table}\" WHERE {filter}"), args)?;
                tx.execute(
                    &format!("INSERT INTO main.\"{table}\" ({cols}) SELECT {cols} FROM r.\"{table}\" WHERE {filter}"),
                    args,
                )?;
                Ok(())
            };
            let owner: String = tx.query_row(
                "SELECT COALESCE(lease_owner, (SELECT worker FROM attempts WHERE job_key = ?1 AND attempt = ?2)) FROM jobs WHERE job_key = ?1",
                params![job_key, attempt],
                |r| r.get(0),
            )?;
            copy("attempts", "job_key = ?1 AND attempt = ?2", &[&job_key, &attempt])?;
            tx.execute(
                "UPDATE main.attempts SET worker = ?3 WHERE job_key = ?1 AND attempt = ?2",
                params![job_key, attempt, owner],
            )?;
            for table in ATTEMPT_TABLES {
                copy(table, "job_key = ?1 AND attempt = ?2", &[&job_key, &attempt])?;
            }
            let outcome = match scratch_state {
                JobState::Done => {
                    for table in JOB_TABLES {
                        copy(table, "job_key = ?1", &[&job_key])?;
                    }
                    copy("phi_readings", "subject = ?1 AND subject_kind = 'job'", &[&job_key])?;
                    if kind == JobKind::Bed {
                        copy("beds", "bed_key = ?1", &[&job_key])?;
                        tx.execute(
                            "UPDATE main.beds SET path = ?2 WHERE bed_key = ?1",
                            params![job_key, bed_path.unwrap_or_default()],
                        )?;
                    }
                    tx.execute(
                        "UPDATE jobs SET state = 'done', lease_owner = NULL, heartbeat_at = NULL, last_error = NULL,
                            deaths_without_progress = 0, updated_at = ?2 WHERE job_key = ?1",
                        params![job_key, now],
                    )?;
                    "done"
                }
                JobState::Failed => {
                    tx.execute(
                        "UPDATE jobs SET state = 'failed', counted_failures = counted_failures + 1, lease_owner = NULL,
                            heartbeat_at = NULL, updated_at = ?2,
                            last_error = (SELECT last_error FROM r.jobs WHERE job_key = ?1) WHERE job_key = ?1",
                        params![job_key, now],
                    )?;
                    fail_dependants(tx, job_key, now)?;
                    // A job the task derived in its place (`halve-dt`) comes home queued, in
                    // the parent's studies.
                    let jobs = quoted(&columns_of(tx, "main", "jobs")?);
                    tx.execute(
                        &format!("INSERT OR IGNORE INTO main.jobs ({jobs}) SELECT {jobs} FROM r.jobs WHERE derived_from = ?1"),
                        [job_key],
                    )?;
                    tx.execute(
                        "INSERT OR IGNORE INTO main.campaign_jobs (campaign, job_key, study, parameter, value, replica)
                         SELECT c.campaign, d.job_key, c.study, c.parameter, c.value, c.replica
                         FROM main.campaign_jobs c JOIN r.jobs d ON d.derived_from = c.job_key WHERE c.job_key = ?1",
                        [job_key],
                    )?;
                    "failed"
                }
                _ => {
                    tx.execute(
                        "UPDATE jobs SET state = 'queued', lease_owner = NULL, heartbeat_at = NULL, updated_at = ?2 WHERE job_key = ?1",
                        params![job_key, now],
                    )?;
                    "interrupted"
                }
            };
            tx.execute(
                "UPDATE slurm_dispatch SET collected = ?3, result_checksum = ?4, collected_at = ?5 WHERE job_key = ?1 AND attempt = ?2",
                params![job_key, attempt, outcome, checksum, now],
            )?;
            Ok(())
        })?;
        let state: JobState = self
            .conn
            .query_row(
                "SELECT state FROM jobs WHERE job_key = ?1",
                [job_key],
                |r| r.get(0),
            )
            .map_err(self.err())?;
        Ok(IngestReport::Stored(state))
    }

    /// The columns in which the attached result's rows of a done job differ from the stored
    /// ones (timings excepted): empty when the second run is bitwise the first.
    fn compare_with_attached(
        &self,
        job_key: &str,
        kind: JobKind,
        columns: &dyn Fn(&str) -> Vec<String>,
    ) -> Result<Vec<String>> {
        let mut tables: Vec<(&str, &str)> = JOB_TABLES.iter().map(|t| (*t, "job_key")).collect();
        if kind == JobKind::Bed {
            tables.push(("beds", "bed_key"));
        }
        let mut differs = Vec::new();
        for (table, key) in tables {
            let cols: Vec<String> = columns(table)
                .into_iter()
                .filter(|c| {
                    let timing = table == "results" && TIMING_COLUMNS.contains(&c.as_str());
                    let local = table == "beds" && MACHINE_BED_COLUMNS.contains(&c.as_str());
                    !(timing || local)
                })
                .collect();
            let list = quoted(&cols);
            let sql = format!(
                "SELECT (SELECT count(*) FROM (SELECT {list} FROM main.\"{table}\" WHERE \"{key}\" = ?1
                                               EXCEPT SELECT {list} FROM r.\"{table}\" WHERE \"{key}\" = ?1))
                      + (SELECT count(*) FROM (SELECT {list} FROM r.\"{table}\" WHERE \"{key}\" = ?1
                                               EXCEPT SELECT {list} FROM main.\"{table}\" WHERE \"{key}\" = ?1))"
            );
            let n: i64 = self
                .conn
                .query_row(&sql, [job_key], |r| r.get(0))
                .map_err(self.err())?;
            if n > 0 {
                differs.push(table.to_string());
            }
        }
        Ok(differs)
    }

    /// Tables with a `job_key` column that a result file's ingestion does not account for
    /// (empty unless a migration added one: then it must join a list above).
    pub fn unaccounted_job_tables(&self) -> Result<Vec<String>> {
        let mut stmt = self
            .conn
            .prepare(
                "SELECT m.name FROM sqlite_master m WHERE m.type = 'table'
                   AND EXISTS (SELECT 1 FROM pragma_table_info(m.name) c WHERE c.name IN ('job_key', 'bed_key', 'subject'))
                 ORDER BY m.name",
            )
            .map_err(self.err())?;
        let names: Vec<String> = stmt
            .query_map([], |r| r.get(0))
            .map_err(self.err())?
            .collect::<std::result::Result<_, _>>()
            .map_err(self.err())?;
        Ok(names
            .into_iter()
            .filter(|n| {
                let n = n.as_str();
                !(JOB_TABLES.contains(&n)
                    || ATTEMPT_TABLES.contains(&n)
                    || NOT_COPIED.contains(&n)
                    || ["attempts", "beds", "phi_readings"].contains(&n))
            })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A migration that adds a table of job rows must say whether result files bring it home.
    #[test]
    fn every_table_of_job_rows_is_accounted_for() {
        let dir = tempfile::tempdir().unwrap();
        let db = Db::open(&dir.path().join("x.sqlite")).unwrap();
        assert_eq!(db.unaccounted_job_tables().unwrap(), Vec::<String>::new());
    }
}
