//! `kphi analyse`: re-fits stored force–depth curves (automatic, manual range in h̃, a campaign
//! window in h_s, unified) and pools the φ readings of each parameter point over its replicas.

use super::*;
use crate::pipeline::measurement;
use crate::pipeline::refit::{refit_curve, RefitInputs};

/// "a,b" with finite a < b (and a ≥ `min`), in units of R.
pub(super) fn parse_window(flag: &str, text: &str, min: f64) -> Result<(f64, f64), UsageError> {
    let parts: Vec<Option<f64>> = text
        .split(',')
        .map(|x| x.trim().parse::<f64>().ok())
        .collect();
    match parts.as_slice() {
        [Some(a), Some(b)] if a.is_finite() && b.is_finite() && *a >= min && a < b => Ok((*a, *b)),
        _ => Err(UsageError(format!(
            "{flag} {text:?}: expected \"min,max\" in units of R with {min} ≤ min < max, e.g. \"1.0,2.0\""
        ))),
    }
}

pub(super) fn analyse(
    db_path: &Path,
    campaign: Option<&str>,
    fit_range: Option<&str>,
    fit_window_hs: Option<&str>,
    phi_window: Option<&str>,
) -> anyhow::Result<i32> {
    let flags = (|| -> Result<_, UsageError> {
        let window =
            |flag, text: Option<&str>, min| text.map(|t| parse_window(flag, t, min)).transpose();
        Ok((
            window("--fit-range", fit_range, 0.0)?,
            window("--fit-window-hs", fit_window_hs, -10.0)?,
            window("--phi-window", phi_window, 0.0)?,
        ))
    })();
    let (range, window_hs, phi_window) = match flags {
        Ok(f) => f,
        Err(UsageError(msg)) => {
            eprintln!("error: {msg}");
            return Ok(2);
        }
    };
    if phi_window.is_some() && campaign.is_none() {
        eprintln!("error: --phi-window is a campaign's analysis setting: give --campaign");
        return Ok(2);
    }
    if window_hs.is_some() && campaign.is_none() {
        eprintln!("error: --fit-window-hs is a campaign's analysis setting: give --campaign");
        return Ok(2);
    }
    if !db_path.exists() {
        eprintln!("error: database {} does not exist", db_path.display());
        return Ok(2);
    }
    let mut db = open_db(db_path)?;
    if !campaign_known(&db, campaign, db_path)? {
        return Ok(2);
    }
    if let (Some(c), Some(text)) = (campaign, fit_window_hs) {
        db.set_campaign_setting(c, "fit_window_hs", text)?;
    }
    if let (Some(c), Some((a, b))) = (campaign, phi_window) {
        db.set_campaign_setting(c, "phi_window", &format!("{a},{b}"))?;
    }
    let curves = db.finished_curves(campaign)?;
    println!(
        "{:<14} {:>12} {:>18} {:>10} {:>10} {:>14} {:>14} {:>15} {:>7}",
        "job",
        "method",
        "K_phi ± error",
        "h_A",
        "h_B",
        "rms residual",
        "R^2",
        "window h_s",
        "steady"
    );
    let scenes: std::collections::HashMap<String, crate::dem::scene::SceneDescription> = db
        .done_penetration_jobs(campaign)?
        .into_iter()
        .filter_map(|(key, json)| {
            let params = crate::sweep::params::params_from_json(&json).ok()?;
            Some((key, crate::sweep::params::scene_from_params(&params)))
        })
        .collect();
    let mut remeasured = 0usize;
    for (key, h, p) in curves {
        // φ is measured again from the stored configurations by today's window rule and
        // readings, so an analysis change reaches φ as it reaches K_φ.
        if let Some(scene) = scenes.get(&key) {
            let stored = db.comoving_sums(&key)?;
            if !stored.is_empty() {
                let radius = scene.intruder_radius();
                let fdr = db.fdr_rows(&key)?;
                let fit_start = crate::analysis::fdr_fit::fit_steady_state(&h, &p, None)
                    .map(|f| f.h_min * radius);
                match crate::pipeline::measurement::remeasure_job(scene, &fdr, fit_start, &stored) {
                    Ok(m) => {
                        db.replace_job_measurement(
                            &key,
                            &m.slope_profile,
                            &m.phi_readings,
                            &m.comoving,
                        )?;
                        remeasured += 1;
                    }
                    Err(e) => eprintln!("warning: job {}: φ not measured again: {e}", &key[..12]),
                }
            }
        }
        let readings = db.job_readings(&key)?;
        let phi_mc = measurement::chosen_reading(&readings, measurement::DEFAULT_ESTIMATOR)
            .and_then(|r| r.phi_deg.map(|phi| (phi, r.error_deg)));
        let inputs = RefitInputs {
            h: &h,
            p: &p,
            hs_offset: db.hs_offset(&key)?,
            psi: db.psi_used(&key)?,
            // The stress φ of the paper's rule, recorded when the job finished.
            phi: db.stored_paper_phi(&key)?,
            phi_mc,
        };
        let refit = refit_curve(&inputs, range, window_hs);
        for note in &refit.notes {
            eprintln!("warning: job {}: {note}", &key[..12]);
        }
        for row in refit.rows {
            let fmt = |x: Option<f64>| x.map(|v| format!("{v:.4}")).unwrap_or_else(|| "-".into());
            let window = match (row.fit_hs_min, row.fit_hs_max) {
                (Some(a), Some(b)) => format!("{a:.2}–{b:.2}"),
                _ => "-".into(),
            };
            // The correlation-aware error where the fit has one.
            let k = match (row.k_phi, row.k_phi_stderr) {
                (Some(k), Some(e)) => format!("{k:.3} ± {e:.3}"),
                (k, _) => fmt(k),
            };
            println!(
                "{:<14} {:>12} {:>18} {:>10} {:>10} {:>14} {:>14} {:>15} {:>7}",
                &key[..12],
                row.method.replace("unified-", "u-"),
                k,
                fmt(row.h_a),
                fmt(row.h_b),
                fmt(row.rms_residual),
                fmt(row.r2),
                window,
                row.steady
                    .map(|s| if s { "yes" } else { "no" })
                    .unwrap_or("-")
            );
            db.store_fit(&key, &row)?;
        }
    }
    println!("\nφ measured again from the stored co-moving configurations for {remeasured} job(s)");
    pool_points(&mut db, campaign, phi_window)
}

/// Groups the done jobs by point key and stores each point's pooled φ readings.
fn pool_points(
    db: &mut Db,
    campaign: Option<&str>,
    phi_window: Option<(f64, f64)>,
) -> anyhow::Result<i32> {
    use std::collections::BTreeMap;
    let mut points: BTreeMap<String, (crate::dem::scene::SceneDescription, Vec<String>)> =
        BTreeMap::new();
    for (key, json) in db.done_penetration_jobs(campaign)? {
        let Ok(params) = crate::sweep::params::params_from_json(&json) else {
            continue;
        };
        let (point, _) = crate::sweep::point_identity(&params);
        let scene = crate::sweep::params::scene_from_params(&params);
        points
            .entry(point)
            .or_insert((scene, Vec::new()))
            .1
            .push(key);
    }
    if points.is_empty() {
        return Ok(0);
    }
    println!();
    println!(
        "{:<14} {:>8} {:>8} {:>16} {:>16} {:>16} {:>9} {:>6} {:>10}",
        "point",
        "replicas",
        "configs",
        "φ Mohr–Coulomb",
        "φ MC debiased",
        "φ mean κ",
        "zone",
        "regime",
        "converged"
    );
    for (point, (scene, jobs)) in points {
        let mut blobs = Vec::new();
        let mut reached = true;
        for job in &jobs {
            blobs.push(db.comoving_sums(job)?);
            reached &= db.job_readings(job)?.iter().any(|r| r.regime_c_reached);
        }
        let rows = match crate::pipeline::pool::pooled_readings(&scene, &blobs, reached, phi_window)
        {
            Ok(rows) => rows,
            Err(e) => {
                eprintln!("warning: point {}: {e}", &point[..12]);
                continue;
            }
        };
        db.store_point_readings(&point, &rows)?;
        let pick = |reading: &str| {
            measurement::default_reading(&rows, reading, measurement::DEFAULT_ESTIMATOR)
        };
        let show = |r: Option<&crate::db::PhiReadingRow>| match r
            .and_then(|r| r.phi_deg.map(|p| (p, r.error_deg)))
        {
            Some((p, Some(e))) => format!("{p:.2} ± {e:.2}°"),
            Some((p, None)) => format!("{p:.2}°"),
            None => "-".into(),
        };
        let mc = pick(measurement::FALLBACK_READING);
        let debiased = pick(measurement::CHOSEN_READING);
        println!(
            "{:<14} {:>8} {:>8} {:>16} {:>16} {:>16} {:>9} {:>6} {:>10}",
            &point[..12],
            jobs.len(),
            mc.map(|r| r.all_configurations).unwrap_or(0),
            show(mc),
            show(debiased),
            show(pick("mean-kappa")),
            mc.map(|r| r.zone_cells.to_string()).unwrap_or("-".into()),
            if reached { "C" } else { "not C" },
            match debiased.or(mc).and_then(|r| r.converged) {
                Some(true) => "yes",
                Some(false) => "no",
                None => "unknown",
            }
        );
        // Over a chosen window, each replica's own reading too (printed, not stored: a job's
        // stored readings stay those of its own window), so the window's effect is seen per job.
        if phi_window.is_some() {
            for (job, blob) in jobs.iter().zip(&blobs) {
                let rows = crate::pipeline::pool::pooled_readings(
                    &scene,
                    std::slice::from_ref(blob),
                    reached,
                    phi_window,
                );
                let rows = rows.unwrap_or_default();
                let find = |reading: &str| {
                    measurement::default_reading(&rows, reading, measurement::DEFAULT_ESTIMATOR)
                };
                let mc = find(measurement::FALLBACK_READING);
                println!(
                    "  job {:<10} {:>8} {:>16} {:>16}",
                    &job[..12.min(job.len())],
                    mc.map(|r| r.all_configurations).unwrap_or(0),
                    show(mc),
                    show(find(measurement::CHOSEN_READING))
                );
            }
        }
    }
    Ok(0)
}
