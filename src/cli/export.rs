//! `kphi export`: campaign tables and coarse-grained fields as CSV and VTK.

use super::*;

pub(super) fn export_fields(db_path: &Path, job: Option<&str>, out: &Path) -> anyhow::Result<i32> {
    use crate::analysis::coarse_grain::principal;
    use crate::analysis::field_frame::FieldFrame;
    use crate::analysis::friction_angle::{cell_kappas, RuleSet};
    let Some(prefix) = job else {
        eprintln!("error: kphi export fields needs a job key (or a unique prefix)");
        return Ok(2);
    };
    let db = Db::open_read_only(db_path)?;
    // The one key resolution of every command: exact or a unique hexadecimal prefix.
    let full_key = match super::names::resolve_key(&db, prefix)? {
        Ok(k) => k,
        Err(message) => {
            eprintln!("error: {message}");
            return Ok(2);
        }
    };
    let matches = db.job_with_bed(&full_key)?;
    let key = match matches.as_slice() {
        [(key, _, _)] => key.clone(),
        [] => {
            eprintln!("error: no job matches {prefix:?}");
            return Ok(2);
        }
        _ => {
            eprintln!(
                "error: {prefix:?} matches {} jobs; give more of the key",
                matches.len()
            );
            return Ok(2);
        }
    };
    let grids = db.field_grids(&key)?;
    if grids.is_empty() {
        eprintln!(
            "error: job {key} has no stored field grids (run it with `kphi run --field-grids`; its κ summaries are in field_summaries)"
        );
        return Ok(2);
    }
    std::fs::create_dir_all(out)?;
    let rules = RuleSet::default();
    let mut written = 0;
    for (frame_index, depth, bytes) in &grids {
        let frame =
            FieldFrame::decode(bytes).map_err(|e| anyhow::anyhow!("frame {frame_index}: {e}"))?;
        let d = frame.geometry.grain_diameter;
        for field in &frame.fields {
            let label = field.estimator.label(d);
            let masks = cell_kappas(field, &frame.geometry, &rules);
            let rows = field.cells.iter().zip(&masks).map(|(cell, mask)| {
                let p = principal(&cell.stress);
                let s = &cell.stress;
                FieldCellRow {
                    r_m: field.grid.r_centre(mask.k),
                    z_m: field.grid.z_centre(mask.l),
                    sigma_rr: s[0],
                    sigma_tt: s[4],
                    sigma_zz: s[8],
                    sigma_rz: 0.5 * (s[2] + s[6]),
                    sigma_rt: 0.5 * (s[1] + s[3]),
                    sigma_tz: 0.5 * (s[5] + s[7]),
                    sigma1: p.sigma1,
                    sigma2: p.sigma2,
                    sigma3: p.sigma3,
                    kappa: p.kappa,
                    admissible: mask.admissible as i32,
                    antisymmetry: p.antisymmetry,
                    density: cell.density,
                    v_r: cell.velocity[0],
                    v_theta: cell.velocity[1],
                    v_z: cell.velocity[2],
                    contacts: cell.contacts,
                }
            });
            super::table::write_csv_rows(
                &out.join(format!("fields_{frame_index:03}_{label}.csv")),
                rows,
            )?;
            written += 1;
        }
        crate::vtk::write_field_frame(
            &out.join(format!("fields_{frame_index:03}.vtk")),
            &frame,
            &format!("kphi fields of job {key} at depth {:.3} mm", depth * 1e3),
        )?;
    }
    println!(
        "wrote {} frames ({written} CSV files, one VTK image per frame) of job {key} to {}",
        grids.len(),
        out.display()
    );
    Ok(0)
}

pub(super) fn export(db_path: &Path, campaign: Option<&str>, out: &Path) -> anyhow::Result<i32> {
    let db = Db::open_read_only(db_path)?;
    std::fs::create_dir_all(out)?;
    let tables = db.export_tables(campaign)?;
    for (name, table) in [
        ("fdr_samples.csv", &tables.fdr_samples),
        ("fits.csv", &tables.fits),
        ("campaign_jobs.csv", &tables.campaign_jobs),
        ("results.csv", &tables.results),
        ("job_energy.csv", &tables.job_energy),
        ("phi_readings.csv", &tables.phi_readings),
        ("slope_profiles.csv", &tables.slope_profiles),
    ] {
        std::fs::write(out.join(name), table::render(table, Format::Csv))?;
    }
    let (curves, fits, results) = (&tables.fdr_samples, &tables.fits, &tables.results);
    println!(
        "wrote {} FDR samples, {} fits, {} job results to {}",
        curves.rows.len(),
        fits.rows.len(),
        results.rows.len(),
        out.display()
    );
    Ok(0)
}

/// One cell of an exported field frame: the (r, θ, z) stress components (symmetrised off the
/// diagonal), principal values and κ, the φ mask, density, velocity and contact count.
#[derive(serde::Serialize)]
struct FieldCellRow {
    r_m: f64,
    z_m: f64,
    sigma_rr: f64,
    sigma_tt: f64,
    sigma_zz: f64,
    sigma_rz: f64,
    sigma_rt: f64,
    sigma_tz: f64,
    sigma1: f64,
    sigma2: f64,
    sigma3: f64,
    kappa: f64,
    admissible: i32,
    antisymmetry: f64,
    density: f64,
    v_r: f64,
    v_theta: f64,
    v_z: f64,
    contacts: f64,
}
