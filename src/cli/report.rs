//! `kphi report convergence --campaign C`: per varied knob, K_φ and the averaged-field φ at each
//! value (seed mean ± standard error), their difference Δ from the knob's finest value (paired by
//! replica where possible) and whether it is resolved (|Δ| > 2σ_Δ), and the wall time per job.

use super::*;
use crate::pipeline::convergence::{knob_tables, Difference, Mean};

fn mean_text(m: &Option<Mean>, digits: usize) -> String {
    match m {
        Some(Mean {
            mean,
            stderr: Some(se),
            n,
        }) => format!("{mean:.digits$} ± {se:.digits$} ({n})"),
        Some(Mean { mean, n, .. }) => format!("{mean:.digits$} ({n})"),
        None => "—".into(),
    }
}

fn delta_text(d: &Option<Difference>, digits: usize) -> String {
    match d {
        Some(d) => {
            let sigma = d
                .sigma
                .map(|s| format!(" ± {s:.digits$}"))
                .unwrap_or_default();
            let verdict = match d.resolved() {
                Some(true) => "resolved",
                Some(false) => "< 2σ",
                None => "one seed",
            };
            format!(
                "{:+.digits$}{sigma} {verdict}{}",
                d.delta,
                if d.paired { ", paired" } else { "" }
            )
        }
        None => "reference".into(),
    }
}

pub(super) fn convergence(db_path: &Path, campaign: &str) -> anyhow::Result<i32> {
    if !db_path.exists() {
        eprintln!("error: database {} does not exist", db_path.display());
        return Ok(2);
    }
    let db = Db::open_read_only(db_path)?;
    let rows = db.convergence_rows(campaign)?;
    if rows.is_empty() {
        eprintln!("error: campaign {campaign:?} has no finished penetration jobs");
        return Ok(2);
    }
    let tables = knob_tables(&rows);
    if tables.is_empty() {
        eprintln!("error: campaign {campaign:?} varies no single knob one at a time");
        return Ok(2);
    }
    for t in &tables {
        println!(
            "\n{} (reference: {}, the finest studied value)",
            t.knob, t.reference
        );
        println!(
            "{:>10}  {:<20} {:<30} {:<20} {:<30} {:>10}",
            "value", "K_φ (seeds)", "ΔK_φ", "φ (°)", "Δφ (°)", "wall/job"
        );
        for v in &t.values {
            println!(
                "{:>10}  {:<20} {:<30} {:<20} {:<30} {:>10}",
                v.value,
                mean_text(&v.k_phi, 1),
                if v.is_reference {
                    "reference".into()
                } else {
                    delta_text(&v.k_delta, 1)
                },
                mean_text(&v.phi, 2),
                if v.is_reference {
                    "reference".into()
                } else {
                    delta_text(&v.phi_delta, 2)
                },
                v.wall_seconds
                    .map(|w| progress::format_seconds(w.mean))
                    .unwrap_or_else(|| "—".into())
            );
        }
    }
    println!("\nK_φ: method `auto` (correlation-aware linear fit); φ: averaged-field Mohr–Coulomb reading (`auto-mc`); ± = standard error over seeds; resolved = |Δ| > 2σ_Δ.");
    Ok(0)
}
