//! A campaign on a live Slurm: `tests/slurm/start.sh` starts a real single-node cluster
//! (slurmctld, slurmd, munge from Debian) on loopback, on free ports, in a private directory;
//! it is stopped again however the test ends. Without root or a package source the test prints
//! SKIPPED and passes, unless `KPHI_REQUIRE_SLURM=1`, when it fails.
//!
//! On `crash`-preset jobs (seconds each): a four-job campaign, two jobs a task, waited for and
//! collected, bitwise equal to a local run on another thread count; a bed group split over two
//! arrays, the second waiting for the first (`afterok`); a failure injected through
//! `KPHI_FAILPOINTS` (exported by sbatch), then `resubmit --failed` without it; a damaged
//! result file refused, then the intact one taken; a second collection that changes nothing; a
//! running array scancelled and resubmitted, its job resuming from its checkpoint.

mod slurm_support;
use slurm_support::*;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

struct Cluster {
    dir: PathBuf,
    conf: String,
}

impl Drop for Cluster {
    fn drop(&mut self) {
        let _ = std::process::Command::new("bash")
            .arg(crate_root().join("tests/slurm/stop.sh"))
            .env("LOCAL_SLURM_DIR", &self.dir)
            .status();
    }
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn skip_or_fail(why: &str) {
    if std::env::var("KPHI_REQUIRE_SLURM").as_deref() == Ok("1") {
        panic!("KPHI_REQUIRE_SLURM=1 but the live Slurm test cannot run: {why}");
    }
    println!("SKIPPED: live Slurm test: {why}");
    eprintln!("SKIPPED: live Slurm test: {why}");
}

fn start(state: &Path) -> Option<Cluster> {
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        skip_or_fail("not root (installing and running slurmd needs it)");
        return None;
    }
    let (ctld, slurmd) = (free_port(), free_port());
    let out = std::process::Command::new("bash")
        .arg(crate_root().join("tests/slurm/start.sh"))
        .env("LOCAL_SLURM_DIR", state)
        .env("LOCAL_SLURM_CTLD_PORT", ctld.to_string())
        .env("LOCAL_SLURM_SLURMD_PORT", slurmd.to_string())
        .output()
        .unwrap();
    let cluster = Cluster {
        dir: state.to_path_buf(),
        conf: state.join("etc/slurm.conf").display().to_string(),
    };
    match out.status.code() {
        Some(0) => Some(cluster),
        Some(77) => {
            skip_or_fail(&format!(
                "no package source: {}",
                String::from_utf8_lossy(&out.stderr).trim()
            ));
            None
        }
        _ => panic!("the test cluster did not start: {}", text(&out)),
    }
}

#[test]
fn campaigns_run_on_a_live_slurm_cluster() {
    let root = tempfile::tempdir().unwrap();
    let Some(cluster) = start(&root.path().join("slurm")) else {
        return;
    };
    let started = Instant::now();
    let conf = cluster.conf.clone();
    let env = [("SLURM_CONF", conf.as_str())];
    let run = |db: &Path, args: &[&str]| kphi(db, args, &env);
    let db = root.path().join("kphi.sqlite");
    std::fs::write(
        db.with_file_name("kphi-slurm.toml"),
        "checkpoint_interval = 1\n",
    )
    .unwrap();

    // Four jobs (two beds, two penetrations), two a task.
    let sweep = crate_root().join("tests/data/sweeps/crash-pair.toml");
    let out = run(&db, &["submit", sweep.to_str().unwrap()]);
    assert!(out.status.success(), "{}", text(&out));
    let out = run(
        &db,
        &[
            "slurm",
            "submit",
            "--campaign",
            "crash-pair",
            "--jobs-per-task",
            "2",
        ],
    );
    assert!(out.status.success(), "{}", text(&out));
    assert!(text(&out).contains("4 jobs in 2 tasks"), "{}", text(&out));
    let out = run(
        &db,
        &["slurm", "wait", "--interval", "0.5", "--timeout", "120"],
    );
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(
        count(&db, "SELECT count(*) FROM jobs WHERE state = 'done'"),
        4
    );
    let local = root.path().join("local.sqlite");
    let out = kphi(
        &local,
        &["run", sweep.to_str().unwrap(), "--workers", "1"],
        &[],
    );
    assert!(out.status.success(), "{}", text(&out));
    assert!(count(&db, "SELECT count(*) FROM fdr_samples") > 10);
    assert_eq!(
        physics(&db),
        physics(&local),
        "cluster (1 thread a task) and local (2 threads) differ"
    );

    // A bed group split over two arrays: the second starts only after the first (afterok) and
    // its jobs find the bed the first prepared.
    let speeds = crate_root().join("tests/data/sweeps/crash-speeds.toml");
    let out = run(&db, &["submit", speeds.to_str().unwrap()]);
    assert!(out.status.success(), "{}", text(&out));
    let out = run(
        &db,
        &[
            "slurm",
            "submit",
            "--campaign",
            "crash-speeds",
            "--jobs-per-task",
            "1",
        ],
    );
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        text(&out).contains(", after "),
        "a dependent array: {}",
        text(&out)
    );
    let out = run(
        &db,
        &["slurm", "wait", "--interval", "0.5", "--timeout", "120"],
    );
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(
        count(&db, "SELECT count(*) FROM jobs WHERE state = 'done'"),
        7
    );

    // A failure injected through the environment sbatch exports; resubmitted without it.
    let failing = root.path().join("crash-fail.toml");
    std::fs::write(
        &failing,
        "name = \"crash-fail\"\n[base]\npreset = \"crash\"\nseed = 5\n",
    )
    .unwrap();
    let out = run(&db, &["submit", failing.to_str().unwrap()]);
    assert!(out.status.success(), "{}", text(&out));
    let out = kphi(
        &db,
        &["slurm", "submit", "--campaign", "crash-fail"],
        &[("SLURM_CONF", &conf), ("KPHI_FAILPOINTS", "analysis=error")],
    );
    assert!(out.status.success(), "{}", text(&out));
    let out = run(
        &db,
        &[
            "slurm",
            "wait",
            "--campaign",
            "crash-fail",
            "--interval",
            "0.5",
            "--timeout",
            "120",
        ],
    );
    assert_eq!(out.status.code(), Some(1), "a failed job: {}", text(&out));
    assert_eq!(
        count(&db, "SELECT count(*) FROM jobs WHERE state = 'failed'"),
        1
    );
    let out = run(
        &db,
        &["slurm", "resubmit", "--failed", "--campaign", "crash-fail"],
    );
    assert!(out.status.success(), "{}", text(&out));
    let out = run(
        &db,
        &[
            "slurm",
            "wait",
            "--no-collect",
            "--interval",
            "0.5",
            "--timeout",
            "120",
        ],
    );
    assert!(out.status.success(), "{}", text(&out));
    // Its result file damaged in transit: refused, nothing stored; the intact one is taken.
    let work = db.with_file_name("kphi.sqlite-slurm");
    let key = query(
        &db,
        "SELECT job_key, attempts FROM jobs WHERE state = 'running'",
    );
    let fields: Vec<&str> = key
        .lines()
        .nth(1)
        .expect("the resubmitted job is out")
        .split(',')
        .collect();
    let result = work
        .join("results")
        .join(format!("{}.{}.sqlite", fields[0], fields[1]));
    let intact = std::fs::read(&result).unwrap();
    let mut damaged = intact.clone();
    let middle = damaged.len() / 2;
    damaged[middle] ^= 0x01;
    std::fs::write(&result, &damaged).unwrap();
    let out = run(&db, &["slurm", "collect"]);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out));
    assert!(text(&out).contains("checksum mismatch"), "{}", text(&out));
    assert_eq!(
        count(&db, "SELECT count(*) FROM jobs WHERE state = 'running'"),
        1
    );
    std::fs::write(&result, &intact).unwrap();
    let out = run(&db, &["slurm", "collect"]);
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(
        count(&db, "SELECT count(*) FROM jobs WHERE state = 'done'"),
        9
    );
    let before = collected_state(&db);
    let out = run(&db, &["slurm", "collect"]);
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(
        collected_state(&db),
        before,
        "a second collection changed the database"
    );

    // A running array scancelled: its job checkpoints and goes back to the queue; resubmitted,
    // it resumes from that checkpoint and ends as an uninterrupted run does.
    let slow = root.path().join("crash-slow.toml");
    std::fs::write(
        &slow,
        "name = \"crash-slow\"\n[base]\npreset = \"crash\"\nseed = 9\nintruder.speed = \"0.2 cm/s\"\n",
    )
    .unwrap();
    let out = run(&db, &["submit", slow.to_str().unwrap()]);
    assert!(out.status.success(), "{}", text(&out));
    let penetration = query(&db, "SELECT j.job_key FROM jobs j JOIN campaign_jobs c USING (job_key) WHERE c.campaign = 'crash-slow' AND j.kind = 'penetration'");
    let penetration = penetration.lines().nth(1).unwrap().trim().to_string();
    let out = run(&db, &["slurm", "submit", "--campaign", "crash-slow"]);
    assert!(out.status.success(), "{}", text(&out));
    let ckpt = work.join("ckpt").join(&penetration);
    let deadline = Instant::now() + Duration::from_secs(120);
    while !std::fs::read_dir(&ckpt).is_ok_and(|mut d| {
        d.any(|e| e.is_ok_and(|e| e.path().extension().is_some_and(|x| x == "ckpt")))
    }) {
        assert!(
            Instant::now() < deadline,
            "no checkpoint of the slow job appeared"
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    let out = run(&db, &["slurm", "cancel", "--campaign", "crash-slow"]);
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(
        count(
            &db,
            &format!(
                "SELECT count(*) FROM jobs WHERE job_key = '{penetration}' AND state = 'queued'"
            )
        ),
        1,
        "{}",
        text(&out)
    );
    let out = run(
        &db,
        &[
            "slurm",
            "resubmit",
            "--interrupted",
            "--lost",
            "--campaign",
            "crash-slow",
        ],
    );
    assert!(out.status.success(), "{}", text(&out));
    let out = run(
        &db,
        &["slurm", "wait", "--interval", "0.5", "--timeout", "120"],
    );
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        count(&db, &format!("SELECT COALESCE(MAX(resumed_from_step), 0) FROM attempts WHERE job_key = '{penetration}' AND outcome = 'done'")) > 0,
        "the resubmitted job did not resume from its checkpoint"
    );
    let local_slow = root.path().join("local-slow.sqlite");
    let out = kphi(&local_slow, &["run", slow.to_str().unwrap()], &[]);
    assert!(out.status.success(), "{}", text(&out));
    let fdr = |d: &Path| {
        query(d, &format!("SELECT sample, printf('%.17g|%.17g', depth_m, force_n) FROM fdr_samples WHERE job_key = '{penetration}' ORDER BY sample"))
    };
    assert_eq!(
        fdr(&db),
        fdr(&local_slow),
        "the resumed job differs from an uninterrupted run"
    );
    println!(
        "live Slurm test: {:.0} s after the cluster start",
        started.elapsed().as_secs_f64()
    );
}
