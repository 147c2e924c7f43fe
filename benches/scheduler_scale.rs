//! Scale of the product shell, measured with a no-op executor (the shipped binary always runs
//! the real kernel):
//! - expanding and submitting a 100 000-job sweep (target < 10 s),
//! - `status` on the 100 000-job database (target < 0.5 s),
//! - scheduler overhead per job: claim, heartbeat set-up, fenced completion (target < 10 ms).
//!
//! Run: `cargo bench --bench scheduler_scale` (prints one `name=value` line per figure).

use kphi::db::{BedRecord, Db, JobEstimate};
use kphi::sched::*;
use kphi::sweep::{parse, ExpandOptions};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

struct NoOp;
impl Executor for NoOp {
    fn execute(&self, ticket: JobTicket, _context: ExecContext) -> ExecFuture {
        if ticket.kind == "bed" {
            std::fs::create_dir_all(ticket.bed_output.parent().unwrap()).unwrap();
            std::fs::write(&ticket.bed_output, b"").unwrap();
            let path = ticket.bed_output.display().to_string();
            return Box::pin(async move {
                ExecOutcome::BedDone(Box::new(BedRecord {
                    path,
                    ..Default::default()
                }))
            });
        }
        Box::pin(async { ExecOutcome::Done(Box::default()) })
    }
}

fn sweep_text(name: &str, mu: usize, e: usize, replicas: usize) -> String {
    let mus: Vec<String> = (0..mu)
        .map(|i| format!("{:.3}", 0.01 + 0.01 * i as f64))
        .collect();
    let es: Vec<String> = (0..e)
        .map(|i| format!("{:.3}", 0.5 + 0.004 * i as f64))
        .collect();
    format!(
        "name = \"{name}\"\nreplicas = {replicas}\n[base]\npreset = \"quick\"\n[[study]]\nname = \"grid\"\nmode = \"grid\"\n[study.vary]\n\"friction.grain_grain\" = [{}]\n\"grain.restitution\" = [{}]\n",
        mus.join(", "),
        es.join(", ")
    )
}

fn estimate(job: &kphi::sweep::ExpandedJob) -> JobEstimate {
    let scene = kphi::sweep::params::scene_from_params(&job.params);
    let grains = scene.estimated_grains() as f64;
    JobEstimate {
        cost: grains * scene.penetration_steps() as f64,
        bed_cost: grains * scene.preparation_steps() as f64,
        memory: scene.estimated_memory() as i64,
    }
}

fn main() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("scale.sqlite");

    // 100 × 100 points × 10 replicas = 100 000 jobs (KPHI_SCALE_POINTS overrides 100 for profiling).
    let points: usize = std::env::var("KPHI_SCALE_POINTS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(100);
    let text = sweep_text("scale", points, 100, 10);
    let start = Instant::now();
    let sweep = parse("scale.toml", &text, ExpandOptions { force: true }).unwrap();
    let expand = start.elapsed().as_secs_f64();
    let mut db = Db::open(&path).unwrap();
    let t = Instant::now();
    let summary = db.submit(&sweep, &estimate, 0.0).unwrap();
    let submit = t.elapsed().as_secs_f64();
    assert_eq!(summary.new_jobs, points * 1000);
    println!("jobs={}", sweep.jobs.len());
    println!("expand_seconds={expand:.3}");
    println!("submit_seconds={submit:.3}");
    println!("expand_and_submit_seconds={:.3}", expand + submit);

    let t = Instant::now();
    let status = db.status(None).unwrap();
    let failed = db.failed_jobs(None).unwrap();
    println!("status_seconds={:.4}", t.elapsed().as_secs_f64());
    // every job has its own bed here (each point and seed differs)
    assert_eq!(status[0].queued as usize, 2 * points * 1000);
    assert!(failed.is_empty());
    drop(db);

    // Scheduler overhead: a separate campaign of 2 000 jobs through the no-op executor.
    let small = parse(
        "small.toml",
        &sweep_text("small", 20, 10, 10),
        ExpandOptions { force: true },
    )
    .unwrap();
    let path_small = dir.path().join("small.sqlite");
    Db::open(&path_small)
        .unwrap()
        .submit(&small, &estimate, 0.0)
        .unwrap();
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .worker_threads(2)
        .build()
        .unwrap();
    let db = Arc::new(Mutex::new(Db::open(&path_small).unwrap()));
    let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel();
    let mut options = SchedulerOptions::new(dir.path().join("checkpoints"));
    options.workers = 2;
    options.heartbeat_interval = Duration::from_secs(5);
    let scheduler = Scheduler::new(db, Arc::new(NoOp), Arc::new(DatabaseClock), options, tx);
    let t = Instant::now();
    let result = runtime.block_on(async {
        let drain = tokio::spawn(async move { while rx.recv().await.is_some() {} });
        let r = scheduler.run().await.unwrap();
        drop(scheduler);
        drain.await.unwrap();
        r
    });
    let seconds = t.elapsed().as_secs_f64();
    // 2 000 penetration jobs and their 2 000 beds (one bed per job here: every point differs).
    assert_eq!(result.done, 4000);
    println!("scheduler_jobs={}", result.done);
    println!(
        "scheduler_overhead_ms_per_job={:.3}",
        1000.0 * seconds / result.done as f64
    );
}
