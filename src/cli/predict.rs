//! Predicted wall time of a sweep (`kphi submit --dry-run`) and of a campaign's remaining jobs
//! (`kphi status`), from the cost model fitted to the database's recorded attempts.

use super::*;
use crate::pipeline::cost::{CostModel, Prediction};

/// Recent attempts the model is fitted to.
const FIT_ATTEMPTS: i64 = 500;
/// Per-job lines printed before the rest is summarised.
const LISTED_JOBS: usize = 40;

/// The model fitted to `db_path`'s records, or the default rates when it has none (or does
/// not exist: a dry run writes nothing, so it never creates the database), predicting one job
/// at a time on all of this machine's cores (what `kphi run --workers 1` does).
pub(super) fn cost_model(db_path: &Path) -> (CostModel, usize) {
    let observations = if db_path.exists() {
        Db::open_read_only(db_path)
            .and_then(|db| db.cost_observations(FIT_ATTEMPTS))
            .unwrap_or_default()
    } else {
        Vec::new()
    };
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    (
        CostModel::fit(&observations).for_threads(cores),
        observations.len(),
    )
}

fn kind_of(job: &sweep::ExpandedJob) -> &'static str {
    if sweep::params::is_triaxial(&job.params) {
        "triaxial"
    } else {
        "penetration"
    }
}

/// Prints each distinct job's predicted wall time (its bed's once, where it needs one) and the
/// total, in jobs run one after another on this machine's recorded rates.
pub(super) fn print_sweep_prediction(db_path: &Path, sweep: &sweep::Sweep) {
    let (model, records) = cost_model(db_path);
    // Jobs and beds already done in the database cost nothing more.
    let done = if db_path.exists() {
        let mut keys: Vec<&str> = sweep.jobs.iter().map(|j| j.key.as_str()).collect();
        keys.extend(sweep.jobs.iter().map(|j| j.bed_key.as_str()));
        Db::open_read_only(db_path)
            .and_then(|db| db.done_among(&keys))
            .unwrap_or_default()
    } else {
        Default::default()
    };
    let mut already = 0usize;
    let mut seen_jobs = std::collections::HashSet::new();
    let mut seen_beds = std::collections::HashSet::new();
    let mut total = 0.0;
    let mut total_cpu = 0.0;
    let mut defaults = false;
    let mut lines = Vec::new();
    let mut add = |label: String, prediction: Option<Prediction>| match prediction {
        Some(p) => {
            total += p.seconds();
            total_cpu += p.cpu_seconds;
            defaults |= p.uses_defaults;
            let phases = p
                .phases
                .iter()
                .filter(|(_, s)| *s > 0.0)
                .map(|(name, s)| format!("{name} {}", progress::format_seconds(*s)))
                .collect::<Vec<_>>()
                .join(", ");
            lines.push(format!(
                "  {label:<44} {:>10}  ({phases})",
                progress::format_seconds(p.seconds())
            ));
        }
        None => lines.push(format!("  {label:<44} {:>10}", "unknown")),
    };
    for job in &sweep.jobs {
        if !seen_jobs.insert(job.key.clone()) {
            continue;
        }
        if done.contains(&job.key) {
            already += 1;
            continue;
        }
        let kind = kind_of(job);
        if kind == "penetration"
            && !done.contains(&job.bed_key)
            && seen_beds.insert(job.bed_key.clone())
        {
            add(
                format!("bed {}", &job.bed_key[..12.min(job.bed_key.len())]),
                model.predict("bed", &job.bed_json),
            );
        }
        let what = match &job.value {
            Some(v) => format!("{} {}={v}", job.study, job.parameter),
            None => job.study.clone(),
        };
        add(
            format!(
                "{} {} r{}",
                &job.key[..12.min(job.key.len())],
                what,
                job.replica
            ),
            model.predict(kind, &job.canonical_json),
        );
    }
    let share = match model.quiet_share() {
        Some(s) => format!(
            "{:.0} % of its threads' time measured on this machine's least contended attempts",
            100.0 * s
        ),
        None => "no attempt recorded at this thread count".to_string(),
    };
    println!(
        "predicted wall time per job with the machine to itself (one job at a time on {} thread(s); CPU rates of {records} recorded phases; parallel share {share}):",
        model.threads()
    );
    for line in lines.iter().take(LISTED_JOBS) {
        println!("{line}");
    }
    if lines.len() > LISTED_JOBS {
        println!("  … and {} more", lines.len() - LISTED_JOBS);
    }
    if already > 0 {
        println!(
            "  ({already} jobs already done in {} are not counted)",
            db_path.display()
        );
    }
    println!(
        "total: {} for {} jobs and {} beds (CPU {}){}",
        progress::format_seconds(total),
        seen_jobs.len() - already,
        seen_beds.len(),
        progress::format_seconds(total_cpu),
        if defaults {
            " (some phases at default rates: nothing like them recorded in this database yet)"
        } else {
            ""
        }
    );
}

/// Predicted seconds of a campaign's queued and running jobs, or None when some job's
/// parameters cannot be read.
pub(super) fn remaining_seconds(db: &Db, model: &CostModel, campaign: &str) -> Option<f64> {
    let pending = db.pending_jobs(Some(campaign)).ok()?;
    let mut total = 0.0;
    for (_, kind, params_json) in pending {
        total += model.predict(&kind, &params_json)?.seconds();
    }
    Some(total)
}
