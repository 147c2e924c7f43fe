//! `kphi report cost --campaign C`: how well the cost model predicts a campaign's jobs. Each job
//! and bed with a finished from-scratch attempt is predicted by the model fitted to every other
//! record of the database (never its own), in CPU time (load-free) and in wall time with the
//! machine to itself; the job's own share of threads × wall says how loaded it ran.

use super::*;
use crate::pipeline::cost_model::{leave_one_job_out, HeldOutCheck};

/// The acceptance band of a prediction.
const TOLERANCE: f64 = 0.25;
/// Attempts whose share is at least this fraction of the quiet share count as quiet.
const QUIET_FRACTION: f64 = 0.8;

fn ratio_text(r: Option<f64>) -> String {
    r.map_or("—".into(), |r| format!("{r:.2}"))
}

pub(super) fn cost(db_path: &Path, campaign: &str) -> anyhow::Result<i32> {
    let db = Db::open_read_only(db_path)?;
    if !db.campaign_exists(campaign)? {
        eprintln!(
            "error: no campaign '{campaign}' in {} (kphi status lists them)",
            db_path.display()
        );
        return Ok(2);
    }
    let all = db.cost_observations(i64::MAX)?;
    let checked = db.campaign_cost_observations(campaign)?;
    let checks = leave_one_job_out(&all, &checked);
    if checks.is_empty() {
        println!("campaign {campaign}: no job has a finished attempt that ran from scratch");
        return Ok(2);
    }
    let quiet = crate::pipeline::cost_model::CostModel::fit(&all);
    println!(
        "campaign {campaign}: {} jobs and beds, each predicted by the model fitted to the other records of {} ({} phases)",
        checks.len(),
        db_path.display(),
        all.len()
    );
    println!(
        "{:<12} {:<11} {:>3} {:>9} {:>9} {:>5}  {:>9} {:>5} {:>9} {:>5}",
        "job", "kind", "thr", "CPU", "predicted", "ratio", "wall", "share", "quiet", "ratio"
    );
    let mut cpu_ratios = Vec::new();
    let (mut measured_cpu, mut predicted_cpu) = (0.0, 0.0);
    let mut quiet_walls = Vec::new();
    for c in &checks {
        let p = c.predicted.as_ref();
        let cpu_ratio = p.map(|p| p.cpu_seconds / c.measured_cpu);
        let wall_ratio = p.map(|p| p.seconds() / c.measured_wall);
        if let Some(p) = p {
            measured_cpu += c.measured_cpu;
            predicted_cpu += p.cpu_seconds;
            cpu_ratios.push(p.cpu_seconds / c.measured_cpu);
            let quiet_share = quiet.clone().for_threads(c.threads as usize).quiet_share();
            if quiet_share.is_some_and(|s| c.share() >= QUIET_FRACTION * s) {
                quiet_walls.push((c, p.seconds()));
            }
        }
        println!(
            "{:<12} {:<11} {:>3} {:>9} {:>9} {:>5}  {:>9} {:>4.0}% {:>9} {:>5}",
            &c.job_key[..12.min(c.job_key.len())],
            c.kind,
            c.threads,
            progress::format_seconds(c.measured_cpu),
            p.map_or("—".into(), |p| progress::format_seconds(p.cpu_seconds)),
            ratio_text(cpu_ratio),
            progress::format_seconds(c.measured_wall),
            100.0 * c.share(),
            p.map_or("—".into(), |p| progress::format_seconds(p.seconds())),
            ratio_text(wall_ratio),
        );
    }
    let within = cpu_ratios
        .iter()
        .filter(|r| (*r - 1.0).abs() <= TOLERANCE)
        .count();
    println!();
    println!(
        "CPU time, all {} predicted: campaign total predicted {} against {} measured (ratio {:.2}); {within} of {} jobs within ±{:.0} %",
        cpu_ratios.len(),
        progress::format_seconds(predicted_cpu),
        progress::format_seconds(measured_cpu),
        predicted_cpu / measured_cpu.max(f64::MIN_POSITIVE),
        cpu_ratios.len(),
        100.0 * TOLERANCE
    );
    print_quiet_walls(&quiet_walls);
    println!(
        "CPU = the job's own threads' CPU time in the modelled phases; share = CPU / (threads × wall); quiet = the predicted wall with the machine to itself (the share of the least contended attempts); ratio = predicted / measured."
    );
    Ok(0)
}

fn print_quiet_walls(quiet: &[(&HeldOutCheck, f64)]) {
    if quiet.is_empty() {
        println!(
            "wall time: no job of this campaign ran with the machine to itself (share ≥ {:.0} % of the quiet share), so its quiet-machine prediction is untested here",
            100.0 * QUIET_FRACTION
        );
        return;
    }
    let measured: f64 = quiet.iter().map(|(c, _)| c.measured_wall).sum();
    let predicted: f64 = quiet.iter().map(|(_, p)| p).sum();
    let within = quiet
        .iter()
        .filter(|(c, p)| (p / c.measured_wall - 1.0).abs() <= TOLERANCE)
        .count();
    println!(
        "wall time of the {} jobs that ran with the machine nearly to themselves: predicted {} against {} measured (ratio {:.2}); {within} within ±{:.0} %",
        quiet.len(),
        progress::format_seconds(predicted),
        progress::format_seconds(measured),
        predicted / measured.max(f64::MIN_POSITIVE),
        100.0 * TOLERANCE
    );
}
