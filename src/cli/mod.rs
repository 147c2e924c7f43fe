//! The command line: clap definitions, dispatch, tables and progress display.
//!
//! Exit codes: 0 all done, 1 some job failed, 2 usage, input or setup error (nothing written),
//! 130 interrupted (running jobs checkpointed and requeued). Only this module prints.

mod analyse;
mod args;
mod bench;
mod bench_job;
mod bench_lattice;
mod bench_tiled;
mod bench_whole_job;
mod budget;
mod cost_report;
mod db_check;
mod elements;
mod names;
use names::{file_stem_of, resolve_key};
mod export;
mod fig7;
mod plot;
mod predict;
mod progress;
mod report;
mod run;
mod slurm;
mod snapshot;
mod status;
mod table;
mod theory;

use crate::db::Db;
use crate::pipeline::DemExecutor;
use crate::sched::{DatabaseClock, Scheduler, SchedulerOptions};
use crate::sweep::{self, ExpandOptions};
use args::*;
use clap::Parser;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// Today's date (UTC) as YYYY-MM-DD, for figure captions.
pub fn today() -> String {
    let days = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs() / 86_400)
        .unwrap_or(0) as i64;
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!("{year:04}-{month:02}-{day:02}")
}

/// The build's commit (from build.rs).
pub const COMMIT: &str = env!("KPHI_COMMIT");

/// `kphi --version`: the crate version, the commit and the kernel model version (part of every
/// job key: results from another model version are not found under this one's keys).
pub fn version_text() -> &'static str {
    static TEXT: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    TEXT.get_or_init(|| {
        format!(
            "{} (commit {COMMIT}, kernel model {})",
            env!("CARGO_PKG_VERSION"),
            crate::dem::MODEL_VERSION
        )
    })
}

/// Usage or setup error: exit code 2.
#[derive(Debug)]
struct UsageError(String);

fn parse_bytes(text: &str) -> Result<i64, UsageError> {
    let t = text.trim();
    let split = t
        .find(|c: char| !c.is_ascii_digit() && c != '.')
        .unwrap_or(t.len());
    let (number, unit) = t.split_at(split);
    let value: f64 = number.parse().map_err(|_| {
        UsageError(format!(
            "--max-memory {text}: expected a size such as 8GiB or 500MB"
        ))
    })?;
    let factor = match unit.trim() {
        "" | "B" => 1.0,
        "KB" | "kB" => 1e3,
        "MB" => 1e6,
        "GB" => 1e9,
        "KiB" => 1024.0,
        "MiB" => 1024.0 * 1024.0,
        "GiB" => 1024.0 * 1024.0 * 1024.0,
        other => {
            return Err(UsageError(format!(
                "--max-memory {text}: unknown unit '{other}' (use B, MB, GB, MiB, GiB)"
            )))
        }
    };
    Ok((value * factor) as i64)
}

pub fn main() -> i32 {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return code;
        }
    };
    match dispatch(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            if e.downcast_ref::<crate::db::DbError>()
                .is_some_and(|d| d.is_damage())
            {
                eprintln!("the database file is damaged; kphi stopped and wrote nothing more to it. `kphi db check` reports what SQLite finds; restore the file from a copy, or recover its rows with the sqlite3 shell's `.recover`");
            }
            2
        }
    }
}

/// Whether `--campaign` (if given) names a campaign; prints the error when it does not.
fn campaign_known(db: &Db, campaign: Option<&str>, db_path: &Path) -> anyhow::Result<bool> {
    match campaign {
        Some(c) if !db.campaign_exists(c)? => {
            eprintln!(
                "error: --campaign {c:?}: no such campaign in {}",
                db_path.display()
            );
            Ok(false)
        }
        _ => Ok(true),
    }
}

fn open_db(path: &Path) -> anyhow::Result<Db> {
    Ok(Db::open(path)?)
}

/// The checkpoint folder beside the database, named after its whole file name
/// (`x.sqlite-checkpoints`, so `x.db` and `x.sqlite` in one folder do not share it), absolute.
fn checkpoint_dir(db: &Path) -> PathBuf {
    let name = db
        .file_name()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_else(|| "kphi".into());
    let parent = match db.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    std::fs::canonicalize(&parent)
        .unwrap_or(parent)
        .join(format!("{name}-checkpoints"))
}

pub use crate::pipeline::cost::estimate_job;

fn load_sweep(file: &Path, force: bool) -> Result<sweep::Sweep, UsageError> {
    sweep::load(file, ExpandOptions { force }).map_err(|e| UsageError(e.to_string()))
}

fn submit(
    db_path: &Path,
    file: &Path,
    force: bool,
    dry_run: bool,
) -> anyhow::Result<Result<sweep::Sweep, UsageError>> {
    let sweep = match load_sweep(file, force) {
        Ok(s) => s,
        Err(e) => return Ok(Err(e)),
    };
    for w in &sweep.warnings {
        eprintln!("warning: {w}");
    }
    if dry_run {
        println!(
            "{}: {} jobs ({} distinct); nothing written",
            sweep.name,
            sweep.jobs.len(),
            sweep.unique_job_count()
        );
        predict::print_sweep_prediction(db_path, &sweep);
        return Ok(Ok(sweep));
    }
    let mut db = open_db(db_path)?;
    let now = db.now()?;
    let summary = db.submit(&sweep, &estimate_job, now)?;
    println!(
        "campaign {}{}: {} new jobs ({} new beds to prepare), {} already in the database, {} new links",
        sweep.name,
        if summary.campaign_created { " (new)" } else { "" },
        summary.new_jobs,
        summary.new_beds,
        summary.existing_jobs,
        summary.new_links
    );
    Ok(Ok(sweep))
}

fn dispatch(cli: Cli) -> anyhow::Result<i32> {
    let db_path = cli.db.clone();
    match cli.command {
        Command::Submit {
            file,
            force,
            dry_run,
        } => match submit(&db_path, &file, force, dry_run)? {
            Ok(_) => Ok(0),
            Err(UsageError(m)) => {
                eprintln!("error: {m}");
                Ok(2)
            }
        },
        Command::Run { file, run, force } => {
            let mut run = run;
            if let Err(UsageError(m)) = run::check_run_args(&run) {
                eprintln!("error: {m}");
                return Ok(2);
            }
            if let Some(file) = file {
                match submit(&db_path, &file, force, false)? {
                    Ok(sweep) => run.campaign = Some(sweep.name),
                    Err(UsageError(m)) => {
                        eprintln!("error: {m}");
                        return Ok(2);
                    }
                }
            }
            run_jobs(&db_path, &run)
        }
        Command::Resume { run } => run_jobs(&db_path, &run),
        Command::Status { campaign } => status(&db_path, campaign.as_deref()),
        Command::Query {
            sql,
            format,
            timeout,
            limit,
        } => {
            if !(timeout.is_finite() && timeout > 0.0 && timeout <= 86_400.0) {
                eprintln!("error: --timeout {timeout}: must be in (0, 86400] seconds");
                return Ok(2);
            }
            let db = Db::open_read_only(&db_path)?;
            let stdout = std::io::stdout();
            let mut out = std::io::BufWriter::new(stdout.lock());
            let answer = table::stream_query(
                &db,
                &sql,
                std::time::Duration::from_secs_f64(timeout),
                format,
                limit,
                &mut out,
            )?;
            use std::io::Write;
            let _ = out.flush();
            match answer {
                Ok(()) => Ok(0),
                Err(e) => {
                    eprintln!("error: {e}");
                    Ok(2)
                }
            }
        }
        Command::Export {
            what: Some(ExportWhat::Fields),
            job,
            out,
            ..
        } => export_fields(&db_path, job.as_deref(), &out),
        Command::Export { campaign, out, .. } => export(&db_path, campaign.as_deref(), &out),
        Command::Cancel { campaign, job } => {
            if campaign.is_none() && job.is_none() {
                eprintln!("error: cancel needs --campaign NAME or a JOB key");
                return Ok(2);
            }
            let mut db = open_db(&db_path)?;
            let key = match job.as_deref() {
                None => None,
                Some(prefix) => match resolve_key(&db, prefix)? {
                    Ok(key) => Some(key),
                    Err(message) => {
                        eprintln!("error: {message}");
                        return Ok(2);
                    }
                },
            };
            let now = db.now()?;
            let n = db.cancel(campaign.as_deref(), key.as_deref(), now)?;
            println!("cancelled {n} job(s); running ones stop at their next heartbeat");
            Ok(0)
        }
        Command::Retry {
            failed,
            cancelled,
            campaign,
        } => {
            if !failed && !cancelled {
                eprintln!("error: retry needs --failed and/or --cancelled");
                return Ok(2);
            }
            let mut db = open_db(&db_path)?;
            let now = db.now()?;
            let n = db.retry(campaign.as_deref(), cancelled, now)?;
            println!("requeued {n} job(s)");
            Ok(0)
        }
        Command::Db {
            command: DbCommand::Check,
        } => db_check::check(&db_path),
        Command::Report {
            command:
                ReportCommand::Convergence {
                    campaign,
                    k_window,
                    k_window_hs,
                },
        } => report::with_k_window((k_window.as_deref(), k_window_hs.as_deref()), |window| {
            report::convergence(&db_path, &campaign, window)
        }),
        Command::Report {
            command: ReportCommand::Numerics { campaign },
        } => report::numerics(&db_path, &campaign),
        Command::Report {
            command: ReportCommand::Cost { campaign },
        } => cost_report::cost(&db_path, &campaign),
        Command::Report {
            command:
                ReportCommand::Budget {
                    campaigns,
                    presets,
                    error_budget,
                    out,
                    k_window,
                    k_window_hs,
                },
        } => report::with_k_window((k_window.as_deref(), k_window_hs.as_deref()), |window| {
            budget::budget(
                &db_path,
                &campaigns,
                &presets,
                error_budget,
                out.as_deref(),
                window,
            )
        }),
        Command::Explain { job } => {
            let db = Db::open_read_only(&db_path)?;
            let found = db.explain(&job)?;
            match found.len() {
                0 => {
                    eprintln!("error: no job key starts with '{job}'");
                    Ok(2)
                }
                1 => {
                    let (key, json, model, state, links) = &found[0];
                    let value: serde_json::Value = serde_json::from_str(json)?;
                    println!("job {key} ({state})");
                    println!("key = first 16 bytes of blake3 over this canonical JSON (sorted keys, SI units, kernel model {model}):");
                    println!("{json}");
                    println!("resolved parameters:");
                    if let Some(params) = value.get("params").and_then(|p| p.as_object()) {
                        for (k, v) in params {
                            let doc = sweep::params::spec(k).map(|s| s.doc).unwrap_or("");
                            println!("  {k:<34} {v:<24} {doc}");
                        }
                    }
                    println!("linked from:");
                    for l in links {
                        if l.parameter.is_empty() {
                            println!(
                                "  {} / {} / baseline / replica {}",
                                l.campaign, l.study, l.replica
                            );
                        } else {
                            println!(
                                "  {} / {} / {} = {} / replica {}",
                                l.campaign, l.study, l.parameter, l.value, l.replica
                            );
                        }
                    }
                    Ok(0)
                }
                _ => {
                    eprintln!(
                        "error: '{job}' is ambiguous: {}",
                        found
                            .iter()
                            .map(|f| f.0.as_str())
                            .collect::<Vec<_>>()
                            .join(", ")
                    );
                    Ok(2)
                }
            }
        }
        Command::Theory { what } => theory(what),
        Command::Fig7 {
            campaign,
            out,
            k_window,
            k_window_hs,
        } => report::with_k_window((k_window.as_deref(), k_window_hs.as_deref()), |window| {
            fig7(&db_path, campaign.as_deref(), &out, window)
        }),
        Command::Elements { campaign, out } => {
            elements::elements(&db_path, campaign.as_deref(), &out)
        }
        Command::Analyse {
            campaign,
            fit_range,
            fit_window_hs,
            phi_window,
        } => analyse(
            &db_path,
            campaign.as_deref(),
            fit_range.as_deref(),
            fit_window_hs.as_deref(),
            phi_window.as_deref(),
        ),
        Command::Plot {
            what:
                PlotCommand::Fields {
                    job,
                    pooled,
                    estimator,
                    out,
                },
        } => plot_fields(&db_path, &job, pooled, &estimator, &out),
        Command::Snapshot { job, depths, out } => snapshot(&db_path, &job, &depths, &out),
        Command::Slurm { command } => slurm::slurm(&db_path, command),
        Command::RunTask {
            manifest,
            task,
            threads,
        } => slurm::run_task(&manifest, task, threads),
        Command::Bench {
            steps,
            threads,
            export_lammps,
            job: Some(phase),
            preset,
            field_frames,
            ..
        } => bench_job::run(
            &preset,
            phase,
            steps,
            threads as usize,
            export_lammps.as_deref(),
            field_frames,
        ),
        Command::Bench {
            job: None,
            field_frames: true,
            ..
        } => {
            eprintln!("error: --field-frames applies to --job penetrate only");
            Ok(2)
        }
        Command::Bench {
            grains,
            steps,
            threads,
            rolling,
            export_lammps,
            shape,
            polydisperse,
            energy,
            frictionless,
            general,
            job: None,
            preset: _,
            field_frames: false,
        } => bench::run(bench::BenchOptions {
            grains: grains as usize,
            steps,
            threads: threads as usize,
            model: match rolling {
                RollingArg::OwnSpin => crate::dem::params::RollingModel::OwnSpin,
                RollingArg::RelativeCdt => crate::dem::params::RollingModel::RelativeCdt,
            },
            shape: match shape {
                ShapeArg::Sphere => crate::dem::shapes::GrainShape::Sphere,
                ShapeArg::Dimer => crate::dem::shapes::GrainShape::Dimer,
                ShapeArg::Trimer => crate::dem::shapes::GrainShape::Trimer,
            },
            polydisperse,
            energy,
            frictionless,
            general,
            export: export_lammps.as_deref(),
        }),
    }
}

use analyse::analyse;
use export::{export, export_fields};
use fig7::fig7;
use plot::plot_fields;
use run::run_jobs;
use snapshot::snapshot;
use status::status;
use theory::theory;
