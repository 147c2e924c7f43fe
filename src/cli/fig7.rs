//! `kphi fig7`: the φ–K_φ dataset, theory curve and figures.

use super::*;

pub(super) fn fig7(db_path: &Path, campaign: Option<&str>, out: &Path) -> anyhow::Result<i32> {
    use crate::db::Cell;
    use crate::plots::{Curve, PhiKPoint};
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
    let points = db.fig7_points(campaign)?;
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
    let real = |v: &Cell| v.as_f64();
    let text = |v: &Cell| v.to_text();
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
            let (h, p) = db.fdr_curve(&key)?;
            let parameter = text(&row[2]);
            curves.push(Curve {
                label: format!(
                    "{}#{} (K_φ {})",
                    if parameter.is_empty() {
                        "baseline ".to_string()
                    } else {
                        format!("{parameter} = {} ", text(&row[3]))
                    },
                    text(&row[4]),
                    real(&row[8])
                        .map(|k| format!("{k:.1}"))
                        .unwrap_or("-".into())
                ),
                h,
                p,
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
