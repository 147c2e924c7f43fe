//! `kphi query` cannot write: every write path is refused with exit 2 and no file appears, a
//! second statement is an error naming it (it used to be dropped silently), and a runaway query
//! ends at its timeout.

use std::process::Command;

fn query(db: &std::path::Path, dir: &std::path::Path, args: &[&str]) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_kphi"))
        .current_dir(dir)
        .arg("--db")
        .arg(db)
        .arg("query")
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr),
    )
}

#[test]
fn query_refuses_every_write_and_stops_runaways() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("q.sqlite");
    let submit = Command::new(env!("CARGO_BIN_EXE_kphi"))
        .arg("--db")
        .arg(&db)
        .args(["submit", "sweeps/smoke.toml"])
        .output()
        .unwrap();
    assert_eq!(submit.status.code(), Some(0));
    let jobs =
        |dir: &std::path::Path| query(&db, dir, &["--format", "csv", "SELECT count(*) FROM jobs"]);
    let (code, before) = jobs(dir.path());
    assert_eq!(code, 0);
    let refused = [
        ("VACUUM INTO 'copy.db'", "copy.db"),
        ("ATTACH DATABASE 'other.db' AS other", "other.db"),
        ("DELETE FROM jobs", ""),
        ("WITH t AS (SELECT 1) DELETE FROM jobs", ""),
        ("UPDATE jobs SET state = 'done'", ""),
        ("CREATE TABLE x (a)", ""),
        ("PRAGMA journal_mode = delete", ""),
        ("PRAGMA writable_schema = 1", ""),
        ("PRAGMA user_version = 7", ""),
        ("SELECT 1; DELETE FROM jobs", ""),
        ("", ""),
    ];
    for (sql, file) in refused {
        let (code, text) = query(&db, dir.path(), &[sql]);
        assert_eq!(code, 2, "{sql:?} was not refused: {text}");
        assert!(text.starts_with("error: "), "{sql:?}: {text}");
        if !file.is_empty() {
            assert!(!dir.path().join(file).exists(), "{sql:?} wrote {file}");
        }
    }
    let (_, second) = query(&db, dir.path(), &["SELECT 1; DELETE FROM jobs"]);
    assert!(second.contains("DELETE FROM jobs"), "{second}");
    let (_, pragma) = query(&db, dir.path(), &["PRAGMA journal_mode = delete"]);
    assert!(pragma.contains("read-only"), "{pragma}");
    assert_eq!(
        jobs(dir.path()).1,
        before,
        "a refused statement changed the database"
    );
    // Reading pragmas and plain SELECTs still work.
    assert_eq!(query(&db, dir.path(), &["PRAGMA user_version"]).0, 0);
    assert_eq!(query(&db, dir.path(), &["PRAGMA table_info(jobs)"]).0, 0);
    // A runaway recursive CTE ends at the timeout.
    let started = std::time::Instant::now();
    let (code, text) = query(
        &db,
        dir.path(),
        &[
            "--timeout",
            "1",
            "WITH RECURSIVE n(i) AS (SELECT 1 UNION ALL SELECT i + 1 FROM n) SELECT max(i) FROM n",
        ],
    );
    assert_eq!(code, 2, "{text}");
    assert!(text.contains("--timeout"), "{text}");
    assert!(started.elapsed().as_secs_f64() < 20.0);
    assert_eq!(
        query(&db, dir.path(), &["--timeout", "inf", "SELECT 1"]).0,
        2
    );
}

/// An error is said once: a directory given as the database used to print
/// "unable to open database file: adir: unable to open database file: adir".
#[test]
fn a_database_error_is_said_once() {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_kphi"))
        .arg("--db")
        .arg(dir.path())
        .args(["submit", "sweeps/smoke.toml"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        stderr.matches("unable to open database file").count(),
        1,
        "{stderr}"
    );
}

/// A million-row answer streams: CSV in bounded memory (it used to be held whole, 360–600 MB),
/// the table format shows its first --limit rows and says how many more there were.
#[cfg(unix)]
#[test]
fn a_million_rows_stream_in_bounded_memory() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("m.sqlite");
    assert!(Command::new(env!("CARGO_BIN_EXE_kphi"))
        .arg("--db")
        .arg(&db)
        .args(["submit", "sweeps/smoke.toml"])
        .output()
        .unwrap()
        .status
        .success());
    let million = "WITH RECURSIVE n(i) AS (SELECT 1 UNION ALL SELECT i + 1 FROM n WHERE i < 1000000) SELECT i, 'a row of some length to hold' AS text FROM n";
    let out = Command::new(env!("CARGO_BIN_EXE_kphi"))
        .arg("--db")
        .arg(&db)
        .args(["query", "--format", "csv", million])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0));
    assert_eq!(
        out.stdout.iter().filter(|b| **b == b'\n').count(),
        1_000_001
    );
    // The largest resident set of any child this test process has waited for.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    assert_eq!(
        unsafe { libc::getrusage(libc::RUSAGE_CHILDREN, &mut usage) },
        0
    );
    let peak_mb = usage.ru_maxrss as f64 / 1024.0;
    assert!(
        peak_mb < 150.0,
        "peak RSS of a streaming query: {peak_mb:.0} MB"
    );
    let table = Command::new(env!("CARGO_BIN_EXE_kphi"))
        .arg("--db")
        .arg(&db)
        .args(["query", "--limit", "5", million])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&table.stdout);
    assert!(
        text.contains("(5 rows)") && text.contains("999995 more rows not shown"),
        "{text}"
    );
}
