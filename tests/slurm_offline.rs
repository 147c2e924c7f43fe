//! The Slurm path without a cluster: fake `sbatch`/`squeue`/`scontrol`/`scancel` scripts (named
//! in the site file) stand in for Slurm, and the test runs each array task itself with
//! `kphi run-task`, as a compute node would. Checks: dispatch leases that local runners leave
//! alone, results bitwise equal to a local run on another thread count, a damaged result file
//! refused with nothing stored, idempotent collection, a failed job resubmitted, a task lost
//! and the late result of a job done meanwhile recognised as a bitwise duplicate, and the
//! refusals of `run-task` and of a bad site file. The live test (`slurm_live.rs`) repeats the
//! essentials on a real Slurm.

mod slurm_support;
use slurm_support::*;
use std::path::{Path, PathBuf};

struct FakeSlurm {
    dir: PathBuf,
}

impl FakeSlurm {
    fn new(root: &Path) -> FakeSlurm {
        let dir = root.join("fake-slurm");
        std::fs::create_dir_all(&dir).unwrap();
        let d = dir.display();
        let scripts = [
            (
                "sbatch",
                format!(
                    "#!/bin/sh\nn=$(cat {d}/count 2>/dev/null || echo 0); n=$((n+1)); echo $n > {d}/count\nfor a in \"$@\"; do last=$a; done\necho \"$@\" >> {d}/sbatch.log\necho $((1000+n))\n"
                ),
            ),
            (
                "squeue",
                format!("#!/bin/sh\nfor a in \"$@\"; do if [ \"$prev\" = \"-j\" ]; then id=$a; fi; prev=$a; done\n[ -n \"$id\" ] && cat {d}/squeue-$id 2>/dev/null\nexit 0\n"),
            ),
            (
                "scontrol",
                "#!/bin/sh\nif [ \"$1\" = show ] && [ \"$2\" = config ]; then printf 'MaxArraySize            = 1001\\nMaxJobCount             = 10000\\nKillWait                = 5 sec\\n'; exit 0; fi\nexit 1\n".to_string(),
            ),
            ("scancel", format!("#!/bin/sh\necho \"$@\" >> {d}/scancel.log\n")),
            ("sacct", "#!/bin/sh\necho 'Slurm accounting storage is disabled' >&2\nexit 1\n".to_string()),
        ];
        for (name, body) in scripts {
            let path = dir.join(name);
            std::fs::write(&path, body).unwrap();
            use std::os::unix::fs::PermissionsExt;
            std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o755)).unwrap();
        }
        FakeSlurm { dir }
    }

    fn site_file(&self, db: &Path) {
        let d = self.dir.display();
        std::fs::write(
            db.with_file_name("kphi-slurm.toml"),
            format!("sbatch = \"{d}/sbatch\"\nsqueue = \"{d}/squeue\"\nscontrol = \"{d}/scontrol\"\nscancel = \"{d}/scancel\"\nsacct = \"{d}/sacct\"\ncheckpoint_interval = 1\n"),
        )
        .unwrap();
    }

    /// What squeue says of an array's tasks from now on.
    fn set_states(&self, array: &str, lines: &str) {
        std::fs::write(self.dir.join(format!("squeue-{array}")), lines).unwrap();
    }
}

/// (manifest path, array id, tasks) of every submitted manifest, oldest first.
fn submitted(db: &Path) -> Vec<(PathBuf, String, usize)> {
    query(
        db,
        "SELECT manifest, array_id, tasks FROM slurm_manifests ORDER BY created_at, manifest_id",
    )
    .lines()
    .skip(1)
    .map(|l| {
        let f: Vec<&str> = l.split(',').collect();
        (PathBuf::from(f[0]), f[1].to_string(), f[2].parse().unwrap())
    })
    .collect()
}

fn run_task(db: &Path, manifest: &Path, task: usize, env: &[(&str, &str)]) -> std::process::Output {
    let t = task.to_string();
    let mut all = vec![
        ("SLURM_ARRAY_TASK_ID", t.as_str()),
        ("SLURM_CPUS_PER_TASK", "1"),
    ];
    all.extend_from_slice(env);
    kphi(
        db,
        &[
            "run-task",
            "--manifest",
            manifest.to_str().unwrap(),
            "--task",
            &t,
        ],
        &all,
    )
}

#[test]
fn slurm_dispatch_collect_and_recovery_with_fake_slurm_commands() {
    let root = tempfile::tempdir().unwrap();
    let fake = FakeSlurm::new(root.path());
    let db = root.path().join("cluster.sqlite");
    fake.site_file(&db);
    let sweep = crate_root().join("tests/data/sweeps/crash-pair.toml");
    let out = kphi(&db, &["submit", sweep.to_str().unwrap()], &[]);
    assert!(out.status.success(), "{}", text(&out));

    // A dry run prints the script and writes nothing.
    let out = kphi(
        &db,
        &[
            "slurm",
            "submit",
            "--campaign",
            "crash-pair",
            "--jobs-per-task",
            "2",
            "--dry-run",
        ],
        &[],
    );
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        text(&out).contains("exec ") && text(&out).contains("--signal=B:USR1@300"),
        "{}",
        text(&out)
    );
    assert_eq!(
        count(&db, "SELECT count(*) FROM jobs WHERE state = 'running'"),
        0
    );

    let out = kphi(
        &db,
        &[
            "slurm",
            "submit",
            "--campaign",
            "crash-pair",
            "--jobs-per-task",
            "2",
        ],
        &[],
    );
    assert!(out.status.success(), "{}", text(&out));
    let arrays = submitted(&db);
    assert_eq!(arrays.len(), 1, "{}", text(&out));
    let (manifest, array, tasks) = arrays[0].clone();
    assert_eq!(tasks, 2, "a bed and its job per task");
    assert_eq!(
        count(&db, &format!("SELECT count(*) FROM jobs WHERE state = 'running' AND lease_owner LIKE 'external:slurm:{array}_%'")),
        4
    );
    // A local runner neither claims nor reaps the dispatched jobs.
    let out = kphi(&db, &["run", "--grace", "0.5"], &[]);
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(
        count(&db, "SELECT count(*) FROM jobs WHERE state = 'running'"),
        4
    );

    for task in 0..tasks {
        let out = run_task(&db, &manifest, task, &[]);
        assert!(out.status.success(), "{}", text(&out));
    }
    // A damaged result file is refused and nothing of it is stored.
    let work = manifest.parent().unwrap().parent().unwrap().to_path_buf();
    let penetration = query(
        &db,
        "SELECT job_key FROM jobs WHERE kind = 'penetration' ORDER BY job_key LIMIT 1",
    );
    let penetration = penetration.lines().nth(1).unwrap().trim().to_string();
    let result = work.join("results").join(format!("{penetration}.1.sqlite"));
    let original = std::fs::read(&result).unwrap();
    let mut damaged = original.clone();
    let middle = damaged.len() / 2;
    damaged[middle] ^= 0x40;
    std::fs::write(&result, &damaged).unwrap();
    let out = kphi(&db, &["slurm", "collect"], &[]);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out));
    assert!(text(&out).contains("checksum mismatch"), "{}", text(&out));
    assert_eq!(
        count(
            &db,
            &format!(
                "SELECT count(*) FROM jobs WHERE job_key = '{penetration}' AND state = 'running'"
            )
        ),
        1
    );
    assert_eq!(
        count(
            &db,
            &format!("SELECT count(*) FROM fdr_samples WHERE job_key = '{penetration}'")
        ),
        0
    );
    std::fs::write(&result, &original).unwrap();
    let out = kphi(&db, &["slurm", "collect"], &[]);
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(
        count(&db, "SELECT count(*) FROM jobs WHERE state = 'done'"),
        4,
        "{}",
        text(&out)
    );
    // Beds came home beside the database, and a second collection changes nothing.
    assert_eq!(
        count(
            &db,
            "SELECT count(*) FROM beds WHERE path LIKE 'cluster.sqlite-beds/%'"
        ),
        2
    );
    let before = collected_state(&db);
    let out = kphi(&db, &["slurm", "collect"], &[]);
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(collected_state(&db), before);
    let out = kphi(&db, &["slurm", "status"], &[]);
    assert!(
        text(&out).contains("no job is out on the cluster"),
        "{}",
        text(&out)
    );

    // Bitwise what a local run gives, at another thread count (the task ran one thread).
    let local = root.path().join("local.sqlite");
    let out = kphi(
        &local,
        &["run", sweep.to_str().unwrap(), "--workers", "1"],
        &[],
    );
    assert!(out.status.success(), "{}", text(&out));
    assert!(count(&db, "SELECT count(*) FROM fdr_samples") > 10);
    assert!(count(&db, "SELECT count(*) FROM fits WHERE k_phi IS NOT NULL") >= 2);
    assert_eq!(physics(&db), physics(&local));

    // A failure injected into a task is stored as failed; `resubmit --failed` runs it again.
    let failing = root.path().join("crash-fail.toml");
    std::fs::write(
        &failing,
        "name = \"crash-fail\"\n[base]\npreset = \"crash\"\nseed = 5\n",
    )
    .unwrap();
    let out = kphi(&db, &["submit", failing.to_str().unwrap()], &[]);
    assert!(out.status.success(), "{}", text(&out));
    let out = kphi(&db, &["slurm", "submit", "--campaign", "crash-fail"], &[]);
    assert!(out.status.success(), "{}", text(&out));
    let (manifest, _, tasks) = submitted(&db).last().unwrap().clone();
    assert_eq!(tasks, 1);
    let out = run_task(&db, &manifest, 0, &[("KPHI_FAILPOINTS", "analysis=error")]);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out));
    let out = kphi(&db, &["slurm", "collect"], &[]);
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(count(&db, "SELECT count(*) FROM jobs j JOIN campaign_jobs c USING (job_key) WHERE c.campaign = 'crash-fail' AND j.state = 'failed'"), 1);
    let out = kphi(
        &db,
        &["slurm", "resubmit", "--failed", "--campaign", "crash-fail"],
        &[],
    );
    assert!(out.status.success(), "{}", text(&out));
    let (manifest, _, _) = submitted(&db).last().unwrap().clone();
    let out = run_task(&db, &manifest, 0, &[]);
    assert!(out.status.success(), "{}", text(&out));
    let out = kphi(
        &db,
        &["slurm", "wait", "--interval", "0.2", "--timeout", "30"],
        &[],
    );
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(
        count(&db, "SELECT count(*) FROM jobs WHERE state = 'done'"),
        6
    );

    // A bed group too big for one task (one job a task): the bed in a first array, its two
    // jobs in a second that waits for it; the jobs find the bed the first array prepared.
    let speeds = crate_root().join("tests/data/sweeps/crash-speeds.toml");
    let out = kphi(&db, &["submit", speeds.to_str().unwrap()], &[]);
    assert!(out.status.success(), "{}", text(&out));
    let before = submitted(&db).len();
    let out = kphi(
        &db,
        &[
            "slurm",
            "submit",
            "--campaign",
            "crash-speeds",
            "--jobs-per-task",
            "1",
        ],
        &[],
    );
    assert!(out.status.success(), "{}", text(&out));
    let arrays: Vec<_> = submitted(&db).into_iter().skip(before).collect();
    assert_eq!(arrays.len(), 2, "{}", text(&out));
    assert_eq!((arrays[0].2, arrays[1].2), (1, 2));
    let log = std::fs::read_to_string(fake.dir.join("sbatch.log")).unwrap();
    assert!(
        log.contains(&format!("--dependency=afterok:{}", arrays[0].1)),
        "{log}"
    );
    let out = run_task(&db, &arrays[0].0, 0, &[]);
    assert!(out.status.success(), "{}", text(&out));
    for task in 0..2 {
        let out = run_task(&db, &arrays[1].0, task, &[]);
        assert!(out.status.success(), "{}", text(&out));
    }
    let out = kphi(&db, &["slurm", "collect"], &[]);
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(
        count(&db, "SELECT count(*) FROM jobs j JOIN campaign_jobs c USING (job_key) WHERE c.campaign = 'crash-speeds' AND j.state = 'done'"),
        3
    );

    // A task that vanishes without a record: its job is lost and queued again; run here
    // meanwhile, the late result is a bitwise duplicate.
    let single = crate_root().join("tests/data/sweeps/crash.toml");
    let other = root.path().join("late.sqlite");
    fake.site_file(&other);
    let out = kphi(&other, &["submit", single.to_str().unwrap()], &[]);
    assert!(out.status.success(), "{}", text(&out));
    let out = kphi(&other, &["slurm", "submit"], &[]);
    assert!(out.status.success(), "{}", text(&out));
    let (manifest, array, _) = submitted(&other)[0].clone();
    fake.set_states(&array, "0 NODE_FAIL\n");
    let out = kphi(&other, &["slurm", "status"], &[]);
    assert!(
        text(&out).contains("NODE_FAIL without a result"),
        "{}",
        text(&out)
    );
    assert_eq!(
        count(&other, "SELECT count(*) FROM jobs WHERE state = 'queued'"),
        2
    );
    let out = kphi(&other, &["run"], &[]);
    assert!(out.status.success(), "{}", text(&out));
    let out = run_task(&other, &manifest, 0, &[]);
    assert!(out.status.success(), "{}", text(&out));
    let out = kphi(&other, &["slurm", "collect"], &[]);
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(
        text(&out).matches("bitwise equal").count(),
        2,
        "{}",
        text(&out)
    );
    assert_eq!(count(&other, "SELECT count(*) FROM attempts WHERE attempt = 1 AND outcome = 'done' AND error = 'duplicate, bitwise equal'"), 2);

    // run-task refuses a manifest of another binary and a task it does not have.
    let mut forged: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&manifest).unwrap()).unwrap();
    forged["binary_hash"] = "0123456789abcdef0123".into();
    let forged_path = manifest.with_file_name("forged.json");
    std::fs::write(&forged_path, serde_json::to_vec(&forged).unwrap()).unwrap();
    let out = run_task(&other, &forged_path, 0, &[]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    assert!(text(&out).contains("this one is"), "{}", text(&out));
    let out = run_task(&other, &manifest, 7, &[]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));

    // A bad site file: the file, the key, what is allowed; nothing written.
    std::fs::write(
        other.with_file_name("kphi-slurm.toml"),
        "cpus_per_task = 0\n",
    )
    .unwrap();
    let before = collected_state(&other);
    let out = kphi(&other, &["slurm", "submit"], &[]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    assert!(
        text(&out).contains("kphi-slurm.toml") && text(&out).contains("cpus_per_task"),
        "{}",
        text(&out)
    );
    assert_eq!(collected_state(&other), before);
}
