//! A lease whose process died is not evidence against its job: it is reaped at once (no waiting
//! out the grace period), its attempt is `lost` and uncounted, and only a job whose process dies
//! three times without a newer checkpoint fails — with that reason. A runner killed by SIGKILL
//! is resumed at once by the next `kphi resume`, and `kphi run` exits 1 whenever the campaign
//! holds failed jobs (a reaping that failed a job used to print "0 failed" and exit 0).

use kphi::db::{Db, JobEstimate, Liveness};
use kphi::sched::{owner_liveness, process_identity};
use kphi::sweep::{parse, ExpandOptions};

fn one_job_db(dir: &std::path::Path) -> (std::path::PathBuf, Db) {
    let path = dir.join("d.sqlite");
    let mut db = Db::open(&path).unwrap();
    let sweep = parse(
        "d.toml",
        "name = \"d\"\n[base]\npreset = \"quick\"\ntest = \"triaxial\"\n",
        ExpandOptions::default(),
    )
    .unwrap();
    let estimate = |_: &kphi::sweep::ExpandedJob| JobEstimate {
        cost: 1.0,
        bed_cost: 0.0,
        memory: 1,
    };
    db.submit(&sweep, &estimate, 0.0).unwrap();
    (path, db)
}

fn state_and_error(db: &Db) -> (String, String) {
    let r = db
        .query("SELECT state, COALESCE(last_error, ''), counted_failures FROM jobs")
        .unwrap();
    let text = |c: &kphi::db::Cell| c.to_text();
    assert_eq!(text(&r.rows[0][2]), "0", "a process death was counted");
    (text(&r.rows[0][0]), text(&r.rows[0][1]))
}

#[test]
fn deaths_without_progress_fail_a_job_and_progress_resets_them() {
    let dir = tempfile::tempdir().unwrap();
    let (_path, mut db) = one_job_db(dir.path());
    let dead = |_: &str| Liveness::Dead;
    // Progress between deaths: a newer checkpoint each time, so the job never fails.
    for round in 1..=5 {
        let claim = db
            .claim("gone", round as f64, None, i64::MAX)
            .unwrap()
            .unwrap();
        db.record_checkpoint(
            &claim.job_key,
            claim.attempt,
            "c.ckpt",
            "shear",
            100 * round,
            round as f64,
        )
        .unwrap();
        // Fresh heartbeat, huge grace: only the death can reap it.
        assert_eq!(db.reap(round as f64, 1e9, 3, &dead).unwrap().len(), 1);
        assert_eq!(state_and_error(&db).0, "queued");
    }
    // Three deaths without a newer checkpoint: failed, with the reason.
    for round in 6..=8 {
        let claim = db
            .claim("gone", round as f64, None, i64::MAX)
            .unwrap()
            .unwrap();
        let _ = claim;
        db.reap(round as f64, 1e9, 3, &dead).unwrap();
    }
    let (state, error) = state_and_error(&db);
    assert_eq!(state, "failed");
    assert!(
        error.contains("process died 3 times running this job without progress"),
        "{error}"
    );
    let lost = db
        .query("SELECT count(*) FROM attempts WHERE outcome = 'lost'")
        .unwrap();
    assert_eq!(lost.rows[0][0].to_text(), "8");
    // A lease of an unknown owner whose heartbeat is old shows as stale in `status`.
    let (stale_path, mut stale) = one_job_db(&dir.path().join("s").tap_mkdir());
    stale
        .claim("otherhost:1/w0", 1.0, None, i64::MAX)
        .unwrap()
        .unwrap();
    drop(stale);
    let status = std::process::Command::new(env!("CARGO_BIN_EXE_kphi"))
        .arg("--db")
        .arg(&stale_path)
        .arg("status")
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&status.stdout);
    assert!(text.contains("stale (no heartbeat"), "{text}");
    // A live (or unknown) owner with a fresh heartbeat is left alone.
    let (_p, mut other) = one_job_db(&dir.path().join("x").tap_mkdir());
    other.claim("alive", 1.0, None, i64::MAX).unwrap().unwrap();
    assert!(other
        .reap(2.0, 60.0, 3, &|_| Liveness::Unknown)
        .unwrap()
        .is_empty());
}

trait TapMkdir {
    fn tap_mkdir(self) -> Self;
}
impl TapMkdir for std::path::PathBuf {
    fn tap_mkdir(self) -> Self {
        std::fs::create_dir_all(&self).unwrap();
        self
    }
}

#[test]
fn this_process_is_alive_and_a_finished_one_is_dead() {
    let me = process_identity();
    assert_eq!(owner_liveness(&format!("{me}/w0")), Liveness::Unknown);
    let mut child = std::process::Command::new("true").spawn().unwrap();
    let pid = child.id();
    child.wait().unwrap();
    let parts: Vec<&str> = me.split(':').collect();
    let dead = format!("{}:{pid}:{}:{}", parts[0], parts[2], parts[3]);
    assert_eq!(owner_liveness(&dead), Liveness::Dead);
    // Another boot of this host: dead. Another host or an old-style owner: unknown.
    let rebooted = format!("{}:{}:{}:other-boot", parts[0], parts[1], parts[2]);
    assert_eq!(owner_liveness(&rebooted), Liveness::Dead);
    assert_eq!(
        owner_liveness(&format!("elsewhere:{pid}:5:{}", parts[3])),
        Liveness::Unknown
    );
    assert_eq!(owner_liveness("oldhost:1234/w0"), Liveness::Unknown);
}

#[cfg(unix)]
#[test]
fn a_killed_runner_is_resumed_at_once_and_failed_jobs_fail_the_run() {
    use std::process::Command;
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("k.sqlite");
    let sweep = dir.path().join("e.toml");
    std::fs::write(
        &sweep,
        "name = \"k\"\n[base]\npreset = \"reduced\"\ntest = \"triaxial\"\ntriaxial.grains = 1500\ntriaxial.final_strain = 0.05\n",
    )
    .unwrap();
    let kphi = || {
        let mut c = Command::new(env!("CARGO_BIN_EXE_kphi"));
        c.arg("--db").arg(&db);
        c
    };
    let mut runner = kphi()
        .args(["run", sweep.to_str().unwrap()])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Wait until the job runs, then SIGKILL the runner.
    let started = std::time::Instant::now();
    loop {
        std::thread::sleep(std::time::Duration::from_millis(100));
        let running = Db::open_read_only(&db)
            .ok()
            .and_then(|d| {
                d.query("SELECT count(*) FROM jobs WHERE state = 'running'")
                    .ok()
            })
            .map(|r| r.rows[0][0].to_text() == "1")
            .unwrap_or(false);
        if running {
            break;
        }
        assert!(started.elapsed().as_secs() < 60, "the job never started");
    }
    runner.kill().unwrap();
    runner.wait().unwrap();
    // `status` says the job's process is gone before anything reaps it.
    let status = kphi().arg("status").output().unwrap();
    let text = String::from_utf8_lossy(&status.stdout);
    assert!(text.contains("its process is gone"), "{text}");
    // The next resume does not wait out its (huge) grace period.
    let resumed = std::time::Instant::now();
    let out = kphi().args(["resume", "--grace", "3600"]).output().unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(resumed.elapsed().as_secs() < 600);
    let check = Db::open_read_only(&db).unwrap();
    let r = check
        .query("SELECT state, counted_failures FROM jobs")
        .unwrap();
    assert_eq!(r.rows[0][0].to_text(), "done");
    assert_eq!(r.rows[0][1].to_text(), "0");
    let lost = check
        .query("SELECT count(*) FROM attempts WHERE outcome = 'lost'")
        .unwrap();
    assert_eq!(lost.rows[0][0].to_text(), "1");
    drop(check);
    // A campaign holding a failed job makes `run` exit 1, even with nothing left to run.
    let (_p, mut failing) = one_job_db(dir.path());
    for t in 1..=3 {
        failing
            .claim("gone", t as f64, None, i64::MAX)
            .unwrap()
            .unwrap();
        failing.reap(t as f64, 1e9, 3, &|_| Liveness::Dead).unwrap();
    }
    drop(failing);
    let out = Command::new(env!("CARGO_BIN_EXE_kphi"))
        .arg("--db")
        .arg(dir.path().join("d.sqlite"))
        .args(["run", "--campaign", "d"])
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("1 failed job(s)"));
}
