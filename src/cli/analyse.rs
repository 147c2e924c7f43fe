//! `kphi analyse`: re-fits stored force–depth curves (automatic, manual range, unified).

use super::*;

pub(super) fn analyse(
    db_path: &Path,
    campaign: Option<&str>,
    fit_range: Option<&str>,
) -> anyhow::Result<i32> {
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
        let psi = db.psi_used(&key)?;
        // The stress φ of the paper's rule, recorded when the job finished.
        let phi = db.stored_paper_phi(&key)?;
        let refit = crate::pipeline::refit::refit_curve(&h, &p, psi, phi, range);
        for note in &refit.notes {
            eprintln!("warning: job {}: {note}", &key[..12]);
        }
        let rows = refit.rows;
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
