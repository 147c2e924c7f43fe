//! `kphi run-task`: one array task on a compute node. It never opens the main database: each
//! job runs through the ordinary scheduler and executor on a scratch database on node-local
//! disk, built from the manifest's rows (the job at its dispatched attempt, its bed, the newest
//! checkpoint in `ckpt/<job_key>/`), so a cluster run is the same code path as a local one.
//! The scratch database, compacted, becomes the job's result file (`results/<job_key>.<attempt>
//! .sqlite`, moved into place by rename) and a completion record names it with its checksum.

use super::manifest::*;
use crate::db::{Db, JobState, RowJson};
use crate::pipeline::DemExecutor;
use crate::sched::{DatabaseClock, Event, Scheduler, SchedulerOptions};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// A checkpoint is assumed to reach disk at least this fast (bytes/s) when deciding whether one
/// fits in the site's KillWait after SIGTERM (this machine's disk writes 420 MB/s synced; a
/// shared file system is often slower).
const CHECKPOINT_WRITE_RATE: f64 = 200e6;
/// A checkpoint's size as a share of the job's memory estimate (1 200 B a grain): `reduced` bed
/// files are 14.6 MB for 38 175 grains, 383 B a grain.
const CHECKPOINT_SHARE_OF_MEMORY: f64 = 0.32;

/// A validated manifest and the task to run.
pub struct LoadedTask {
    pub manifest: Manifest,
    pub task: Task,
    pub work: WorkDir,
}

/// How the task ended.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TaskReport {
    pub done: usize,
    pub failed: usize,
    pub interrupted: usize,
    /// Jobs a requeued task found already finished.
    pub skipped: usize,
}

/// Reads the manifest and refuses what this binary or node must not run.
pub fn load_task(manifest_path: &Path, task: usize) -> Result<LoadedTask, String> {
    let manifest: Manifest = read_json(manifest_path, 256 << 20)?;
    if manifest.format != FORMAT {
        return Err(format!(
            "{}: manifest format {}, this kphi reads {FORMAT}",
            manifest_path.display(),
            manifest.format
        ));
    }
    let ours = binary_hash()?;
    if manifest.binary_hash != ours {
        return Err(format!(
            "{}: written for the kphi binary {}…, this one is {}…; run the binary its script names ({})",
            manifest_path.display(),
            &manifest.binary_hash[..12.min(manifest.binary_hash.len())],
            &ours[..12],
            manifest.binary
        ));
    }
    if manifest.model_version != crate::dem::MODEL_VERSION {
        return Err(format!(
            "{}: kernel model {}, this kphi runs {}",
            manifest_path.display(),
            manifest.model_version,
            crate::dem::MODEL_VERSION
        ));
    }
    let missing = missing_cpu_features(&manifest.cpu_features);
    if !missing.is_empty() {
        return Err(format!(
            "this node's CPU lacks {} (the binary is built for {}): submit to a partition of newer nodes, or build kphi for a lower level",
            missing.join(", "),
            manifest.cpu_level
        ));
    }
    let work = WorkDir::of_manifest(manifest_path);
    let found = manifest.tasks.iter().find(|t| t.index == task).cloned();
    let task = found.ok_or_else(|| {
        format!(
            "{}: no task {task} (the manifest has {})",
            manifest_path.display(),
            manifest.tasks.len()
        )
    })?;
    Ok(LoadedTask {
        manifest,
        task,
        work,
    })
}

impl LoadedTask {
    /// Whether, after SIGTERM, a checkpoint would take too long for the site's KillWait (then
    /// the task stops at once and relies on its periodic checkpoints).
    pub fn stop_at_once_on_sigterm(&self) -> bool {
        let largest = self
            .task
            .jobs
            .iter()
            .filter_map(|j| j.job_row.get("estimated_memory").and_then(|v| v.as_f64()))
            .fold(0.0, f64::max);
        largest * CHECKPOINT_SHARE_OF_MEMORY / CHECKPOINT_WRITE_RATE
            > self.manifest.kill_wait_s / 3.0
    }

    /// Runs the task's jobs in order until done or `shutdown`.
    pub fn run(
        &self,
        threads: usize,
        shutdown: Arc<AtomicBool>,
        log: &(dyn Fn(String) + Sync),
    ) -> Result<TaskReport, String> {
        let started = Instant::now();
        let mut report = TaskReport::default();
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .enable_all()
            .worker_threads(2)
            .build()
            .map_err(|e| format!("cannot start the runtime: {e}"))?;
        // Beds prepared earlier in this task: their rows for the jobs that follow.
        let mut prepared: Vec<(String, RowJson, String)> = Vec::new();
        for job in &self.task.jobs {
            if shutdown.load(Ordering::SeqCst) {
                break;
            }
            let record_path = self.work.completion(&job.job_key, job.attempt);
            if let Ok(old) = read_json::<Completion>(&record_path, MAX_RECORD_BYTES) {
                if old.outcome != "interrupted" {
                    log(format!(
                        "{} attempt {}: already {} (task requeued)",
                        job.job_key, job.attempt, old.outcome
                    ));
                    report.skipped += 1;
                    if let (Some(sum), Some(row)) =
                        (&old.bed_checksum, self.bed_row_from_result(&old))
                    {
                        prepared.push((job.job_key.clone(), row, sum.clone()));
                    }
                    continue;
                }
            }
            let outcome = self.run_job(job, threads, &shutdown, &runtime, &prepared, log)?;
            match outcome.outcome.as_str() {
                "done" => report.done += 1,
                "failed" => report.failed += 1,
                _ => report.interrupted += 1,
            }
            if let (Some(sum), Some(row)) =
                (&outcome.bed_checksum, self.bed_row_from_result(&outcome))
            {
                prepared.push((job.job_key.clone(), row, sum.clone()));
            }
        }
        runtime.shutdown_timeout(std::time::Duration::from_secs(2));
        let marker = TaskMarker {
            manifest_id: self.manifest.manifest_id.clone(),
            task: self.task.index,
            host: host_name(),
            jobs_done: report.done + report.skipped,
            jobs_failed: report.failed,
            interrupted: shutdown.load(Ordering::SeqCst),
            wall_seconds: started.elapsed().as_secs_f64(),
        };
        write_json(
            &self
                .work
                .marker(&self.manifest.manifest_id, self.task.index),
            &marker,
        )
        .map_err(|e| format!("cannot write the task marker: {e}"))?;
        Ok(report)
    }

    /// The `beds` row a finished bed job's result file holds.
    fn bed_row_from_result(&self, record: &Completion) -> Option<RowJson> {
        if record.outcome != "done" || record.bed_file.is_none() {
            return None;
        }
        let db = Db::open_read_only(&self.work.resolve(&record.result_file)).ok()?;
        db.row_json("beds", "bed_key", &record.job_key)
            .ok()
            .flatten()
    }

    /// The bed a job starts from: its file (checksum verified) and its `beds` row.
    fn bed_for(
        &self,
        job: &ManifestJob,
        prepared: &[(String, RowJson, String)],
    ) -> Result<Option<(PathBuf, RowJson, RowJson)>, String> {
        let Some(bed) = &job.bed else { return Ok(None) };
        let file = self.work.resolve(&bed.file);
        let (row, checksum) = match (&bed.bed_row, &bed.checksum) {
            (Some(row), Some(sum)) => (row.clone(), sum.clone()),
            _ => {
                let found = prepared
                    .iter()
                    .find(|(k, _, _)| *k == bed.bed_key)
                    .map(|(_, r, s)| (r.clone(), s.clone()))
                    .or_else(|| {
                        let attempt = bed.prepared_attempt?;
                        let record: Completion = read_json(
                            &self.work.completion(&bed.bed_key, attempt),
                            MAX_RECORD_BYTES,
                        )
                        .ok()?;
                        let row = self.bed_row_from_result(&record)?;
                        Some((row, record.bed_checksum?))
                    });
                found.ok_or_else(|| {
                    format!(
                        "its bed {} was not prepared (the task preparing it failed or has not run)",
                        bed.bed_key
                    )
                })?
            }
        };
        let actual =
            file_checksum(&file).map_err(|e| format!("its bed {}: {e}", file.display()))?;
        if actual != checksum {
            return Err(format!(
                "its bed {} does not match its checksum (copy damaged?)",
                file.display()
            ));
        }
        let mut row = row;
        row.insert("path".into(), file.display().to_string().into());
        Ok(Some((file, bed.job_row.clone(), row)))
    }

    /// Builds the job's scratch database, runs it, and sends its result home.
    fn run_job(
        &self,
        job: &ManifestJob,
        threads: usize,
        shutdown: &Arc<AtomicBool>,
        runtime: &tokio::runtime::Runtime,
        prepared: &[(String, RowJson, String)],
        log: &(dyn Fn(String) + Sync),
    ) -> Result<Completion, String> {
        let started = Instant::now();
        let scratch_dir = std::env::temp_dir().join(format!(
            "kphi-{}-{}-{}",
            self.manifest.manifest_id,
            self.task.index,
            std::process::id()
        ));
        let _ = std::fs::remove_dir_all(&scratch_dir);
        std::fs::create_dir_all(&scratch_dir)
            .map_err(|e| format!("cannot create {}: {e}", scratch_dir.display()))?;
        let scratch_path = scratch_dir.join(format!("{}.sqlite", job.job_key));
        let db_error = |e: crate::db::DbError| format!("scratch database: {e}");
        let mut db = Db::open(&scratch_path).map_err(db_error)?;
        let ckpt_dir = self.work.checkpoints(&job.job_key);
        std::fs::create_dir_all(&ckpt_dir).map_err(|e| format!("{}: {e}", ckpt_dir.display()))?;
        let bed = self.bed_for(job, prepared);
        let mut row = job.job_row.clone();
        for (column, value) in [
            ("state", "queued".into()),
            ("attempts", (job.attempt - 1).into()),
            ("lease_owner", serde_json::Value::Null),
            ("heartbeat_at", serde_json::Value::Null),
            ("derived_from", serde_json::Value::Null),
            ("counted_failures", 0.into()),
            ("last_error", serde_json::Value::Null),
        ] {
            row.insert(column.into(), value);
        }
        let bed_error = match &bed {
            Ok(Some((_, bed_job, bed_row))) => {
                let mut bed_job = bed_job.clone();
                for (c, v) in [
                    ("state", "done".into()),
                    ("lease_owner", serde_json::Value::Null),
                    ("derived_from", serde_json::Value::Null),
                ] {
                    bed_job.insert(c.into(), v);
                }
                db.insert_row_json("jobs", &bed_job).map_err(db_error)?;
                db.insert_row_json("beds", bed_row).map_err(db_error)?;
                None
            }
            Ok(None) => None,
            Err(e) => Some(e.clone()),
        };
        db.insert_row_json("jobs", &row).map_err(db_error)?;
        if let Some(checkpoint) = newest_checkpoint(&ckpt_dir, &job.job_key) {
            let mut ckpt = RowJson::new();
            ckpt.insert("job_key".into(), job.job_key.clone().into());
            ckpt.insert("path".into(), checkpoint.display().to_string().into());
            ckpt.insert("phase".into(), "unknown".into());
            ckpt.insert("step".into(), 0.into());
            ckpt.insert("model_version".into(), crate::dem::MODEL_VERSION.into());
            ckpt.insert("written_at".into(), 0.into());
            db.insert_row_json("checkpoints", &ckpt).map_err(db_error)?;
            log(format!(
                "{}: resuming from {}",
                job.job_key,
                checkpoint.display()
            ));
        }
        if let Some(error) = &bed_error {
            // The job cannot start: its attempt fails here, with the reason, like any other.
            db.fail_unstarted(&job.job_key, job.attempt, error, crate::dem::MODEL_VERSION)
                .map_err(db_error)?;
        } else {
            self.schedule(
                db,
                &scratch_path,
                &ckpt_dir,
                threads,
                shutdown,
                runtime,
                log,
            )?;
        }
        let record = self.send_home(job, &scratch_path, started)?;
        write_json(&self.work.completion(&job.job_key, job.attempt), &record)
            .map_err(|e| format!("cannot write the completion record: {e}"))?;
        let _ = std::fs::remove_dir_all(&scratch_dir);
        // A finished job's checkpoint folder is empty (its checkpoints were removed): drop it.
        let _ = std::fs::remove_dir(&ckpt_dir);
        log(format!(
            "{} attempt {}: {}{}",
            job.job_key,
            job.attempt,
            record.outcome,
            record
                .error
                .as_deref()
                .map(|e| format!(" ({e})"))
                .unwrap_or_default()
        ));
        Ok(record)
    }

    /// The scratch database, compacted, becomes the job's result file (temporary name, synced,
    /// renamed); the completion record that names it is returned (written by the caller).
    fn send_home(
        &self,
        job: &ManifestJob,
        scratch_path: &Path,
        started: Instant,
    ) -> Result<Completion, String> {
        let db_error = |e: crate::db::DbError| format!("scratch database: {e}");
        let db = Db::open(scratch_path).map_err(db_error)?;
        let ended = db.scratch_outcome(&job.job_key).map_err(db_error)?;
        let outcome = match ended.state {
            JobState::Done => "done",
            JobState::Failed => "failed",
            _ => "interrupted",
        };
        let result = self.work.result(&job.job_key, job.attempt);
        let tmp = result.with_extension(format!("sqlite.tmp-{}", std::process::id()));
        let _ = std::fs::remove_file(&tmp);
        if let Some(dir) = result.parent() {
            std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        }
        db.copy_into(&tmp).map_err(db_error)?;
        drop(db);
        std::fs::File::open(&tmp)
            .and_then(|f| f.sync_all())
            .map_err(|e| format!("{}: {e}", tmp.display()))?;
        let checksum = file_checksum(&tmp).map_err(|e| format!("{}: {e}", tmp.display()))?;
        let bytes = std::fs::metadata(&tmp).map(|m| m.len()).unwrap_or(0);
        std::fs::rename(&tmp, &result).map_err(|e| format!("{}: {e}", result.display()))?;
        let bed_file =
            (job.kind == "bed" && outcome == "done").then(|| self.work.bed(&job.job_key));
        let bed_checksum = match &bed_file {
            Some(f) => Some(file_checksum(f).map_err(|e| format!("{}: {e}", f.display()))?),
            None => None,
        };
        Ok(Completion {
            format: FORMAT,
            manifest_id: self.manifest.manifest_id.clone(),
            task: self.task.index,
            job_key: job.job_key.clone(),
            attempt: job.attempt,
            outcome: outcome.into(),
            error: ended.last_error.filter(|_| outcome == "failed"),
            result_file: self.work.relative(&result),
            result_checksum: checksum,
            result_bytes: bytes,
            bed_file: bed_file.map(|f| self.work.relative(&f)),
            bed_checksum,
            binary_hash: self.manifest.binary_hash.clone(),
            cpu_level: self.manifest.cpu_level.clone(),
            host: host_name(),
            slurm_job_id: std::env::var("SLURM_JOB_ID").ok(),
            restart_count: std::env::var("SLURM_RESTART_COUNT")
                .ok()
                .and_then(|v| v.parse().ok())
                .unwrap_or(0),
            wall_seconds: started.elapsed().as_secs_f64(),
        })
    }

    /// The ordinary scheduler on the scratch database: one worker, no retries inside the task
    /// (a failure goes home and `kphi slurm resubmit` decides).
    #[allow(clippy::too_many_arguments)]
    fn schedule(
        &self,
        db: Db,
        scratch_path: &Path,
        ckpt_dir: &Path,
        threads: usize,
        shutdown: &Arc<AtomicBool>,
        runtime: &tokio::runtime::Runtime,
        log: &(dyn Fn(String) + Sync),
    ) -> Result<(), String> {
        let mut options = SchedulerOptions::new(ckpt_dir.to_path_buf());
        options.bed_dir = self.work.0.join("beds");
        options.workers = 1;
        options.cores = threads.max(1);
        options.max_counted_failures = 1;
        options.worker_name = format!(
            "slurm:{}_{}@{}",
            std::env::var("SLURM_ARRAY_JOB_ID").unwrap_or_else(|_| "local".into()),
            self.task.index,
            host_name()
        );
        std::fs::create_dir_all(&options.bed_dir)
            .map_err(|e| format!("{}: {e}", options.bed_dir.display()))?;
        let (sender, mut receiver) = tokio::sync::mpsc::unbounded_channel();
        let scheduler = Scheduler::new(
            Arc::new(Mutex::new(db)),
            Arc::new(DemExecutor {
                checkpoint_interval: std::time::Duration::from_secs_f64(
                    self.manifest.checkpoint_interval_s,
                ),
                store_field_grids: self.manifest.field_grids,
                field_sensitivity: self.manifest.field_sensitivity,
            }),
            Arc::new(DatabaseClock),
            options,
            sender,
        );
        let flag = scheduler.shutdown_flag();
        let watched = shutdown.clone();
        let result = runtime.block_on(async move {
            let watcher = tokio::spawn(async move {
                loop {
                    if watched.load(Ordering::SeqCst) {
                        flag.store(true, Ordering::SeqCst);
                        return;
                    }
                    tokio::time::sleep(std::time::Duration::from_millis(100)).await;
                }
            });
            let run = scheduler.run().await;
            watcher.abort();
            drop(scheduler);
            run
        });
        while let Ok(event) = receiver.try_recv() {
            match event {
                Event::JobStarted {
                    job_key,
                    kind,
                    attempt,
                    threads,
                    ..
                } => log(format!(
                    "start {kind} {job_key} attempt {attempt} ({threads} thread(s))"
                )),
                Event::Log(text) => log(text),
                _ => {}
            }
        }
        result.map_err(|e| format!("scratch database {}: {e}", scratch_path.display()))?;
        Ok(())
    }
}

/// The newest checkpoint of a job in its checkpoint folder (`<job_key>-a<N>.ckpt`, largest N).
fn newest_checkpoint(dir: &Path, job_key: &str) -> Option<PathBuf> {
    let prefix = format!("{job_key}-a");
    std::fs::read_dir(dir)
        .ok()?
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let n: u64 = name
                .strip_prefix(&prefix)?
                .strip_suffix(".ckpt")?
                .parse()
                .ok()?;
            Some((n, e.path()))
        })
        .max_by_key(|(n, _)| *n)
        .map(|(_, p)| p)
}
