//! `kphi status`: counts, spent and remaining time per campaign.

use super::*;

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
