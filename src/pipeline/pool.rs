//! Pooling the replicas of one parameter point: their co-moving configurations are independent,
//! so the point's averaged field is the sum of all of them, and its φ readings carry a jackknife
//! error over every configuration of every replica.

use super::measurement::{configuration_readings, mark_convergence};
use crate::analysis::comoving::{decode_configurations, in_depth_window, ComovingSums};
use crate::analysis::phi_readings::{read_phi, FlowScales, ReadingSettings};
use crate::db::PhiReadingRow;
use crate::dem::scene::SceneDescription;

/// The Gaussian width in d of an estimator label (`gauss-w0.500d` → 0.5; NaN for another).
pub fn width_d_of_label(label: &str) -> f64 {
    label
        .strip_prefix("gauss-w")
        .and_then(|s| s.strip_suffix('d'))
        .and_then(|s| s.parse::<f64>().ok())
        .unwrap_or(f64::NAN)
}

/// The configurations of one stored blob that a reading uses: those of the job's own window,
/// or, given `window` (depths in m), those whose frames all lie in it.
pub fn windowed(blob: &[u8], window: Option<(f64, f64)>) -> Result<Vec<ComovingSums>, String> {
    let all = decode_configurations(blob)?;
    Ok(match window {
        Some((start, end)) => in_depth_window(&all, start, end),
        None => all.into_iter().filter(|c| c.in_window).collect(),
    })
}

/// The pooled readings of one point from its jobs' stored sums (estimator label, blob), over
/// each job's own window or over `window` (the intruder's travel since the start of the
/// penetration, h̃ = h/R, as for the FDR). `regime_c_reached` is true only when every replica
/// reached it.
pub fn pooled_readings(
    scene: &SceneDescription,
    jobs: &[Vec<(String, Vec<u8>)>],
    regime_c_reached: bool,
    window: Option<(f64, f64)>,
) -> Result<Vec<PhiReadingRow>, String> {
    let radius = scene.intruder_radius();
    let window_rows = window.map_or((None, None), |(a, b)| (Some(a), Some(b)));
    let window = window.map(|(a, b)| (a * radius, b * radius));
    let mut labels: Vec<String> = jobs
        .iter()
        .flat_map(|j| j.iter().map(|(l, _)| l.clone()))
        .collect();
    labels.sort();
    labels.dedup();
    let mut rows = Vec::new();
    for label in labels {
        let mut configurations: Vec<ComovingSums> = Vec::new();
        for job in jobs {
            for (l, blob) in job {
                if *l == label {
                    configurations.extend(windowed(blob, window)?);
                }
            }
        }
        if configurations.is_empty() {
            continue;
        }
        // Configurations of one job before and inside its window, and of different replicas,
        // differ only in their row range; other differences are an error.
        let configurations = crate::analysis::comoving::align(&configurations)?;
        rows.extend(configuration_readings(
            scene,
            &label,
            width_d_of_label(&label),
            &configurations,
            window_rows,
            regime_c_reached,
        )?);
    }
    mark_convergence(&mut rows);
    Ok(rows)
}

/// The cells of an averaged field for `plots::fields`, and the chosen φ reading of it.
pub fn field_figure_cells(
    scene: &SceneDescription,
    configurations: &[ComovingSums],
) -> Result<Option<(Vec<crate::plots::fields::FieldCell>, f64, f64, Option<f64>)>, String> {
    use crate::analysis::comoving::{align, pool};
    use crate::analysis::phi_readings::analyse_field;
    let configurations = &align(configurations)?[..];
    let Some(pooled) = pool(configurations)? else {
        return Ok(None);
    };
    let scales = FlowScales {
        intruder_speed: scene.intruder_speed,
        intruder_radius: scene.intruder_radius(),
        grain_diameter: scene.grain_diameter,
        grain_density: scene.material.density,
    };
    let settings = ReadingSettings::default();
    let field = analyse_field(&pooled, &scales, &settings);
    let admissible =
        |c: &crate::analysis::phi_readings::AnalysedCell| c.sigma[2] > 0.0 && c.kappa.is_finite();
    let kappa_max = field
        .cells
        .iter()
        .flatten()
        .filter(|c| admissible(c))
        .map(|c| c.kappa)
        .fold(f64::NEG_INFINITY, f64::max);
    let cells = field
        .cells
        .iter()
        .flatten()
        .map(|c| crate::plots::fields::FieldCell {
            r: c.r,
            z: c.z,
            kappa: c.kappa,
            speed: c.mean.velocity.iter().map(|v| v * v).sum::<f64>().sqrt(),
            plastic: c.plastic,
            band: admissible(c) && c.kappa >= settings.band_threshold * kappa_max,
        })
        .collect();
    let phi = read_phi(configurations, &scales, &settings)?
        .and_then(|r| r.mohr_coulomb_debiased.or(r.mohr_coulomb))
        .map(|r| r.phi_deg);
    Ok(Some((cells, field.grid.dr, field.grid.dz, phi)))
}
