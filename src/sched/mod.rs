//! The local scheduler: tokio worker tasks that claim jobs from the database under a lease,
//! heartbeat it, run each job through an [`Executor`], and commit the result at most once.
//!
//! Invariants:
//! - every "now" comes from the injected [`Clock`] (the database clock in production), so lease
//!   logic is testable with a manual clock;
//! - a claim increments the job's attempt number; heartbeats, completion, failure and
//!   interruption are all fenced by it, so a worker whose lease was reaped discards its result;
//! - attempt outcomes are `done`, `failed`, `interrupted` and `lost`; only `failed` (non
//!   deterministic) and the `lost` of a live but silent runner count towards the retry limit
//!   (a runner whose process died costs its job nothing, unless it dies three times without a
//!   newer checkpoint); a deterministic numerical failure fails the job at once;
//! - cancellation sets each running job's flag; executors checkpoint and return `Interrupted`,
//!   and the job goes back to `queued`.
//!
//! This module holds no SQL and prints nothing: it calls `db` methods and emits [`Event`]s.

mod lease_owner;
mod resources;
pub use lease_owner::{owner_liveness, process_identity};
use resources::{Slot, ThreadBudget};

use crate::db::{
    BedRecord, Claim, Db, DbError, DerivedJob, ElementTestRecord, JobKind, JobState, Outcome,
    ResultRecord,
};
use std::future::Future;
use std::path::PathBuf;
use std::pin::Pin;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Source of "now" (unix seconds) for leases.
pub trait Clock: Send + Sync {
    fn now(&self, db: &Db) -> Result<f64, DbError>;
}

/// Production clock: the database's own, read once per transaction.
pub struct DatabaseClock;
impl Clock for DatabaseClock {
    fn now(&self, db: &Db) -> Result<f64, DbError> {
        db.now()
    }
}

/// A clock tests move by hand.
#[derive(Clone, Default)]
pub struct ManualClock(pub Arc<Mutex<f64>>);
impl ManualClock {
    pub fn new(start: f64) -> Self {
        ManualClock(Arc::new(Mutex::new(start)))
    }
    pub fn advance(&self, seconds: f64) {
        *self.0.lock().unwrap() += seconds;
    }
    pub fn set(&self, t: f64) {
        *self.0.lock().unwrap() = t;
    }
}
impl Clock for ManualClock {
    fn now(&self, _db: &Db) -> Result<f64, DbError> {
        Ok(*self.0.lock().unwrap())
    }
}

/// What a worker hands an executor.
#[derive(Clone, Debug)]
pub struct JobTicket {
    pub job_key: String,
    pub kind: JobKind,
    pub attempt: i64,
    pub params_json: String,
    /// Where this job's checkpoints go.
    pub checkpoint_path: PathBuf,
    /// A checkpoint of this job from an earlier attempt, if one is recorded.
    pub resume_from: Option<PathBuf>,
    /// For a penetration job: the prepared bed it starts from.
    pub bed_path: Option<PathBuf>,
    /// For a bed job: where to store the prepared bed.
    pub bed_output: PathBuf,
}

/// Progress of one running job.
#[derive(Clone, Debug, PartialEq)]
pub struct JobProgress {
    pub phase: String,
    pub phase_fraction: f64,
    pub depth: f64,
    pub target_depth: f64,
    pub grains: usize,
    pub particle_steps_per_second: f64,
}

#[derive(Clone, Debug, PartialEq)]
pub enum Event {
    JobStarted {
        job_key: String,
        kind: JobKind,
        attempt: i64,
        estimated_cost: f64,
        threads: usize,
    },
    Progress {
        job_key: String,
        progress: JobProgress,
    },
    JobFinished {
        job_key: String,
        outcome: Outcome,
        detail: String,
        wall_seconds: f64,
    },
    Log(String),
}

/// Everything an executor gets besides the ticket.
#[derive(Clone)]
pub struct ExecContext {
    pub cancel: Arc<AtomicBool>,
    /// Rayon threads the job should use now; may change while it runs.
    pub threads: Arc<AtomicUsize>,
    pub events: tokio::sync::mpsc::UnboundedSender<Event>,
    pub db: Arc<Mutex<Db>>,
    pub clock: Arc<dyn Clock>,
}

#[derive(Debug)]
pub enum ExecOutcome {
    Done(Box<ResultRecord>),
    BedDone(Box<BedRecord>),
    ElementDone(Box<ElementTestRecord>),
    /// The job's prepared bed is damaged (checksum, format): it is moved aside and prepared
    /// again; the job waits for it, its attempt uncounted.
    BedDamaged {
        bed_path: PathBuf,
        error: String,
    },
    Failed {
        error: String,
        deterministic: bool,
    },
    /// A numerical blow-up in the penetration: a deterministic failure, and, where the job's
    /// policy is `halve-dt`, the job at half its penetration step to queue in its place.
    BlowUp {
        error: String,
        halved: Option<DerivedJob>,
    },
    /// The disk (or quota) is full: the attempt failed through no fault of the job, which goes
    /// back to the queue uncounted; the runner claims nothing more.
    StorageFull {
        error: String,
    },
    Interrupted,
}

pub type ExecFuture = Pin<Box<dyn Future<Output = ExecOutcome> + Send>>;

/// Runs one job. The real one drives the DEM kernel under `spawn_blocking`; tests use async
/// fakes.
pub trait Executor: Send + Sync + 'static {
    fn execute(&self, ticket: JobTicket, context: ExecContext) -> ExecFuture;
}

#[derive(Clone, Debug)]
pub struct SchedulerOptions {
    pub workers: usize,
    pub campaign: Option<String>,
    /// Cores shared by the running jobs' rayon pools.
    pub cores: usize,
    pub max_memory: i64,
    pub heartbeat_interval: Duration,
    /// A running job whose heartbeat is older than this is stale.
    pub grace_seconds: f64,
    pub max_counted_failures: i64,
    /// How often an idle worker looks for claimable work.
    pub poll_interval: Duration,
    pub checkpoint_dir: PathBuf,
    /// Where prepared beds are kept.
    pub bed_dir: PathBuf,
    pub worker_name: String,
}

impl SchedulerOptions {
    pub fn new(checkpoint_dir: PathBuf) -> Self {
        let bed_dir = checkpoint_dir.with_file_name(format!(
            "{}-beds",
            checkpoint_dir
                .file_name()
                .map(|n| n
                    .to_string_lossy()
                    .trim_end_matches("-checkpoints")
                    .to_string())
                .unwrap_or_else(|| "kphi".into())
        ));
        let cores = std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1);
        SchedulerOptions {
            workers: cores,
            campaign: None,
            cores,
            max_memory: default_memory_budget(),
            heartbeat_interval: Duration::from_secs(5),
            grace_seconds: 60.0,
            max_counted_failures: 3,
            poll_interval: Duration::from_millis(500),
            checkpoint_dir,
            bed_dir,
            worker_name: process_identity(),
        }
    }
}

/// 80 % of physical memory (from /proc/meminfo), or 4 GiB if unknown.
pub fn default_memory_budget() -> i64 {
    let total_kib = std::fs::read_to_string("/proc/meminfo").ok().and_then(|s| {
        s.lines()
            .find(|l| l.starts_with("MemTotal:"))
            .and_then(|l| l.split_whitespace().nth(1)?.parse::<i64>().ok())
    });
    total_kib.map(|k| k * 1024 / 10 * 8).unwrap_or(4 << 30)
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct RunSummary {
    pub done: usize,
    pub failed: usize,
    pub interrupted: usize,
    pub lost: usize,
    pub reaped: usize,
    /// Jobs put back to wait for a bed prepared again (the old one was damaged).
    pub requeued: usize,
    /// Queued jobs no worker could take (e.g. over the memory budget).
    pub unclaimable: i64,
    /// Set when a job found the disk full: no worker claims another job after it.
    pub storage_full: Option<String>,
    /// Jobs whose attempt failed on the full disk (queued again, uncounted).
    pub stopped_by_full_disk: usize,
}

pub struct Scheduler {
    db: Arc<Mutex<Db>>,
    executor: Arc<dyn Executor>,
    clock: Arc<dyn Clock>,
    options: SchedulerOptions,
    shutdown: Arc<AtomicBool>,
    events: tokio::sync::mpsc::UnboundedSender<Event>,
}

async fn with_db<T: Send + 'static>(
    db: &Arc<Mutex<Db>>,
    f: impl FnOnce(&mut Db) -> T + Send + 'static,
) -> T {
    let db = db.clone();
    tokio::task::spawn_blocking(move || {
        let mut guard = db.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        f(&mut guard)
    })
    .await
    .expect("database task panicked")
}

impl Scheduler {
    pub fn new(
        db: Arc<Mutex<Db>>,
        executor: Arc<dyn Executor>,
        clock: Arc<dyn Clock>,
        options: SchedulerOptions,
        events: tokio::sync::mpsc::UnboundedSender<Event>,
    ) -> Scheduler {
        Scheduler {
            db,
            executor,
            clock,
            options,
            shutdown: Arc::new(AtomicBool::new(false)),
            events,
        }
    }

    /// Setting this flag stops claiming and interrupts running jobs.
    pub fn shutdown_flag(&self) -> Arc<AtomicBool> {
        self.shutdown.clone()
    }

    /// Reaps stale leases, then runs workers until nothing claimable is left or shutdown.
    pub async fn run(&self) -> Result<RunSummary, DbError> {
        let summary = Arc::new(Mutex::new(RunSummary::default()));
        let budget = Arc::new(ThreadBudget {
            cores: self.options.cores.max(1),
            workers: self.options.workers.max(1),
            running: Mutex::new(Vec::new()),
        });
        let memory_in_use = Arc::new(Mutex::new(0i64));
        let local_running = Arc::new(AtomicUsize::new(0));
        let mut handles = Vec::new();
        for index in 0..self.options.workers.max(1) {
            let worker = Worker {
                name: format!("{}/w{}", self.options.worker_name, index),
                db: self.db.clone(),
                executor: self.executor.clone(),
                clock: self.clock.clone(),
                options: self.options.clone(),
                shutdown: self.shutdown.clone(),
                events: self.events.clone(),
                summary: summary.clone(),
                budget: budget.clone(),
                memory_in_use: memory_in_use.clone(),
                local_running: local_running.clone(),
            };
            handles.push(tokio::spawn(async move { worker.run().await }));
        }
        let mut first_error = None;
        for h in handles {
            match h.await {
                Ok(Ok(())) => {}
                Ok(Err(e)) => first_error = first_error.or(Some(e)),
                Err(join) => {
                    first_error =
                        first_error.or(Some(DbError::Query(format!("worker task failed: {join}"))))
                }
            }
        }
        if let Some(e) = first_error {
            return Err(e);
        }
        let result = summary.lock().unwrap().clone();
        Ok(result)
    }
}

struct Worker {
    name: String,
    db: Arc<Mutex<Db>>,
    executor: Arc<dyn Executor>,
    clock: Arc<dyn Clock>,
    options: SchedulerOptions,
    shutdown: Arc<AtomicBool>,
    events: tokio::sync::mpsc::UnboundedSender<Event>,
    summary: Arc<Mutex<RunSummary>>,
    budget: Arc<ThreadBudget>,
    memory_in_use: Arc<Mutex<i64>>,
    local_running: Arc<AtomicUsize>,
}

impl Worker {
    async fn run(self) -> Result<(), DbError> {
        let result = self.work().await;
        if result.as_ref().is_err_and(|e| e.is_damage()) {
            // A damaged database: every worker stops (running jobs checkpoint and end).
            self.shutdown.store(true, Ordering::SeqCst);
        }
        result
    }

    async fn work(&self) -> Result<(), DbError> {
        loop {
            if self.shutdown.load(Ordering::Relaxed)
                || self.summary.lock().unwrap().storage_full.is_some()
            {
                return Ok(());
            }
            let clock = self.clock.clone();
            let grace = self.options.grace_seconds;
            let max_failures = self.options.max_counted_failures;
            let name = self.name.clone();
            let campaign = self.options.campaign.clone();
            let free_memory = self.options.max_memory - *self.memory_in_use.lock().unwrap();
            // The thread budget only asks whether more jobs wait than there are cores.
            let queue_cap = self.options.cores.max(1) as i64 + 1;
            let (reaped, claim, queued) = with_db(&self.db, move |db| -> Result<_, DbError> {
                let now = clock.now(db)?;
                let reaped = db.reap(now, grace, max_failures, &owner_liveness)?;
                let claim = db.claim(&name, now, campaign.as_deref(), free_memory)?;
                let queued =
                    db.count_in_state_up_to(JobState::Queued, campaign.as_deref(), queue_cap)?;
                Ok((reaped, claim, queued))
            })
            .await?;
            if !reaped.is_empty() {
                self.summary.lock().unwrap().reaped += reaped.len();
                let _ = self.events.send(Event::Log(format!(
                    "reaped {} stale job(s): {}",
                    reaped.len(),
                    reaped.join(", ")
                )));
            }
            let Some(claim) = claim else {
                if queued == 0 {
                    return Ok(());
                }
                if self.local_running.load(Ordering::SeqCst) == 0 {
                    // Nothing of ours runs, yet queued jobs cannot be claimed: they exceed the
                    // memory budget (or another process holds them). Wait one poll, then stop.
                    tokio::time::sleep(self.options.poll_interval).await;
                    if self.local_running.load(Ordering::SeqCst) == 0 {
                        let campaign = self.options.campaign.clone();
                        let all = with_db(&self.db, move |db| {
                            db.count_in_state(JobState::Queued, campaign.as_deref())
                        })
                        .await?;
                        let mut s = self.summary.lock().unwrap();
                        s.unclaimable = all;
                        return Ok(());
                    }
                }
                tokio::time::sleep(self.options.poll_interval).await;
                continue;
            };
            self.run_claim(claim, queued).await?;
        }
    }

    async fn run_claim(&self, claim: Claim, queued: i64) -> Result<(), DbError> {
        let cancel = Arc::new(AtomicBool::new(false));
        let threads = Arc::new(AtomicUsize::new(1));
        let slot = Slot::take(self, &claim, threads.clone());
        self.budget.rebalance(queued);
        let Some(ticket) = self.ticket_for(&claim).await? else {
            return Ok(());
        };
        let _ = self.events.send(Event::JobStarted {
            job_key: claim.job_key.to_string(),
            kind: claim.kind,
            attempt: claim.attempt,
            estimated_cost: claim.estimated_cost,
            threads: threads.load(Ordering::Relaxed),
        });
        let context = ExecContext {
            cancel: cancel.clone(),
            threads: threads.clone(),
            events: self.events.clone(),
            db: self.db.clone(),
            clock: self.clock.clone(),
        };
        let started = Instant::now();
        let execution = tokio::spawn(self.executor.execute(ticket, context));
        let joined = self.supervise(execution, &cancel, &claim).await?;
        let wall = started.elapsed().as_secs_f64();
        let outcome = match joined {
            Ok(outcome) => outcome,
            Err(join_error) => ExecOutcome::Failed {
                error: if join_error.is_panic() {
                    format!("job panicked: {}", panic_message(join_error.into_panic()))
                } else {
                    "job task was cancelled".to_string()
                },
                deterministic: false,
            },
        };
        let requeued = matches!(outcome, ExecOutcome::BedDamaged { .. });
        let storage_full = match &outcome {
            ExecOutcome::StorageFull { error } => Some(error.clone()),
            _ => None,
        };
        let (clock, options, claim_for_db) =
            (self.clock.clone(), self.options.clone(), claim.clone());
        let (label, detail, committed) = with_db(&self.db, move |db| {
            let now = clock.now(db)?;
            store_outcome(db, &claim_for_db, outcome, wall, now, &options)
        })
        .await?;
        self.tally(label, committed, requeued, storage_full);
        let _ = self.events.send(Event::JobFinished {
            job_key: claim.job_key.to_string(),
            outcome: if committed { label } else { Outcome::Lost },
            detail,
            wall_seconds: wall,
        });
        drop(slot);
        let campaign = self.options.campaign.clone();
        let cap = self.options.cores.max(1) as i64 + 1;
        let queued = with_db(&self.db, move |db| {
            db.count_in_state_up_to(JobState::Queued, campaign.as_deref(), cap)
        })
        .await?;
        self.budget.rebalance(queued);
        Ok(())
    }

    /// What the executor needs for a claim: its checkpoint paths and its bed. `None` when the
    /// job's bed file is gone: the bed is queued for preparation again and the job put back,
    /// uncounted.
    async fn ticket_for(&self, claim: &Claim) -> Result<Option<JobTicket>, DbError> {
        // One file per attempt: a worker that lost its lease never overwrites the live one's.
        let checkpoint_path = self
            .options
            .checkpoint_dir
            .join(format!("{}-a{}.ckpt", claim.job_key, claim.attempt));
        let key = claim.job_key.clone();
        let resume_from = with_db(&self.db, move |db| db.checkpoint_of(&key))
            .await?
            .and_then(|(path, version)| {
                (version == crate::dem::MODEL_VERSION).then(|| PathBuf::from(path))
            })
            .filter(|p| p.exists());
        let bed_path = match &claim.bed_key {
            Some(bed_key) => {
                let key = bed_key.clone();
                with_db(&self.db, move |db| db.bed_path(&key))
                    .await?
                    .map(PathBuf::from)
            }
            None => None,
        };
        if let (Some(bed_key), true) = (
            &claim.bed_key,
            bed_path.as_ref().is_none_or(|p| !p.exists()),
        ) {
            let (clock, bed_key, claim_copy) = (self.clock.clone(), bed_key.clone(), claim.clone());
            with_db(&self.db, move |db| -> Result<(), DbError> {
                let now = clock.now(db)?;
                db.requeue_bed(&bed_key, now)?;
                db.interrupt(&claim_copy, 0.0, now)?;
                Ok(())
            })
            .await?;
            let _ = self.events.send(Event::Log(format!(
                "bed of {} missing: it will be prepared again",
                claim.job_key
            )));
            return Ok(None);
        }
        Ok(Some(JobTicket {
            job_key: claim.job_key.to_string(),
            kind: claim.kind,
            attempt: claim.attempt,
            params_json: claim.params_json.clone(),
            checkpoint_path,
            resume_from,
            bed_path,
            bed_output: self.options.bed_dir.join(format!("{}.bed", claim.job_key)),
        }))
    }

    /// Waits for the execution, beating the lease's heart and passing a shutdown on as a
    /// cancel; a lost lease cancels the run (its result will be discarded).
    async fn supervise(
        &self,
        mut execution: tokio::task::JoinHandle<ExecOutcome>,
        cancel: &AtomicBool,
        claim: &Claim,
    ) -> Result<Result<ExecOutcome, tokio::task::JoinError>, DbError> {
        let mut heartbeat = tokio::time::interval(self.options.heartbeat_interval);
        heartbeat.tick().await;
        let mut shutdown_poll = tokio::time::interval(Duration::from_millis(200));
        let mut lease_lost = false;
        Ok(loop {
            tokio::select! {
                result = &mut execution => break result,
                _ = shutdown_poll.tick() => {
                    if self.shutdown.load(Ordering::Relaxed) {
                        cancel.store(true, Ordering::Relaxed);
                    }
                }
                _ = heartbeat.tick() => {
                    if self.shutdown.load(Ordering::Relaxed) {
                        cancel.store(true, Ordering::Relaxed);
                    }
                    let clock = self.clock.clone();
                    let key = claim.job_key.clone();
                    let attempt = claim.attempt;
                    let alive = with_db(&self.db, move |db| -> Result<bool, DbError> {
                        let now = clock.now(db)?;
                        db.heartbeat(&key, attempt, now)
                    }).await?;
                    if !alive && !lease_lost {
                        lease_lost = true;
                        cancel.store(true, Ordering::Relaxed);
                        let _ = self.events.send(Event::Log(format!("lease of {} lost; its result will be discarded", claim.job_key)));
                    }
                }
            }
        })
    }

    /// Counts a finished claim in the run's summary.
    fn tally(&self, label: Outcome, committed: bool, requeued: bool, storage_full: Option<String>) {
        let mut s = self.summary.lock().unwrap();
        let full = storage_full.is_some();
        if full {
            s.storage_full = s.storage_full.take().or(storage_full);
        }
        match (label, committed) {
            (_, false) => s.lost += 1,
            _ if requeued => s.requeued += 1,
            _ if full => s.stopped_by_full_disk += 1,
            (Outcome::Done, true) => s.done += 1,
            (Outcome::Failed, true) => s.failed += 1,
            _ => s.interrupted += 1,
        }
    }
}

/// Stores an execution's outcome under the attempt's lease: (the attempt's outcome, a detail
/// for the person at the terminal, whether the write happened — false when the lease was lost).
fn store_outcome(
    db: &mut Db,
    claim: &Claim,
    outcome: ExecOutcome,
    wall: f64,
    now: f64,
    options: &SchedulerOptions,
) -> Result<(Outcome, String, bool), DbError> {
    let lost = |ok: bool, what: &str| {
        if ok {
            String::new()
        } else {
            format!("lease lost: {what} discarded")
        }
    };
    Ok(match outcome {
        ExecOutcome::Done(record) => {
            // Read before completing: completion forgets the checkpoint row.
            let stale = db.checkpoint_of(&claim.job_key)?;
            let ok = db.complete(claim, &record, now)?;
            crate::failpoints::hit("result-after-commit");
            if let (true, Some((path, _))) = (ok, stale) {
                let _ = std::fs::remove_file(path);
            }
            (Outcome::Done, lost(ok, "result"), ok)
        }
        ExecOutcome::BedDamaged { bed_path, error } => {
            let aside = bed_path.with_extension("bed.damaged");
            let _ = std::fs::rename(&bed_path, &aside);
            if let Some(bed_key) = &claim.bed_key {
                db.requeue_bed(bed_key, now)?;
            }
            let ok = db.interrupt(claim, 0.0, now)?;
            (
                Outcome::Interrupted,
                format!(
                    "its bed is damaged ({error}); moved to {} and queued for preparation again",
                    aside.display()
                ),
                ok,
            )
        }
        ExecOutcome::ElementDone(test) => {
            let ok = db.complete_element(claim, &test, now)?;
            (Outcome::Done, lost(ok, "element test"), ok)
        }
        ExecOutcome::BedDone(bed) => {
            let ok = db.complete_bed(claim, &bed, now)?;
            let detail = if ok {
                "bed prepared".into()
            } else {
                lost(ok, "bed")
            };
            (Outcome::Done, detail, ok)
        }
        ExecOutcome::Failed {
            error,
            deterministic,
        } => {
            let ok = db.fail(
                claim,
                &error,
                deterministic,
                options.max_counted_failures,
                wall,
                now,
            )?;
            (Outcome::Failed, error, ok)
        }
        ExecOutcome::BlowUp { error, halved } => {
            let ok = db.fail(claim, &error, true, options.max_counted_failures, wall, now)?;
            let derived = match (ok, halved) {
                (true, Some(job)) => db.derive_job(&claim.job_key, &job, now)?,
                _ => false,
            };
            let detail = if derived {
                format!("{error}; queued again at half the step as a derived job")
            } else {
                error
            };
            (Outcome::Failed, detail, ok)
        }
        ExecOutcome::StorageFull { error } => {
            let ok = db.fail_uncounted(claim, &error, wall, now)?;
            (Outcome::Failed, error, ok)
        }
        ExecOutcome::Interrupted => {
            let ok = db.interrupt(claim, wall, now)?;
            (Outcome::Interrupted, String::new(), ok)
        }
    })
}

fn panic_message(payload: Box<dyn std::any::Any + Send>) -> String {
    if let Some(s) = payload.downcast_ref::<&str>() {
        s.to_string()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "unknown panic".to_string()
    }
}
