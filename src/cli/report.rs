//! `kphi report convergence --campaign C`: per varied knob, K_φ and the averaged-field φ at each
//! value (seed mean ± standard error), their difference Δ from the knob's finest value (paired by
//! replica where possible) and whether it is resolved (|Δ| > 2σ_Δ), and the wall time per job;
//! with three or more baseline seeds, whether the single-run error bar describes their scatter.
//! `kphi report numerics --campaign C`: per penetration job, the numbers that say whether its
//! integration can be trusted.

use super::*;
use crate::pipeline::convergence::{
    error_bar_check, finest_end, knob_label, knob_tables, Difference, ErrorBarCheck, Mean,
};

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
                if d.paired {
                    ", paired"
                } else if d.single_run {
                    ", 1 seed: its σ̂"
                } else {
                    ""
                }
            )
        }
        None => "reference".into(),
    }
}

/// The common K_φ window of `--k-window` (h̃) or `--k-window-hs` (h_s), if either is given.
pub(super) fn k_window_arg(
    (travel, below_surface): (Option<&str>, Option<&str>),
) -> Result<Option<crate::pipeline::k_window::KWindow>, UsageError> {
    use crate::pipeline::k_window::KWindow;
    Ok(match (travel, below_surface) {
        (Some(t), _) => {
            let (a, b) = super::analyse::parse_window("--k-window", t, 0.0)?;
            Some(KWindow::Travel(a, b))
        }
        (None, Some(t)) => {
            let (a, b) = super::analyse::parse_window("--k-window-hs", t, -10.0)?;
            Some(KWindow::BelowSurface(a, b))
        }
        (None, None) => None,
    })
}

/// Runs a command with its parsed `--k-window`/`--k-window-hs`, or refuses a bad one with exit 2
/// before anything is read or written.
pub(super) fn with_k_window(
    k_window: (Option<&str>, Option<&str>),
    command: impl FnOnce(Option<crate::pipeline::k_window::KWindow>) -> anyhow::Result<i32>,
) -> anyhow::Result<i32> {
    match k_window_arg(k_window) {
        Ok(window) => command(window),
        Err(UsageError(message)) => {
            eprintln!("error: {message}");
            Ok(2)
        }
    }
}

pub(super) fn convergence(
    db_path: &Path,
    campaign: &str,
    window: Option<crate::pipeline::k_window::KWindow>,
) -> anyhow::Result<i32> {
    let rows = match crate::pipeline::campaign_source::load_rows_with(campaign, db_path, window)? {
        Ok((rows, notes)) => {
            for note in notes {
                eprintln!("note: {note}");
            }
            rows
        }
        Err(message) => {
            eprintln!("error: {message}");
            return Ok(2);
        }
    };
    let tables = knob_tables(&rows);
    let checks = baseline_error_bars(&rows);
    if tables.is_empty() && checks.is_empty() {
        eprintln!(
            "error: campaign {campaign:?} varies no single knob one at a time and has fewer than three baseline seeds"
        );
        return Ok(2);
    }
    for t in &tables {
        println!(
            "\n{} (reference: {}, {})",
            t.knob,
            knob_label(&t.knob, t.reference),
            if finest_end(&t.knob).is_some() {
                "the finest studied value"
            } else {
                "the baseline's value"
            }
        );
        println!(
            "{:>13}  {:<20} {:<30} {:<20} {:<30} {:>10} {:>10}",
            "value", "K_φ (seeds)", "ΔK_φ", "φ (°)", "Δφ (°)", "wall/job", "|R|/W_int"
        );
        for v in &t.values {
            println!(
                "{:>13}  {:<20} {:<30} {:<20} {:<30} {:>10} {:>10}",
                knob_label(&t.knob, v.value),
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
                    .unwrap_or_else(|| "—".into()),
                v.energy_residual
                    .map(|r| format!("{:.2} %", 100.0 * r.mean))
                    .unwrap_or_else(|| "—".into())
            );
        }
    }
    for (name, c) in &checks {
        println!(
            "\n{name} of the baseline, {} seeds: mean {:.2}, seed-to-seed sd s = {:.2}, mean single-run σ̂ = {:.2}: σ̂/s = {:.2}, 90 % χ² interval [{:.2}, {:.2}] → {}",
            c.n,
            c.mean,
            c.sample_sd,
            c.mean_sigma_hat,
            c.ratio,
            c.interval.0,
            c.interval.1,
            if c.consistent() {
                "the single-run error bar describes the scatter"
            } else if c.ratio > c.interval.1 {
                "σ̂ overstates the scatter (revise the error model)"
            } else {
                "σ̂ understates the scatter (revise the error model)"
            }
        );
    }
    let k_method = match window {
        Some(w) => format!(
            "linear fit over {} for every job (correlation-aware error)",
            w.label()
        ),
        None => "method `auto` (correlation-aware linear fit)".to_string(),
    };
    println!("\nK_φ: {k_method}; φ: averaged-field Mohr–Coulomb reading (`auto-mc`: less its jackknife bias for jobs measured since 2026-12-22, window from regime C but not before the K_φ fit's start); ± = standard error over seeds; resolved = |Δ| > 2σ_Δ; |R|/W_int = the energy balance's residual over the intruder's work (flagged above 1 %).");
    Ok(0)
}

/// The error-bar checks of K_φ and φ over the baseline jobs (no knob varied), one per job.
fn baseline_error_bars(rows: &[crate::db::ConvergenceRow]) -> Vec<(&'static str, ErrorBarCheck)> {
    let mut seen = std::collections::BTreeSet::new();
    let baseline: Vec<_> = rows
        .iter()
        .filter(|r| r.parameter.is_empty() && seen.insert(r.job_key.clone()))
        .collect();
    let k: Vec<(f64, f64)> = baseline
        .iter()
        .filter_map(|r| Some((r.k_phi?, r.k_phi_stderr?)))
        .collect();
    let phi: Vec<(f64, f64)> = baseline
        .iter()
        .filter_map(|r| Some((r.phi_deg?, r.phi_error_deg?)))
        .collect();
    [
        ("K_φ", error_bar_check(&k)),
        ("φ (°)", error_bar_check(&phi)),
    ]
    .into_iter()
    .filter_map(|(name, c)| Some((name, c?)))
    .collect()
}

/// The penetration's time step in Rayleigh times (its own, or the job's).
fn penetration_dt_fraction(params_json: &str) -> Option<f64> {
    let params = crate::sweep::params::params_from_json(params_json).ok()?;
    crate::sweep::params::penetration_dt_of(&params)
        .or_else(|| params.get("numerics.dt_fraction").map(|v| v.as_f64()))
}

pub(super) fn numerics(db_path: &Path, campaign: &str) -> anyhow::Result<i32> {
    if !db_path.exists() {
        eprintln!("error: database {} does not exist", db_path.display());
        return Ok(2);
    }
    let db = Db::open_read_only(db_path)?;
    db.require_current_schema()?;
    let rows = db.numerics_rows(campaign)?;
    if rows.is_empty() {
        eprintln!("error: campaign {campaign:?} has no penetration jobs");
        return Ok(2);
    }
    let number = |x: Option<f64>, digits: usize| {
        x.map(|v| format!("{v:.digits$}"))
            .unwrap_or_else(|| "—".into())
    };
    println!(
        "{:<12} {:<34} {:>2} {:>6} {:<8} {:>8} {:>6} {:>11} {:>7} {:>11} {:>6} {:>9} {:>4}",
        "job",
        "point",
        "r",
        "dt/T_R",
        "state",
        "steps",
        "dt·ω",
        "p99.9 n/t",
        "steps/c",
        "δ/r p99.9",
        "δ/r",
        "|R|/W_int",
        "warn"
    );
    for r in &rows {
        let point = if r.parameter.is_empty() {
            "baseline".to_string()
        } else {
            format!("{}={}", r.parameter, r.value.as_deref().unwrap_or("?"))
        };
        let warnings = r
            .warnings
            .as_deref()
            .and_then(|w| serde_json::from_str::<Vec<String>>(w).ok())
            .map_or(0, |w| w.len());
        println!(
            "{:<12} {:<34} {:>2} {:>6} {:<8} {:>8} {:>6} {:>11} {:>7} {:>11} {:>6} {:>9} {:>4}",
            &r.job_key[..12.min(r.job_key.len())],
            point,
            r.replica,
            number(penetration_dt_fraction(&r.params_json), 2),
            r.state,
            r.steps.map_or("—".into(), |s| s.to_string()),
            number(r.max_stiffness_number, 2),
            format!(
                "{}/{}",
                number(r.stiffness_normal_p999, 2),
                number(r.stiffness_tangential_p999, 2)
            ),
            // Steps per half-period of the stiffest 0.1 % of loaded grain–grain contacts: the
            // resolution of a collision there.
            number(r.stiffness_normal_p999.map(|w| std::f64::consts::PI / w), 0),
            format!(
                "{}/{}",
                number(r.overlap_pairs_p999, 3),
                number(r.overlap_intruder_p999, 3)
            ),
            number(r.max_overlap_fraction, 2),
            r.energy_residual
                .map_or("—".into(), |x| format!("{:.2} %", 100.0 * x)),
            warnings
        );
        if let Some(error) = &r.last_error {
            if r.state == "failed" {
                println!("{:<12} failed: {error}", "");
            }
        }
    }
    println!(
        "\ndt·ω: the run's largest dt·√(k/m*) (preparation included); p99.9 n/t: 99.9th percentiles of the grain–grain normal and tangential–rotational numbers over the attempt's samples; steps/c = π / (dt·ω_n at p99.9), steps per contact half-period; δ/r p99.9: grain–grain / grain–intruder; δ/r: the largest overlap; |R|/W_int: the energy balance's residual (flagged above 1 %); warn: warnings of the job."
    );
    Ok(0)
}
