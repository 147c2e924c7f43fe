//! `kphi slurm …` and `kphi run-task`: settings resolved from the command line and the site
//! file, what was submitted, collected and reconciled, printed for the person at the terminal
//! (or, for `run-task`, into the task's Slurm log).

use super::args::{SlurmCommand, SlurmSubmitArgs, SlurmTarget};
use super::*;
use crate::slurm::collect::{collect, CollectReport};
use crate::slurm::site::{
    parse_jobs_per_task, parse_mem, parse_time, read_site_file, site_file, Limit, SiteSettings,
};
use crate::slurm::submit::{submit as slurm_submit, SubmitRequest};
use std::collections::HashMap;

fn site_for(explicit: Option<&Path>, db_path: &Path) -> Result<SiteSettings, UsageError> {
    match site_file(explicit, db_path) {
        Some(path) => read_site_file(&path).map_err(UsageError),
        None => Ok(SiteSettings::default()),
    }
}

/// The site file, overridden by the command line.
fn resolve(args: &SlurmSubmitArgs, db_path: &Path) -> Result<SiteSettings, UsageError> {
    let mut site = site_for(args.site.as_deref(), db_path)?;
    let flag = |name: &str, e: String| UsageError(format!("--{name}: {e}"));
    if let Some(v) = &args.partition {
        site.partition = Some(v.clone());
    }
    if let Some(v) = &args.account {
        site.account = Some(v.clone());
    }
    if let Some(v) = &args.qos {
        site.qos = Some(v.clone());
    }
    if let Some(v) = &args.time {
        site.time = parse_time(v).map_err(|e| flag("time", e))?;
    }
    if let Some(v) = &args.mem {
        site.mem = parse_mem(v).map_err(|e| flag("mem", e))?;
    }
    if let Some(v) = args.cpus_per_task {
        site.cpus_per_task = v as usize;
    }
    if let Some(v) = &args.jobs_per_task {
        site.jobs_per_task = parse_jobs_per_task(v).map_err(|e| flag("jobs-per-task", e))?;
    }
    if let Some(v) = args.throttle {
        site.throttle = Some(v as usize);
    }
    site.sbatch_args.extend(args.sbatch_args.iter().cloned());
    if let Some(v) = args.checkpoint_interval {
        if !(v > 0.0 && v <= 86_400.0) {
            return Err(flag(
                "checkpoint-interval",
                format!("{v}: must be in (0, 86400] seconds"),
            ));
        }
        site.checkpoint_interval_s = v;
    }
    if let Some(dir) = &args.work_dir {
        site.work_dir = Some(dir.clone());
    }
    Ok(site)
}

/// `<db>-slurm` beside the database, absolute.
fn default_work_dir(db_path: &Path) -> PathBuf {
    let checkpoints = checkpoint_dir(db_path);
    let name = checkpoints
        .file_name()
        .unwrap_or_default()
        .to_string_lossy()
        .replace("-checkpoints", "-slurm");
    checkpoints.with_file_name(name)
}

fn bed_dir(db_path: &Path) -> PathBuf {
    SchedulerOptions::new(checkpoint_dir(db_path)).bed_dir
}

fn absolute(path: &Path) -> PathBuf {
    if path.is_absolute() {
        path.to_path_buf()
    } else {
        std::env::current_dir()
            .map(|d| d.join(path))
            .unwrap_or_else(|_| path.to_path_buf())
    }
}

fn limit_text(limit: &Limit<f64>) -> String {
    match limit {
        Limit::Auto => "auto (predicted × 1.5 + 7 min)".into(),
        Limit::Fixed(t) => crate::slurm::plan::slurm_time(*t),
    }
}

/// The resolved settings of a dry run.
fn print_settings(site: &SiteSettings, work_dir: &Path) {
    println!(
        "settings{}:",
        site.source
            .as_ref()
            .map(|s| format!(" (site file {})", s.display()))
            .unwrap_or_default()
    );
    println!("  work dir        {}", work_dir.display());
    for (name, value) in [
        ("partition", &site.partition),
        ("account", &site.account),
        ("qos", &site.qos),
    ] {
        println!(
            "  {name:<15} {}",
            value.as_deref().unwrap_or("(site default)")
        );
    }
    println!("  time            {}", limit_text(&site.time));
    println!(
        "  mem             {}",
        match site.mem {
            Limit::Auto => "auto (largest job's estimate × 1.25 + 512 MiB)".into(),
            Limit::Fixed(m) => format!("{} MiB", m >> 20),
        }
    );
    println!("  cpus per task   {}", site.cpus_per_task);
    println!(
        "  jobs per task   {}",
        match site.jobs_per_task {
            crate::slurm::plan::JobsPerTask::Auto =>
                "auto (about 30 min of predicted work a task)".to_string(),
            crate::slurm::plan::JobsPerTask::Fixed(k) => k.to_string(),
        }
    );
    println!(
        "  throttle        {}",
        site.throttle
            .map(|t| t.to_string())
            .unwrap_or("none".into())
    );
    println!("  sbatch args     {:?}", site.sbatch_args);
    println!("  checkpoints     every {} s", site.checkpoint_interval_s);
}

fn submit_cmd(
    db_path: &Path,
    args: &SlurmSubmitArgs,
    only: Option<Vec<String>>,
    min_time: HashMap<String, f64>,
    min_mem: HashMap<String, i64>,
) -> anyhow::Result<i32> {
    let site = match resolve(args, db_path) {
        Ok(s) => s,
        Err(UsageError(msg)) => {
            eprintln!("error: {msg}");
            return Ok(2);
        }
    };
    let mut db = open_db(db_path)?;
    if let Some(c) = &args.campaign {
        if !db.campaign_exists(c)? {
            eprintln!("error: no campaign named {c} in {}", db_path.display());
            return Ok(2);
        }
    }
    let work_dir = absolute(
        &site
            .work_dir
            .clone()
            .unwrap_or_else(|| default_work_dir(db_path)),
    );
    if args.dry_run {
        print_settings(&site, &work_dir);
    }
    let request = SubmitRequest {
        campaign: args.campaign.as_deref(),
        only,
        site: &site,
        work_dir,
        dry_run: args.dry_run,
        field_grids: args.field_grids,
        field_sensitivity: args.field_sensitivity,
        min_time,
        min_mem,
    };
    let report = match slurm_submit(&mut db, &request) {
        Ok(r) => r,
        Err(why) => {
            eprintln!("error: {why}");
            return Ok(1);
        }
    };
    for (key, why) in &report.skipped {
        eprintln!("skipped {key}: {why}");
    }
    if report.arrays.is_empty() {
        println!(
            "nothing to submit: no queued job{}",
            args.campaign
                .as_ref()
                .map(|c| format!(" in campaign {c}"))
                .unwrap_or_default()
        );
        return Ok(0);
    }
    if let Some(config) = &report.slurm_config {
        if args.dry_run {
            println!(
                "  site limits     MaxArraySize {}, MaxJobCount {}, KillWait {} s",
                config.max_array_size, config.max_job_count, config.kill_wait_s
            );
        }
    }
    for array in &report.arrays {
        println!(
            "{} {}: {} jobs in {} tasks, predicted {} of work, time limit {} a task, {} MiB{}{}",
            if args.dry_run {
                "would submit"
            } else {
                "submitted"
            },
            array
                .array_id
                .as_ref()
                .map(|id| format!("array {id} (manifest {})", array.manifest_id))
                .unwrap_or(format!("manifest {}", array.manifest_id)),
            array.jobs,
            array.tasks,
            progress::format_seconds(array.predicted_seconds),
            crate::slurm::plan::slurm_time(array.longest_time_s),
            (array.largest_mem + (1 << 20) - 1) >> 20,
            if array.depends_on.is_empty() {
                String::new()
            } else {
                format!(", after {}", array.depends_on.join(", "))
            },
            if report.uses_default_rates {
                " (some rates are defaults: nothing like these jobs recorded yet)"
            } else {
                ""
            },
        );
        if args.dry_run {
            println!("--- {} ---\n{}", array.script_path.display(), array.script);
        }
    }
    if !args.dry_run {
        println!("`kphi slurm wait` collects the results as tasks finish (`kphi slurm status` shows where they are)");
    }
    Ok(0)
}

fn print_collect(report: &CollectReport) {
    use crate::db::IngestReport;
    for (key, attempt, outcome) in &report.ingested {
        let what = match outcome {
            IngestReport::Stored(state) => format!("stored ({state})"),
            IngestReport::DuplicateEqual => "duplicate of a done job, bitwise equal".into(),
            IngestReport::DuplicateDiffers(t) => format!(
                "DETERMINISM ERROR: a second result differs from the stored one in {}",
                t.join(", ")
            ),
            IngestReport::OtherBuildDiffers(t) => format!("warning: a second result from another binary or CPU level differs from the stored one in {}", t.join(", ")),
            IngestReport::AlreadyCollected => continue,
            IngestReport::Stale => "stale (the job moved on; ignored)".into(),
        };
        println!("{key} attempt {attempt}: {what}");
    }
    for (path, why) in &report.rejected {
        eprintln!("rejected {}: {why}", path.display());
    }
    for (key, attempt, state) in &report.lost {
        println!("{key} attempt {attempt}: its task ended {state} without a result; queued again (`kphi slurm resubmit --lost` or `--interrupted`)");
    }
    for (manifest, id) in &report.reattached {
        println!("manifest {manifest}: found as array {id}");
    }
    for manifest in &report.abandoned {
        println!("manifest {manifest}: never reached Slurm; its jobs are queued again");
    }
}

fn collect_cmd(
    db_path: &Path,
    campaign: Option<&str>,
    site: Option<&Path>,
    reconcile: bool,
) -> anyhow::Result<(i32, CollectReport)> {
    let site = match site_for(site, db_path) {
        Ok(s) => s,
        Err(UsageError(msg)) => {
            eprintln!("error: {msg}");
            return Ok((2, CollectReport::default()));
        }
    };
    let mut db = open_db(db_path)?;
    match collect(
        &mut db,
        campaign,
        &bed_dir(db_path),
        &site.commands,
        reconcile,
    ) {
        Ok(report) => {
            print_collect(&report);
            Ok((if report.rejected.is_empty() { 0 } else { 1 }, report))
        }
        Err(why) => {
            eprintln!("error: {why}");
            Ok((1, CollectReport::default()))
        }
    }
}

fn status_cmd(
    db_path: &Path,
    campaign: Option<String>,
    site: Option<PathBuf>,
) -> anyhow::Result<i32> {
    let (code, report) = collect_cmd(db_path, campaign.as_deref(), site.as_deref(), true)?;
    let mut by_state: std::collections::BTreeMap<&str, usize> = Default::default();
    for (_, _, state) in &report.waiting {
        *by_state.entry(state.as_str()).or_default() += 1;
    }
    if by_state.is_empty() {
        println!("no job is out on the cluster");
    } else {
        let parts: Vec<String> = by_state
            .iter()
            .map(|(s, n)| format!("{n} {}", s.to_lowercase()))
            .collect();
        println!("on the cluster: {}", parts.join(", "));
    }
    status(db_path, campaign.as_deref())?;
    Ok(code)
}

fn wait_cmd(
    db_path: &Path,
    campaign: Option<String>,
    site: Option<PathBuf>,
    interval: f64,
    timeout: Option<f64>,
    no_collect: bool,
) -> anyhow::Result<i32> {
    let started = std::time::Instant::now();
    loop {
        let out = if no_collect {
            match crate::slurm::collect::unrecorded(
                &open_db(db_path)?,
                campaign.as_deref(),
                &site_for(site.as_deref(), db_path)
                    .unwrap_or_default()
                    .commands,
            ) {
                Ok(n) => n,
                Err(why) => {
                    eprintln!("error: {why}");
                    return Ok(1);
                }
            }
        } else {
            let (code, report) = collect_cmd(db_path, campaign.as_deref(), site.as_deref(), true)?;
            if code == 2 {
                return Ok(2);
            }
            report.open()
        };
        if out == 0 {
            break;
        }
        if timeout.is_some_and(|t| started.elapsed().as_secs_f64() > t) {
            eprintln!("timed out with {out} job(s) still out on the cluster");
            return Ok(3);
        }
        std::thread::sleep(std::time::Duration::from_secs_f64(interval.max(0.2)));
    }
    let failed =
        open_db(db_path)?.count_in_state(crate::db::JobState::Failed, campaign.as_deref())?;
    if failed > 0 {
        eprintln!("{failed} failed job(s) (`kphi status` lists them; `kphi slurm resubmit --failed` hands them back)");
        return Ok(1);
    }
    println!("nothing left out on the cluster");
    Ok(0)
}

fn resubmit_cmd(
    db_path: &Path,
    failed: bool,
    lost: bool,
    interrupted: bool,
    args: SlurmSubmitArgs,
) -> anyhow::Result<i32> {
    if !(failed || lost || interrupted) {
        eprintln!("error: say which jobs: --failed, --lost and/or --interrupted");
        return Ok(2);
    }
    if args.dry_run {
        eprintln!("error: --dry-run is not available with resubmit (it requeues failed jobs); use `kphi slurm submit --dry-run` after `kphi retry --failed`");
        return Ok(2);
    }
    let mut db = open_db(db_path)?;
    let again = match crate::slurm::prepare_resubmission(
        &mut db,
        args.campaign.as_deref(),
        failed,
        lost,
        interrupted,
    ) {
        Ok(r) => r,
        Err(why) => {
            eprintln!("error: {why}");
            return Ok(1);
        }
    };
    drop(db);
    if again.jobs.is_empty() {
        println!("nothing to resubmit");
        return Ok(0);
    }
    for (key, what) in &again.granted {
        println!("{key}: its last task hit its {what} limit; granted twice that");
    }
    submit_cmd(
        db_path,
        &args,
        Some(again.jobs),
        again.min_time,
        again.min_mem,
    )
}

fn cancel_cmd(
    db_path: &Path,
    campaign: Option<String>,
    site: Option<PathBuf>,
) -> anyhow::Result<i32> {
    let settings = match site_for(site.as_deref(), db_path) {
        Ok(s) => s,
        Err(UsageError(msg)) => {
            eprintln!("error: {msg}");
            return Ok(2);
        }
    };
    let arrays = crate::slurm::open_arrays(&open_db(db_path)?, campaign.as_deref())
        .map_err(anyhow::Error::msg)?;
    if arrays.is_empty() {
        println!("no array to cancel");
        return Ok(0);
    }
    for id in &arrays {
        match settings.commands.cancel(id) {
            Ok(()) => println!("scancel {id}"),
            Err(why) => eprintln!("error: {why}"),
        }
    }
    // Running tasks checkpoint and write their records within KillWait; then collect.
    let wait = settings
        .commands
        .config()
        .map(|c| c.kill_wait_s)
        .unwrap_or(30.0)
        + 15.0;
    let started = std::time::Instant::now();
    loop {
        let (code, report) = collect_cmd(db_path, campaign.as_deref(), site.as_deref(), true)?;
        if report.open() == 0 || started.elapsed().as_secs_f64() > wait {
            if report.open() > 0 {
                eprintln!(
                    "{} job(s) still out after {wait:.0} s (`kphi slurm status` later)",
                    report.open()
                );
            }
            return Ok(code);
        }
        std::thread::sleep(std::time::Duration::from_millis(500));
    }
}

pub(super) fn slurm(db_path: &Path, command: SlurmCommand) -> anyhow::Result<i32> {
    match command {
        SlurmCommand::Submit { args } => {
            submit_cmd(db_path, &args, None, HashMap::new(), HashMap::new())
        }
        SlurmCommand::Collect {
            target: SlurmTarget { campaign, site },
        } => Ok(collect_cmd(db_path, campaign.as_deref(), site.as_deref(), false)?.0),
        SlurmCommand::Status {
            target: SlurmTarget { campaign, site },
        } => status_cmd(db_path, campaign, site),
        SlurmCommand::Wait {
            target: SlurmTarget { campaign, site },
            interval,
            timeout,
            no_collect,
        } => wait_cmd(db_path, campaign, site, interval, timeout, no_collect),
        SlurmCommand::Resubmit {
            failed,
            lost,
            interrupted,
            args,
        } => resubmit_cmd(db_path, failed, lost, interrupted, args),
        SlurmCommand::Cancel {
            target: SlurmTarget { campaign, site },
        } => cancel_cmd(db_path, campaign, site),
    }
}

/// `kphi run-task`: validates the manifest, installs the Slurm signal handling, runs the task.
pub(super) fn run_task(manifest: &Path, task: usize, threads: Option<u64>) -> anyhow::Result<i32> {
    let loaded = match crate::slurm::task::load_task(manifest, task) {
        Ok(t) => t,
        Err(why) => {
            eprintln!("error: {why}");
            return Ok(2);
        }
    };
    let threads = threads
        .map(|t| t as usize)
        .or_else(|| {
            std::env::var("SLURM_CPUS_PER_TASK")
                .ok()
                .and_then(|v| v.parse().ok())
        })
        .unwrap_or(loaded.manifest.cpus_per_task)
        .max(1);
    let shutdown = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let at_once = loaded.stop_at_once_on_sigterm();
    {
        let flag = shutdown.clone();
        std::thread::spawn(move || {
            let runtime = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
                .expect("signal runtime");
            runtime.block_on(async move {
                use tokio::signal::unix::{signal, SignalKind};
                let mut usr1 = signal(SignalKind::user_defined1()).expect("SIGUSR1 handler");
                let mut term = signal(SignalKind::terminate()).expect("SIGTERM handler");
                let mut int = signal(SignalKind::interrupt()).expect("SIGINT handler");
                loop {
                    let name = tokio::select! {
                        _ = usr1.recv() => "SIGUSR1 (time limit near)",
                        _ = term.recv() => "SIGTERM",
                        _ = int.recv() => "SIGINT",
                    };
                    if flag.load(std::sync::atomic::Ordering::SeqCst)
                        || (name == "SIGTERM" && at_once)
                    {
                        eprintln!("{name}: stopping at once (the last periodic checkpoints stand)");
                        std::process::exit(143);
                    }
                    eprintln!("{name}: checkpointing the running job and ending the task");
                    flag.store(true, std::sync::atomic::Ordering::SeqCst);
                }
            });
        });
    }
    println!(
        "task {} of manifest {}: {} job(s), {threads} thread(s), on {}",
        task,
        loaded.manifest.manifest_id,
        loaded.task.jobs.len(),
        crate::slurm::manifest::host_name()
    );
    let log = |line: String| println!("{line}");
    match loaded.run(threads, shutdown, &log) {
        Ok(report) => {
            println!(
                "task done: {} done, {} failed, {} interrupted, {} already finished",
                report.done, report.failed, report.interrupted, report.skipped
            );
            Ok(if report.failed > 0 { 1 } else { 0 })
        }
        Err(why) => {
            eprintln!("error: {why}");
            Ok(1)
        }
    }
}
