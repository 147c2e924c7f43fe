//! The job database: connection, pragmas, migrations, and every SQL statement of kphi.
//!
//! One SQLite file; WAL on local disks, a busy timeout, `BEGIN IMMEDIATE` for every write so
//! two processes never deadlock upgrading a read lock. Migrations are the numbered files of
//! `migrations/`, compiled in, applied in order and recorded in `PRAGMA user_version`; they are
//! append-only. Times are unix seconds taken from the caller's clock (the scheduler reads the
//! database clock once per transaction through [`Db::now`] in production, a manual clock in
//! tests): no statement here calls `now()` itself.

mod costs;
mod derived;
mod elements;
mod integrity;
mod leases;
mod measurements;
mod numerics;
mod reads;
mod results;
mod rows;
mod slurm;
mod states;
mod submit;

pub use costs::{AttemptCost, ConvergenceRow, CostItem, CostObservation, OverlapRow, StiffnessRow};
pub use elements::StoredElementTest;
pub use integrity::{damage_report, StoredFile};
pub use numerics::NumericsRow;
pub use reads::{ExportTables, StoredPhi};
pub use rows::*;
pub use slurm::{
    DispatchCandidate, DispatchedAttempt, IngestReport, ResultFile, RowJson, ScratchOutcome,
};
pub use states::{Cell, JobKey, JobKind, JobState, Liveness, Outcome};

use rusqlite::{Connection, OpenFlags, TransactionBehavior};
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
    (
        "0008_measurement.sql",
        include_str!("../../migrations/0008_measurement.sql"),
    ),
    (
        "0009_element_tests.sql",
        include_str!("../../migrations/0009_element_tests.sql"),
    ),
    (
        "0010_process_deaths.sql",
        include_str!("../../migrations/0010_process_deaths.sql"),
    ),
    (
        "0011_cost_records.sql",
        include_str!("../../migrations/0011_cost_records.sql"),
    ),
    (
        "0012_overlap_stats.sql",
        include_str!("../../migrations/0012_overlap_stats.sql"),
    ),
    (
        "0013_claim_order_index.sql",
        include_str!("../../migrations/0013_claim_order_index.sql"),
    ),
    (
        "0014_fit_errors.sql",
        include_str!("../../migrations/0014_fit_errors.sql"),
    ),
    (
        "0015_slurm.sql",
        include_str!("../../migrations/0015_slurm.sql"),
    ),
    (
        "0016_derived_jobs.sql",
        include_str!("../../migrations/0016_derived_jobs.sql"),
    ),
    (
        "0017_energy_balance.sql",
        include_str!("../../migrations/0017_energy_balance.sql"),
    ),
    (
        "0018_stiffness_distribution.sql",
        include_str!("../../migrations/0018_stiffness_distribution.sql"),
    ),
];

#[derive(Debug, thiserror::Error)]
pub enum DbError {
    // Not marked as the error's source: the message already carries it, and a chain would
    // print it twice ("unable to open database file: x: unable to open database file: x").
    #[error("database {path}: {cause}")]
    Sqlite {
        path: String,
        cause: rusqlite::Error,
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
    #[error("database {path}: migration {migration}: {message}")]
    Migration {
        path: String,
        migration: &'static str,
        message: String,
    },
}

impl DbError {
    /// The database file itself is damaged (SQLITE_CORRUPT or SQLITE_NOTADB): nothing more
    /// should be written to it.
    pub fn is_damage(&self) -> bool {
        matches!(
            self,
            DbError::Sqlite {
                cause: rusqlite::Error::SqliteFailure(failure, _),
                ..
            } if matches!(
                failure.code,
                rusqlite::ErrorCode::DatabaseCorrupt | rusqlite::ErrorCode::NotADatabase
            )
        )
    }
}

pub type Result<T> = std::result::Result<T, DbError>;

pub struct Db {
    conn: Connection,
    path: PathBuf,
}

fn wrap(path: &Path) -> impl Fn(rusqlite::Error) -> DbError + '_ {
    move |cause| DbError::Sqlite {
        path: path.display().to_string(),
        cause,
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

/// Switches the file to WAL, retrying while another process holds it. The switch takes an
/// exclusive lock that SQLite requests once, without the busy handler: several processes opening
/// a fresh database together (three runners and a `submit`) otherwise see "database is locked"
/// from this pragma alone, busy timeout or not.
fn enable_wal(conn: &Connection) -> rusqlite::Result<()> {
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(30);
    let mut pause = std::time::Duration::from_millis(1);
    loop {
        match conn.pragma_update(None, "journal_mode", "WAL") {
            Err(rusqlite::Error::SqliteFailure(e, _))
                if e.code == rusqlite::ErrorCode::DatabaseBusy
                    && std::time::Instant::now() < deadline =>
            {
                std::thread::sleep(pause);
                pause = (pause * 2).min(std::time::Duration::from_millis(50));
            }
            other => return other,
        }
    }
}

impl Db {
    /// Opens (creating if needed) and migrates the database.
    pub fn open(path: &Path) -> Result<Db> {
        let w = wrap(path);
        let conn = Connection::open(path).map_err(&w)?;
        conn.busy_timeout(std::time::Duration::from_secs(30))
            .map_err(&w)?;
        if local_file_system(path) {
            enable_wal(&conn).map_err(&w)?;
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
        // Belt and braces beside the read-only open: refuses VACUUM INTO and other writes
        // SQLite would otherwise carry out through a read-only handle.
        conn.pragma_update(None, "query_only", true).map_err(&w)?;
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

    /// For a read-only reader of tables added later: an error that says how to upgrade when the
    /// database predates them (a read-only handle cannot migrate).
    pub fn require_current_schema(&self) -> Result<()> {
        let found = self.schema_version()?;
        let known = MIGRATIONS.len() as i64;
        if found < known {
            return Err(DbError::Query(format!(
                "database {} has schema version {found}, older than this kphi ({known}); any writing command (e.g. `kphi --db {} status`) upgrades it",
                self.path.display(),
                self.path.display()
            )));
        }
        Ok(())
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
            // A table rebuild drops and renames a table others reference: foreign keys stay
            // off while it runs (the pragma is a no-op inside a transaction, so it is set
            // outside), and PRAGMA foreign_key_check must come back empty before it commits.
            let rebuild = sql.contains("-- kphi-migration: rebuild");
            if rebuild {
                self.conn
                    .pragma_update(None, "foreign_keys", "OFF")
                    .map_err(wrap(&path))?;
            }
            let applied = self.apply_migration(index, sql, rebuild);
            if rebuild {
                self.conn
                    .pragma_update(None, "foreign_keys", "ON")
                    .map_err(wrap(&path))?;
            }
            applied?;
        }
        Ok(())
    }

    fn apply_migration(&mut self, index: usize, sql: &str, rebuild: bool) -> Result<()> {
        {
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
                return Ok(());
            }
            tx.execute_batch(sql).map_err(wrap(&path))?;
            if rebuild {
                let dangling: i64 = tx
                    .query_row("SELECT count(*) FROM pragma_foreign_key_check", [], |r| {
                        r.get(0)
                    })
                    .map_err(wrap(&path))?;
                if dangling != 0 {
                    return Err(DbError::Migration {
                        path: path.display().to_string(),
                        migration: MIGRATIONS[index].0,
                        message: format!("{dangling} rows violate foreign keys after the rebuild"),
                    });
                }
            }
            tx.pragma_update(None, "user_version", index as i64 + 1)
                .map_err(wrap(&path))?;
            tx.commit().map_err(wrap(&path))?;
        }
        Ok(())
    }

    /// The directory holding the database file, absolute: stored bed and checkpoint paths are
    /// relative to it, so a campaign resumes from any working directory.
    pub fn directory(&self) -> PathBuf {
        let parent = match self.path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        std::fs::canonicalize(&parent).unwrap_or(parent)
    }

    /// How a file path is stored: relative to [`Db::directory`] when it lies inside it, else
    /// absolute.
    pub(crate) fn relative_file(&self, path: &str) -> String {
        let path = Path::new(path);
        let absolute = if path.is_absolute() {
            path.to_path_buf()
        } else {
            std::env::current_dir()
                .map(|d| d.join(path))
                .unwrap_or_else(|_| path.to_path_buf())
        };
        let absolute = match (absolute.parent(), absolute.file_name()) {
            (Some(dir), Some(name)) => std::fs::canonicalize(dir)
                .map(|d| d.join(name))
                .unwrap_or(absolute.clone()),
            _ => absolute,
        };
        match absolute.strip_prefix(self.directory()) {
            Ok(inside) => inside.display().to_string(),
            Err(_) => absolute.display().to_string(),
        }
    }

    /// A stored file path made usable from here: relative paths are relative to the database's
    /// directory; rows written before that rule held paths relative to the runner's working
    /// directory, which are used when only they exist.
    pub(crate) fn resolve_file(&self, stored: &str) -> String {
        let path = Path::new(stored);
        if path.is_absolute() {
            return stored.to_string();
        }
        let beside = self.directory().join(path);
        if beside.exists() || !path.exists() {
            beside.display().to_string()
        } else {
            stored.to_string()
        }
    }

    /// The database's clock, unix seconds.
    pub fn now(&self) -> Result<f64> {
        self.conn
            .query_row("SELECT (julianday('now') - 2440587.5) * 86400.0", [], |r| {
                r.get(0)
            })
            .map_err(self.err())
    }

    /// Runs `body` in one `BEGIN IMMEDIATE` transaction and commits it. A body that returns
    /// early without writing (a lost fence) commits nothing, so it needs no rollback.
    fn write<T>(
        &mut self,
        body: impl FnOnce(&rusqlite::Transaction) -> rusqlite::Result<T>,
    ) -> Result<T> {
        let path = self.path.clone();
        let tx = self
            .conn
            .transaction_with_behavior(TransactionBehavior::Immediate)
            .map_err(wrap(&path))?;
        let value = body(&tx).map_err(wrap(&path))?;
        tx.commit().map_err(wrap(&path))?;
        Ok(value)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Processes (here threads, each with its own connection) opening one fresh database
    /// together all get it: none sees "database is locked" from the switch to WAL.
    #[test]
    fn many_openers_of_a_fresh_database_all_succeed() {
        for round in 0..10 {
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join(format!("fresh-{round}.sqlite"));
            let openers: Vec<_> = (0..6)
                .map(|_| {
                    let path = path.clone();
                    std::thread::spawn(move || Db::open(&path).map(|_| ()))
                })
                .collect();
            for opener in openers {
                opener.join().unwrap().unwrap();
            }
            let db = Db::open(&path).unwrap();
            assert_eq!(db.schema_version().unwrap(), MIGRATIONS.len() as i64);
        }
    }

    /// Migration 0009 rebuilds `jobs` (a CHECK cannot be altered in SQLite): a database at
    /// version 8 with jobs, beds, links and attempts comes through with every row, every
    /// reference intact and the new kind allowed.
    #[test]
    fn the_jobs_rebuild_keeps_every_row_and_reference() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("v8.sqlite");
        {
            let conn = Connection::open(&path).unwrap();
            conn.pragma_update(None, "foreign_keys", "ON").unwrap();
            for (index, (_, sql)) in MIGRATIONS.iter().take(8).enumerate() {
                conn.execute_batch(sql).unwrap();
                conn.pragma_update(None, "user_version", index as i64 + 1)
                    .unwrap();
            }
            conn.execute_batch(
                "INSERT INTO campaigns VALUES ('c', '', 'c.toml', '', 0);
                 INSERT INTO jobs (job_key, kind, params_json, model_version, created_at, updated_at, priority)
                     VALUES ('bed1', 'bed', '{}', 'm', 0, 0, 5);
                 INSERT INTO jobs (job_key, kind, params_json, model_version, bed_key, derived_from, created_at, updated_at, priority)
                     VALUES ('job1', 'penetration', '{}', 'm', 'bed1', NULL, 0, 0, 3);
                 INSERT INTO jobs (job_key, kind, params_json, model_version, derived_from, created_at, updated_at)
                     VALUES ('job2', 'penetration', '{}', 'm', 'job1', 0, 0);
                 INSERT INTO campaign_jobs (campaign, job_key, study, parameter, value, replica)
                     VALUES ('c', 'job1', 's', '', NULL, 0), ('c', 'bed1', '(beds)', '', NULL, 0);
                 INSERT INTO attempts (job_key, attempt, worker, started_at, outcome, kernel_version) VALUES ('job1', 1, 'w', 0, 'done', 'm');",
            )
            .unwrap();
        }
        let db = Db::open(&path).unwrap();
        assert_eq!(db.schema_version().unwrap(), MIGRATIONS.len() as i64);
        let count = |sql: &str| -> i64 { db.conn.query_row(sql, [], |r| r.get(0)).unwrap() };
        assert_eq!(count("SELECT count(*) FROM jobs"), 3);
        assert_eq!(
            count("SELECT CAST(priority AS INTEGER) FROM jobs WHERE job_key = 'bed1'"),
            5
        );
        assert_eq!(
            count("SELECT count(*) FROM jobs WHERE job_key = 'job2' AND derived_from = 'job1'"),
            1
        );
        assert_eq!(count("SELECT count(*) FROM pragma_foreign_key_check"), 0);
        assert_eq!(count("SELECT count(*) FROM attempts"), 1);
        assert_eq!(count("SELECT count(*) FROM fig7_points"), 0);
        // Foreign keys are back on after the rebuild, and the CHECK knows the new kind only.
        assert_eq!(count("PRAGMA foreign_keys"), 1);
        db.conn
            .execute_batch(
                "INSERT INTO jobs (job_key, kind, params_json, model_version, created_at, updated_at)
                 VALUES ('t1', 'triaxial', '{}', 'm', 0, 0)",
            )
            .unwrap();
        assert!(db
            .conn
            .execute_batch(
                "INSERT INTO jobs (job_key, kind, params_json, model_version, created_at, updated_at)
                 VALUES ('t2', 'other', '{}', 'm', 0, 0)",
            )
            .is_err());
        assert!(db
            .conn
            .execute_batch("INSERT INTO campaign_jobs (campaign, job_key, study, parameter, value, replica) VALUES ('c', 'nope', 's', '', NULL, 0)")
            .is_err());
        let indexes = count("SELECT count(*) FROM sqlite_master WHERE type = 'index' AND tbl_name = 'jobs' AND name LIKE 'jobs_%'");
        assert_eq!(indexes, 3);
    }
}
