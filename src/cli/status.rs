//! `kphi status`: counts, spent and remaining time per campaign.

use super::*;

/// A running job whose heartbeat is older than this (the default `--grace`) is shown as stale.
const STALE_AFTER_SECONDS: f64 = 60.0;

pub(super) fn status(db_path: &Path, campaign: Option<&str>) -> anyhow::Result<i32> {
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
    // The cost model's prediction for the queued and running jobs (a running job counted in
    // full); the campaign's own throughput where a job's parameters cannot be read.
    let (model, _) = predict::cost_model(db_path);
    for s in &rows {
        let remaining = match (
            predict::remaining_seconds(&db, &model, &s.campaign),
            s.throughput,
        ) {
            (Some(seconds), _) => progress::format_seconds(seconds),
            (None, Some(rate)) if rate > 0.0 => progress::format_seconds(s.remaining_cost / rate),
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
    let running = db.running_jobs(campaign)?;
    if !running.is_empty() {
        println!("\nrunning jobs:");
        for r in running.iter().take(50) {
            let state = if r.owner.starts_with("external:") {
                String::new()
            } else if crate::sched::owner_liveness(&r.owner) == crate::db::Liveness::Dead {
                "  — its process is gone: `kphi resume` puts it back at once".into()
            } else if r.seconds_since_heartbeat > STALE_AFTER_SECONDS {
                format!(
                    "  — stale (no heartbeat for more than {STALE_AFTER_SECONDS:.0} s, the default grace): `kphi resume` puts it back"
                )
            } else {
                String::new()
            };
            println!(
                "  {} ({}, {}) on {}, heartbeat {} ago{}",
                &r.job_key[..12.min(r.job_key.len())],
                r.campaign,
                r.kind,
                r.owner.split(':').take(2).collect::<Vec<_>>().join(":"),
                progress::format_seconds(r.seconds_since_heartbeat.max(0.0)),
                state
            );
        }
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
