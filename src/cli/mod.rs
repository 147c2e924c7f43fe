//! The command line: clap definitions, dispatch, tables and progress display.
//!
//! Exit codes: 0 all done, 1 some job failed, 2 usage, input or setup error (nothing written),
//! 130 interrupted (running jobs checkpointed and requeued). Only this module prints.

mod bench;
mod progress;
mod table;

use crate::db::Db;
use crate::pipeline::DemExecutor;
use crate::sched::{DatabaseClock, Scheduler, SchedulerOptions};
use crate::sweep::{self, ExpandOptions};
use clap::{Parser, Subcommand, ValueEnum};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

#[derive(Parser)]
#[command(
    name = "kphi",
    version,
    about = "DEM penetration sweeps (Feng, Blumenfeld & Liu 2019) on an embedded kernel, kept in SQLite"
)]
struct Cli {
    /// The job database.
    #[arg(long, global = true, default_value = "kphi.sqlite")]
    db: PathBuf,
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
enum Format {
    Table,
    Csv,
    Json,
}

#[derive(Subcommand)]
enum Command {
    /// Validate a sweep file and add its campaign and jobs to the database.
    Submit {
        file: PathBuf,
        /// Accept a sweep larger than its max_jobs.
        #[arg(long)]
        force: bool,
        /// Validate and expand only; write nothing.
        #[arg(long)]
        dry_run: bool,
    },
    /// Run queued jobs; with a sweep file, submit it first and run that campaign.
    Run {
        file: Option<PathBuf>,
        #[command(flatten)]
        run: RunArgs,
        #[arg(long)]
        force: bool,
    },
    /// Reap stale leases and run what is queued (jobs restart from their checkpoints).
    Resume {
        #[command(flatten)]
        run: RunArgs,
    },
    /// Counts by state per campaign, failed jobs, time spent and estimated remaining.
    Status {
        #[arg(long)]
        campaign: Option<String>,
    },
    /// Run one SQL statement on the database, opened read-only.
    Query {
        sql: String,
        #[arg(long, value_enum, default_value = "table")]
        format: Format,
    },
    /// Write CSV files of FDR curves and fits (`kphi export`), or the coarse-grained fields of
    /// one job as CSV and VTK (`kphi export fields JOB`, needs a run with `--field-grids`).
    Export {
        /// `fields` for the field grids of JOB; omitted: curves and fits.
        #[arg(value_enum)]
        what: Option<ExportWhat>,
        /// A job key or a unique prefix (with `fields`).
        job: Option<String>,
        #[arg(long)]
        campaign: Option<String>,
        #[arg(long, default_value = "export")]
        out: PathBuf,
    },
    /// Cancel queued and running jobs of a campaign or a job.
    Cancel {
        #[arg(long)]
        campaign: Option<String>,
        /// A job key or a unique prefix.
        job: Option<String>,
    },
    /// Requeue failed jobs.
    Retry {
        #[arg(long)]
        failed: bool,
        #[arg(long)]
        cancelled: bool,
        #[arg(long)]
        campaign: Option<String>,
    },
    /// Show what went into a job key.
    Explain { job: String },
    /// Re-run a job (bitwise, from its prepared bed) and write VTK snapshots of the grains and
    /// the intruder at chosen depths, for ParaView.
    Snapshot {
        /// A job key or a unique prefix.
        job: String,
        /// Depths, e.g. "2 mm,5 mm,10 mm" (bare numbers are metres).
        #[arg(long)]
        depths: String,
        #[arg(long, default_value = "snapshots")]
        out: PathBuf,
    },
    /// Recompute the fits of finished jobs from their stored FDR (no re-run): the linear
    /// steady-state fit and both readings of the unified fit.
    Analyse {
        #[arg(long)]
        campaign: Option<String>,
        /// Also fit K_φ over a fixed range of h̃, e.g. "0.5,1.5", stored as method `manual`
        /// (the automatic fit is kept).
        #[arg(long)]
        fit_range: Option<String>,
    },
    /// The paper's Fig. 7 dataset: fig7_points.csv, theory_curve.csv, fig7.svg/.png (φ–K_φ points
    /// by study on the MALT curve) and Fig. 3-style FDR panels per study (fdr_<study>.svg/.png).
    Fig7 {
        #[arg(long)]
        campaign: Option<String>,
        #[arg(long, default_value = "fig7")]
        out: PathBuf,
    },
    /// The MALT theory curve K_φ(φ) (paper eqs 10–11) and its inverse.
    Theory {
        #[command(subcommand)]
        what: TheoryCommand,
    },
    /// Throughput of the kernel on a settled bed.
    Bench {
        #[arg(long, default_value_t = 10_000)]
        grains: usize,
        #[arg(long, default_value_t = 1000)]
        steps: u64,
        #[arg(long, default_value_t = 1)]
        threads: usize,
        /// Rolling model: own-spin (paper eq 4) or relative-cdt (LIGGGHTS).
        #[arg(long, default_value = "own-spin")]
        rolling: String,
        /// Also write the settled bed as a LIGGGHTS data file (for benches/liggghts.sh).
        #[arg(long)]
        export_lammps: Option<PathBuf>,
        /// Grain shape: sphere, dimer or trimer (--grains counts member spheres).
        #[arg(long, default_value = "sphere")]
        shape: String,
        /// Spheres of Gaussian diameters (sd 0.1 d, ±2σ): the kernel's per-grain-size path.
        #[arg(long)]
        polydisperse: bool,
    },
}

#[derive(Subcommand)]
enum TheoryCommand {
    /// K_φ for an internal friction angle (prints K alone on the last line).
    K {
        #[arg(long)]
        phi_deg: f64,
    },
    /// The friction angle in degrees for a steady-state gradient K (alone on the last line).
    Phi {
        #[arg(long)]
        k: f64,
    },
    /// A table of K_φ over φ = 0°, step, …, 50°.
    Curve {
        #[arg(long, default_value_t = 5.0)]
        step_deg: f64,
    },
}

#[derive(clap::Args, Clone)]
struct RunArgs {
    #[arg(long)]
    campaign: Option<String>,
    /// Worker tasks (jobs side by side); default: the number of cores.
    #[arg(long)]
    workers: Option<usize>,
    /// Memory budget for running jobs, e.g. 8GiB (default 80 % of RAM).
    #[arg(long)]
    max_memory: Option<String>,
    /// Seconds without heartbeat after which another run may reclaim a job.
    #[arg(long, default_value_t = 60.0)]
    grace: f64,
    /// Keep the full coarse-grained (r, z) grids of every field frame in the database (≈1 MB a
    /// frame at `reduced` scale), for `kphi export fields`; κ summaries and φ are always kept.
    #[arg(long)]
    field_grids: bool,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum ExportWhat {
    Fields,
}

/// Usage or setup error: exit code 2.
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
            2
        }
    }
}

fn open_db(path: &Path) -> anyhow::Result<Db> {
    Ok(Db::open(path)?)
}

fn checkpoint_dir(db: &Path) -> PathBuf {
    let stem = db
        .file_stem()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_else(|| "kphi".into());
    db.with_file_name(format!("{stem}-checkpoints"))
}

/// Cost (grains × steps) of a job and of its bed, and its memory estimate.
pub fn estimate_job(job: &sweep::ExpandedJob) -> crate::db::JobEstimate {
    let scene = sweep::params::scene_from_params(&job.params);
    let grains = scene.estimated_grains() as f64;
    crate::db::JobEstimate {
        cost: grains * scene.penetration_steps() as f64,
        bed_cost: grains * scene.preparation_steps() as f64,
        memory: scene.estimated_memory() as i64,
    }
}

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
        Command::Query { sql, format } => {
            let db = Db::open_read_only(&db_path)?;
            match db.query(&sql) {
                Ok(result) => {
                    print!("{}", table::render(&result, format));
                    Ok(0)
                }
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
            let now = db.now()?;
            let n = db.cancel(campaign.as_deref(), job.as_deref(), now)?;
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
                        println!("  {l}");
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
        Command::Fig7 { campaign, out } => fig7(&db_path, campaign.as_deref(), &out),
        Command::Analyse {
            campaign,
            fit_range,
        } => analyse(&db_path, campaign.as_deref(), fit_range.as_deref()),
        Command::Snapshot { job, depths, out } => snapshot(&db_path, &job, &depths, &out),
        Command::Bench {
            grains,
            steps,
            threads,
            rolling,
            export_lammps,
            shape,
            polydisperse,
        } => bench::run(
            grains,
            steps,
            threads,
            &rolling,
            &shape,
            polydisperse,
            export_lammps.as_deref(),
        ),
    }
}

fn snapshot(db_path: &Path, job: &str, depths: &str, out: &Path) -> anyhow::Result<i32> {
    use crate::dem::penetration::{RunControl, RunStatus, SceneRun};
    use crate::sweep::units::{parse_quantity, Dimension};
    let mut targets = Vec::new();
    for text in depths.split(',') {
        let t = text.trim();
        let value = if t.chars().any(|c| c.is_alphabetic()) {
            parse_quantity(t, Dimension::Length)
        } else {
            t.parse::<f64>()
                .map_err(|e| sweep::units::QuantityError(e.to_string()))
        };
        match value {
            Ok(v) if v >= 0.0 => targets.push(v),
            _ => {
                eprintln!("error: --depths: '{t}' is not a depth (e.g. \"5 mm\")");
                return Ok(2);
            }
        }
    }
    targets.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let db = Db::open_read_only(db_path)?;
    let found = db.job_with_bed(job)?;
    let (key, params_json, bed) = match found.len() {
        1 => found[0].clone(),
        0 => {
            eprintln!("error: no penetration job key starts with '{job}'");
            return Ok(2);
        }
        _ => {
            eprintln!("error: '{job}' is ambiguous");
            return Ok(2);
        }
    };
    let params = sweep::params::params_from_json(&params_json).map_err(anyhow::Error::msg)?;
    let scene = sweep::params::scene_from_params(&params);
    if let Some(&deepest) = targets.last() {
        if deepest > scene.target_depth {
            eprintln!(
                "error: --depths: {} mm is deeper than the job's target depth {} mm",
                deepest * 1e3,
                scene.target_depth * 1e3
            );
            return Ok(2);
        }
    }
    let mut run = match bed.as_deref().map(Path::new).filter(|p| p.exists()) {
        Some(path) => {
            let mut run = SceneRun::load(path)?;
            run.adopt_scene(scene.clone()).map_err(anyhow::Error::msg)?;
            run
        }
        None => {
            println!("no prepared bed on disk: preparing one (deterministic, same as the job's)");
            SceneRun::new(scene.clone())
        }
    };
    std::fs::create_dir_all(out)?;
    let cancel = std::sync::atomic::AtomicBool::new(false);
    let threads = std::sync::atomic::AtomicUsize::new(
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1),
    );
    let mut progress = |_: &crate::dem::penetration::Progress| {};
    for target in targets {
        // Step until the intruder has reached the depth (preparation first if needed).
        loop {
            let reached = run.phase == crate::dem::penetration::Phase::Penetrate
                && run.depth() >= target - 1e-12;
            if reached {
                break;
            }
            let mut control = RunControl {
                cancel: &cancel,
                threads: &threads,
                progress: &mut progress,
                checkpoint: None,
                stop_after_steps: Some(1),
                on_checkpoint: None,
                stop_at_preparation_end: false,
                field_sampler: None,
            };
            if let RunStatus::Finished(_) = run.run(&mut control)? {
                break;
            }
        }
        let tag = format!("{}-{:.3}mm", &key[..12], run.depth() * 1e3);
        let grains = out.join(format!("{tag}-grains.vtk"));
        crate::vtk::write_grains(
            &grains,
            &run.sim,
            &format!("kphi job {key} grains at depth {:.3} mm", run.depth() * 1e3),
        )?;
        if let Some(intruder) = &run.sim.intruder {
            crate::vtk::write_intruder(
                &out.join(format!("{tag}-intruder.vtk")),
                intruder,
                48,
                &format!("kphi job {key} intruder"),
            )?;
        }
        println!("{}", grains.display());
    }
    Ok(0)
}

fn analyse(db_path: &Path, campaign: Option<&str>, fit_range: Option<&str>) -> anyhow::Result<i32> {
    let range = match fit_range {
        None => None,
        Some(text) => {
            let parts: Vec<Option<f64>> = text
                .split(',')
                .map(|x| x.trim().parse::<f64>().ok())
                .collect();
            match parts.as_slice() {
                [Some(a), Some(b)] if a.is_finite() && b.is_finite() && *a >= 0.0 && a < b => {
                    Some((*a, *b))
                }
                _ => {
                    eprintln!("error: --fit-range {text:?}: expected \"h_min,h_max\" in units of R with 0 ≤ h_min < h_max, e.g. \"0.5,1.5\"");
                    return Ok(2);
                }
            }
        }
    };
    let mut db = open_db(db_path)?;
    let curves = db.finished_curves(campaign)?;
    println!(
        "{:<14} {:>12} {:>12} {:>10} {:>10} {:>14} {:>14}",
        "job", "method", "K_phi", "h_A", "h_B", "rms residual", "R^2"
    );
    for (key, h, p) in curves {
        let linear = crate::analysis::fdr_fit::fit_steady_state(&h, &p, None);
        let mut rows = Vec::new();
        let real = |sql: String| -> anyhow::Result<Vec<Option<f64>>> {
            let result = db.query(&sql)?;
            Ok(result
                .rows
                .first()
                .map(|r| {
                    r.iter()
                        .map(|v| match v {
                            rusqlite::types::Value::Real(x) => Some(*x),
                            _ => None,
                        })
                        .collect()
                })
                .unwrap_or_default())
        };
        let psi = real(format!(
            "SELECT psi_used FROM fits WHERE job_key = '{key}' AND method = 'auto'"
        ))?
        .first()
        .copied()
        .flatten();
        // The stress φ of the paper's rule, recorded when the job finished.
        let phi = real(format!(
            "SELECT phi_deg, spread_deg, k_theory FROM phi_estimates
             WHERE job_key = '{key}' AND estimator = 'paper' AND threshold = 0.995 AND window = 1"
        ))?;
        let phi_deg = phi.first().copied().flatten();
        if let Some(fit) = &linear {
            let dh = if h.len() > 1 { h[1] - h[0] } else { 0.0 };
            let mut row = crate::pipeline::linear_fit_row(fit, psi, dh);
            row.phi_deg = phi_deg;
            row.phi_spread_deg = phi.get(1).copied().flatten();
            row.k_theory = phi.get(2).copied().flatten();
            rows.push(row);
        }
        if let Some(r) = range {
            let points = h.iter().filter(|x| **x >= r.0 && **x <= r.1).count();
            match crate::analysis::fdr_fit::fit_steady_state(&h, &p, Some(r)) {
                Some(fit) if points >= 5 => {
                    let dh = if h.len() > 1 { h[1] - h[0] } else { 0.0 };
                    let mut row = crate::pipeline::linear_fit_row(&fit, psi, dh);
                    row.method = "manual".into();
                    row.phi_deg = phi_deg;
                    row.phi_spread_deg = phi.get(1).copied().flatten();
                    row.k_theory = phi.get(2).copied().flatten();
                    rows.push(row);
                }
                _ => eprintln!(
                    "warning: job {}: fewer than 5 FDR samples in h̃ ∈ [{}, {}]; no manual fit",
                    &key[..12],
                    r.0,
                    r.1
                ),
            }
        }
        rows.extend(crate::pipeline::unified_fits(
            &h,
            &p,
            linear.as_ref().map(|f| f.line.slope),
            phi_deg,
        ));
        for row in rows {
            let fmt = |x: Option<f64>| x.map(|v| format!("{v:.4}")).unwrap_or_else(|| "-".into());
            println!(
                "{:<14} {:>12} {:>12} {:>10} {:>10} {:>14} {:>14}",
                &key[..12],
                row.method.replace("unified-", "u-"),
                fmt(row.k_phi),
                fmt(row.h_a),
                fmt(row.h_b),
                fmt(row.rms_residual),
                fmt(row.r2)
            );
            db.store_fit(&key, &row)?;
        }
    }
    Ok(0)
}

fn theory(what: TheoryCommand) -> anyhow::Result<i32> {
    use crate::analysis::malt;
    match what {
        TheoryCommand::K { phi_deg } => match malt::k_of_phi_deg(phi_deg) {
            Ok(k) => {
                println!("K_phi(phi = {phi_deg} deg), MALT eqs 10-11 with lengths in units of R:");
                println!("{k:.12}");
                Ok(0)
            }
            Err(e) => {
                eprintln!("error: --phi-deg {phi_deg}: {e}");
                Ok(2)
            }
        },
        TheoryCommand::Phi { k } => match malt::phi_of_k_deg(k) {
            Ok(phi) => {
                println!("phi (deg) for K_phi = {k}, inverse of MALT eqs 10-11:");
                println!("{phi:.12}");
                Ok(0)
            }
            Err(e) => {
                eprintln!("error: --k {k}: {e}");
                Ok(2)
            }
        },
        TheoryCommand::Curve { step_deg } => {
            if !(step_deg > 0.0 && step_deg <= malt::MAX_PHI_DEG) {
                eprintln!(
                    "error: --step-deg {step_deg}: must be in (0, {}]",
                    malt::MAX_PHI_DEG
                );
                return Ok(2);
            }
            println!("phi_deg,k_phi");
            let mut phi = 0.0;
            while phi <= malt::MAX_PHI_DEG + 1e-9 {
                println!(
                    "{phi},{:.12}",
                    malt::k_of_phi_deg(phi.min(malt::MAX_PHI_DEG))?
                );
                phi += step_deg;
            }
            Ok(0)
        }
    }
}

fn status(db_path: &Path, campaign: Option<&str>) -> anyhow::Result<i32> {
    if !db_path.exists() {
        eprintln!("error: database {} does not exist", db_path.display());
        return Ok(2);
    }
    // Opened read-write so a database from an older kphi is migrated first: status relies on
    // the covering index of migration 0004.
    let db = Db::open(db_path)?;
    let rows = db.status(campaign)?;
    if rows.is_empty() {
        println!(
            "no campaigns{}",
            campaign.map(|c| format!(" named {c}")).unwrap_or_default()
        );
        return Ok(0);
    }
    println!(
        "{:<24} {:>8} {:>8} {:>8} {:>8} {:>9} {:>10} {:>12}",
        "campaign", "queued", "running", "done", "failed", "cancelled", "spent", "remaining"
    );
    for s in &rows {
        let remaining = match s.throughput {
            Some(rate) if rate > 0.0 => progress::format_seconds(s.remaining_cost / rate),
            _ => "unknown".into(),
        };
        println!(
            "{:<24} {:>8} {:>8} {:>8} {:>8} {:>9} {:>10} {:>12}",
            s.campaign,
            s.queued,
            s.running,
            s.done,
            s.failed,
            s.cancelled,
            progress::format_seconds(s.spent_seconds),
            remaining
        );
    }
    for s in &rows {
        let total = s.queued + s.running + s.done + s.failed + s.cancelled;
        println!(
            "{}: {} jobs, of which {} are prepared beds shared by the others",
            s.campaign, total, s.beds
        );
    }
    let failed = db.failed_jobs(campaign)?;
    if !failed.is_empty() {
        println!("\nfailed jobs:");
        for f in failed.iter().take(50) {
            println!(
                "  {} ({}, {} attempts): {}",
                &f.job_key[..12.min(f.job_key.len())],
                f.campaign,
                f.attempts,
                f.error
            );
        }
        if failed.len() > 50 {
            println!("  … and {} more (kphi query \"SELECT job_key, last_error FROM jobs WHERE state = 'failed'\")", failed.len() - 50);
        }
    }
    Ok(0)
}

fn fig7(db_path: &Path, campaign: Option<&str>, out: &Path) -> anyhow::Result<i32> {
    use crate::plots::{Curve, PhiKPoint};
    use rusqlite::types::Value;
    let db = Db::open_read_only(db_path)?;
    if let Some(c) = campaign {
        if !db.campaign_exists(c)? {
            eprintln!(
                "error: --campaign {c:?}: no such campaign in {}",
                db_path.display()
            );
            return Ok(2);
        }
    }
    std::fs::create_dir_all(out)?;
    let filter = campaign
        .map(|c| format!("WHERE campaign = '{}'", c.replace('\'', "''")))
        .unwrap_or_default();
    let points = db.query(&format!(
        "SELECT campaign, study, parameter, value, replica, job_key, phi_deg, phi_spread_deg, k_phi, k_phi_stderr, k_theory, k_residual, psi_used
         FROM fig7_points {filter} ORDER BY campaign, study, value, replica"
    ))?;
    std::fs::write(
        out.join("fig7_points.csv"),
        table::render(&points, Format::Csv),
    )?;
    let mut theory = Vec::new();
    let mut csv = String::from("phi_deg,k_phi\n");
    for i in 0..=100 {
        let phi = 0.5 * i as f64;
        let k = crate::analysis::malt::k_of_phi_deg(phi)?;
        csv.push_str(&format!("{phi},{k}\n"));
        theory.push((phi, k));
    }
    std::fs::write(out.join("theory_curve.csv"), csv)?;
    let real = |v: &Value| match v {
        Value::Real(x) => Some(*x),
        Value::Integer(i) => Some(*i as f64),
        _ => None,
    };
    let text = |v: &Value| match v {
        Value::Text(t) => t.clone(),
        Value::Integer(i) => i.to_string(),
        Value::Real(x) => x.to_string(),
        _ => String::new(),
    };
    let mut plotted = Vec::new();
    let mut without_phi = 0;
    for row in &points.rows {
        match (real(&row[6]), real(&row[8])) {
            (Some(phi), Some(k)) => plotted.push(PhiKPoint {
                study: text(&row[1]),
                label: format!("{}={}", text(&row[2]), text(&row[3])),
                phi_deg: phi,
                phi_spread_deg: real(&row[7]).unwrap_or(0.0),
                k_phi: k,
                k_error: real(&row[9]).unwrap_or(0.0),
            }),
            _ => without_phi += 1,
        }
    }
    crate::plots::fig7(&out.join("fig7"), &plotted, &theory)?;
    let mut studies: Vec<String> = points.rows.iter().map(|r| text(&r[1])).collect();
    studies.sort();
    studies.dedup();
    for study in &studies {
        let mut curves = Vec::new();
        for row in points.rows.iter().filter(|r| text(&r[1]) == *study) {
            let key = text(&row[5]);
            let samples = db.query(&format!(
                "SELECT h, p FROM fdr_samples WHERE job_key = '{key}' ORDER BY sample"
            ))?;
            let parameter = text(&row[2]);
            curves.push(Curve {
                label: format!(
                    "{}{} (K_φ {})",
                    if parameter.is_empty() {
                        "baseline ".to_string()
                    } else {
                        format!("{parameter} = {} ", text(&row[3]))
                    },
                    format!("#{}", text(&row[4])),
                    real(&row[8])
                        .map(|k| format!("{k:.1}"))
                        .unwrap_or("-".into())
                ),
                h: samples.rows.iter().filter_map(|r| real(&r[0])).collect(),
                p: samples.rows.iter().filter_map(|r| real(&r[1])).collect(),
            });
        }
        let safe: String = study
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || c == '-' {
                    c
                } else {
                    '_'
                }
            })
            .collect();
        crate::plots::fdr_panel(
            &out.join(format!("fdr_{safe}")),
            &format!("FDR, study {study}"),
            &curves,
        )?;
    }
    println!(
        "wrote {} points ({} without φ, not plotted), the theory curve, fig7.svg/.png and {} FDR panels to {}",
        points.rows.len(),
        without_phi,
        studies.len(),
        out.display()
    );
    Ok(0)
}

fn export_fields(db_path: &Path, job: Option<&str>, out: &Path) -> anyhow::Result<i32> {
    use crate::analysis::coarse_grain::principal;
    use crate::analysis::field_frame::FieldFrame;
    use crate::analysis::friction_angle::{cell_kappas, RuleSet};
    use std::fmt::Write as _;
    let Some(prefix) = job else {
        eprintln!("error: kphi export fields needs a job key (or a unique prefix)");
        return Ok(2);
    };
    let db = Db::open_read_only(db_path)?;
    let matches = db.job_with_bed(prefix)?;
    let key = match matches.as_slice() {
        [(key, _, _)] => key.clone(),
        [] => {
            eprintln!("error: no job matches {prefix:?}");
            return Ok(2);
        }
        _ => {
            eprintln!(
                "error: {prefix:?} matches {} jobs; give more of the key",
                matches.len()
            );
            return Ok(2);
        }
    };
    let grids = db.field_grids(&key)?;
    if grids.is_empty() {
        eprintln!(
            "error: job {key} has no stored field grids (run it with `kphi run --field-grids`; its κ summaries are in field_summaries)"
        );
        return Ok(2);
    }
    std::fs::create_dir_all(out)?;
    let rules = RuleSet::default();
    let mut written = 0;
    for (frame_index, depth, bytes) in &grids {
        let frame =
            FieldFrame::decode(bytes).map_err(|e| anyhow::anyhow!("frame {frame_index}: {e}"))?;
        let d = frame.geometry.grain_diameter;
        for field in &frame.fields {
            let label = field.estimator.label(d);
            let masks = cell_kappas(field, &frame.geometry, &rules);
            let mut csv = String::from("r_m,z_m,sigma_rr,sigma_tt,sigma_zz,sigma_rz,sigma_rt,sigma_tz,sigma1,sigma2,sigma3,kappa,admissible,antisymmetry,density,v_r,v_theta,v_z,contacts\n");
            for (cell, mask) in field.cells.iter().zip(&masks) {
                let p = principal(&cell.stress);
                let s = &cell.stress;
                let _ = writeln!(
                    csv,
                    "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
                    field.grid.r_centre(mask.k),
                    field.grid.z_centre(mask.l),
                    s[0],
                    s[4],
                    s[8],
                    0.5 * (s[2] + s[6]),
                    0.5 * (s[1] + s[3]),
                    0.5 * (s[5] + s[7]),
                    p.sigma1,
                    p.sigma2,
                    p.sigma3,
                    p.kappa,
                    mask.admissible as i32,
                    p.antisymmetry,
                    cell.density,
                    cell.velocity[0],
                    cell.velocity[1],
                    cell.velocity[2],
                    cell.contacts
                );
            }
            std::fs::write(
                out.join(format!("fields_{frame_index:03}_{label}.csv")),
                csv,
            )?;
            written += 1;
        }
        crate::vtk::write_field_frame(
            &out.join(format!("fields_{frame_index:03}.vtk")),
            &frame,
            &format!("kphi fields of job {key} at depth {:.3} mm", depth * 1e3),
        )?;
    }
    println!(
        "wrote {} frames ({written} CSV files, one VTK image per frame) of job {key} to {}",
        grids.len(),
        out.display()
    );
    Ok(0)
}

fn export(db_path: &Path, campaign: Option<&str>, out: &Path) -> anyhow::Result<i32> {
    let db = Db::open_read_only(db_path)?;
    std::fs::create_dir_all(out)?;
    let filter = campaign
        .map(|c| {
            format!(
                "WHERE job_key IN (SELECT job_key FROM campaign_jobs WHERE campaign = '{}')",
                c.replace('\'', "''")
            )
        })
        .unwrap_or_default();
    let curves = db.query(&format!("SELECT job_key, sample, depth_m, force_n, h, p, force_bottom_n, force_side_n, force_rim_n, force_lateral_n FROM fdr_samples {filter} ORDER BY job_key, sample"))?;
    std::fs::write(
        out.join("fdr_samples.csv"),
        table::render(&curves, Format::Csv),
    )?;
    let fits = db.query(&format!(
        "SELECT * FROM fits {filter} ORDER BY job_key, method"
    ))?;
    std::fs::write(out.join("fits.csv"), table::render(&fits, Format::Csv))?;
    let links = db.query(&format!(
        "SELECT campaign, job_key, study, parameter, value, replica FROM campaign_jobs {} ORDER BY campaign, study, job_key",
        campaign.map(|c| format!("WHERE campaign = '{}'", c.replace('\'', "''"))).unwrap_or_default()
    ))?;
    std::fs::write(
        out.join("campaign_jobs.csv"),
        table::render(&links, Format::Csv),
    )?;
    let results = db.query(&format!(
        "SELECT j.params_json, r.* FROM results r JOIN jobs j USING (job_key) {} ORDER BY r.job_key",
        filter.replace("WHERE job_key", "WHERE r.job_key")
    ))?;
    std::fs::write(
        out.join("results.csv"),
        table::render(&results, Format::Csv),
    )?;
    println!(
        "wrote {} FDR samples, {} fits, {} job results to {}",
        curves.rows.len(),
        fits.rows.len(),
        results.rows.len(),
        out.display()
    );
    Ok(0)
}

fn run_jobs(db_path: &Path, args: &RunArgs) -> anyhow::Result<i32> {
    let db = open_db(db_path)?;
    if let Some(c) = &args.campaign {
        if !db.campaign_exists(c)? {
            eprintln!("error: no campaign named {c} in {}", db_path.display());
            return Ok(2);
        }
    }
    let total = db.status(args.campaign.as_deref())?;
    let mut options = SchedulerOptions::new(checkpoint_dir(db_path));
    if let Some(w) = args.workers {
        if w == 0 {
            eprintln!("error: --workers must be at least 1");
            return Ok(2);
        }
        options.workers = w;
    }
    if let Some(m) = &args.max_memory {
        match parse_bytes(m) {
            Ok(b) => options.max_memory = b,
            Err(UsageError(msg)) => {
                eprintln!("error: {msg}");
                return Ok(2);
            }
        }
    }
    if !(args.grace > 0.0) {
        eprintln!("error: --grace must be positive");
        return Ok(2);
    }
    options.grace_seconds = args.grace;
    // Several heartbeats per grace period, so a live job is never mistaken for a stale one.
    options.heartbeat_interval = std::time::Duration::from_secs_f64((args.grace / 4.0).min(5.0));
    options.campaign = args.campaign.clone();
    std::fs::create_dir_all(&options.checkpoint_dir)?;
    std::fs::create_dir_all(&options.bed_dir)?;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .worker_threads(2)
        .build()?;
    let db = Arc::new(Mutex::new(db));
    let (sender, receiver) = tokio::sync::mpsc::unbounded_channel();
    let scheduler = Scheduler::new(
        db.clone(),
        Arc::new(DemExecutor {
            store_field_grids: args.field_grids,
            ..DemExecutor::default()
        }),
        Arc::new(DatabaseClock),
        options,
        sender,
    );
    let shutdown = scheduler.shutdown_flag();
    let todo: i64 = total.iter().map(|s| s.queued + s.running).sum();
    let done_before: i64 = total.iter().map(|s| s.done).sum();
    let remaining_cost: f64 = total.iter().map(|s| s.remaining_cost).sum();
    let summary = runtime.block_on(async move {
        let display = tokio::spawn(progress::display(
            receiver,
            todo,
            done_before,
            remaining_cost,
        ));
        let flag = shutdown.clone();
        tokio::spawn(async move {
            let ctrl_c = tokio::signal::ctrl_c();
            #[cfg(unix)]
            {
                let mut term =
                    tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
                        .expect("SIGTERM handler");
                tokio::select! {
                    _ = ctrl_c => {}
                    _ = term.recv() => {}
                }
            }
            #[cfg(not(unix))]
            let _ = ctrl_c.await;
            eprintln!("\ninterrupt: checkpointing running jobs and returning them to the queue…");
            flag.store(true, std::sync::atomic::Ordering::SeqCst);
        });
        let result = scheduler.run().await;
        drop(scheduler);
        let _ = display.await;
        result
    })?;
    runtime.shutdown_timeout(std::time::Duration::from_secs(2));
    println!(
        "finished: {} done, {} failed, {} interrupted, {} lost, {} stale reaped",
        summary.done, summary.failed, summary.interrupted, summary.lost, summary.reaped
    );
    if summary.unclaimable > 0 {
        eprintln!("warning: {} queued job(s) could not be started (memory budget, or held by another process)", summary.unclaimable);
    }
    if summary.interrupted > 0 {
        return Ok(130);
    }
    Ok(if summary.failed > 0 { 1 } else { 0 })
}
