//! Scheduler and database: migrations, submission identity, leases under a manual clock, fenced
//! completion, retries, cancellation, panics, thread budget, memory budget, cost order. The
//! executors here are async fakes; the shipped binary always runs the real kernel.

use kphi::db::{BedRecord, Db, JobEstimate, ResultRecord, MIGRATIONS};
use kphi::sched::*;
use kphi::sweep::{parse, ExpandOptions, Sweep};
use std::collections::HashMap;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::Duration;

fn sweep(name: &str, values: &[f64]) -> Sweep {
    let list = values
        .iter()
        .map(|v| v.to_string())
        .collect::<Vec<_>>()
        .join(", ");
    let text = format!("name = \"{name}\"\n[base]\npreset = \"quick\"\n[[study]]\nname = \"mu\"\nmode = \"grid\"\n[study.vary]\n\"friction.grain_grain\" = [{list}]\n");
    parse("t.toml", &text, ExpandOptions::default()).unwrap()
}

/// Cost grows with μ so the order of claims is known; beds are cheap.
fn estimate(job: &kphi::sweep::ExpandedJob) -> JobEstimate {
    let mu = job.params["friction.grain_grain"].as_f64();
    JobEstimate {
        cost: 1000.0 * mu,
        bed_cost: 0.5,
        memory: 1000,
    }
}

fn temp_db() -> (tempfile::TempDir, std::path::PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("test.sqlite");
    (dir, path)
}

#[derive(Clone, Debug)]
enum Behaviour {
    Succeed,
    FailTransient,
    FailDeterministic,
    Panic,
    WaitForCancel,
    /// Sleeps, ignoring cancellation, then claims success.
    SleepThenSucceed(u64),
    DiskFull,
}

#[derive(Default)]
struct FakeExecutor {
    /// Behaviours per attempt, keyed by μ of the job.
    script: Mutex<HashMap<String, Vec<Behaviour>>>,
    started: Mutex<Vec<(String, i64, usize)>>,
}

impl FakeExecutor {
    fn with(script: &[(&str, Vec<Behaviour>)]) -> Arc<FakeExecutor> {
        let e = FakeExecutor::default();
        for (k, v) in script {
            e.script.lock().unwrap().insert(k.to_string(), v.clone());
        }
        Arc::new(e)
    }
}

fn mu_of(params_json: &str) -> String {
    let v: serde_json::Value = serde_json::from_str(params_json).unwrap();
    v["params"]["friction.grain_grain"].to_string()
}

fn record() -> ResultRecord {
    ResultRecord {
        grains: 10,
        warnings: vec![],
        ..Default::default()
    }
}

impl Executor for FakeExecutor {
    fn execute(&self, ticket: JobTicket, context: ExecContext) -> ExecFuture {
        if ticket.kind == "bed" {
            // Beds succeed at once; the fake's file stands for the prepared bed.
            std::fs::create_dir_all(ticket.bed_output.parent().unwrap()).unwrap();
            std::fs::write(&ticket.bed_output, b"bed").unwrap();
            let path = ticket.bed_output.display().to_string();
            return Box::pin(async move {
                ExecOutcome::BedDone(Box::new(BedRecord {
                    path,
                    grains: 10,
                    ..Default::default()
                }))
            });
        }
        assert!(
            ticket.bed_path.as_ref().is_some_and(|p| p.exists()),
            "a penetration job starts from its bed"
        );
        let mu = mu_of(&ticket.params_json);
        self.started.lock().unwrap().push((
            mu.clone(),
            ticket.attempt,
            context.threads.load(Ordering::Relaxed),
        ));
        let behaviour = {
            let mut script = self.script.lock().unwrap();
            let list = script.entry(mu).or_default();
            if list.is_empty() {
                Behaviour::Succeed
            } else {
                list.remove(0)
            }
        };
        Box::pin(async move {
            tokio::time::sleep(Duration::from_millis(20)).await;
            match behaviour {
                Behaviour::Succeed => ExecOutcome::Done(Box::new(record())),
                Behaviour::FailTransient => ExecOutcome::Failed {
                    error: "disk full".into(),
                    deterministic: false,
                },
                Behaviour::FailDeterministic => ExecOutcome::Failed {
                    error: "numerical failure: NaN".into(),
                    deterministic: true,
                },
                Behaviour::Panic => panic!("fake kernel panic"),
                Behaviour::DiskFull => ExecOutcome::StorageFull {
                    error: "disk full: No space left on device (os error 28)".into(),
                },
                Behaviour::WaitForCancel => {
                    while !context.cancel.load(Ordering::Relaxed) {
                        tokio::time::sleep(Duration::from_millis(10)).await;
                    }
                    ExecOutcome::Interrupted
                }
                Behaviour::SleepThenSucceed(ms) => {
                    tokio::time::sleep(Duration::from_millis(ms)).await;
                    ExecOutcome::Done(Box::new(record()))
                }
            }
        })
    }
}

fn options(dir: &std::path::Path, workers: usize) -> SchedulerOptions {
    let mut o = SchedulerOptions::new(dir.join("checkpoints"));
    o.workers = workers;
    o.cores = 2;
    o.heartbeat_interval = Duration::from_millis(30);
    o.poll_interval = Duration::from_millis(20);
    o.grace_seconds = 60.0;
    o
}

fn scheduler(
    path: &std::path::Path,
    executor: Arc<FakeExecutor>,
    clock: ManualClock,
    opts: SchedulerOptions,
) -> (Scheduler, tokio::sync::mpsc::UnboundedReceiver<Event>) {
    let db = Arc::new(Mutex::new(Db::open(path).unwrap()));
    let (tx, rx) = tokio::sync::mpsc::unbounded_channel();
    (Scheduler::new(db, executor, Arc::new(clock), opts, tx), rx)
}

fn states(path: &std::path::Path) -> Vec<(String, String, i64)> {
    let db = Db::open(path).unwrap();
    let r = db.query("SELECT CAST(friction_gg AS TEXT), state, attempts FROM jobs WHERE kind = 'penetration' ORDER BY friction_gg").unwrap();
    r.rows
        .iter()
        .map(|row| {
            let s = |v: &kphi::db::Cell| match v {
                kphi::db::Cell::Text(t) => t.clone(),
                kphi::db::Cell::Integer(i) => i.to_string(),
                other => format!("{other:?}"),
            };
            (
                s(&row[0]),
                s(&row[1]),
                match row[2] {
                    kphi::db::Cell::Integer(i) => i,
                    _ => -1,
                },
            )
        })
        .collect()
}

fn outcomes(path: &std::path::Path, mu: f64) -> Vec<String> {
    let db = Db::open(path).unwrap();
    let r = db
        .query(&format!("SELECT outcome FROM attempts a JOIN jobs j USING (job_key) WHERE j.friction_gg = {mu} AND j.kind = 'penetration' ORDER BY attempt"))
        .unwrap();
    r.rows
        .iter()
        .map(|row| match &row[0] {
            kphi::db::Cell::Text(t) => t.clone(),
            _ => String::new(),
        })
        .collect()
}

#[test]
fn migrations_apply_once_and_match_the_migrations_folder() {
    let (_dir, path) = temp_db();
    let db = Db::open(&path).unwrap();
    assert_eq!(db.schema_version().unwrap(), MIGRATIONS.len() as i64);
    drop(db);
    let db = Db::open(&path).unwrap();
    assert_eq!(db.schema_version().unwrap(), MIGRATIONS.len() as i64);
    let tables = db
        .query("SELECT name FROM sqlite_master WHERE type IN ('table', 'view') ORDER BY name")
        .unwrap();
    let names: Vec<String> = tables.rows.iter().map(|r| format!("{:?}", r[0])).collect();
    for t in [
        "campaigns",
        "campaign_jobs",
        "jobs",
        "attempts",
        "fdr_samples",
        "fits",
        "fig7_points",
        "results",
        "checkpoints",
    ] {
        assert!(names.iter().any(|n| n.contains(t)), "missing {t}");
    }
    let mut files: Vec<String> = std::fs::read_dir("migrations")
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .collect();
    files.sort();
    let listed: Vec<String> = MIGRATIONS.iter().map(|(n, _)| n.to_string()).collect();
    assert_eq!(
        files, listed,
        "every migrations/ file is compiled in, in order"
    );
}

#[test]
fn submitting_twice_adds_nothing_and_campaigns_share_jobs() {
    let (_dir, path) = temp_db();
    let mut db = Db::open(&path).unwrap();
    let a = sweep("a", &[0.1, 0.2]);
    let first = db.submit(&a, &estimate, 1.0).unwrap();
    assert_eq!((first.new_jobs, first.new_beds, first.new_links), (2, 2, 2));
    let again = db.submit(&a, &estimate, 2.0).unwrap();
    assert_eq!(
        (again.new_jobs, again.new_links, again.existing_jobs),
        (0, 0, 2)
    );
    let b = sweep("b", &[0.2, 0.3]);
    let other = db.submit(&b, &estimate, 3.0).unwrap();
    assert_eq!(
        (other.new_jobs, other.existing_jobs, other.new_links),
        (1, 1, 2)
    );
    let n = db
        .query("SELECT COUNT(*) FROM jobs WHERE kind = 'penetration'")
        .unwrap();
    assert_eq!(n.rows[0][0], kphi::db::Cell::Integer(3));
    let shared = db.query("SELECT COUNT(DISTINCT campaign) FROM campaign_jobs j JOIN jobs USING (job_key) WHERE friction_gg = 0.2 AND kind = 'penetration'").unwrap();
    assert_eq!(shared.rows[0][0], kphi::db::Cell::Integer(2));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn runs_everything_longest_first_with_the_thread_budget() {
    let (dir, path) = temp_db();
    Db::open(&path)
        .unwrap()
        .submit(&sweep("c", &[0.1, 0.2, 0.3, 0.4]), &estimate, 0.0)
        .unwrap();
    let executor = FakeExecutor::with(&[]);
    let (s, _rx) = scheduler(
        &path,
        executor.clone(),
        ManualClock::new(100.0),
        options(dir.path(), 1),
    );
    let summary = s.run().await.unwrap();
    assert_eq!(summary.done, 8, "four beds and four jobs");
    let started = executor.started.lock().unwrap().clone();
    let order: Vec<&str> = started.iter().map(|(m, _, _)| m.as_str()).collect();
    assert_eq!(
        order,
        ["0.4", "0.3", "0.2", "0.1"],
        "largest estimated cost first"
    );
    // One worker: nothing else can run beside its job, which gets both cores even while
    // others wait (it once got one thread while three or more were queued).
    assert!(
        started.iter().all(|(_, _, threads)| *threads == 2),
        "{started:?}"
    );
    assert!(states(&path).iter().all(|(_, s, a)| s == "done" && *a == 1));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_workers_with_a_long_queue_take_one_thread_each() {
    let (dir, path) = temp_db();
    Db::open(&path)
        .unwrap()
        .submit(&sweep("c", &[0.1, 0.2, 0.3, 0.4, 0.5, 0.6]), &estimate, 0.0)
        .unwrap();
    let executor = FakeExecutor::with(&[]);
    let (s, _rx) = scheduler(
        &path,
        executor.clone(),
        ManualClock::new(100.0),
        options(dir.path(), 2),
    );
    assert_eq!(s.run().await.unwrap().done, 12);
    let started = executor.started.lock().unwrap().clone();
    // Three or more queued and a worker free to take one: one thread each.
    assert_eq!(started[0].2, 1, "{started:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn transient_failures_and_panics_retry_deterministic_failures_do_not() {
    let (dir, path) = temp_db();
    Db::open(&path)
        .unwrap()
        .submit(&sweep("r", &[0.1, 0.2, 0.3, 0.4]), &estimate, 0.0)
        .unwrap();
    let executor = FakeExecutor::with(&[
        (
            "0.1",
            vec![
                Behaviour::FailTransient,
                Behaviour::FailTransient,
                Behaviour::Succeed,
            ],
        ),
        ("0.2", vec![Behaviour::FailDeterministic]),
        ("0.3", vec![Behaviour::Panic, Behaviour::Succeed]),
        (
            "0.4",
            vec![
                Behaviour::FailTransient,
                Behaviour::FailTransient,
                Behaviour::FailTransient,
                Behaviour::Succeed,
            ],
        ),
    ]);
    let (s, _rx) = scheduler(
        &path,
        executor,
        ManualClock::new(100.0),
        options(dir.path(), 2),
    );
    let summary = s.run().await.unwrap();
    let st = states(&path);
    assert_eq!(st[0], ("0.1".into(), "done".into(), 3));
    assert_eq!(
        st[1],
        ("0.2".into(), "failed".into(), 1),
        "a deterministic failure is not retried"
    );
    assert_eq!(
        st[2],
        ("0.3".into(), "done".into(), 2),
        "a panicking job is recorded and retried"
    );
    assert_eq!(
        st[3],
        ("0.4".into(), "failed".into(), 3),
        "three counted failures end it"
    );
    assert_eq!(outcomes(&path, 0.3), ["failed", "done"]);
    assert_eq!(summary.done, 2 + 4, "two jobs and four beds");
    let db = Db::open(&path).unwrap();
    let e = db.query("SELECT error FROM attempts a JOIN jobs j USING (job_key) WHERE j.friction_gg = 0.3 AND attempt = 1 AND j.kind = 'penetration'").unwrap();
    assert!(format!("{:?}", e.rows[0][0]).contains("fake kernel panic"));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_full_disk_stops_claiming_and_counts_nothing_against_the_job() {
    let (dir, path) = temp_db();
    Db::open(&path)
        .unwrap()
        .submit(&sweep("full", &[0.1, 0.2, 0.3]), &estimate, 0.0)
        .unwrap();
    // The costliest job (μ = 0.3) is claimed first, after the beds.
    let executor = FakeExecutor::with(&[("0.3", vec![Behaviour::DiskFull])]);
    let (s, _rx) = scheduler(
        &path,
        executor.clone(),
        ManualClock::new(100.0),
        options(dir.path(), 1),
    );
    let summary = s.run().await.unwrap();
    assert!(summary
        .storage_full
        .as_deref()
        .is_some_and(|e| e.contains("os error 28")));
    assert_eq!(summary.stopped_by_full_disk, 1);
    assert_eq!(summary.failed, 0);
    let started = executor.started.lock().unwrap().clone();
    assert_eq!(
        started.len(),
        1,
        "nothing claimed after the full disk: {started:?}"
    );
    let st = states(&path);
    assert!(st.iter().all(|(_, s, _)| s == "queued"), "{st:?}");
    assert_eq!(outcomes(&path, 0.3), ["failed"]);
    let counted = Db::open(&path)
        .unwrap()
        .query("SELECT sum(counted_failures) FROM jobs")
        .unwrap();
    assert_eq!(counted.rows[0][0], kphi::db::Cell::Integer(0));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cancellation_interrupts_without_counting_a_failure() {
    let (dir, path) = temp_db();
    Db::open(&path)
        .unwrap()
        .submit(&sweep("x", &[0.1, 0.2]), &estimate, 0.0)
        .unwrap();
    let executor = FakeExecutor::with(&[
        ("0.1", vec![Behaviour::WaitForCancel]),
        ("0.2", vec![Behaviour::WaitForCancel]),
    ]);
    let (s, _rx) = scheduler(
        &path,
        executor,
        ManualClock::new(100.0),
        options(dir.path(), 2),
    );
    let flag = s.shutdown_flag();
    tokio::spawn(async move {
        tokio::time::sleep(Duration::from_millis(300)).await;
        flag.store(true, Ordering::SeqCst);
    });
    let summary = tokio::time::timeout(Duration::from_secs(10), s.run())
        .await
        .expect("exits promptly")
        .unwrap();
    assert_eq!(summary.interrupted, 2);
    for (_, state, _) in states(&path) {
        assert_eq!(state, "queued");
    }
    assert_eq!(outcomes(&path, 0.1), ["interrupted"]);
    let db = Db::open(&path).unwrap();
    let r = db.query("SELECT SUM(counted_failures) FROM jobs").unwrap();
    assert_eq!(
        Db::open(&path)
            .unwrap()
            .query("SELECT COUNT(*) FROM beds")
            .unwrap()
            .rows[0][0],
        kphi::db::Cell::Integer(2)
    );
    assert_eq!(r.rows[0][0], kphi::db::Cell::Integer(0));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stale_lease_is_reaped_and_the_job_runs_again() {
    let (dir, path) = temp_db();
    let mut db = Db::open(&path).unwrap();
    db.submit(&sweep("s", &[0.1]), &estimate, 0.0).unwrap();
    // A worker that died right after claiming, at t = 1000: the bed comes first.
    let dead = db
        .claim("dead-worker", 1000.0, None, i64::MAX)
        .unwrap()
        .unwrap();
    assert_eq!((dead.kind.as_str(), dead.attempt), ("bed", 1));
    drop(db);
    let clock = ManualClock::new(1030.0);
    let (s, _rx) = scheduler(
        &path,
        FakeExecutor::with(&[]),
        clock.clone(),
        options(dir.path(), 1),
    );
    // Within the grace period nothing is claimable: the run ends with the job untouched.
    let summary = s.run().await.unwrap();
    assert_eq!(summary.done, 0);
    assert_eq!(states(&path)[0].1, "queued", "the job waits for its bed");
    clock.set(1061.0);
    let summary = s.run().await.unwrap();
    assert_eq!(
        (summary.reaped, summary.done),
        (1, 2),
        "the bed is reaped, then bed and job run"
    );
    assert_eq!(outcomes(&path, 0.1), ["done"]);
    let r = Db::open(&path)
        .unwrap()
        .query("SELECT attempts, counted_failures, state FROM jobs WHERE kind = 'bed'")
        .unwrap();
    assert_eq!(r.rows[0][0], kphi::db::Cell::Integer(2));
    assert_eq!(r.rows[0][1], kphi::db::Cell::Integer(1));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_worker_that_lost_its_lease_discards_its_result() {
    let (dir, path) = temp_db();
    Db::open(&path)
        .unwrap()
        .submit(&sweep("f", &[0.1]), &estimate, 0.0)
        .unwrap();
    let clock = ManualClock::new(2000.0);
    let executor = FakeExecutor::with(&[("0.1", vec![Behaviour::SleepThenSucceed(600)])]);
    let (s, mut rx) = scheduler(&path, executor, clock.clone(), options(dir.path(), 1));
    let other_path = path.clone();
    let other_clock = clock.clone();
    let rival = tokio::spawn(async move {
        // Wait until the job runs, freeze the clock past the grace period, and let a second
        // "process" (its own connection) reap and claim it.
        loop {
            if let Some(Event::JobStarted { kind, .. }) = rx.recv().await {
                if kind == "penetration" {
                    break;
                }
            }
        }
        other_clock.advance(120.0);
        tokio::task::spawn_blocking(move || {
            let mut db = Db::open(&other_path).unwrap();
            let reaped = db.reap_stale(2200.0, 60.0, 3).unwrap();
            // (the bed finished long before; only the penetration job is stale). The rival's
            // clock is ahead of the worker's last possible heartbeat (2120), so the lease is
            // stale whatever the interleaving.
            assert_eq!(reaped.len(), 1);
            let claim = db.claim("rival", 2200.0, None, i64::MAX).unwrap().unwrap();
            assert_eq!(claim.attempt, 2);
            claim
        })
        .await
        .unwrap()
    });
    let summary = s.run().await.unwrap();
    let rival_claim = rival.await.unwrap();
    assert_eq!(summary.lost, 1, "the first worker's result is discarded");
    assert_eq!(summary.done, 1, "only the bed");
    let mut db = Db::open(&path).unwrap();
    assert!(db.complete(&rival_claim, &record(), 2210.0).unwrap());
    let rows = db.query("SELECT attempt FROM results").unwrap();
    assert_eq!(
        rows.rows,
        vec![vec![kphi::db::Cell::Integer(2)]],
        "exactly one result, from the live lease"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_job_over_the_memory_budget_is_never_started() {
    let (dir, path) = temp_db();
    Db::open(&path)
        .unwrap()
        .submit(&sweep("m", &[0.1]), &estimate, 0.0)
        .unwrap();
    let mut o = options(dir.path(), 1);
    o.max_memory = 10;
    let executor = FakeExecutor::with(&[]);
    let (s, _rx) = scheduler(&path, executor.clone(), ManualClock::new(0.0), o);
    let summary = s.run().await.unwrap();
    assert_eq!(summary.unclaimable, 2, "the bed and its job");
    assert!(executor.started.lock().unwrap().is_empty());
    assert_eq!(states(&path)[0].1, "queued");
}
