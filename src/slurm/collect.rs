//! `kphi slurm collect` and the reconciliation behind `status` and `wait`: where the main
//! database lives, read each dispatched attempt's completion record, validate its result file
//! (size, checksum, manifest, job identity) and ingest it; for attempts without a record ask
//! Slurm (`squeue`, then `scontrol`, then `sacct`) whether their task still exists, and return
//! the jobs of a task that is gone to the queue as `lost`. Idempotent: an attempt is ingested
//! once, a second collection changes nothing.

use super::commands::{is_terminal, SlurmCommands};
use super::manifest::*;
use crate::db::{Db, DispatchedAttempt, IngestReport, ResultFile};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// What one collection did.
#[derive(Clone, Debug, Default)]
pub struct CollectReport {
    pub ingested: Vec<(String, i64, IngestReport)>,
    /// Result files refused (nothing of them was stored), with the reason.
    pub rejected: Vec<(PathBuf, String)>,
    /// Attempts whose task is gone without a record: (job, attempt, Slurm state).
    pub lost: Vec<(String, i64, String)>,
    /// Attempts still out (their task pending or running).
    pub waiting: Vec<(String, i64, String)>,
    /// Manifests whose array id was found again by job name.
    pub reattached: Vec<(String, String)>,
    /// Manifests never submitted: their jobs were queued again.
    pub abandoned: Vec<String>,
}

impl CollectReport {
    pub fn open(&self) -> usize {
        self.waiting.len()
    }
}

/// How long a manifest may wait for its array id before it is taken as never submitted.
const PENDING_MANIFEST_GRACE_S: f64 = 120.0;

/// Validates a completion record against its dispatch, and its result file against the record.
fn validate(
    record_path: &Path,
    d: &DispatchedAttempt,
    work: &WorkDir,
) -> Result<(Completion, PathBuf), String> {
    let record: Completion = read_json(record_path, MAX_RECORD_BYTES)?;
    if record.format != FORMAT {
        return Err(format!(
            "completion format {}, expected {FORMAT}",
            record.format
        ));
    }
    if record.job_key != d.job_key
        || record.attempt != d.attempt
        || record.manifest_id != d.manifest_id
    {
        return Err(format!(
            "the record is for {}.{} of manifest {}, its dispatch is {}.{} of {}",
            record.job_key, record.attempt, record.manifest_id, d.job_key, d.attempt, d.manifest_id
        ));
    }
    let result = work.resolve(&record.result_file);
    if result.parent() != Some(work.0.join("results").as_path()) {
        return Err(format!(
            "result file {} lies outside results/",
            record.result_file
        ));
    }
    let size = std::fs::metadata(&result)
        .map_err(|e| format!("{}: {e}", result.display()))?
        .len();
    if size > MAX_RESULT_BYTES || size != record.result_bytes {
        return Err(format!(
            "{}: {size} bytes, the record says {} (limit {MAX_RESULT_BYTES})",
            result.display(),
            record.result_bytes
        ));
    }
    let sum = file_checksum(&result).map_err(|e| format!("{}: {e}", result.display()))?;
    if sum != record.result_checksum {
        return Err(format!(
            "{}: checksum mismatch (file damaged or changed)",
            result.display()
        ));
    }
    Ok((record, result))
}

/// Brings a prepared bed home beside the database (checksum verified); returns its path. A
/// different file already at the usual place (the bed was prepared here meanwhile) is never
/// overwritten: the cluster's copy then goes beside it under its attempt number.
fn bring_bed_home(
    record: &Completion,
    work: &WorkDir,
    bed_dir: &Path,
) -> Result<Option<PathBuf>, String> {
    let (Some(file), Some(sum)) = (&record.bed_file, &record.bed_checksum) else {
        return Ok(None);
    };
    let from = work.resolve(file);
    let usual = bed_dir.join(format!("{}.bed", record.job_key));
    let to = match file_checksum(&usual) {
        Ok(existing) if existing == *sum => return Ok(Some(usual)),
        Ok(_) => bed_dir.join(format!("{}.{}.bed", record.job_key, record.attempt)),
        Err(_) => usual,
    };
    if file_checksum(&to).ok().as_deref() == Some(sum.as_str()) {
        return Ok(Some(to));
    }
    std::fs::create_dir_all(bed_dir).map_err(|e| format!("{}: {e}", bed_dir.display()))?;
    let tmp = bed_dir.join(format!(
        ".{}.bed.tmp-{}",
        record.job_key,
        std::process::id()
    ));
    std::fs::copy(&from, &tmp).map_err(|e| format!("{}: {e}", from.display()))?;
    if file_checksum(&tmp).map_err(|e| e.to_string())? != *sum {
        let _ = std::fs::remove_file(&tmp);
        return Err(format!(
            "{}: the bed does not match its checksum",
            from.display()
        ));
    }
    std::fs::rename(&tmp, &to).map_err(|e| format!("{}: {e}", to.display()))?;
    Ok(Some(to))
}

/// Collects every record that has arrived; with `reconcile`, also asks Slurm about the rest.
pub fn collect(
    db: &mut Db,
    campaign: Option<&str>,
    bed_dir: &Path,
    commands: &SlurmCommands,
    reconcile: bool,
) -> Result<CollectReport, String> {
    let e = |e: crate::db::DbError| e.to_string();
    let mut report = CollectReport::default();
    if reconcile {
        reattach(db, campaign, commands, &mut report)?;
    }
    let open = db.open_dispatches(campaign).map_err(e)?;
    // Slurm's view of each array, asked once per collection, before the records are read: a
    // task writes its records before it ends, so a task seen gone whose record is still missing
    // really left none.
    let mut states: HashMap<String, Vec<(i64, String)>> = HashMap::new();
    if reconcile {
        for d in &open {
            if let Some(id) = &d.array_id {
                if !states.contains_key(id) {
                    let s = commands.array_states(id)?;
                    states.insert(id.clone(), s);
                }
            }
        }
    }
    for d in &open {
        let work = WorkDir(PathBuf::from(&d.work_dir));
        let record_path = work.completion(&d.job_key, d.attempt);
        if record_path.exists() {
            match validate(&record_path, d, &work) {
                Ok((record, result)) => {
                    let home = match bring_bed_home(&record, &work, bed_dir) {
                        Ok(home) => home,
                        Err(why) => {
                            report.rejected.push((result, why));
                            continue;
                        }
                    };
                    let now = db.now().map_err(e)?;
                    let same_build = binary_hash().ok().as_deref()
                        == Some(record.binary_hash.as_str())
                        && record.cpu_level == cpu_level_name(&build_cpu_features());
                    let home = home.as_ref().map(|p| p.display().to_string());
                    let file = ResultFile {
                        path: &result,
                        job_key: &d.job_key,
                        attempt: d.attempt,
                        checksum: &record.result_checksum,
                        home_bed_path: home.as_deref(),
                        same_build,
                    };
                    match db.ingest_result(&file, now) {
                        Ok(outcome) => {
                            report
                                .ingested
                                .push((d.job_key.clone(), d.attempt, outcome))
                        }
                        Err(why) => report.rejected.push((result, why.to_string())),
                    }
                }
                Err(why) => report.rejected.push((record_path, why)),
            }
            continue;
        }
        if d.closed {
            continue;
        }
        let Some(array) = &d.array_id else {
            report
                .waiting
                .push((d.job_key.clone(), d.attempt, "NOT_YET_SUBMITTED".into()));
            continue;
        };
        if !reconcile {
            report
                .waiting
                .push((d.job_key.clone(), d.attempt, "?".into()));
            continue;
        }
        let listed = states.get(array).and_then(|s| {
            s.iter()
                .find(|(t, _)| *t == d.task)
                .map(|(_, st)| st.clone())
        });
        let state = match listed {
            Some(s) if !is_terminal(&s) => {
                report.waiting.push((d.job_key.clone(), d.attempt, s));
                continue;
            }
            Some(s) => s,
            None => commands
                .task_state(array, d.task)
                .unwrap_or_else(|| "GONE".into()),
        };
        if !is_terminal(&state) && state != "GONE" {
            report.waiting.push((d.job_key.clone(), d.attempt, state));
            continue;
        }
        if record_path.exists() {
            // Written between our look at Slurm and now: the next collection takes it.
            report.waiting.push((d.job_key.clone(), d.attempt, state));
            continue;
        }
        let death = matches!(state.as_str(), "TIMEOUT" | "OUT_OF_MEMORY");
        let now = db.now().map_err(e)?;
        if db
            .close_lost_dispatch(&d.job_key, d.attempt, &state, death, now)
            .map_err(e)?
        {
            report.lost.push((d.job_key.clone(), d.attempt, state));
        }
    }
    Ok(report)
}

/// Manifests without an array id: found again by job name, or (after a grace period) given up.
fn reattach(
    db: &mut Db,
    campaign: Option<&str>,
    commands: &SlurmCommands,
    report: &mut CollectReport,
) -> Result<(), String> {
    let e = |e: crate::db::DbError| e.to_string();
    for (manifest_id, array_id, _, manifest) in db.slurm_manifests(campaign).map_err(e)? {
        if array_id.is_some() {
            continue;
        }
        let now = db.now().map_err(e)?;
        match commands.find_by_name(&format!("kphi-{manifest_id}")) {
            Some(id) => {
                db.set_array_id(&manifest_id, &id, now).map_err(e)?;
                report.reattached.push((manifest_id, id));
            }
            None => {
                let age = read_json::<Manifest>(Path::new(&manifest), 256 << 20)
                    .map(|m| now - m.created_at)
                    .unwrap_or(f64::INFINITY);
                if age > PENDING_MANIFEST_GRACE_S {
                    db.abandon_manifest(
                        &manifest_id,
                        "never reached Slurm (no array of its name)",
                        now,
                    )
                    .map_err(e)?;
                    report.abandoned.push(manifest_id);
                }
            }
        }
    }
    Ok(())
}

/// Dispatched attempts with no completion record yet whose task may still write one (pending,
/// running, or unknown to a Slurm that cannot be asked): what `wait --no-collect` waits for.
pub fn unrecorded(
    db: &Db,
    campaign: Option<&str>,
    commands: &SlurmCommands,
) -> Result<usize, String> {
    let open = db.open_dispatches(campaign).map_err(|e| e.to_string())?;
    let mut states: HashMap<String, Vec<(i64, String)>> = HashMap::new();
    let mut out = 0;
    for d in open.iter().filter(|d| !d.closed) {
        let work = WorkDir(PathBuf::from(&d.work_dir));
        if work.completion(&d.job_key, d.attempt).exists() {
            continue;
        }
        let Some(array) = d.array_id.as_ref().filter(|a| !a.is_empty()) else {
            out += 1;
            continue;
        };
        if !states.contains_key(array) {
            states.insert(array.clone(), commands.array_states(array)?);
        }
        let state = states[array]
            .iter()
            .find(|(t, _)| *t == d.task)
            .map(|(_, s)| s.clone());
        // A task Slurm no longer lists, or lists as ended, will write nothing more.
        if state.is_some_and(|s| !is_terminal(&s)) {
            out += 1;
        }
    }
    Ok(out)
}
