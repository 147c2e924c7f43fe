//! `kphi export`: campaign tables and coarse-grained fields as CSV and VTK.

use super::*;

pub(super) fn export_fields(db_path: &Path, job: Option<&str>, out: &Path) -> anyhow::Result<i32> {
    use crate::analysis::coarse_grain::principal;
    use crate::analysis::field_frame::FieldFrame;
    use crate::analysis::friction_angle::{cell_kappas, RuleSet};
    use std::fmt::Write as _;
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
            let mut csv = String::from("r_m,z_m,sigma_rr,sigma_tt,sigma_zz,sigma_rz,sigma_rt,sigma_tz,sigma1,sigma2,sigma3,kappa,admissible,antisymmetry,density,v_r,v_theta,v_z,contacts\n");
            for (cell, mask) in field.cells.iter().zip(&masks) {
                let p = principal(&cell.stress);
                let s = &cell.stress;
                let _ = writeln!(
                    csv,
                    "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
                    field.grid.r_centre(mask.k),
                    field.grid.z_centre(mask.l),
                    s[0],
                    s[4],
                    s[8],
                    0.5 * (s[2] + s[6]),
                    0.5 * (s[1] + s[3]),
                    0.5 * (s[5] + s[7]),
                    p.sigma1,
                    p.sigma2,
                    p.sigma3,
                    p.kappa,
                    mask.admissible as i32,
                    p.antisymmetry,
                    cell.density,
                    cell.velocity[0],
                    cell.velocity[1],
                    cell.velocity[2],
                    cell.contacts
                );
            }
            std::fs::write(
                out.join(format!("fields_{frame_index:03}_{label}.csv")),
                csv,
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
