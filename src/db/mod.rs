//! The job database: connection, pragmas, migrations, and every SQL statement of kphi.
//!
//! One SQLite file; WAL on local disks, a busy timeout, `BEGIN IMMEDIATE` for every write so
//! two processes never deadlock upgrading a read lock. Migrations are the numbered files of
//! `migrations/`, compiled in, applied in order and recorded in `PRAGMA user_version`; they are
//! append-only. Times are unix seconds taken from the caller's clock (the scheduler reads the
//! database clock once per transaction through [`Db::now`] in production, a manual clock in
//! tests): no statement here calls `now()` itself.

use crate::sweep::params::Value;
use crate::sweep::{ExpandedJob, Sweep};
use rusqlite::{params, Connection, OpenFlags, OptionalExtension, TransactionBehavior};
use std::path::{Path, PathBuf};

/// The migrations, in order. Append only: never edit one that has shipped.
pub const MIGRATIONS: &[(&str, &str)] = &[
    (
        "0001_initial.sql",
        include_str!("../../migrations/0001_initial.sql"),
    ),
    (
        "0002_shared_beds.sql",
        include_str!("../../migrations/0002_shared_beds.sql"),
    ),
    (
        "0003_packing_control.sql",
        include_str!("../../migrations/0003_packing_control.sql"),
    ),
    (
        "0004_status_index.sql",
        include_str!("../../migrations/0004_status_index.sql"),
    ),
    (
        "0005_unified_fit.sql",
        include_str!("../../migrations/0005_unified_fit.sql"),
    ),
    (
        "0006_fields.sql",
        include_str!("../../migrations/0006_fields.sql"),
    ),
    (
        "0007_fig7_view.sql",
        include_str!("../../migrations/0007_fig7_view.sql"),
    ),
];

#[derive(Debug, thiserror::Error)]
pub enum DbError {
    #[error("database {path}: {source}")]
    Sqlite {
        path: String,
        source: rusqlite::Error,
    },
    #[error(
        "database {path} has schema version {found}, newer than this kphi ({known}); upgrade kphi"
    )]
    TooNew {
        path: String,
        found: i64,
        known: i64,
    },
    #[error("{0}")]
    Query(String),
}

pub type Result<T> = std::result::Result<T, DbError>;

pub struct Db {
    conn: Connection,
    path: PathBuf,
}

/// A claimed job: the fencing token is `attempt`.
#[derive(Clone, Debug, PartialEq)]
pub struct Claim {
    pub job_key: String,
    /// `penetration` or `bed`.
    pub kind: String,
    /// The bed a penetration job starts from.
    pub bed_key: Option<String>,
    pub attempt: i64,
    pub params_json: String,
    pub estimated_cost: f64,
    pub estimated_memory: i64,
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct SubmitSummary {
    pub new_jobs: usize,
    pub new_beds: usize,
    pub existing_jobs: usize,
    pub new_links: usize,
    pub campaign_created: bool,
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct FdrRow {
    pub depth_m: f64,
    pub force_n: f64,
    pub h: f64,
    pub p: f64,
    pub force_bottom_n: f64,
    pub force_side_n: f64,
    pub force_rim_n: f64,
    pub force_lateral_n: f64,
    pub steps: i64,
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct FitRow {
    pub method: String,
    pub k_phi: Option<f64>,
    pub k_phi_stderr: Option<f64>,
    pub k_phi_stderr_naive: Option<f64>,
    pub p0: Option<f64>,
    pub r2: Option<f64>,
    pub h_a: Option<f64>,
    pub h_b: Option<f64>,
    pub fit_h_min: Option<f64>,
    pub fit_h_max: Option<f64>,
    pub n_points: Option<i64>,
    pub correlation_length: Option<f64>,
    pub phi_deg: Option<f64>,
    pub phi_spread_deg: Option<f64>,
    pub k_theory: Option<f64>,
    pub psi_used: Option<f64>,
    pub k_a: Option<f64>,
    pub delta: Option<f64>,
    pub h_ss: Option<f64>,
    pub rms_residual: Option<f64>,
}

/// Estimates of one penetration job and its bed.
/// One recorded field frame: where it was taken, the per-estimator κ summary, and (optionally)
/// the encoded grids.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FieldFrameRow {
    pub frame: i64,
    pub depth_m: f64,
    pub h: f64,
    pub surface_m: f64,
    pub intruder_bottom_m: f64,
    pub grid: Option<Vec<u8>>,
    pub summaries: Vec<FieldSummaryRow>,
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct FieldSummaryRow {
    pub estimator: String,
    pub kappa_max: Option<f64>,
    pub sin_phi: Option<f64>,
    pub phi_deg: Option<f64>,
    pub cells_yielding: Option<i64>,
    pub cells_admissible: Option<i64>,
    pub max_speed: Option<f64>,
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct PhiRow {
    pub estimator: String,
    pub threshold: f64,
    pub window: i64,
    pub phi_deg: f64,
    pub spread_deg: f64,
    pub frames: i64,
    pub k_theory: Option<f64>,
    pub regime_c_start_h: f64,
}

#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct JobEstimate {
    /// grains × penetration steps
    pub cost: f64,
    /// grains × preparation steps
    pub bed_cost: f64,
    /// bytes
    pub memory: i64,
}

/// A prepared bed, stored when a bed job finishes.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BedRecord {
    pub path: String,
    pub grains: i64,
    pub surface_height_m: f64,
    pub intruder_start_m: f64,
    pub immersion_d: f64,
    pub psi_global: f64,
    pub psi_core: f64,
    pub settle_converged: bool,
    pub kinetic_ratio: f64,
    pub adjustments: i64,
    pub steps: i64,
    pub particle_steps: i64,
    pub wall_seconds: f64,
    pub warnings: Vec<String>,
    pub packing_target: Option<f64>,
    /// (μ_prep, ψ_core) of each preparation try.
    pub packing_tries: Vec<(f64, f64)>,
}

/// Everything stored when a job finishes.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ResultRecord {
    pub grains: i64,
    pub surface_height_m: f64,
    pub surface_footprint_m: Option<f64>,
    pub intruder_start_m: f64,
    pub immersion_d: f64,
    pub psi_global: f64,
    pub psi_core: f64,
    pub settle_converged: bool,
    pub kinetic_ratio: f64,
    pub adjustments: i64,
    pub steps: i64,
    pub particle_steps: i64,
    pub wall_seconds: f64,
    pub pour_seconds: f64,
    pub settle_seconds: f64,
    pub penetrate_seconds: f64,
    pub max_overlap_fraction: f64,
    pub max_stiffness_number: f64,
    pub warnings: Vec<String>,
    pub packing_target: Option<f64>,
    pub packing_tries: Vec<(f64, f64)>,
    pub fdr: Vec<FdrRow>,
    pub fits: Vec<FitRow>,
    pub field_frames: Vec<FieldFrameRow>,
    pub phi_estimates: Vec<PhiRow>,
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct CampaignStatus {
    pub campaign: String,
    pub queued: i64,
    pub running: i64,
    pub done: i64,
    pub failed: i64,
    pub cancelled: i64,
    /// How many of the counted jobs are prepared beds (kind `bed`).
    pub beds: i64,
    /// Wall seconds spent on finished attempts.
    pub spent_seconds: f64,
    /// Estimated cost (grains × steps) of the jobs not yet done.
    pub remaining_cost: f64,
    /// Measured particle-steps per wall second over finished attempts (None before the first).
    pub throughput: Option<f64>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct FailedJob {
    pub job_key: String,
    pub campaign: String,
    pub error: String,
    pub attempts: i64,
}

/// A query result, with every cell rendered for display.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct QueryResult {
    pub columns: Vec<String>,
    pub rows: Vec<Vec<rusqlite::types::Value>>,
}

fn wrap(path: &Path) -> impl Fn(rusqlite::Error) -> DbError + '_ {
    move |source| DbError::Sqlite {
        path: path.display().to_string(),
        source,
    }
}

fn number(job: &ExpandedJob, key: &str) -> Option<f64> {
    match job.params.get(key) {
        Some(Value::Number(x)) => Some(*x),
        _ => None,
    }
}
fn text(job: &ExpandedJob, key: &str) -> Option<String> {
    match job.params.get(key) {
        Some(Value::Text(s)) => Some(s.clone()),
        _ => None,
    }
}

/// Whether `path` is on a file system where WAL works (not NFS/SMB, whose locks are unreliable).
fn local_file_system(path: &Path) -> bool {
    let Ok(mounts) = std::fs::read_to_string("/proc/mounts") else {
        return true;
    };
    let canonical = path
        .parent()
        .and_then(|p| std::fs::canonicalize(p).ok())
        .unwrap_or_else(|| PathBuf::from("/"));
    let mut best: Option<(usize, String)> = None;
    for line in mounts.lines() {
        let fields: Vec<&str> = line.split_whitespace().collect();
        if fields.len() < 3 {
            continue;
        }
        if canonical.starts_with(fields[1]) && best.as_ref().is_none_or(|b| fields[1].len() > b.0) {
            best = Some((fields[1].len(), fields[2].to_string()));
        }
    }
    !matches!(
        best.map(|b| b.1).as_deref(),
        Some("nfs" | "nfs4" | "cifs" | "smb3" | "fuse.sshfs")
    )
}

impl Db {
    /// Opens (creating if needed) and migrates the database.
    pub fn open(path: &Path) -> Result<Db> {
        let w = wrap(path);
        let conn = Connection::open(path).map_err(&w)?;
        conn.busy_timeout(std::time::Duration::from_secs(30))
            .map_err(&w)?;
        if local_file_system(path) {
            conn.pragma_update(None, "journal_mode", "WAL")
                .map_err(&w)?;
        }
        conn.pragma_update(None, "foreign_keys", "ON").map_err(&w)?;
        conn.pragma_update(None, "synchronous", "NORMAL")
            .map_err(&w)?;
        // Job keys are random hashes, so large submissions touch B-tree pages all over: a 64 MiB
        // page cache keeps a 100 000-job campaign in memory.
        conn.pragma_update(None, "cache_size", -65536).map_err(&w)?;
        let mut db = Db {
            conn,
            path: path.to_path_buf(),
        };
        db.migrate()?;
        Ok(db)
    }

    /// Opens an existing database read-only (for `kphi query`).
    pub fn open_read_only(path: &Path) -> Result<Db> {
        let w = wrap(path);
        if !path.exists() {
            return Err(DbError::Query(format!(
                "database {} does not exist",
                path.display()
            )));
        }
        let conn = Connection::open_with_flags(
            path,
            OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX,
        )
        .map_err(&w)?;
        conn.busy_timeout(std::time::Duration::from_secs(30))
            .map_err(&w)?;
        conn.pragma_update(None, "cache_size", -65536).map_err(&w)?;
        Ok(Db {
            conn,
            path: path.to_path_buf(),
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn err(&self) -> impl Fn(rusqlite::Error) -> DbError + '_ {
        wrap(&self.path)
    }

    pub fn schema_version(&self) -> Result<i64> {
        self.conn
            .query_row("PRAGMA user_version", [], |r| r.get(0))
            .map_err(self.err())
    }

    /// Applies the migrations not yet recorded in `user_version`, each in its own transaction.
    pub fn migrate(&mut self) -> Result<()> {
        let current = self.schema_version()?;
        let known = MIGRATIONS.len() as i64;
        if current > known {
            return Err(DbError::TooNew {
                path: self.path.display().to_string(),
                found: current,
                known,
            });
        }
        for (index, (_, sql)) in MIGRATIONS.iter().enumerate().skip(current as usize) {
            let path = self.path.clone();
            let tx = self
                .conn
                .transaction_with_behavior(TransactionBehavior::Immediate)
                .map_err(wrap(&path))?;
            // Another process may have migrated meanwhile.
            let now_version: i64 = tx
                .query_row("PRAGMA user_version", [], |r| r.get(0))
                .map_err(wrap(&path))?;
            if now_version > index as i64 {
                continue;
            }
            tx.execute_batch(sql).map_err(wrap(&path))?;
            tx.pragma_update(None, "user_version", index as i64 + 1)
                .map_err(wrap(&path))?;
            tx.commit().map_err(wrap(&path))?;
        }
        Ok(())
    }

    /// The database's clock, unix seconds.
    pub fn now(&self) -> Result<f64> {
        self.conn
            .query_row("SELECT (julianday('now') - 2440587.5) * 86400.0", [], |r| {
                r.get(0)
            })
            .map_err(self.err())
    }

    /// Adds a sweep's campaign, its new jobs and its links, in one transaction. Existing jobs
    /// are linked, never duplicated; submitting the same file twice adds nothing.
    pub fn submit(
        &mut self,
        sweep: &Sweep,
        estimate: &dyn Fn(&ExpandedJob) -> JobEstimate,
        now: f64,
    ) -> Result<SubmitSummary> {
        let path = self.path.clone();
        let w = wrap(&path);
        let tx = self
            .conn
            .transaction_with_behavior(TransactionBehavior::Immediate)
            .map_err(&w)?;
        let mut summary = SubmitSummary::default();
        summary.campaign_created = tx
            .execute(
                "INSERT OR IGNORE INTO campaigns (name, description, sweep_file, sweep_text, created_at) VALUES (?1, ?2, ?3, ?4, ?5)",
                params![sweep.name, sweep.description, sweep.file, sweep.text, now],
            )
            .map_err(&w)?
            == 1;
        {
            let mut insert_job = tx
                .prepare(
                    "INSERT OR IGNORE INTO jobs (job_key, kind, params_json, model_version, preset, grain_shape, grain_diameter, grain_density,
                        shear_modulus, poisson_ratio, restitution, friction_gg, friction_gi, friction_gw, rolling_friction,
                        container_diameter, intruder_diameter, intruder_speed, target_depth, dt_fraction, protocol, seed,
                        estimated_cost, estimated_memory, priority, bed_key, created_at, updated_at)
                     VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16, ?17, ?18, ?19, ?20, ?21, ?22, ?23, ?24, ?25, ?26, ?27, ?27)",
                )
                .map_err(&w)?;
            let mut raise_bed_priority = tx
                .prepare("UPDATE jobs SET priority = ?2 WHERE job_key = ?1 AND priority < ?2")
                .map_err(&w)?;
            let mut insert_link = tx
                .prepare(
                    "INSERT OR IGNORE INTO campaign_jobs (campaign, job_key, study, parameter, value, replica) VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
                )
                .map_err(&w)?;
            for job in &sweep.jobs {
                let seed = match job.params.get("seed") {
                    Some(Value::Integer(s)) => *s as i64,
                    _ => 0,
                };
                let e = estimate(job);
                let bed_priority = e.bed_cost + e.cost;
                for (key, kind, json, cost, priority, bed) in [
                    (
                        &job.bed_key,
                        "bed",
                        &job.bed_json,
                        e.bed_cost,
                        bed_priority,
                        None,
                    ),
                    (
                        &job.key,
                        "penetration",
                        &job.canonical_json,
                        e.cost,
                        e.cost,
                        Some(&job.bed_key),
                    ),
                ] {
                    let penetration = kind == "penetration";
                    let inserted = insert_job
                        .execute(params![
                            key,
                            kind,
                            json,
                            crate::dem::MODEL_VERSION,
                            job.preset,
                            text(job, "grain.shape"),
                            number(job, "grain.diameter"),
                            number(job, "grain.density"),
                            number(job, "grain.shear_modulus"),
                            number(job, "grain.poisson_ratio"),
                            number(job, "grain.restitution"),
                            number(job, "friction.grain_grain"),
                            number(job, "friction.grain_intruder"),
                            number(job, "friction.grain_wall"),
                            number(job, "friction.rolling"),
                            number(job, "container.diameter"),
                            number(job, "intruder.diameter"),
                            if penetration {
                                number(job, "intruder.speed")
                            } else {
                                None
                            },
                            if penetration {
                                number(job, "penetration.target_depth")
                            } else {
                                None
                            },
                            number(job, "numerics.dt_fraction"),
                            text(job, "preparation.protocol"),
                            seed,
                            cost,
                            e.memory,
                            priority,
                            bed,
                            now
                        ])
                        .map_err(&w)?;
                    match (inserted, penetration) {
                        (1, true) => summary.new_jobs += 1,
                        (1, false) => summary.new_beds += 1,
                        (_, false) => {
                            raise_bed_priority
                                .execute(params![key, priority])
                                .map_err(&w)?;
                        }
                        _ => {}
                    }
                }
                summary.new_links += insert_link
                    .execute(params![
                        sweep.name,
                        job.key,
                        job.study,
                        job.parameter,
                        job.value,
                        job.replica
                    ])
                    .map_err(&w)?;
                insert_link
                    .execute(params![
                        sweep.name,
                        job.bed_key,
                        "(beds)",
                        "",
                        Option::<String>::None,
                        0
                    ])
                    .map_err(&w)?;
            }
        }
        summary.existing_jobs = sweep.unique_job_count() - summary.new_jobs;
        tx.commit().map_err(&w)?;
        Ok(summary)
    }

    /// Returns running jobs whose heartbeat is older than `grace` seconds to the queue (or to
    /// `failed` once `max_counted_failures` is reached), recording the attempt as `lost`.
    /// Leases held by an external engine (`lease_owner` starting with `external:`) are left alone.
    pub fn reap_stale(
        &mut self,
        now: f64,
        grace: f64,
        max_counted_failures: i64,
    ) -> Result<Vec<String>> {
        let path = self.path.clone();
        let w = wrap(&path);
        let tx = self
            .conn
            .transaction_with_behavior(TransactionBehavior::Immediate)
            .map_err(&w)?;
        let stale: Vec<(String, i64)> = {
            let mut stmt = tx
                .prepare(
                    "SELECT job_key, attempts FROM jobs WHERE state = 'running' AND heartbeat_at < ?1
                     AND (lease_owner IS NULL OR lease_owner NOT LIKE 'external:%') ORDER BY job_key",
                )
                .map_err(&w)?;
            let rows = stmt
                .query_map([now - grace], |r| Ok((r.get(0)?, r.get(1)?)))
                .map_err(&w)?;
            rows.collect::<std::result::Result<_, _>>().map_err(&w)?
        };
        for (key, attempt) in &stale {
            tx.execute(
                "UPDATE jobs SET counted_failures = counted_failures + 1,
                    state = CASE WHEN counted_failures + 1 >= ?3 THEN 'failed' ELSE 'queued' END,
                    last_error = CASE WHEN counted_failures + 1 >= ?3 THEN 'lease lost too often (worker stopped heart-beating)' ELSE last_error END,
                    lease_owner = NULL, heartbeat_at = NULL, updated_at = ?2
                 WHERE job_key = ?1 AND state = 'running'",
                params![key, now, max_counted_failures],
            )
            .map_err(&w)?;
            tx.execute(
                "UPDATE attempts SET outcome = 'lost', ended_at = ?3, error = 'no heartbeat within the grace period'
                 WHERE job_key = ?1 AND attempt = ?2 AND outcome = 'running'",
                params![key, attempt, now],
            )
            .map_err(&w)?;
            fail_dependants(&tx, key, now).map_err(&w)?;
        }
        tx.commit().map_err(&w)?;
        Ok(stale.into_iter().map(|(k, _)| k).collect())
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
        let path = self.path.clone();
        let w = wrap(&path);
        let tx = self
            .conn
            .transaction_with_behavior(TransactionBehavior::Immediate)
            .map_err(&w)?;
        let candidate: Option<(String, String, f64, i64, String, Option<String>)> = tx
            .query_row(
                "SELECT job_key, params_json, estimated_cost, estimated_memory, kind, bed_key FROM jobs j
                 WHERE state = 'queued' AND estimated_memory <= ?2
                   AND (?1 IS NULL OR EXISTS (SELECT 1 FROM campaign_jobs c WHERE c.job_key = j.job_key AND c.campaign = ?1))
                   AND (j.bed_key IS NULL OR EXISTS (SELECT 1 FROM jobs b WHERE b.job_key = j.bed_key AND b.state = 'done'))
                 ORDER BY priority DESC, job_key LIMIT 1",
                params![campaign, memory_budget],
                |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?, r.get(4)?, r.get(5)?)),
            )
            .optional()
            .map_err(&w)?;
        let Some((job_key, params_json, estimated_cost, estimated_memory, kind, bed_key)) =
            candidate
        else {
            tx.commit().map_err(&w)?;
            return Ok(None);
        };
        let changed = tx
            .execute(
                "UPDATE jobs SET state = 'running', attempts = attempts + 1, lease_owner = ?2, heartbeat_at = ?3, updated_at = ?3
                 WHERE job_key = ?1 AND state = 'queued'",
                params![job_key, worker, now],
            )
            .map_err(&w)?;
        if changed != 1 {
            tx.commit().map_err(&w)?;
            return Ok(None);
        }
        let attempt: i64 = tx
            .query_row(
                "SELECT attempts FROM jobs WHERE job_key = ?1",
                [&job_key],
                |r| r.get(0),
            )
            .map_err(&w)?;
        tx.execute(
            "INSERT INTO attempts (job_key, attempt, worker, started_at, estimated_cost, kernel_version) VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
            params![job_key, attempt, worker, now, estimated_cost, crate::dem::MODEL_VERSION],
        )
        .map_err(&w)?;
        tx.commit().map_err(&w)?;
        Ok(Some(Claim {
            job_key,
            kind,
            bed_key,
            attempt,
            params_json,
            estimated_cost,
            estimated_memory,
        }))
    }

    /// Renews a lease. False if the lease is no longer this attempt's (reaped, cancelled).
    pub fn heartbeat(&mut self, job_key: &str, attempt: i64, now: f64) -> Result<bool> {
        let path = self.path.clone();
        let w = wrap(&path);
        let tx = self
            .conn
            .transaction_with_behavior(TransactionBehavior::Immediate)
            .map_err(&w)?;
        let n = tx
            .execute(
                "UPDATE jobs SET heartbeat_at = ?3 WHERE job_key = ?1 AND attempts = ?2 AND state = 'running'",
                params![job_key, attempt, now],
            )
            .map_err(&w)?;
        tx.commit().map_err(&w)?;
        Ok(n == 1)
    }

    /// Stores a finished job's results, fenced by the attempt: returns false (and writes
    /// nothing) if this attempt no longer holds the lease.
    pub fn complete(&mut self, claim: &Claim, record: &ResultRecord, now: f64) -> Result<bool> {
        let path = self.path.clone();
        let w = wrap(&path);
        let tx = self
            .conn
            .transaction_with_behavior(TransactionBehavior::Immediate)
            .map_err(&w)?;
        let fenced = tx
            .execute(
                "UPDATE jobs SET state = 'done', lease_owner = NULL, heartbeat_at = NULL, last_error = NULL, updated_at = ?3
                 WHERE job_key = ?1 AND attempts = ?2 AND state = 'running'",
                params![claim.job_key, claim.attempt, now],
            )
            .map_err(&w)?;
        if fenced != 1 {
            tx.rollback().map_err(&w)?;
            return Ok(false);
        }
        let key = &claim.job_key;
        tx.execute("DELETE FROM fdr_samples WHERE job_key = ?1", [key])
            .map_err(&w)?;
        for table in ["fits", "field_frames", "field_summaries", "phi_estimates"] {
            tx.execute(&format!("DELETE FROM {table} WHERE job_key = ?1"), [key])
                .map_err(&w)?;
        }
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
        )
        .map_err(&w)?;
        {
            let mut stmt = tx
                .prepare(
                    "INSERT INTO fdr_samples (job_key, sample, depth_m, force_n, h, p, force_bottom_n, force_side_n, force_rim_n, force_lateral_n, steps)
                     VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11)",
                )
                .map_err(&w)?;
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
                    s.steps
                ])
                .map_err(&w)?;
            }
        }
        for f in &record.fits {
            insert_fit(&tx, key, f).map_err(&w)?;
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
            )
            .map_err(&w)?;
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
                )
                .map_err(&w)?;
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
            )
            .map_err(&w)?;
        }
        tx.execute(
            "UPDATE attempts SET outcome = 'done', ended_at = ?3, wall_seconds = ?4, steps = ?5, particle_steps = ?6
             WHERE job_key = ?1 AND attempt = ?2",
            params![key, claim.attempt, now, record.wall_seconds, record.steps, record.particle_steps],
        )
        .map_err(&w)?;
        let stale_checkpoint: Option<String> = tx
            .query_row(
                "SELECT path FROM checkpoints WHERE job_key = ?1",
                [key],
                |r| r.get(0),
            )
            .optional()
            .map_err(&w)?;
        tx.execute("DELETE FROM checkpoints WHERE job_key = ?1", [key])
            .map_err(&w)?;
        tx.commit().map_err(&w)?;
        if let Some(p) = stale_checkpoint {
            let _ = std::fs::remove_file(p);
        }
        Ok(true)
    }

    /// Stores a prepared bed, fenced like [`Db::complete`].
    pub fn complete_bed(&mut self, claim: &Claim, bed: &BedRecord, now: f64) -> Result<bool> {
        let path = self.path.clone();
        let w = wrap(&path);
        let tx = self
            .conn
            .transaction_with_behavior(TransactionBehavior::Immediate)
            .map_err(&w)?;
        let fenced = tx
            .execute(
                "UPDATE jobs SET state = 'done', lease_owner = NULL, heartbeat_at = NULL, last_error = NULL, updated_at = ?3
                 WHERE job_key = ?1 AND attempts = ?2 AND state = 'running' AND kind = 'bed'",
                params![claim.job_key, claim.attempt, now],
            )
            .map_err(&w)?;
        if fenced != 1 {
            tx.rollback().map_err(&w)?;
            return Ok(false);
        }
        tx.execute(
            "INSERT OR REPLACE INTO beds (bed_key, path, grains, surface_height_m, intruder_start_m, immersion_d, psi_global, psi_core,
                settle_converged, kinetic_ratio, adjustments, steps, particle_steps, wall_seconds, warnings, created_at, packing_target, packing_tries)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16, ?17, ?18)",
            params![
                claim.job_key,
                bed.path,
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
        )
        .map_err(&w)?;
        tx.execute(
            "UPDATE attempts SET outcome = 'done', ended_at = ?3, wall_seconds = ?4, steps = ?5, particle_steps = ?6 WHERE job_key = ?1 AND attempt = ?2",
            params![claim.job_key, claim.attempt, now, bed.wall_seconds, bed.steps, bed.particle_steps],
        )
        .map_err(&w)?;
        tx.execute(
            "DELETE FROM checkpoints WHERE job_key = ?1",
            [&claim.job_key],
        )
        .map_err(&w)?;
        tx.commit().map_err(&w)?;
        Ok(true)
    }

    /// The stored bed file of a bed key.
    pub fn bed_path(&self, bed_key: &str) -> Result<Option<String>> {
        self.conn
            .query_row("SELECT path FROM beds WHERE bed_key = ?1", [bed_key], |r| {
                r.get(0)
            })
            .optional()
            .map_err(self.err())
    }

    /// A bed whose file has gone missing is prepared again: back to `queued`.
    pub fn requeue_bed(&mut self, bed_key: &str, now: f64) -> Result<()> {
        let path = self.path.clone();
        let w = wrap(&path);
        let tx = self
            .conn
            .transaction_with_behavior(TransactionBehavior::Immediate)
            .map_err(&w)?;
        tx.execute("DELETE FROM beds WHERE bed_key = ?1", [bed_key])
            .map_err(&w)?;
        tx.execute(
            "UPDATE jobs SET state = 'queued', last_error = 'bed file missing; preparing again', updated_at = ?2 WHERE job_key = ?1 AND state = 'done'",
            params![bed_key, now],
        )
        .map_err(&w)?;
        tx.commit().map_err(&w)?;
        Ok(())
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
        let path = self.path.clone();
        let w = wrap(&path);
        let tx = self
            .conn
            .transaction_with_behavior(TransactionBehavior::Immediate)
            .map_err(&w)?;
        let fenced = tx
            .execute(
                "UPDATE jobs SET counted_failures = counted_failures + 1,
                    state = CASE WHEN ?4 OR counted_failures + 1 >= ?5 THEN 'failed' ELSE 'queued' END,
                    last_error = ?3, lease_owner = NULL, heartbeat_at = NULL, updated_at = ?6
                 WHERE job_key = ?1 AND attempts = ?2 AND state = 'running'",
                params![claim.job_key, claim.attempt, error, deterministic, max_counted_failures, now],
            )
            .map_err(&w)?;
        if fenced == 1 {
            tx.execute(
                "UPDATE attempts SET outcome = 'failed', ended_at = ?3, error = ?4, wall_seconds = ?5 WHERE job_key = ?1 AND attempt = ?2",
                params![claim.job_key, claim.attempt, now, error, wall_seconds],
            )
            .map_err(&w)?;
            fail_dependants(&tx, &claim.job_key, now).map_err(&w)?;
        }
        tx.commit().map_err(&w)?;
        Ok(fenced == 1)
    }

    /// Returns an interrupted job to the queue without counting the attempt.
    pub fn interrupt(&mut self, claim: &Claim, wall_seconds: f64, now: f64) -> Result<bool> {
        let path = self.path.clone();
        let w = wrap(&path);
        let tx = self
            .conn
            .transaction_with_behavior(TransactionBehavior::Immediate)
            .map_err(&w)?;
        let fenced = tx
            .execute(
                "UPDATE jobs SET state = 'queued', lease_owner = NULL, heartbeat_at = NULL, updated_at = ?3
                 WHERE job_key = ?1 AND attempts = ?2 AND state = 'running'",
                params![claim.job_key, claim.attempt, now],
            )
            .map_err(&w)?;
        tx.execute(
            "UPDATE attempts SET outcome = 'interrupted', ended_at = ?3, wall_seconds = ?4 WHERE job_key = ?1 AND attempt = ?2 AND outcome = 'running'",
            params![claim.job_key, claim.attempt, now, wall_seconds],
        )
        .map_err(&w)?;
        tx.commit().map_err(&w)?;
        Ok(fenced == 1)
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
        let p = self.path.clone();
        let w = wrap(&p);
        let tx = self
            .conn
            .transaction_with_behavior(TransactionBehavior::Immediate)
            .map_err(&w)?;
        let n = tx
            .execute(
                "INSERT OR REPLACE INTO checkpoints (job_key, path, phase, step, model_version, written_at)
                 SELECT ?1, ?2, ?3, ?4, ?5, ?6 WHERE EXISTS (SELECT 1 FROM jobs WHERE job_key = ?1 AND attempts = ?7 AND state = 'running')",
                params![job_key, path, phase, step, crate::dem::MODEL_VERSION, now, attempt],
            )
            .map_err(&w)?;
        tx.commit().map_err(&w)?;
        Ok(n == 1)
    }

    /// The latest checkpoint of a job: (path, model version).
    pub fn checkpoint_of(&self, job_key: &str) -> Result<Option<(String, String)>> {
        self.conn
            .query_row(
                "SELECT path, model_version FROM checkpoints WHERE job_key = ?1",
                [job_key],
                |r| Ok((r.get(0)?, r.get(1)?)),
            )
            .optional()
            .map_err(self.err())
    }

    pub fn note_attempt(
        &mut self,
        job_key: &str,
        attempt: i64,
        resumed_from_step: Option<i64>,
        note: Option<&str>,
    ) -> Result<()> {
        let p = self.path.clone();
        let w = wrap(&p);
        let tx = self
            .conn
            .transaction_with_behavior(TransactionBehavior::Immediate)
            .map_err(&w)?;
        tx.execute(
            "UPDATE attempts SET resumed_from_step = ?3, error = COALESCE(?4, error) WHERE job_key = ?1 AND attempt = ?2",
            params![job_key, attempt, resumed_from_step, note],
        )
        .map_err(&w)?;
        tx.commit().map_err(&w)?;
        Ok(())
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

    pub fn count_in_state(&self, state: &str, campaign: Option<&str>) -> Result<i64> {
        self.conn
            .query_row(
                "SELECT COUNT(*) FROM jobs j WHERE state = ?1
                 AND (?2 IS NULL OR EXISTS (SELECT 1 FROM campaign_jobs c WHERE c.job_key = j.job_key AND c.campaign = ?2))",
                params![state, campaign],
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
        let mut stmt = self
            .conn
            .prepare(sql)
            .map_err(|e| DbError::Query(format!("{e}")))?;
        let columns: Vec<String> = stmt.column_names().iter().map(|s| s.to_string()).collect();
        let n = columns.len();
        let mut rows = Vec::new();
        let mut cursor = stmt.query([]).map_err(|e| DbError::Query(format!("{e}")))?;
        while let Some(row) = cursor.next().map_err(|e| DbError::Query(format!("{e}")))? {
            let mut values = Vec::with_capacity(n);
            for i in 0..n {
                values.push(
                    row.get::<_, rusqlite::types::Value>(i)
                        .map_err(|e| DbError::Query(format!("{e}")))?,
                );
            }
            rows.push(values);
        }
        Ok(QueryResult { columns, rows })
    }

    /// Jobs whose key starts with `prefix`: (key, params_json, model_version, state, links).
    pub fn explain(
        &self,
        prefix: &str,
    ) -> Result<Vec<(String, String, String, String, Vec<String>)>> {
        let pattern = format!("{}%", prefix.replace(['%', '_'], ""));
        let mut stmt = self
            .conn
            .prepare("SELECT job_key, params_json, model_version, state FROM jobs WHERE job_key LIKE ?1 ORDER BY job_key LIMIT 5")
            .map_err(self.err())?;
        let jobs: Vec<(String, String, String, String)> = stmt
            .query_map([pattern], |r| {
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
            let links: Vec<String> = links_stmt
                .query_map([&key], |r| {
                    let (c, s, p, v, rep): (String, String, String, String, i64) =
                        (r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?, r.get(4)?);
                    Ok(if p.is_empty() {
                        format!("{c} / {s} / baseline / replica {rep}")
                    } else {
                        format!("{c} / {s} / {p} = {v} / replica {rep}")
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
        let pattern = format!("{}%", prefix.replace(['%', '_'], ""));
        let mut stmt = self
            .conn
            .prepare(
                "SELECT j.job_key, j.params_json, b.path FROM jobs j LEFT JOIN beds b ON b.bed_key = j.bed_key
                 WHERE j.kind = 'penetration' AND j.job_key LIKE ?1 ORDER BY j.job_key LIMIT 5",
            )
            .map_err(self.err())?;
        let rows = stmt
            .query_map([pattern], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)))
            .map_err(self.err())?;
        rows.collect::<std::result::Result<_, _>>()
            .map_err(self.err())
    }

    /// Cancels queued (and marks running) jobs of a campaign or a job-key prefix.
    pub fn cancel(
        &mut self,
        campaign: Option<&str>,
        job_prefix: Option<&str>,
        now: f64,
    ) -> Result<usize> {
        let path = self.path.clone();
        let w = wrap(&path);
        let tx = self
            .conn
            .transaction_with_behavior(TransactionBehavior::Immediate)
            .map_err(&w)?;
        let n = tx
            .execute(
                "UPDATE jobs SET state = 'cancelled', lease_owner = NULL, heartbeat_at = NULL, updated_at = ?3
                 WHERE state IN ('queued', 'running')
                   AND (?1 IS NULL OR job_key IN (SELECT job_key FROM campaign_jobs WHERE campaign = ?1))
                   AND (?2 IS NULL OR job_key LIKE ?2 || '%')",
                params![campaign, job_prefix, now],
            )
            .map_err(&w)?;
        tx.commit().map_err(&w)?;
        Ok(n)
    }

    /// Requeues failed (and cancelled, if asked) jobs, resetting their counted failures.
    pub fn retry(
        &mut self,
        campaign: Option<&str>,
        include_cancelled: bool,
        now: f64,
    ) -> Result<usize> {
        let path = self.path.clone();
        let w = wrap(&path);
        let tx = self
            .conn
            .transaction_with_behavior(TransactionBehavior::Immediate)
            .map_err(&w)?;
        let n = tx
            .execute(
                "UPDATE jobs SET state = 'queued', counted_failures = 0, updated_at = ?2
                 WHERE (state = 'failed' OR (?3 AND state = 'cancelled'))
                   AND (?1 IS NULL OR job_key IN (SELECT job_key FROM campaign_jobs WHERE campaign = ?1))",
                params![campaign, now, include_cancelled],
            )
            .map_err(&w)?;
        tx.commit().map_err(&w)?;
        Ok(n)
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

    pub fn store_fit(&mut self, job_key: &str, fit: &FitRow) -> Result<()> {
        let path = self.path.clone();
        let w = wrap(&path);
        let tx = self
            .conn
            .transaction_with_behavior(TransactionBehavior::Immediate)
            .map_err(&w)?;
        tx.execute(
            "DELETE FROM fits WHERE job_key = ?1 AND method = ?2",
            params![job_key, fit.method],
        )
        .map_err(&w)?;
        insert_fit(&tx, job_key, fit).map_err(&w)?;
        tx.commit().map_err(&w)?;
        Ok(())
    }
}

/// When `bed_key` has just failed for good, its queued dependants fail with it.
fn fail_dependants(tx: &rusqlite::Transaction, bed_key: &str, now: f64) -> rusqlite::Result<usize> {
    tx.execute(
        "UPDATE jobs SET state = 'failed', updated_at = ?2,
            last_error = 'its bed ' || ?1 || ' failed: ' || COALESCE((SELECT last_error FROM jobs WHERE job_key = ?1), '')
         WHERE bed_key = ?1 AND state = 'queued' AND EXISTS (SELECT 1 FROM jobs WHERE job_key = ?1 AND state = 'failed')",
        params![bed_key, now],
    )
}

fn insert_fit(tx: &rusqlite::Transaction, key: &str, f: &FitRow) -> rusqlite::Result<usize> {
    tx.execute(
        "INSERT INTO fits (job_key, method, k_phi, k_phi_stderr, k_phi_stderr_naive, p0, r2, h_a, h_b, fit_h_min, fit_h_max, n_points,
            correlation_length, phi_deg, phi_spread_deg, k_theory, psi_used, k_a, delta, h_ss, rms_residual)
         VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16, ?17, ?18, ?19, ?20, ?21)",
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
            f.rms_residual
        ],
    )
}
