//! `kphi slurm submit`: the queued jobs of a campaign → tasks (by the cost model) → one
//! manifest and sbatch script per array, the binary and the done beds copied into the work
//! directory, the jobs `running` under `external:slurm:` leases, the arrays submitted. A
//! failure between writing a manifest and recording its array id is reconciled later by the
//! array's job name (`kphi-<manifest id>`).

use super::commands::{render_script, ScriptSettings, SlurmConfig};
use super::manifest::*;
use super::plan::{auto_memory, auto_time_limit, pack, PlanJob};
use super::site::{Limit, SiteSettings};
use crate::db::{Db, DispatchCandidate, JobKind, JobState};
use crate::pipeline::cost::CostModel;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// What to submit and how.
pub struct SubmitRequest<'a> {
    pub campaign: Option<&'a str>,
    /// Only these jobs (a resubmission); else every queued job of the campaign.
    pub only: Option<Vec<String>>,
    pub site: &'a SiteSettings,
    pub work_dir: PathBuf,
    pub dry_run: bool,
    pub field_grids: bool,
    pub field_sensitivity: bool,
    /// Per job, the least time or memory limit its task gets (a resubmission after TIMEOUT or
    /// OUT_OF_MEMORY is granted twice the last limit, once).
    pub min_time: HashMap<String, f64>,
    pub min_mem: HashMap<String, i64>,
}

/// One array as planned (and, unless a dry run, submitted).
#[derive(Clone, Debug)]
pub struct ArrayPlan {
    pub manifest_id: String,
    pub manifest_path: PathBuf,
    pub script_path: PathBuf,
    pub script: String,
    pub tasks: usize,
    pub jobs: usize,
    pub depends_on: Vec<String>,
    pub array_id: Option<String>,
    pub longest_time_s: f64,
    pub largest_mem: i64,
    pub predicted_seconds: f64,
}

#[derive(Clone, Debug, Default)]
pub struct SubmitReport {
    pub arrays: Vec<ArrayPlan>,
    /// Jobs left out, and why.
    pub skipped: Vec<(String, String)>,
    pub slurm_config: Option<SlurmConfig>,
    /// Some predictions used default rates (nothing like them recorded yet).
    pub uses_default_rates: bool,
}

fn predicted(model: &CostModel, c: &DispatchCandidate, defaults: &mut bool) -> f64 {
    match model.predict(c.kind.as_str(), &c.params_json) {
        Some(p) => {
            *defaults |= p.uses_defaults;
            p.seconds()
        }
        None => {
            *defaults = true;
            c.estimated_cost / 3.0e6
        }
    }
}

fn new_manifest_id(campaign: Option<&str>, keys: &[&str], part: usize) -> String {
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0);
    let mut hasher = blake3::Hasher::new();
    hasher.update(&now.to_le_bytes());
    hasher.update(&std::process::id().to_le_bytes());
    for k in keys {
        hasher.update(k.as_bytes());
    }
    let stem: String = campaign
        .unwrap_or("all")
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' {
                c
            } else {
                '-'
            }
        })
        .take(24)
        .collect();
    format!("{stem}-{}-{part}", &hasher.finalize().to_hex()[..8])
}

/// Copies `from` to `to` (temporary name, then rename) unless `to` already has `checksum`.
fn copy_checked(from: &Path, to: &Path, checksum: &str) -> Result<(), String> {
    if file_checksum(to).ok().as_deref() == Some(checksum) {
        return Ok(());
    }
    let dir = to.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let tmp = dir.join(format!(
        ".{}.tmp-{}",
        to.file_name().unwrap_or_default().to_string_lossy(),
        std::process::id()
    ));
    std::fs::copy(from, &tmp)
        .map_err(|e| format!("copying {} to {}: {e}", from.display(), tmp.display()))?;
    let copied = file_checksum(&tmp).map_err(|e| format!("{}: {e}", tmp.display()))?;
    if copied != checksum {
        let _ = std::fs::remove_file(&tmp);
        return Err(format!(
            "the copy of {} does not match its checksum",
            from.display()
        ));
    }
    std::fs::rename(&tmp, to).map_err(|e| format!("{}: {e}", to.display()))
}

/// The candidates that can go now; the others with the reason.
fn choose(candidates: &[DispatchCandidate]) -> (Vec<DispatchCandidate>, Vec<(String, String)>) {
    let queued_beds: Vec<&str> = candidates
        .iter()
        .filter(|c| c.kind == JobKind::Bed)
        .map(|c| c.job_key.as_str())
        .collect();
    let (mut chosen, mut skipped) = (Vec::new(), Vec::new());
    for c in candidates {
        let why = match (&c.bed_key, c.bed_state) {
            (None, _) => None,
            (Some(_), Some(JobState::Done)) => match &c.bed_path {
                Some(p) if Path::new(p).exists() => None,
                _ => Some("its bed's file is missing here (`kphi db check`)".to_string()),
            },
            (Some(b), Some(JobState::Queued)) if queued_beds.contains(&b.as_str()) => None,
            (Some(b), state) => Some(format!(
                "its bed {b} is {} (submit again once it is done)",
                state.map(|s| s.as_str()).unwrap_or("missing")
            )),
        };
        match why {
            Some(why) => skipped.push((c.job_key.clone(), why)),
            None => chosen.push(c.clone()),
        }
    }
    (chosen, skipped)
}

/// What every manifest of one submission shares.
struct Common<'a> {
    request: &'a SubmitRequest<'a>,
    chosen: &'a [DispatchCandidate],
    seconds: &'a [f64],
    work: WorkDir,
    hash: String,
    binary: PathBuf,
    config: SlurmConfig,
    /// The attempt each chosen job is dispatched at.
    attempt_of: HashMap<String, i64>,
}

impl Common<'_> {
    fn manifest_job(&self, db: &Db, i: usize) -> Result<ManifestJob, String> {
        let e = |e: crate::db::DbError| e.to_string();
        let c = &self.chosen[i];
        let job_row = db
            .row_json("jobs", "job_key", &c.job_key)
            .map_err(e)?
            .ok_or("job vanished")?;
        let bed = match &c.bed_key {
            None => None,
            Some(b) => {
                let bed_job = db
                    .row_json("jobs", "job_key", b)
                    .map_err(e)?
                    .ok_or("bed vanished")?;
                let done = c.bed_state == Some(JobState::Done);
                let (bed_row, checksum) = if done {
                    let source = c.bed_path.as_deref().unwrap_or_default();
                    let sum =
                        file_checksum(Path::new(source)).map_err(|e| format!("{source}: {e}"))?;
                    (db.row_json("beds", "bed_key", b).map_err(e)?, Some(sum))
                } else {
                    (None, None)
                };
                Some(ManifestBed {
                    bed_key: b.clone(),
                    file: self.work.relative(&self.work.bed(b)),
                    checksum,
                    job_row: bed_job,
                    bed_row,
                    prepared_attempt: (!done)
                        .then(|| self.attempt_of.get(b.as_str()).copied())
                        .flatten(),
                })
            }
        };
        Ok(ManifestJob {
            job_key: c.job_key.clone(),
            kind: c.kind.as_str().into(),
            attempt: c.attempts + 1,
            params_json: c.params_json.clone(),
            predicted_seconds: self.seconds[i],
            job_row,
            bed,
        })
    }

    /// A task's time and memory limits: the site's or the automatic ones, at least what a
    /// resubmission was granted.
    fn limits(&self, members: &[usize]) -> (f64, i64) {
        let (site, request) = (self.request.site, self.request);
        let predicted: f64 = members.iter().map(|&i| self.seconds[i]).sum();
        let key = |i: usize| &self.chosen[i].job_key;
        let least_time = members
            .iter()
            .filter_map(|&i| request.min_time.get(key(i)))
            .fold(0.0_f64, |a, b| a.max(*b));
        let least_mem = members
            .iter()
            .filter_map(|&i| request.min_mem.get(key(i)))
            .fold(0_i64, |a, b| a.max(*b));
        let time = match site.time {
            Limit::Auto => auto_time_limit(predicted),
            Limit::Fixed(t) => t,
        }
        .max(least_time);
        let largest = members
            .iter()
            .map(|&i| self.chosen[i].estimated_memory)
            .max()
            .unwrap_or(0);
        let mem = match site.mem {
            Limit::Auto => auto_memory(largest),
            Limit::Fixed(m) => m,
        }
        .max(least_mem);
        (time, mem)
    }

    fn manifest(
        &self,
        db: &Db,
        part: usize,
        tasks: &[Vec<usize>],
        depends_on: Vec<String>,
    ) -> Result<Manifest, String> {
        let e = |e: crate::db::DbError| e.to_string();
        let keys: Vec<&str> = tasks
            .iter()
            .flatten()
            .map(|&i| self.chosen[i].job_key.as_str())
            .collect();
        let mut manifest_tasks = Vec::new();
        for (index, members) in tasks.iter().enumerate() {
            let jobs = members
                .iter()
                .map(|&i| self.manifest_job(db, i))
                .collect::<Result<Vec<_>, _>>()?;
            let (time_limit_s, mem_bytes) = self.limits(members);
            manifest_tasks.push(Task {
                index,
                predicted_seconds: members.iter().map(|&i| self.seconds[i]).sum(),
                time_limit_s,
                mem_bytes,
                jobs,
            });
        }
        let features = build_cpu_features();
        Ok(Manifest {
            format: FORMAT,
            manifest_id: new_manifest_id(self.request.campaign, &keys, part),
            campaign: self.request.campaign.map(str::to_string),
            created_at: db.now().map_err(e)?,
            kphi_version: env!("CARGO_PKG_VERSION").into(),
            binary_hash: self.hash.clone(),
            binary: self.work.relative(&self.binary),
            cpu_level: cpu_level_name(&features),
            cpu_features: features,
            model_version: crate::dem::MODEL_VERSION.into(),
            schema_version: db.schema_version().map_err(e)?,
            cpus_per_task: self.request.site.cpus_per_task,
            checkpoint_interval_s: self.request.site.checkpoint_interval_s,
            kill_wait_s: self.config.kill_wait_s,
            depends_on,
            field_grids: self.request.field_grids,
            field_sensitivity: self.request.field_sensitivity,
            tasks: manifest_tasks,
        })
    }

    /// The array's script and summary.
    fn array_plan(&self, manifest: &Manifest) -> ArrayPlan {
        let site = self.request.site;
        let longest = manifest
            .tasks
            .iter()
            .map(|t| t.time_limit_s)
            .fold(0.0, f64::max);
        let largest = manifest
            .tasks
            .iter()
            .map(|t| t.mem_bytes)
            .max()
            .unwrap_or(0);
        let script = render_script(&ScriptSettings {
            job_name: format!("kphi-{}", manifest.manifest_id),
            tasks: manifest.tasks.len(),
            throttle: site.throttle,
            time_limit_s: longest,
            mem_bytes: largest,
            cpus_per_task: site.cpus_per_task,
            partition: site.partition.as_deref(),
            account: site.account.as_deref(),
            qos: site.qos.as_deref(),
            extra: &site.sbatch_args,
            log_dir: &self.work.logs(),
            binary: &self.binary,
            manifest: &self.work.manifest(&manifest.manifest_id),
        });
        ArrayPlan {
            manifest_id: manifest.manifest_id.clone(),
            manifest_path: self.work.manifest(&manifest.manifest_id),
            script_path: self.work.script(&manifest.manifest_id),
            script,
            tasks: manifest.tasks.len(),
            jobs: manifest.tasks.iter().map(|t| t.jobs.len()).sum(),
            depends_on: manifest.depends_on.clone(),
            array_id: None,
            longest_time_s: longest,
            largest_mem: largest,
            predicted_seconds: manifest.tasks.iter().map(|t| t.predicted_seconds).sum(),
        }
    }
}

/// Plans, and unless `dry_run` writes and submits, the arrays for `request`.
pub fn submit(db: &mut Db, request: &SubmitRequest) -> Result<SubmitReport, String> {
    let e = |e: crate::db::DbError| e.to_string();
    let mut report = SubmitReport::default();
    let candidates = db
        .dispatch_candidates(request.campaign, request.only.as_deref())
        .map_err(e)?;
    let (chosen, skipped) = choose(&candidates);
    report.skipped = skipped;
    if chosen.is_empty() {
        return Ok(report);
    }
    let model = CostModel::fit(&db.cost_observations(500).map_err(e)?);
    let mut defaults = false;
    let seconds: Vec<f64> = chosen
        .iter()
        .map(|c| predicted(&model, c, &mut defaults))
        .collect();
    report.uses_default_rates = defaults;
    let plan_jobs: Vec<PlanJob> = chosen
        .iter()
        .zip(&seconds)
        .map(|(c, s)| PlanJob {
            job_key: c.job_key.clone(),
            bed_key: c.bed_key.clone(),
            is_bed: c.kind == JobKind::Bed,
            predicted_seconds: *s,
        })
        .collect();
    let plan = pack(&plan_jobs, request.site.jobs_per_task);
    let config = match (request.site.commands.config(), request.dry_run) {
        (Ok(c), _) => c,
        (Err(_), true) => SlurmConfig::default(),
        (Err(why), false) => return Err(format!("cannot read the site's limits: {why}")),
    };
    let total_tasks = plan.first.len() + plan.dependants.len();
    if total_tasks > config.max_job_count {
        return Err(format!(
            "{total_tasks} tasks exceed the site's MaxJobCount {}: use --jobs-per-task to pack more jobs a task",
            config.max_job_count
        ));
    }
    report.slurm_config = Some(config.clone());
    let work = WorkDir(request.work_dir.clone());
    let hash = binary_hash()?;
    let common = Common {
        request,
        chosen: &chosen,
        seconds: &seconds,
        binary: work.binary(&hash),
        work,
        hash,
        config: config.clone(),
        attempt_of: chosen
            .iter()
            .map(|c| (c.job_key.clone(), c.attempts + 1))
            .collect(),
    };
    // Arrays below MaxArraySize; the dependants' arrays wait for every first array.
    let chunk = config.max_array_size.max(1);
    let mut manifests = Vec::new();
    let mut first_ids: Vec<String> = Vec::new();
    for tasks in plan.first.chunks(chunk) {
        let m = common.manifest(db, manifests.len(), tasks, Vec::new())?;
        first_ids.push(m.manifest_id.clone());
        manifests.push(m);
    }
    for tasks in plan.dependants.chunks(chunk) {
        manifests.push(common.manifest(db, manifests.len(), tasks, first_ids.clone())?);
    }
    report.arrays = manifests.iter().map(|m| common.array_plan(m)).collect();
    if request.dry_run {
        return Ok(report);
    }
    write_work_files(&common.work, &common.binary, &common.hash, &chosen)?;
    let mut array_ids: HashMap<String, String> = HashMap::new();
    for (manifest, array) in manifests.iter().zip(report.arrays.iter_mut()) {
        dispatch_one(db, request, &common.work, manifest, array, &array_ids)?;
        array_ids.insert(
            manifest.manifest_id.clone(),
            array.array_id.clone().unwrap_or_default(),
        );
    }
    Ok(report)
}

/// The binary and the done beds, into the work directory.
fn write_work_files(
    work: &WorkDir,
    binary: &Path,
    hash: &str,
    chosen: &[DispatchCandidate],
) -> Result<(), String> {
    for dir in [
        "manifests",
        "scripts",
        "logs",
        "beds",
        "ckpt",
        "results",
        "done",
        "tasks",
        "bin",
    ] {
        std::fs::create_dir_all(work.0.join(dir))
            .map_err(|e| format!("{}: {e}", work.0.join(dir).display()))?;
    }
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    copy_checked(&exe, binary, hash)?;
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(binary, std::fs::Permissions::from_mode(0o755))
            .map_err(|e| e.to_string())?;
    }
    for c in chosen {
        if let (Some(bed), Some(JobState::Done), Some(path)) =
            (&c.bed_key, c.bed_state, &c.bed_path)
        {
            let sum = file_checksum(Path::new(path)).map_err(|e| format!("{path}: {e}"))?;
            copy_checked(Path::new(path), &work.bed(bed), &sum)?;
        }
    }
    Ok(())
}

/// One manifest: file, database record (jobs `running`), script, sbatch, array id.
fn dispatch_one(
    db: &mut Db,
    request: &SubmitRequest,
    work: &WorkDir,
    manifest: &Manifest,
    array: &mut ArrayPlan,
    array_ids: &HashMap<String, String>,
) -> Result<(), String> {
    let e = |e: crate::db::DbError| e.to_string();
    let path = work.manifest(&manifest.manifest_id);
    write_json(&path, manifest).map_err(|e| format!("{}: {e}", path.display()))?;
    let jobs: Vec<(String, i64, i64, f64, i64)> = manifest
        .tasks
        .iter()
        .flat_map(|t| {
            t.jobs.iter().map(move |j| {
                (
                    j.job_key.clone(),
                    j.attempt,
                    t.index as i64,
                    t.time_limit_s,
                    t.mem_bytes,
                )
            })
        })
        .collect();
    let now = db.now().map_err(e)?;
    let recorded = db.record_manifest(
        &manifest.manifest_id,
        request.campaign,
        &work.0.display().to_string(),
        &path.display().to_string(),
        &manifest.binary_hash,
        (!manifest.depends_on.is_empty())
            .then(|| manifest.depends_on.join(","))
            .as_deref(),
        manifest.tasks.len() as i64,
        &jobs,
        now,
    );
    if let Err(why) = recorded {
        let _ = std::fs::remove_file(&path);
        return Err(why.to_string());
    }
    std::fs::write(&array.script_path, &array.script)
        .map_err(|e| format!("{}: {e}", array.script_path.display()))?;
    let after: Vec<String> = manifest
        .depends_on
        .iter()
        .filter_map(|m| array_ids.get(m).cloned())
        .collect();
    match request.site.commands.submit(&array.script_path, &after) {
        Ok(id) => {
            db.set_array_id(&manifest.manifest_id, &id, db.now().map_err(e)?)
                .map_err(e)?;
            array.array_id = Some(id);
            Ok(())
        }
        Err(why) => {
            db.abandon_manifest(
                &manifest.manifest_id,
                &format!("sbatch refused the array: {why}"),
                db.now().map_err(e)?,
            )
            .map_err(e)?;
            Err(format!(
                "sbatch refused {}: {why}; its jobs are queued again",
                array.script_path.display()
            ))
        }
    }
}
