//! The two headline measurements of a finished penetration job, each with its window stated:
//! the local-slope profile of the FDR in h_s (and where regime C starts, if it does), and φ from
//! the averaged co-moving stress field of that regime (`analysis::comoving`,
//! `analysis::phi_readings`), read several ways side by side.
//!
//! Regime C for φ: from the start the slope profile finds; where it finds none ("regime C not
//! reached", as at the `reduced` scale), the last third of the travel.

use crate::analysis::coarse_grain::Estimator;
use crate::analysis::comoving::{
    accumulate_configurations, decode_configurations, encode_configurations, ComovingFrame,
    ComovingSums,
};
use crate::analysis::field_frame::FieldFrame;
use crate::analysis::phi_readings::{read_phi, FlowScales, PhiReadings, ReadingSettings};
use crate::analysis::slope_profile::{local_slopes, steady_start, PROFILE_STEP, PROFILE_WINDOW};
use crate::db::{FdrRow, PhiReadingRow, SlopeRow};
use crate::dem::scene::SceneDescription;

/// Plastic-zone thresholds reported (v/d); the first is the default.
pub const STRAIN_RATE_THRESHOLDS: [f64; 3] = [0.02, 0.01, 0.05];
/// Configuration counts of the convergence table (besides "all").
pub const CONFIGURATION_SUBSETS: [usize; 3] = [1, 4, 16];
/// "Converged": φ(w) within ±1° for w from d/2 to d, with a zone of this many connected cells.
pub const MIN_CONNECTED_CELLS: usize = 20;
pub const PLATEAU_HALF_WIDTH_DEG: f64 = 1.0;
/// The reading Fig. 7 uses (see the README for why): the Mohr–Coulomb fit less its jackknife
/// bias; where that cannot be formed (one configuration, or a job measured before it existed),
/// [`FALLBACK_READING`].
pub const CHOSEN_READING: &str = "mohr-coulomb-debiased";
pub const FALLBACK_READING: &str = "mohr-coulomb";

/// The estimator every default reading is taken at: the Gaussian coarse-graining at w = d/2.
pub const DEFAULT_ESTIMATOR: &str = "gauss-w0.500d";

/// The row of `reading` among `rows` at the estimator `label`, the default strain-rate threshold
/// and all configurations (with or without a value).
pub fn default_reading<'a>(
    rows: &'a [PhiReadingRow],
    reading: &str,
    label: &str,
) -> Option<&'a PhiReadingRow> {
    rows.iter().find(|r| {
        r.reading == reading
            && r.estimator == label
            && r.strain_rate_threshold == STRAIN_RATE_THRESHOLDS[0]
            && r.configurations == r.all_configurations
    })
}

/// The chosen reading among `rows` at the estimator `label`, the default threshold and all
/// configurations: [`CHOSEN_READING`] when it has a value, else [`FALLBACK_READING`].
pub fn chosen_reading<'a>(rows: &'a [PhiReadingRow], label: &str) -> Option<&'a PhiReadingRow> {
    let with_value =
        |reading: &str| default_reading(rows, reading, label).filter(|r| r.phi_deg.is_some());
    with_value(CHOSEN_READING).or_else(|| with_value(FALLBACK_READING))
}

pub struct JobMeasurement {
    pub slope_profile: Vec<SlopeRow>,
    pub phi_readings: Vec<PhiReadingRow>,
    pub comoving: Vec<(String, Vec<u8>)>,
}

impl JobMeasurement {
    /// The chosen φ reading at the default width and threshold over all configurations.
    pub fn chosen(&self, grain_diameter_label: &str) -> Option<&PhiReadingRow> {
        chosen_reading(&self.phi_readings, grain_diameter_label)
    }
}

/// The label of the default co-moving estimator (Gaussian, w = d/2).
pub fn default_estimator_label(scene: &SceneDescription) -> String {
    Estimator::Gauss {
        width: 0.5 * scene.grain_diameter,
    }
    .label(scene.grain_diameter)
}

/// The readings of `configurations` as rows, one per reading kind.
pub fn reading_rows(
    readings: &PhiReadings,
    estimator: &str,
    width_d: f64,
    threshold: f64,
    all_configurations: usize,
    window: (Option<f64>, Option<f64>),
    regime_c_reached: bool,
) -> Vec<PhiReadingRow> {
    let base = PhiReadingRow {
        estimator: estimator.to_string(),
        width_d,
        strain_rate_threshold: threshold,
        configurations: readings.configurations as i64,
        all_configurations: all_configurations as i64,
        zone_cells: readings.zone_cells as i64,
        zone_connected: readings.zone_connected as i64,
        frames: readings.frames as i64,
        lode: readings.lode,
        misalignment_deg: readings.misalignment_deg,
        inertial_number: readings.inertial_number,
        regime_c_reached,
        window_h_min: window.0,
        window_h_max: window.1,
        ..Default::default()
    };
    let mut rows = Vec::new();
    for (name, reading) in [
        ("mean-kappa", readings.mean_kappa),
        ("mohr-coulomb", readings.mohr_coulomb),
        ("mohr-coulomb-unscaled", readings.mohr_coulomb_unscaled),
        ("mohr-coulomb-debiased", readings.mohr_coulomb_debiased),
    ] {
        rows.push(PhiReadingRow {
            reading: name.into(),
            phi_deg: reading.map(|r| r.phi_deg),
            error_deg: reading.and_then(|r| r.error_deg),
            ..base.clone()
        });
    }
    rows.push(PhiReadingRow {
        reading: "kappa-max".into(),
        phi_deg: readings.kappa_max.map(|b| b.phi_deg),
        band_cells: readings.kappa_max.map(|b| b.band_cells as i64),
        band_r_m: readings.kappa_max.map(|b| b.band_centre.0),
        band_z_m: readings.kappa_max.map(|b| b.band_centre.1),
        ..base
    });
    rows
}

/// Marks the chosen reading of each estimator with the convergence verdict over widths.
pub fn mark_convergence(rows: &mut [PhiReadingRow]) {
    let chosen = |r: &PhiReadingRow| {
        r.reading == CHOSEN_READING
            && r.strain_rate_threshold == STRAIN_RATE_THRESHOLDS[0]
            && r.configurations == r.all_configurations
    };
    let by_width: Vec<(f64, Option<f64>, i64)> = rows
        .iter()
        .filter(|r| chosen(r))
        .map(|r| (r.width_d, r.phi_deg, r.zone_connected))
        .collect();
    let in_range: Vec<&(f64, Option<f64>, i64)> = by_width
        .iter()
        .filter(|(w, _, _)| (0.5 - 1e-9..=1.0 + 1e-9).contains(w))
        .collect();
    let smallest_zone = in_range.iter().map(|(_, _, z)| *z).min().unwrap_or(0);
    let phis: Vec<f64> = in_range.iter().filter_map(|(_, p, _)| *p).collect();
    let (verdict, note) =
        if in_range.len() < 2 || !in_range.iter().any(|(w, _, _)| *w >= 1.0 - 1e-9) {
            (
                None,
                "one width only: run with --field-sensitivity for φ(w) from d/2 to d".to_string(),
            )
        } else if phis.len() < in_range.len() {
            (Some(false), "no plastic zone at some width".to_string())
        } else {
            let spread = phis.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
                - phis.iter().cloned().fold(f64::INFINITY, f64::min);
            if (smallest_zone as usize) < MIN_CONNECTED_CELLS {
                (
                    Some(false),
                    format!("zone of {smallest_zone} connected cells (< {MIN_CONNECTED_CELLS})"),
                )
            } else if spread > 2.0 * PLATEAU_HALF_WIDTH_DEG {
                (
                    Some(false),
                    format!("φ(w) spans {spread:.2}° between w = d/2 and d (plateau needs ≤ ±1°)"),
                )
            } else {
                (
                    Some(true),
                    format!("φ(w) within {spread:.2}° for w = d/2 … d"),
                )
            }
        };
    let widths: Vec<String> = by_width
        .iter()
        .map(|(w, p, _)| match p {
            Some(p) => format!("{w:.2}d: {p:.2}°"),
            None => format!("{w:.2}d: -"),
        })
        .collect();
    for r in rows.iter_mut().filter(|r| chosen(r)) {
        r.converged = verdict;
        r.note = Some(format!("{note}; φ(w) {}", widths.join(", ")));
    }
}

/// Where a job's φ window starts (depth of travel, m) and whether regime C was reached: regime C's
/// start by the slope profile, never before the K_φ fit's own start, so that φ and K_φ describe
/// the same part of the travel; without regime C, the last third. On single `reduced` seeds the
/// profile rule called regime C from h̃ ≈ 0.1, and the one configuration before h̃ ≈ 0.4 read φ
/// 1.0–1.4° below the rest (six jobs; from h̃ 0.4 to 1.2 the start moved φ by ≤ 0.4°).
pub fn phi_window_start(
    regime_c_start: Option<f64>,
    fit_start: Option<f64>,
    final_depth: f64,
) -> (f64, bool) {
    match regime_c_start {
        Some(start) => (start.max(fit_start.unwrap_or(start)), true),
        None => (2.0 / 3.0 * final_depth, false),
    }
}

/// A job's slope profile, where its φ window starts (m of travel) and whether regime C was
/// reached.
fn job_window(
    scene: &SceneDescription,
    fdr: &[FdrRow],
    fit_start_depth: Option<f64>,
) -> (Vec<SlopeRow>, f64, bool) {
    let radius = scene.intruder_radius();
    let h_s: Vec<f64> = fdr.iter().filter_map(|r| r.h_s).collect();
    let p: Vec<f64> = fdr.iter().map(|r| r.p).collect();
    let profile = if h_s.len() == p.len() {
        local_slopes(&h_s, &p, PROFILE_WINDOW, PROFILE_STEP)
    } else {
        Vec::new()
    };
    let regime_c_start_hs = steady_start(&profile);
    let slope_profile = profile
        .iter()
        .map(|s| SlopeRow {
            h_s: s.h_s,
            slope: s.slope,
            stderr: s.stderr,
            points: s.points as i64,
        })
        .collect();
    let offset = fdr
        .first()
        .and_then(|r| r.h_s.map(|hs| hs - r.h))
        .unwrap_or(0.0);
    let final_depth = fdr.last().map(|r| r.depth_m).unwrap_or(0.0);
    let (window_start, reached) = phi_window_start(
        regime_c_start_hs.map(|hs| (hs - offset) * radius),
        fit_start_depth,
        final_depth,
    );
    (slope_profile, window_start, reached)
}

/// Slope profile and φ readings of one job. `fdr` carries h_s; `frames` are the decoded field
/// frames in depth order; `fit_start_depth` is where the automatic K_φ fit starts (m of travel).
pub fn measure_job(
    scene: &SceneDescription,
    frames: &[FieldFrame],
    fdr: &[FdrRow],
    fit_start_depth: Option<f64>,
) -> JobMeasurement {
    let radius = scene.intruder_radius();
    let d = scene.grain_diameter;
    let (slope_profile, window_start, reached) = job_window(scene, fdr, fit_start_depth);
    let pressure_at = |depth: f64| -> Option<f64> {
        let nearest = fdr.iter().min_by(|a, b| {
            (a.depth_m - depth)
                .abs()
                .total_cmp(&(b.depth_m - depth).abs())
        })?;
        let pressure = nearest.force_n / (std::f64::consts::PI * radius * radius);
        (pressure > 0.0).then_some(pressure)
    };
    let mut labels: Vec<(String, f64)> = Vec::new();
    for frame in frames {
        for field in &frame.fields {
            if let Estimator::Gauss { width } = field.estimator {
                let label = field.estimator.label(d);
                if !labels.iter().any(|(l, _)| *l == label) {
                    labels.push((label, width));
                }
            }
        }
    }
    let mut phi_readings = Vec::new();
    let mut comoving = Vec::new();
    for (label, width) in &labels {
        // Every co-moving frame of the travel is accumulated and stored, so a window can be
        // chosen again at analysis time (`kphi analyse --phi-window`). The frames inside the
        // job's own window (regime C, or the last third) are grouped from its start, exactly
        // as the job's readings always were; those before it from the schedule's start.
        let every: Vec<ComovingFrame> = frames
            .iter()
            .filter(|f| super::fields::frame_role(scene, f.geometry.depth).comoving)
            .filter_map(|f| {
                let field = f.fields.iter().find(|g| g.estimator.label(d) == *label)?;
                Some(ComovingFrame {
                    field,
                    geometry: f.geometry,
                    pressure: pressure_at(f.geometry.depth)?,
                })
            })
            .collect();
        let (inside, before): (Vec<ComovingFrame>, Vec<ComovingFrame>) = every
            .into_iter()
            .partition(|f| f.geometry.depth >= window_start);
        let Ok(configurations) = accumulate_configurations(&inside, *width) else {
            continue;
        };
        if configurations.is_empty() {
            continue;
        }
        let mut all_configurations = accumulate_configurations(&before, *width).unwrap_or_default();
        for c in &mut all_configurations {
            c.in_window = false;
        }
        all_configurations.extend(configurations.iter().cloned());
        phi_readings.extend(
            configuration_readings(
                scene,
                label,
                width / d,
                &configurations,
                span_of(scene, &configurations),
                reached,
            )
            .unwrap_or_default(),
        );
        comoving.push((label.clone(), encode_configurations(&all_configurations)));
    }
    mark_convergence(&mut phi_readings);
    JobMeasurement {
        slope_profile,
        phi_readings,
        comoving,
    }
}

/// The φ readings of one estimator's configurations: every threshold over all of them, and the
/// chosen readings over the first 1, 4 and 16 (the convergence table), each row stating
/// `window` (h̃) and whether regime C was reached.
pub fn configuration_readings(
    scene: &SceneDescription,
    label: &str,
    width_d: f64,
    configurations: &[ComovingSums],
    window: (Option<f64>, Option<f64>),
    reached: bool,
) -> Result<Vec<PhiReadingRow>, String> {
    let scales = FlowScales {
        intruder_speed: scene.intruder_speed,
        intruder_radius: scene.intruder_radius(),
        grain_diameter: scene.grain_diameter,
        grain_density: scene.material.density,
    };
    let mut rows = Vec::new();
    for threshold in STRAIN_RATE_THRESHOLDS {
        let settings = ReadingSettings {
            strain_rate_threshold: threshold,
            ..ReadingSettings::default()
        };
        if let Some(r) = read_phi(configurations, &scales, &settings)? {
            rows.extend(reading_rows(
                &r,
                label,
                width_d,
                threshold,
                configurations.len(),
                window,
                reached,
            ));
        }
    }
    for n in CONFIGURATION_SUBSETS {
        if n >= configurations.len() {
            continue;
        }
        if let Some(r) = read_phi(&configurations[..n], &scales, &ReadingSettings::default())? {
            rows.extend(
                reading_rows(
                    &r,
                    label,
                    width_d,
                    STRAIN_RATE_THRESHOLDS[0],
                    configurations.len(),
                    window,
                    reached,
                )
                .into_iter()
                .filter(|row| [CHOSEN_READING, FALLBACK_READING].contains(&row.reading.as_str())),
            );
        }
    }
    Ok(rows)
}

/// The window in h̃ that a job's configurations span.
fn span_of(
    scene: &SceneDescription,
    configurations: &[ComovingSums],
) -> (Option<f64>, Option<f64>) {
    let radius = scene.intruder_radius();
    (
        configurations.first().map(|c| c.first_depth / radius),
        configurations.last().map(|c| c.last_depth / radius),
    )
}

/// A finished job measured again from what is stored (`kphi analyse`): its slope profile from
/// the FDR, its φ window by today's rule, and its readings over the stored configurations that
/// start inside that window (each configuration's `in_window` flag rewritten, so the point
/// pooling follows). A job stored by this build re-reads to the same numbers; one stored under an
/// earlier window rule re-reads over whole stored configurations, which were grouped from its
/// old window's start, so its new window begins at the first of them inside. Blobs from before
/// configurations carried depths keep their own flags.
pub fn remeasure_job(
    scene: &SceneDescription,
    fdr: &[FdrRow],
    fit_start_depth: Option<f64>,
    stored: &[(String, Vec<u8>)],
) -> Result<JobMeasurement, String> {
    let (slope_profile, window_start, reached) = job_window(scene, fdr, fit_start_depth);
    let mut phi_readings = Vec::new();
    let mut comoving = Vec::new();
    for (label, blob) in stored {
        let mut all = decode_configurations(blob)?;
        if all.iter().all(|c| c.first_depth.is_finite()) {
            for c in &mut all {
                c.in_window = c.first_depth >= window_start;
            }
        }
        let inside: Vec<ComovingSums> = all.iter().filter(|c| c.in_window).cloned().collect();
        let width_d = super::pool::width_d_of_label(label);
        if !inside.is_empty() {
            phi_readings.extend(
                configuration_readings(
                    scene,
                    label,
                    width_d,
                    &inside,
                    span_of(scene, &inside),
                    reached,
                )
                .unwrap_or_default(),
            );
        }
        comoving.push((label.clone(), encode_configurations(&all)));
    }
    mark_convergence(&mut phi_readings);
    Ok(JobMeasurement {
        slope_profile,
        phi_readings,
        comoving,
    })
}

#[cfg(test)]
mod tests {
    use super::phi_window_start;

    #[test]
    fn the_phi_window_starts_at_regime_c_but_never_before_the_k_phi_fit() {
        // Regime C called early (h̃ 0.1 of R = 15 mm) and the fit from h̃_B = 0.37: the fit wins.
        let (start, reached) = phi_window_start(Some(0.0015), Some(0.0055), 0.025);
        assert_eq!((start, reached), (0.0055, true));
        // Regime C after the fit's start: regime C.
        assert_eq!(
            phi_window_start(Some(0.012), Some(0.0055), 0.025),
            (0.012, true)
        );
        // No fit: regime C as found.
        assert_eq!(phi_window_start(Some(0.0015), None, 0.025), (0.0015, true));
        // Not reached: the last third of the travel, whatever the fit.
        let (start, reached) = phi_window_start(None, Some(0.0055), 0.024);
        assert!(!reached);
        assert!((start - 0.016).abs() < 1e-15);
    }
}
