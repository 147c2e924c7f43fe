//! `kphi fig7`: the φ–K_φ dataset, theory curve and figures.

use super::*;

pub(super) fn fig7(
    db_path: &Path,
    campaign: Option<&str>,
    out: &Path,
    window: Option<crate::pipeline::k_window::KWindow>,
) -> anyhow::Result<i32> {
    use crate::db::Cell;
    use crate::pipeline::k_window::{k_in_window, KWindow};
    use crate::plots::{Curve, PhiKPoint};
    let db = Db::open_read_only(db_path)?;
    if !campaign_known(&db, campaign, db_path)? {
        return Ok(2);
    }
    std::fs::create_dir_all(out)?;
    let mut points = db.fig7_points(campaign)?;
    // K_φ over the common window, appended as two columns: the plotted K_φ is then that one.
    let (k_col, k_err_col) = match window {
        None => (8, 9),
        Some(window) => {
            let mut uncovered = Vec::new();
            for row in points.rows.iter_mut() {
                let key = row[5].to_text();
                // The same curves and depths as `report convergence --k-window` fits.
                let samples = db.fdr_with_hs(&key)?;
                let travel = matches!(window, KWindow::Travel(..));
                let depth: Option<Vec<f64>> = samples
                    .iter()
                    .map(|s| if travel { Some(s.0) } else { s.1 })
                    .collect();
                let fit = depth.and_then(|depth| {
                    let p = samples.iter().map(|s| s.2).collect();
                    let curve = crate::pipeline::k_window::Curve { h_s: depth, p };
                    k_in_window(&curve, window.bounds())
                });
                if fit.is_none() {
                    uncovered.push(key[..12.min(key.len())].to_string());
                }
                let (k, e) = fit.map_or((Cell::Null, Cell::Null), |(k, e)| {
                    (Cell::Real(k), Cell::Real(e))
                });
                row.push(k);
                row.push(e);
            }
            if !uncovered.is_empty() {
                eprintln!(
                    "note: {} job(s) whose curve does not cover {} are not plotted: {}",
                    uncovered.len(),
                    window.label(),
                    uncovered.join(", ")
                );
            }
            points.columns.push("k_phi_window".into());
            points.columns.push("k_phi_window_stderr".into());
            let n = points.columns.len();
            (n - 2, n - 1)
        }
    };
    std::fs::write(
        out.join("fig7_points.csv"),
        table::render(&points, Format::Csv),
    )?;
    let mut theory = Vec::new();
    for i in 0..=100 {
        let phi = 0.5 * i as f64;
        theory.push((phi, crate::analysis::malt::k_of_phi_deg(phi)?));
    }
    #[derive(serde::Serialize)]
    struct TheoryRow {
        phi_deg: f64,
        k_phi: f64,
    }
    table::write_csv_rows(
        &out.join("theory_curve.csv"),
        theory
            .iter()
            .map(|&(phi_deg, k_phi)| TheoryRow { phi_deg, k_phi }),
    )?;
    let real = |v: &Cell| v.as_f64();
    let text = |v: &Cell| v.to_text();
    let mut plotted = Vec::new();
    let mut without_phi = 0;
    // Fig. 7 plots φ of the averaged co-moving field (Mohr–Coulomb reading, ± its jackknife
    // error); the single-frame φ stays in the CSV (`phi_deg`) for comparison only.
    for row in &points.rows {
        match (real(&row[13]), real(&row[k_col])) {
            (Some(phi), Some(k)) => plotted.push(PhiKPoint {
                study: text(&row[1]),
                label: if text(&row[2]).is_empty() {
                    "baseline".into()
                } else {
                    format!("{} = {}", text(&row[2]), text(&row[3]))
                },
                phi_deg: phi,
                phi_spread_deg: real(&row[14]).unwrap_or(0.0),
                k_phi: k,
                k_error: real(&row[k_err_col]).unwrap_or(0.0),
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
        let mut drawn: Vec<String> = Vec::new();
        for row in points.rows.iter().filter(|r| text(&r[1]) == *study) {
            let key = text(&row[5]);
            // Each job once, even when several links of the study name it.
            if drawn.contains(&key) {
                continue;
            }
            drawn.push(key.clone());
            let (h, p) = db.fdr_curve(&key)?;
            let parameter = text(&row[2]);
            let fit = db.linear_fit(&key, "auto")?;
            let offset = match (
                fit.as_ref().and_then(|f| f.fit_hs_min),
                fit.as_ref().and_then(|f| f.fit_h_min),
            ) {
                (Some(hs), Some(h)) => Some(hs - h),
                _ => None,
            };
            let slopes = match offset {
                Some(o) => db
                    .slope_profile(&key)?
                    .iter()
                    .map(|s| (s.h_s - o, s.slope, s.stderr))
                    .collect(),
                None => Vec::new(),
            };
            let k_text = match (real(&row[8]), real(&row[9])) {
                (Some(k), Some(e)) => format!("K_φ {k:.1} ± {e:.1}"),
                (Some(k), None) => format!("K_φ {k:.1}"),
                _ => "K_φ -".into(),
            };
            curves.push(Curve {
                label: format!(
                    "{}#{} ({k_text})",
                    if parameter.is_empty() {
                        "baseline ".to_string()
                    } else {
                        format!("{parameter} = {} ", text(&row[3]))
                    },
                    text(&row[4]),
                ),
                h,
                p,
                fit: fit
                    .as_ref()
                    .and_then(|f| Some((f.k_phi?, f.p0?, f.fit_h_min?, f.fit_h_max?))),
                regimes: fit.as_ref().map(|f| (f.h_a, f.h_b)).unwrap_or((None, None)),
                slopes,
            });
        }
        let safe = file_stem_of(study);
        crate::plots::fdr_panel(
            &out.join(format!("fdr_{safe}")),
            &format!("FDR, study {study}"),
            &curves,
        )?;
    }
    std::fs::write(
        out.join("fig7.caption.txt"),
        format!(
            "Fig. 7 of Feng, Blumenfeld & Liu (2019) regenerated by kphi.\nCampaign: {}. Commit: {COMMIT}. Kernel model: {}. Date: {}.\nφ: Mohr–Coulomb fit q = p sin φ over the plastic zone of the averaged co-moving stress (Gaussian, w = d/2, strain-rate threshold 0.02 v/d), less its jackknife bias (the plain fit for jobs measured before 2026-12-22 or with one configuration), ± its jackknife error over independent configurations (fits method auto-mc). K_φ: {k_text} ± its correlation-aware error. Marker: study; colour: varied value. Curve: MALT, eqs 10–11. Jobs without an averaged-field φ ({without_phi}) are in fig7_points.csv but not plotted.\n",
            campaign.unwrap_or("all campaigns"),
            crate::dem::MODEL_VERSION,
            today(),
            k_text = match window {
                None => "automatic steady-state fit".to_string(),
                Some(w) => format!("linear fit over the common window {} of every job", w.label()),
            },
        ),
    )?;
    println!(
        "wrote {} points ({} without φ, not plotted), the theory curve, fig7.svg/.png and {} FDR panels to {}",
        points.rows.len(),
        without_phi,
        studies.len(),
        out.display()
    );
    Ok(0)
}
