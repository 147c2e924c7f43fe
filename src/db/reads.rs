//! Read-only questions: status, failed jobs, explain, curves, field grids, user queries.

use super::rows::*;
use super::states::{Cell, JobState};
use super::{wrap, Db, DbError, Result};
use rusqlite::{params, OptionalExtension};

impl Db {
    /// The stored bed file of a bed key, resolved against the database's directory.
    pub fn bed_path(&self, bed_key: &str) -> Result<Option<String>> {
        let stored: Option<String> = self
            .conn
            .query_row("SELECT path FROM beds WHERE bed_key = ?1", [bed_key], |r| {
                r.get(0)
            })
            .optional()
            .map_err(self.err())?;
        Ok(stored.map(|p| self.resolve_file(&p)))
    }

    /// The latest checkpoint of a job: (path resolved against the database's directory, model
    /// version).
    pub fn checkpoint_of(&self, job_key: &str) -> Result<Option<(String, String)>> {
        let stored: Option<(String, String)> = self
            .conn
            .query_row(
                "SELECT path, model_version FROM checkpoints WHERE job_key = ?1",
                [job_key],
                |r| Ok((r.get(0)?, r.get(1)?)),
            )
            .optional()
            .map_err(self.err())?;
        Ok(stored.map(|(p, v)| (self.resolve_file(&p), v)))
    }

    /// Counts of jobs by state, per campaign (or for one campaign): the campaign's links in key
    /// order, joined to the covering index `jobs_status_cover` (never the large job rows).
    pub fn status(&self, campaign: Option<&str>) -> Result<Vec<CampaignStatus>> {
        let names: Vec<String> = {
            let mut stmt = self
                .conn
                .prepare("SELECT name FROM campaigns WHERE ?1 IS NULL OR name = ?1 ORDER BY name")
                .map_err(self.err())?;
            let rows = stmt
                .query_map([campaign], |r| r.get(0))
                .map_err(self.err())?;
            rows.collect::<std::result::Result<_, _>>()
                .map_err(self.err())?
        };
        let mut counts = self
            .conn
            .prepare(
                "SELECT SUM(state = 'queued'), SUM(state = 'running'), SUM(state = 'done'), SUM(state = 'failed'), SUM(state = 'cancelled'),
                        SUM(CASE WHEN state IN ('queued', 'running') THEN estimated_cost ELSE 0 END),
                        (SELECT COUNT(*) FROM campaign_jobs b WHERE b.campaign = ?1 AND b.study = '(beds)')
                 FROM (SELECT DISTINCT job_key FROM campaign_jobs WHERE campaign = ?1) c
                 JOIN jobs j INDEXED BY jobs_status_cover ON j.job_key = c.job_key",
            )
            .map_err(self.err())?;
        let mut spent = self
            .conn
            .prepare(
                "SELECT COALESCE(SUM(a.wall_seconds), 0), SUM(a.particle_steps), SUM(CASE WHEN a.particle_steps IS NOT NULL THEN a.wall_seconds END)
                 FROM attempts a WHERE EXISTS (SELECT 1 FROM campaign_jobs c WHERE c.campaign = ?1 AND c.job_key = a.job_key)",
            )
            .map_err(self.err())?;
        let mut out = Vec::new();
        for name in names {
            let mut s = counts
                .query_row([&name], |r| {
                    Ok(CampaignStatus {
                        campaign: name.clone(),
                        queued: r.get::<_, Option<i64>>(0)?.unwrap_or(0),
                        running: r.get::<_, Option<i64>>(1)?.unwrap_or(0),
                        done: r.get::<_, Option<i64>>(2)?.unwrap_or(0),
                        failed: r.get::<_, Option<i64>>(3)?.unwrap_or(0),
                        cancelled: r.get::<_, Option<i64>>(4)?.unwrap_or(0),
                        remaining_cost: r.get::<_, Option<f64>>(5)?.unwrap_or(0.0),
                        beds: r.get::<_, Option<i64>>(6)?.unwrap_or(0),
                        ..Default::default()
                    })
                })
                .map_err(wrap(&self.path))?;
            let (seconds, psteps, timed): (f64, Option<f64>, Option<f64>) = spent
                .query_row([&name], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)))
                .map_err(wrap(&self.path))?;
            s.spent_seconds = seconds;
            s.throughput = match (psteps, timed) {
                (Some(p), Some(t)) if t > 0.0 => Some(p / t),
                _ => None,
            };
            out.push(s);
        }
        Ok(out)
    }

    /// Running jobs (of a campaign) with their lease: (key, campaign, kind, owner, seconds
    /// since the last heartbeat by the database clock).
    pub fn running_jobs(&self, campaign: Option<&str>) -> Result<Vec<RunningJob>> {
        let now = self.now()?;
        let mut stmt = self
            .conn
            .prepare(
                "SELECT DISTINCT j.job_key, c.campaign, j.kind, COALESCE(j.lease_owner, ''), COALESCE(j.heartbeat_at, 0)
                 FROM jobs j INDEXED BY jobs_by_state JOIN campaign_jobs c ON c.job_key = j.job_key
                 WHERE j.state = 'running' AND (?1 IS NULL OR c.campaign = ?1) ORDER BY c.campaign, j.job_key",
            )
            .map_err(self.err())?;
        let rows = stmt
            .query_map([campaign], |r| {
                let heartbeat: f64 = r.get(4)?;
                Ok(RunningJob {
                    job_key: r.get(0)?,
                    campaign: r.get(1)?,
                    kind: r.get(2)?,
                    owner: r.get(3)?,
                    seconds_since_heartbeat: now - heartbeat,
                })
            })
            .map_err(self.err())?;
        rows.collect::<std::result::Result<_, _>>()
            .map_err(self.err())
    }

    pub fn failed_jobs(&self, campaign: Option<&str>) -> Result<Vec<FailedJob>> {
        let mut stmt = self
            .conn
            .prepare(
                "SELECT DISTINCT j.job_key, c.campaign, COALESCE(j.last_error, ''), j.attempts FROM jobs j INDEXED BY jobs_by_state
                 JOIN campaign_jobs c ON c.job_key = j.job_key
                 WHERE j.state = 'failed' AND (?1 IS NULL OR c.campaign = ?1) ORDER BY c.campaign, j.job_key",
            )
            .map_err(self.err())?;
        let rows = stmt
            .query_map([campaign], |r| {
                Ok(FailedJob {
                    job_key: r.get(0)?,
                    campaign: r.get(1)?,
                    error: r.get(2)?,
                    attempts: r.get(3)?,
                })
            })
            .map_err(self.err())?;
        rows.collect::<std::result::Result<_, _>>()
            .map_err(self.err())
    }

    pub fn count_in_state(&self, state: JobState, campaign: Option<&str>) -> Result<i64> {
        self.conn
            .query_row(
                "SELECT COUNT(*) FROM jobs j WHERE state = ?1
                 AND (?2 IS NULL OR EXISTS (SELECT 1 FROM campaign_jobs c WHERE c.job_key = j.job_key AND c.campaign = ?2))",
                params![state, campaign],
                |r| r.get(0),
            )
            .map_err(self.err())
    }

    /// `count_in_state`, but counting no further than `limit`: what the scheduler needs after
    /// every job (is anything queued, and are there more than the cores?) without walking a
    /// queue of 10⁵ jobs each time.
    pub fn count_in_state_up_to(
        &self,
        state: JobState,
        campaign: Option<&str>,
        limit: i64,
    ) -> Result<i64> {
        self.conn
            .query_row(
                "SELECT COUNT(*) FROM (SELECT 1 FROM jobs j WHERE state = ?1
                 AND (?2 IS NULL OR EXISTS (SELECT 1 FROM campaign_jobs c WHERE c.job_key = j.job_key AND c.campaign = ?2))
                 LIMIT ?3)",
                params![state, campaign, limit],
                |r| r.get(0),
            )
            .map_err(self.err())
    }

    pub fn campaign_exists(&self, name: &str) -> Result<bool> {
        Ok(self
            .conn
            .query_row(
                "SELECT COUNT(*) FROM campaigns WHERE name = ?1",
                [name],
                |r| r.get::<_, i64>(0),
            )
            .map_err(self.err())?
            > 0)
    }

    /// Runs one user statement (the connection should be read-only for `kphi query`).
    pub fn query(&self, sql: &str) -> Result<QueryResult> {
        self.query_with_timeout(sql, std::time::Duration::from_secs(30))
    }

    /// A user's query, safe as [`Db::query_with_timeout`], handing each row to `on_row` as it
    /// comes (nothing is held: a million-row answer streams in bounded memory); `on_row`
    /// returning false stops early. `on_columns` sees the column names first. Returns the rows
    /// handed over.
    pub fn query_streaming(
        &self,
        sql: &str,
        timeout: std::time::Duration,
        on_columns: &mut dyn FnMut(&[String]),
        on_row: &mut dyn FnMut(Vec<Cell>) -> bool,
    ) -> Result<u64> {
        self.guarded(sql, timeout, on_columns, on_row)
    }

    /// A user's query, made safe: exactly one statement, which SQLite reports read-only
    /// (`sqlite3_stmt_readonly`), on a connection with `PRAGMA query_only`; ATTACH, DETACH and
    /// any PRAGMA outside a read-only list are denied by an authorizer (ATTACH counts as
    /// read-only to SQLite, yet creates files); the query is interrupted after `timeout`.
    pub fn query_with_timeout(
        &self,
        sql: &str,
        timeout: std::time::Duration,
    ) -> Result<QueryResult> {
        let mut columns = Vec::new();
        let mut rows = Vec::new();
        self.guarded(sql, timeout, &mut |c| columns = c.to_vec(), &mut |row| {
            rows.push(row);
            true
        })?;
        Ok(QueryResult { columns, rows })
    }

    fn guarded(
        &self,
        sql: &str,
        timeout: std::time::Duration,
        on_columns: &mut dyn FnMut(&[String]),
        on_row: &mut dyn FnMut(Vec<Cell>) -> bool,
    ) -> Result<u64> {
        let refuse = |e: rusqlite::Error| DbError::Query(format!("{e}"));
        self.conn
            .authorizer(Some(|context: rusqlite::hooks::AuthContext<'_>| {
                use rusqlite::hooks::{AuthAction, Authorization};
                match context.action {
                    AuthAction::Attach { .. } | AuthAction::Detach { .. } => Authorization::Deny,
                    AuthAction::Pragma {
                        pragma_name,
                        pragma_value,
                    } => {
                        let name = pragma_name.to_ascii_lowercase();
                        // A value sets the pragma, except where it names what to inspect.
                        let allowed = match pragma_value {
                            None => {
                                READ_ONLY_PRAGMAS.contains(&name.as_str())
                                    || INSPECTING_PRAGMAS.contains(&name.as_str())
                            }
                            Some(_) => INSPECTING_PRAGMAS.contains(&name.as_str()),
                        };
                        if allowed {
                            Authorization::Allow
                        } else {
                            Authorization::Deny
                        }
                    }
                    _ => Authorization::Allow,
                }
            }));
        let started = std::time::Instant::now();
        self.conn
            .progress_handler(10_000, Some(move || started.elapsed() > timeout));
        let result = self.run_user_query(sql, timeout, started, on_columns, on_row);
        self.conn.authorizer(
            None::<fn(rusqlite::hooks::AuthContext<'_>) -> rusqlite::hooks::Authorization>,
        );
        self.conn.progress_handler(0, None::<fn() -> bool>);
        result.map_err(|e| match e {
            DbError::Sqlite { cause, .. } => refuse(cause),
            other => other,
        })
    }

    fn run_user_query(
        &self,
        sql: &str,
        timeout: std::time::Duration,
        started: std::time::Instant,
        on_columns: &mut dyn FnMut(&[String]),
        on_row: &mut dyn FnMut(Vec<Cell>) -> bool,
    ) -> Result<u64> {
        let refuse = |e: rusqlite::Error| {
            if started.elapsed() > timeout {
                DbError::Query(format!(
                    "the query ran longer than {} s and was stopped (--timeout)",
                    timeout.as_secs_f64()
                ))
            } else {
                DbError::Query(match e {
                    rusqlite::Error::SqliteFailure(f, Some(m))
                        if f.code == rusqlite::ErrorCode::AuthorizationForStatementDenied =>
                    {
                        format!("{m}: kphi query refuses ATTACH, DETACH and PRAGMAs that set or write (it is read-only)")
                    }
                    other => format!("{other}"),
                })
            }
        };
        let mut batch = rusqlite::Batch::new(&self.conn, sql);
        let mut stmt = batch
            .next()
            .map_err(refuse)?
            .ok_or_else(|| DbError::Query("the query is empty".into()))?;
        if let Some(second) = batch.next().map_err(refuse)? {
            return Err(DbError::Query(format!(
                "kphi query runs exactly one statement; a second one follows: {}",
                second.expanded_sql().unwrap_or_default().trim()
            )));
        }
        if !stmt.readonly() {
            return Err(DbError::Query(format!(
                "refused: {} would write; kphi query is read-only",
                stmt.expanded_sql().unwrap_or_default().trim()
            )));
        }
        let columns: Vec<String> = stmt.column_names().iter().map(|s| s.to_string()).collect();
        let n = columns.len();
        on_columns(&columns);
        let mut handed = 0u64;
        let mut cursor = stmt.query([]).map_err(refuse)?;
        while let Some(row) = cursor.next().map_err(refuse)? {
            let mut values = Vec::with_capacity(n);
            for i in 0..n {
                values.push(row.get::<_, Cell>(i).map_err(refuse)?);
            }
            handed += 1;
            if !on_row(values) {
                break;
            }
        }
        Ok(handed)
    }

    /// Up to `limit` job keys that start with `prefix` (compared as text, no pattern
    /// characters: `%` or `_` are just characters that no key contains).
    pub fn keys_with_prefix(&self, prefix: &str, limit: usize) -> Result<Vec<String>> {
        let (low, high) = key_range(prefix);
        let mut stmt = self
            .conn
            .prepare("SELECT job_key FROM jobs WHERE job_key >= ?1 AND job_key < ?2 ORDER BY job_key LIMIT ?3")
            .map_err(self.err())?;
        let keys = stmt
            .query_map(rusqlite::params![low, high, limit as i64], |r| r.get(0))
            .map_err(self.err())?
            .collect::<std::result::Result<Vec<String>, _>>()
            .map_err(self.err())?;
        Ok(keys)
    }

    /// Jobs whose key starts with `prefix`: (key, params_json, model_version, state, links).
    pub fn explain(
        &self,
        prefix: &str,
    ) -> Result<Vec<(String, String, String, String, Vec<JobLink>)>> {
        let (low, high) = key_range(prefix);
        let mut stmt = self
            .conn
            .prepare("SELECT job_key, params_json, model_version, state FROM jobs WHERE job_key >= ?1 AND job_key < ?2 ORDER BY job_key LIMIT 5")
            .map_err(self.err())?;
        let jobs: Vec<(String, String, String, String)> = stmt
            .query_map([low, high], |r| {
                Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?))
            })
            .map_err(self.err())?
            .collect::<std::result::Result<_, _>>()
            .map_err(self.err())?;
        let mut links_stmt = self
            .conn
            .prepare("SELECT campaign, study, parameter, COALESCE(value, ''), replica FROM campaign_jobs WHERE job_key = ?1 ORDER BY campaign, study")
            .map_err(self.err())?;
        let mut out = Vec::new();
        for (key, json, model, state) in jobs {
            let links: Vec<JobLink> = links_stmt
                .query_map([&key], |r| {
                    Ok(JobLink {
                        campaign: r.get(0)?,
                        study: r.get(1)?,
                        parameter: r.get(2)?,
                        value: r.get(3)?,
                        replica: r.get(4)?,
                    })
                })
                .map_err(wrap(&self.path))?
                .collect::<std::result::Result<_, _>>()
                .map_err(wrap(&self.path))?;
            out.push((key, json, model, state, links));
        }
        Ok(out)
    }

    /// A penetration job by key prefix: (key, params_json, path of its prepared bed).
    pub fn job_with_bed(&self, prefix: &str) -> Result<Vec<(String, String, Option<String>)>> {
        let (low, high) = key_range(prefix);
        let mut stmt = self
            .conn
            .prepare(
                "SELECT j.job_key, j.params_json, b.path FROM jobs j LEFT JOIN beds b ON b.bed_key = j.bed_key
                 WHERE j.kind = 'penetration' AND j.job_key >= ?1 AND j.job_key < ?2 ORDER BY j.job_key LIMIT 5",
            )
            .map_err(self.err())?;
        let rows: Vec<(String, String, Option<String>)> = stmt
            .query_map([low, high], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)))
            .map_err(self.err())?
            .collect::<std::result::Result<_, _>>()
            .map_err(self.err())?;
        Ok(rows
            .into_iter()
            .map(|(key, json, bed)| (key, json, bed.map(|p| self.resolve_file(&p))))
            .collect())
    }

    /// Finished penetration jobs (of a campaign) with their FDR (h̃, p̃) and stored ψ.
    pub fn finished_curves(
        &self,
        campaign: Option<&str>,
    ) -> Result<Vec<(String, Vec<f64>, Vec<f64>)>> {
        let mut jobs = self
            .conn
            .prepare(
                "SELECT job_key FROM jobs j WHERE kind = 'penetration' AND state = 'done'
                 AND (?1 IS NULL OR EXISTS (SELECT 1 FROM campaign_jobs c WHERE c.campaign = ?1 AND c.job_key = j.job_key)) ORDER BY job_key",
            )
            .map_err(self.err())?;
        let keys: Vec<String> = jobs
            .query_map([campaign], |r| r.get(0))
            .map_err(self.err())?
            .collect::<std::result::Result<_, _>>()
            .map_err(self.err())?;
        let mut samples = self
            .conn
            .prepare("SELECT h, p FROM fdr_samples WHERE job_key = ?1 ORDER BY sample")
            .map_err(self.err())?;
        let mut out = Vec::new();
        for key in keys {
            let rows: Vec<(f64, f64)> = samples
                .query_map([&key], |r| Ok((r.get(0)?, r.get(1)?)))
                .map_err(wrap(&self.path))?
                .collect::<std::result::Result<_, _>>()
                .map_err(wrap(&self.path))?;
            let (h, p) = rows.into_iter().unzip();
            out.push((key, h, p));
        }
        Ok(out)
    }

    /// Replaces stored fits of one method (used when re-analysing without re-running).
    /// The stored field grids of a job: (frame, depth, encoded grid), in frame order.
    pub fn field_grids(&self, job_key: &str) -> Result<Vec<(i64, f64, Vec<u8>)>> {
        let w = self.err();
        let mut stmt = self
            .conn
            .prepare(
                "SELECT frame, depth_m, grid FROM field_frames WHERE job_key = ?1 AND grid IS NOT NULL ORDER BY frame",
            )
            .map_err(&w)?;
        let rows = stmt
            .query_map([job_key], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)))
            .map_err(&w)?;
        rows.collect::<rusqlite::Result<Vec<_>>>().map_err(&w)
    }
}

/// The tables `kphi export` writes, each a plain query answer.
pub struct ExportTables {
    pub fdr_samples: QueryResult,
    pub fits: QueryResult,
    pub campaign_jobs: QueryResult,
    pub results: QueryResult,
    /// Each penetration's energy balance (`job_energy`).
    pub job_energy: QueryResult,
    /// Each job's φ readings, with the window of h̃ each was read over (`phi_readings`).
    pub phi_readings: QueryResult,
    /// Each job's local-slope profile in h_s, from which its regime C (and so its φ window)
    /// starts (`slope_profiles`).
    pub slope_profiles: QueryResult,
}

/// The paper's single-frame φ recorded when a job finished (estimator `paper`, threshold 0.995,
/// one frame).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StoredPhi {
    pub phi_deg: Option<f64>,
    pub spread_deg: Option<f64>,
    pub k_theory: Option<f64>,
}

impl Db {
    /// Runs a fixed statement with bound parameters and returns its typed cells.
    fn select(&self, sql: &str, params: &[&dyn rusqlite::ToSql]) -> Result<QueryResult> {
        let w = self.err();
        let mut stmt = self.conn.prepare(sql).map_err(&w)?;
        let columns: Vec<String> = stmt.column_names().iter().map(|s| s.to_string()).collect();
        let n = columns.len();
        let rows = stmt
            .query_map(params, |row| {
                (0..n).map(|i| row.get::<_, Cell>(i)).collect()
            })
            .map_err(&w)?
            .collect::<rusqlite::Result<Vec<Vec<Cell>>>>()
            .map_err(&w)?;
        Ok(QueryResult { columns, rows })
    }

    /// ψ used for the automatic fit of a job, if stored.
    pub fn psi_used(&self, job_key: &str) -> Result<Option<f64>> {
        Ok(self
            .conn
            .query_row(
                "SELECT psi_used FROM fits WHERE job_key = ?1 AND method = 'auto'",
                [job_key],
                |r| r.get::<_, Option<f64>>(0),
            )
            .optional()
            .map_err(self.err())?
            .flatten())
    }

    /// The single-frame `paper` φ of a job (see [`StoredPhi`]).
    pub fn stored_paper_phi(&self, job_key: &str) -> Result<StoredPhi> {
        Ok(self
            .conn
            .query_row(
                "SELECT phi_deg, spread_deg, k_theory FROM phi_estimates
                 WHERE job_key = ?1 AND estimator = 'paper' AND threshold = 0.995 AND window = 1",
                [job_key],
                |r| {
                    Ok(StoredPhi {
                        phi_deg: r.get(0)?,
                        spread_deg: r.get(1)?,
                        k_theory: r.get(2)?,
                    })
                },
            )
            .optional()
            .map_err(self.err())?
            .unwrap_or_default())
    }

    /// The rows of the `fig7_points` view, of one campaign or all.
    pub fn fig7_points(&self, campaign: Option<&str>) -> Result<QueryResult> {
        self.select(
            "SELECT campaign, study, parameter, value, replica, job_key, phi_deg, phi_spread_deg, k_phi, k_phi_stderr, k_theory, k_residual, psi_used,
                    phi_mc_deg, phi_mc_error_deg, k_theory_mc, k_residual_mc, fit_hs_min, fit_hs_max, steady
             FROM fig7_points WHERE ?1 IS NULL OR campaign = ?1 ORDER BY campaign, study, value, replica",
            &[&campaign],
        )
    }

    /// A job's force–depth curve as (h̃, p̃), in sample order.
    pub fn fdr_curve(&self, job_key: &str) -> Result<(Vec<f64>, Vec<f64>)> {
        let w = self.err();
        let mut stmt = self
            .conn
            .prepare("SELECT h, p FROM fdr_samples WHERE job_key = ?1 ORDER BY sample")
            .map_err(&w)?;
        let rows = stmt
            .query_map([job_key], |r| {
                Ok((r.get::<_, f64>(0)?, r.get::<_, f64>(1)?))
            })
            .map_err(&w)?
            .collect::<rusqlite::Result<Vec<_>>>()
            .map_err(&w)?;
        Ok(rows.into_iter().unzip())
    }

    /// The tables of `kphi export`, of one campaign or all.
    pub fn export_tables(&self, campaign: Option<&str>) -> Result<ExportTables> {
        const IN_CAMPAIGN: &str =
            "(?1 IS NULL OR job_key IN (SELECT job_key FROM campaign_jobs WHERE campaign = ?1))";
        Ok(ExportTables {
            fdr_samples: self.select(
                &format!("SELECT job_key, sample, depth_m, force_n, h, p, force_bottom_n, force_side_n, force_rim_n, force_lateral_n
                          FROM fdr_samples WHERE {IN_CAMPAIGN} ORDER BY job_key, sample"),
                &[&campaign],
            )?,
            fits: self.select(
                &format!("SELECT * FROM fits WHERE {IN_CAMPAIGN} ORDER BY job_key, method"),
                &[&campaign],
            )?,
            campaign_jobs: self.select(
                "SELECT campaign, job_key, study, parameter, value, replica FROM campaign_jobs
                 WHERE ?1 IS NULL OR campaign = ?1 ORDER BY campaign, study, job_key",
                &[&campaign],
            )?,
            results: self.select(
                "SELECT j.params_json, r.* FROM results r JOIN jobs j USING (job_key)
                 WHERE ?1 IS NULL OR r.job_key IN (SELECT job_key FROM campaign_jobs WHERE campaign = ?1) ORDER BY r.job_key",
                &[&campaign],
            )?,
            job_energy: self.select(
                &format!("SELECT * FROM job_energy WHERE {IN_CAMPAIGN} ORDER BY job_key"),
                &[&campaign],
            )?,
            phi_readings: self.select(
                "SELECT subject AS job_key, reading, estimator, width_d, strain_rate_threshold,
                        configurations, all_configurations, phi_deg, error_deg, zone_cells,
                        zone_connected, frames, lode, misalignment_deg, inertial_number,
                        regime_c_reached, window_h_min, window_h_max, converged, note
                 FROM phi_readings WHERE subject_kind = 'job' AND (?1 IS NULL OR subject IN
                     (SELECT job_key FROM campaign_jobs WHERE campaign = ?1))
                 ORDER BY subject, estimator, reading, strain_rate_threshold, configurations",
                &[&campaign],
            )?,
            slope_profiles: self.select(
                &format!("SELECT * FROM slope_profiles WHERE {IN_CAMPAIGN} ORDER BY job_key, h_s"),
                &[&campaign],
            )?,
        })
    }
}

/// The key range [prefix, prefix + U+10FFFF) holding exactly the keys that start with `prefix`:
/// a range scan of the primary key, with no pattern characters to escape.
fn key_range(prefix: &str) -> (String, String) {
    (prefix.to_string(), format!("{prefix}\u{10FFFF}"))
}

/// PRAGMAs a user query may read without a value (with one they would set something).
const READ_ONLY_PRAGMAS: [&str; 13] = [
    "user_version",
    "schema_version",
    "application_id",
    "page_count",
    "page_size",
    "freelist_count",
    "journal_mode",
    "encoding",
    "compile_options",
    "database_list",
    "collation_list",
    "pragma_list",
    "function_list",
];

/// PRAGMAs whose value names what to inspect (a table, an index, a row limit): read-only either
/// way.
const INSPECTING_PRAGMAS: [&str; 10] = [
    "table_info",
    "table_xinfo",
    "table_list",
    "index_list",
    "index_info",
    "index_xinfo",
    "foreign_key_list",
    "foreign_key_check",
    "integrity_check",
    "quick_check",
];
