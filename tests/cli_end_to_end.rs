//! The shipped binary end to end: submit and run `sweeps/smoke.toml` with the real kernel, read
//! the fit back with `kphi query`; bad input exits 2 and writes nothing; two processes on one
//! database, one frozen past the grace period, leave exactly one result.

mod common;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn kphi() -> Command {
    Command::new(env!("CARGO_BIN_EXE_kphi"))
}

/// Like [`query`], but None while the database is not ready (the file may exist before its
/// migrations have run).
fn try_query(db: &std::path::Path, sql: &str) -> Option<String> {
    common::try_query_csv(db, sql)
}

fn query(db: &std::path::Path, sql: &str) -> String {
    common::query_csv(db, sql)
}

#[test]
fn smoke_campaign_runs_end_to_end_and_its_fit_is_queryable() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("kphi.sqlite");
    let db_arg = db.to_str().unwrap();
    let out = kphi()
        .args(["--db", db_arg, "run", "sweeps/smoke.toml"])
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "stdout {} stderr {}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let fit = query(&db, "SELECT method, k_phi, k_phi_stderr, r2 FROM fits");
    let line = fit.lines().nth(1).expect("one fit row");
    let fields: Vec<&str> = line.split(',').collect();
    assert_eq!(fields[0], "auto");
    let k: f64 = fields[1].parse().unwrap();
    let err: f64 = fields[2].parse().unwrap();
    // The smoke bed (R/d = 2) is for plumbing: its K_φ is noise-dominated, only finite.
    assert!(
        k.is_finite() && err.is_finite() && err > 0.0,
        "K_φ {k} ± {err}"
    );
    let samples = query(&db, "SELECT COUNT(*) FROM fdr_samples");
    assert!(samples.lines().nth(1).unwrap().parse::<i64>().unwrap() >= 30);
    // status, explain and export work on the finished campaign
    let status = kphi().args(["--db", db_arg, "status"]).output().unwrap();
    assert!(String::from_utf8_lossy(&status.stdout).contains("smoke"));
    let key = query(&db, "SELECT job_key FROM jobs WHERE kind = 'penetration'")
        .lines()
        .nth(1)
        .unwrap()
        .to_string();
    let explain = kphi()
        .args(["--db", db_arg, "explain", &key[..8]])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&explain.stdout).contains("grain.diameter"));
    let export = kphi()
        .args([
            "--db",
            db_arg,
            "export",
            "--out",
            dir.path().join("out").to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(export.status.success());
    assert!(
        std::fs::read_to_string(dir.path().join("out/fdr_samples.csv"))
            .unwrap()
            .lines()
            .count()
            > 30
    );
    // VTK snapshots, read back with a minimal legacy-VTK reader written here (not vtkio's).
    let snap = dir.path().join("snap");
    let out = kphi()
        .args([
            "--db",
            db_arg,
            "snapshot",
            &key[..10],
            "--depths",
            "1 mm,3 mm",
            "--out",
            snap.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let files: Vec<String> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|s| s.to_string())
        .collect();
    assert_eq!(files.len(), 2);
    let grains: usize = query(&db, "SELECT grains FROM results")
        .lines()
        .nth(1)
        .unwrap()
        .parse()
        .unwrap();
    let text = std::fs::read_to_string(&files[0]).unwrap();
    let tokens: Vec<&str> = text.split_whitespace().collect();
    let find = |word: &str, name: &str| {
        tokens
            .windows(2)
            .position(|w| w[0] == word && w[1] == name)
            .unwrap_or_else(|| panic!("{word} {name} missing"))
    };
    let at = tokens.iter().position(|t| *t == "POINTS").unwrap();
    assert_eq!(tokens[at + 1].parse::<usize>().unwrap(), grains);
    let coords: Vec<f64> = tokens[at + 3..at + 3 + 3 * grains]
        .iter()
        .map(|t| t.parse().unwrap())
        .collect();
    assert!(coords.iter().all(|x| x.is_finite() && x.abs() < 0.1));
    let radius_at = find("SCALARS", "radius") + 6;
    let radii: Vec<f64> = tokens[radius_at..radius_at + grains]
        .iter()
        .map(|t| t.parse().unwrap())
        .collect();
    assert!(
        radii.iter().all(|r| (r - 0.002).abs() < 1e-12),
        "smoke grains have r = 2 mm"
    );
    let force_at = find("VECTORS", "force") + 3;
    assert!(tokens[force_at..force_at + 3 * grains]
        .iter()
        .all(|t| t.parse::<f64>().unwrap().is_finite()));
    let intruder =
        std::fs::read_to_string(files[0].replace("-grains.vtk", "-intruder.vtk")).unwrap();
    assert!(intruder.contains("POLYGONS 192 768"));
    // submitting again adds nothing
    let again = kphi()
        .args(["--db", db_arg, "submit", "sweeps/smoke.toml"])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&again.stdout).contains("0 new jobs"));
}

#[test]
fn a_bad_sweep_exits_2_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("kphi.sqlite");
    let out = kphi()
        .args([
            "--db",
            db.to_str().unwrap(),
            "run",
            "tests/data/sweeps/bad/negative_friction.toml",
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("negative_friction.toml:5:"), "{stderr}");
    assert!(!db.exists(), "no database may be created on bad input");
}

/// Bad flags are refused before anything is opened: `run --workers 0` with a sweep file neither
/// creates the database nor submits the campaign (it used to do both, then refuse the flag).
#[test]
fn bad_run_flags_exit_2_and_write_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("kphi.sqlite");
    for flags in [
        &["--workers", "0"][..],
        &["--grace", "0"][..],
        &["--grace", "inf"][..],
        &["--grace", "NaN"][..],
        &["--workers", "100000"][..],
        &["--max-memory", "lots"][..],
    ] {
        let mut args = vec!["--db", db.to_str().unwrap(), "run", "sweeps/smoke.toml"];
        args.extend_from_slice(flags);
        let out = kphi().args(&args).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "{flags:?}");
        assert!(
            String::from_utf8_lossy(&out.stderr).contains(flags[0]),
            "{flags:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(!db.exists(), "{flags:?}: no database may be created");
        assert!(
            std::fs::read_dir(dir.path()).unwrap().next().is_none(),
            "{flags:?}: nothing may be written"
        );
    }
}

/// SIGSTOPs `pid` at a moment it holds no SQLite write lock: a process frozen inside a write
/// transaction would block every other writer for the busy timeout, which no lease scheme can
/// prevent (transactions are kept to milliseconds so this window is rare, but a test must not
/// depend on luck).
#[cfg(unix)]
fn freeze_outside_a_transaction(pid: i32, db: &std::path::Path) {
    for _ in 0..100 {
        unsafe { libc::kill(pid, libc::SIGSTOP) };
        let conn = rusqlite::Connection::open(db).unwrap();
        conn.busy_timeout(Duration::from_millis(0)).unwrap();
        if conn.execute_batch("BEGIN IMMEDIATE; ROLLBACK;").is_ok() {
            return;
        }
        unsafe { libc::kill(pid, libc::SIGCONT) };
        std::thread::sleep(Duration::from_millis(20));
    }
    panic!("could not freeze the process outside a transaction");
}

#[cfg(unix)]
#[test]
fn two_processes_with_one_frozen_past_the_grace_period_leave_one_result() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("kphi.sqlite");
    let db_arg = db.to_str().unwrap().to_string();
    let submit = kphi()
        .args(["--db", &db_arg, "submit", "sweeps/smoke.toml"])
        .output()
        .unwrap();
    assert!(submit.status.success());
    let mut first = kphi()
        .args(["--db", &db_arg, "resume", "--grace", "2", "--workers", "1"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while !try_query(&db, "SELECT state FROM jobs WHERE kind = 'bed'")
        .is_some_and(|s| s.contains("running"))
    {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "first process never claimed the job"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let pid = first.id() as i32;
    freeze_outside_a_transaction(pid, &db);
    std::thread::sleep(Duration::from_secs(3));
    let second = kphi()
        .args(["--db", &db_arg, "resume", "--grace", "2", "--workers", "1"])
        .output()
        .unwrap();
    assert_eq!(
        second.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&second.stderr)
    );
    unsafe { libc::kill(pid, libc::SIGCONT) };
    let status = first.wait().unwrap();
    assert!(status.code().is_some());
    // The first process was frozen while preparing the bed: the second reaped it, prepared the
    // bed again and ran the job; the first discarded its late bed.
    assert_eq!(
        query(&db, "SELECT COUNT(*) FROM results").lines().nth(1),
        Some("1")
    );
    assert_eq!(
        query(&db, "SELECT COUNT(*) FROM beds").lines().nth(1),
        Some("1")
    );
    let outcomes = query(&db, "SELECT outcome FROM attempts JOIN jobs USING (job_key) WHERE kind = 'bed' ORDER BY attempt");
    assert_eq!(
        outcomes.lines().skip(1).collect::<Vec<_>>(),
        ["lost", "done"]
    );
    assert_eq!(
        query(&db, "SELECT state FROM jobs WHERE kind = 'penetration'")
            .lines()
            .nth(1),
        Some("done")
    );
}

#[cfg(unix)]
#[test]
fn ctrl_c_checkpoints_requeues_and_resume_continues_from_the_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("kphi.sqlite");
    let db_arg = db.to_str().unwrap().to_string();
    let mut child = kphi()
        .args(["--db", &db_arg, "run", "tests/data/sweeps/smoke-slow.toml"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let start = Instant::now();
    // Wait until the penetration job itself runs (its bed comes first, over a minute on a
    // loaded machine).
    while !try_query(&db, "SELECT state FROM jobs WHERE kind = 'penetration'")
        .is_some_and(|s| s.contains("running"))
    {
        assert!(
            start.elapsed() < Duration::from_secs(300),
            "the job never started"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    std::thread::sleep(Duration::from_millis(1500));
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let stopping = Instant::now();
    let status = child.wait().unwrap();
    assert!(
        stopping.elapsed() < Duration::from_secs(5),
        "exit took {:?}",
        stopping.elapsed()
    );
    assert_eq!(status.code(), Some(130));
    assert_eq!(
        query(&db, "SELECT state FROM jobs WHERE kind = 'penetration'")
            .lines()
            .nth(1),
        Some("queued")
    );
    assert_eq!(
        query(
            &db,
            "SELECT outcome FROM attempts JOIN jobs USING (job_key) WHERE kind = 'penetration'"
        )
        .lines()
        .nth(1),
        Some("interrupted")
    );
    let step: i64 = query(&db, "SELECT step FROM checkpoints")
        .lines()
        .nth(1)
        .unwrap()
        .parse()
        .unwrap();
    assert!(step > 0);
    let resumed = kphi().args(["--db", &db_arg, "resume"]).output().unwrap();
    assert_eq!(
        resumed.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&resumed.stderr)
    );
    let attempt2 = query(&db, "SELECT outcome, resumed_from_step FROM attempts JOIN jobs USING (job_key) WHERE kind = 'penetration' AND attempt = 2");
    let fields: Vec<&str> = attempt2.lines().nth(1).unwrap().split(',').collect();
    assert_eq!(fields[0], "done");
    assert_eq!(
        fields[1].parse::<i64>().unwrap(),
        step,
        "resumed from the checkpoint"
    );
    // The interrupted attempt does not count as a failure.
    assert_eq!(
        query(
            &db,
            "SELECT counted_failures FROM jobs WHERE kind = 'penetration'"
        )
        .lines()
        .nth(1),
        Some("0")
    );
}

#[cfg(unix)]
#[test]
fn a_second_ctrl_c_stops_at_once_and_resume_reaps_the_attempt_uncounted() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("kphi.sqlite");
    let db_arg = db.to_str().unwrap().to_string();
    let child = kphi()
        .args(["--db", &db_arg, "run", "tests/data/sweeps/crash.toml"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while !try_query(&db, "SELECT state FROM jobs WHERE kind = 'bed'")
        .is_some_and(|s| s.contains("running"))
    {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "the bed never started"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(300));
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    std::thread::sleep(Duration::from_millis(20));
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let stopping = Instant::now();
    let out = child.wait_with_output().unwrap();
    assert!(
        stopping.elapsed() < Duration::from_secs(2),
        "took {:?}",
        stopping.elapsed()
    );
    assert_eq!(out.status.code(), Some(130));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("second interrupt"), "{stderr}");
    // The next run reaps the dead process's lease at once, uncounted, and finishes.
    let resumed = kphi().args(["--db", &db_arg, "resume"]).output().unwrap();
    assert_eq!(
        resumed.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&resumed.stderr)
    );
    assert_eq!(
        query(&db, "SELECT count(*) FROM jobs WHERE state = 'done'")
            .lines()
            .nth(1),
        Some("2")
    );
    assert_eq!(
        query(&db, "SELECT sum(counted_failures) FROM jobs")
            .lines()
            .nth(1),
        Some("0")
    );
}
