//! `kphi elements`: the triaxial element tests of a campaign — one line per test, the I → 0
//! limit of φ_cs per study, material and confining stress, CSV tables and the stress–strain and
//! volumetric curves per study.

use super::*;
use crate::analysis::element_test::{intercept, power_law_limit, PowerLawLimit};
use crate::db::StoredElementTest;
use crate::plots::element::ElementCurve;
use std::collections::BTreeMap;

/// φ_cs of one group of tests (study, material, σ₃) extrapolated to I → 0: linearly in I, and
/// (with four or more inertial numbers) by a power law with a free exponent.
struct Limit {
    study: String,
    material_key: String,
    confining_stress: f64,
    stiffness_number: f64,
    tests: usize,
    inertial_numbers: Vec<f64>,
    phi: Option<(f64, f64, f64)>,
    power: Option<PowerLawLimit>,
}

fn limits(tests: &[StoredElementTest]) -> Vec<Limit> {
    let mut groups: BTreeMap<(String, String, i64), Vec<&StoredElementTest>> = BTreeMap::new();
    for t in tests {
        let stress = (t.record.confining_stress * 1e3).round() as i64;
        groups
            .entry((t.study.clone(), t.record.material_key.clone(), stress))
            .or_default()
            .push(t);
    }
    groups
        .into_iter()
        .map(|((study, material_key, _), members)| {
            let points: Vec<(f64, f64, f64)> = members
                .iter()
                .filter_map(|t| {
                    Some((
                        t.record.inertial_number_measured?,
                        t.record.phi_cs_deg?,
                        t.record.phi_cs_error_deg?,
                    ))
                })
                .collect();
            let mut inertial_numbers: Vec<f64> =
                members.iter().map(|t| t.record.inertial_number).collect();
            inertial_numbers.sort_by(|a, b| a.total_cmp(b));
            inertial_numbers.dedup();
            let phi = (inertial_numbers.len() >= 2)
                .then(|| intercept(&points))
                .flatten()
                .map(|(a, slope)| (a.value, a.error, slope));
            let power = power_law_limit(&points);
            Limit {
                study,
                material_key,
                confining_stress: members[0].record.confining_stress,
                stiffness_number: members[0].record.stiffness_number,
                tests: members.len(),
                inertial_numbers,
                phi,
                power,
            }
        })
        .collect()
}

/// The campaign link's varied values other than σ₃ and I (which every label shows), e.g.
/// "friction.grain_grain = 0.5; ".
fn varied_other_than_stress_and_inertia(t: &StoredElementTest) -> String {
    let values: Vec<&str> = t.value.as_deref().unwrap_or("").split(',').collect();
    t.parameter
        .split(',')
        .zip(values)
        .filter(|(p, _)| {
            !p.is_empty() && *p != "triaxial.confining_stress" && *p != "triaxial.inertial_number"
        })
        .map(|(p, v)| format!("{p} = {v}; "))
        .collect()
}

fn opt(x: Option<f64>, digits: usize) -> String {
    x.map(|v| format!("{v:.digits$}"))
        .unwrap_or_else(|| "—".into())
}

pub(super) fn elements(db_path: &Path, campaign: Option<&str>, out: &Path) -> anyhow::Result<i32> {
    let db = Db::open_read_only(db_path)?;
    if !campaign_known(&db, campaign, db_path)? {
        return Ok(2);
    }
    let tests = db.element_tests(campaign)?;
    if tests.is_empty() {
        println!(
            "no finished element tests in {} (submit a sweep with test = \"triaxial\")",
            campaign.unwrap_or("the database")
        );
        return Ok(0);
    }
    std::fs::create_dir_all(out)?;
    print_tests(&tests);
    super::table::write_csv_rows(
        &out.join("element_tests.csv"),
        tests.iter().map(ElementTestRow::of),
    )?;
    println!(
        "\nφ_cs extrapolated to I → 0 (linear in the measured I, weighted by the block errors):"
    );
    let limits = limits(&tests);
    for l in &limits {
        print_limit(l);
    }
    super::table::write_csv_rows(
        &out.join("element_limits.csv"),
        limits.iter().map(LimitRow::of),
    )?;
    let figures = write_figures(&tests, campaign, out)?;
    println!(
        "\nwrote element_tests.csv, element_limits.csv and {figures} figure(s) to {}",
        out.display()
    );
    Ok(0)
}

fn print_tests(tests: &[StoredElementTest]) {
    println!(
        "{:<16} {:>12} {:>7} {:>8} {:>6} {:>6} {:>11} {:>7} {:>13} {:>8} {:>8} {:>6}",
        "study",
        "job",
        "σ₃ kPa",
        "I",
        "κ",
        "ψ",
        "Q6 bef/aft",
        "φ_peak",
        "φ_cs",
        "dil. %",
        "CG/wall",
        "s"
    );
    for t in tests {
        let r = &t.record;
        let converged = r.compression_converged && r.relaxation_converged;
        println!(
            "{:<16} {:>12} {:>7.1} {:>8.1e} {:>6.0} {:>6.3} {:>5.3}/{:<5.3} {:>7} {:>6}±{:<5} {:>8} {:>8} {:>6.0}{}",
            t.study,
            &t.job_key[..12],
            r.confining_stress / 1e3,
            r.inertial_number,
            r.stiffness_number,
            r.psi_global,
            r.q6_before,
            r.q6_after,
            opt(r.phi_peak_deg, 2),
            opt(r.phi_cs_deg, 2),
            opt(r.phi_cs_error_deg, 2),
            opt(r.max_dilation.map(|d| 100.0 * d), 2),
            opt(r.coarse_over_wall[0], 4),
            r.wall_seconds,
            if converged { "" } else { "  (preparation not converged)" }
        );
    }
}

/// One line of `element_tests.csv`.
#[derive(serde::Serialize)]
struct ElementTestRow<'a> {
    job_key: &'a str,
    study: &'a str,
    parameter: &'a str,
    value: &'a str,
    replica: i64,
    material_key: &'a str,
    confining_stress_pa: f64,
    inertial_number: f64,
    inertial_number_measured: Option<f64>,
    stiffness_number: f64,
    psi_global: f64,
    psi_interior: Option<f64>,
    q6_before: f64,
    q6_after: f64,
    phi_peak_deg: Option<f64>,
    strain_at_peak: Option<f64>,
    phi_cs_deg: Option<f64>,
    phi_cs_error_deg: Option<f64>,
    max_dilation: Option<f64>,
    final_volumetric_strain: Option<f64>,
    coarse_over_wall_z: Option<f64>,
    coarse_over_wall_x: Option<f64>,
    coarse_over_wall_y: Option<f64>,
    converged: bool,
    wall_seconds: f64,
}

impl<'a> ElementTestRow<'a> {
    fn of(t: &'a StoredElementTest) -> Self {
        let r = &t.record;
        ElementTestRow {
            job_key: &t.job_key,
            study: &t.study,
            parameter: &t.parameter,
            value: t.value.as_deref().unwrap_or_default(),
            replica: t.replica,
            material_key: &r.material_key,
            confining_stress_pa: r.confining_stress,
            inertial_number: r.inertial_number,
            inertial_number_measured: r.inertial_number_measured,
            stiffness_number: r.stiffness_number,
            psi_global: r.psi_global,
            psi_interior: r.psi_interior,
            q6_before: r.q6_before,
            q6_after: r.q6_after,
            phi_peak_deg: r.phi_peak_deg,
            strain_at_peak: r.strain_at_peak,
            phi_cs_deg: r.phi_cs_deg,
            phi_cs_error_deg: r.phi_cs_error_deg,
            max_dilation: r.max_dilation,
            final_volumetric_strain: r.final_volumetric_strain,
            coarse_over_wall_z: r.coarse_over_wall[0],
            coarse_over_wall_x: r.coarse_over_wall[1],
            coarse_over_wall_y: r.coarse_over_wall[2],
            converged: r.compression_converged && r.relaxation_converged,
            wall_seconds: r.wall_seconds,
        }
    }
}

fn inertial_numbers_text(l: &Limit) -> String {
    l.inertial_numbers
        .iter()
        .map(|i| format!("{i:.0e}"))
        .collect::<Vec<_>>()
        .join(" ")
}

fn print_limit(l: &Limit) {
    let numbers = inertial_numbers_text(l);
    match l.phi {
        Some((phi, error, slope)) => println!(
            "  {:<16} material {} σ₃ = {:.1} kPa, κ = {:.0}: φ_cs(I→0) = {:.2} ± {:.2}° (dφ/dI = {:.0}°) from {} tests at I = {}",
            l.study,
            &l.material_key[..12],
            l.confining_stress / 1e3,
            l.stiffness_number,
            phi,
            error,
            slope,
            l.tests,
            numbers
        ),
        None => println!(
            "  {:<16} material {} σ₃ = {:.1} kPa: one inertial number ({numbers}), no extrapolation",
            l.study,
            &l.material_key[..12],
            l.confining_stress / 1e3
        ),
    }
    if let Some(p) = &l.power {
        println!(
            "  {:<16}   power law φ₀ + c·I^α: φ_cs(I→0) = {:.2} ± {:.2}° at α = {:.2} (Δχ² ≤ 1: {:.2}–{:.2}), χ² = {:.1} for {} dof",
            "",
            p.limit.value,
            p.limit.error,
            p.exponent,
            p.exponent_range.0,
            p.exponent_range.1,
            p.chi2,
            p.limit.pieces - 3
        );
    }
}

/// One line of `element_limits.csv`.
#[derive(serde::Serialize)]
struct LimitRow<'a> {
    study: &'a str,
    material_key: &'a str,
    confining_stress_pa: f64,
    stiffness_number: f64,
    tests: usize,
    inertial_numbers: String,
    phi_cs_limit_deg: Option<f64>,
    phi_cs_limit_error_deg: Option<f64>,
    slope_deg_per_unit_i: Option<f64>,
    power_law_limit_deg: Option<f64>,
    power_law_limit_error_deg: Option<f64>,
    power_law_exponent: Option<f64>,
    power_law_exponent_low: Option<f64>,
    power_law_exponent_high: Option<f64>,
    power_law_chi2: Option<f64>,
}

impl<'a> LimitRow<'a> {
    fn of(l: &'a Limit) -> Self {
        let p = l.power.as_ref();
        LimitRow {
            study: &l.study,
            material_key: &l.material_key,
            confining_stress_pa: l.confining_stress,
            stiffness_number: l.stiffness_number,
            tests: l.tests,
            inertial_numbers: inertial_numbers_text(l),
            phi_cs_limit_deg: l.phi.map(|x| x.0),
            phi_cs_limit_error_deg: l.phi.map(|x| x.1),
            slope_deg_per_unit_i: l.phi.map(|x| x.2),
            power_law_limit_deg: p.map(|p| p.limit.value),
            power_law_limit_error_deg: p.map(|p| p.limit.error),
            power_law_exponent: p.map(|p| p.exponent),
            power_law_exponent_low: p.map(|p| p.exponent_range.0),
            power_law_exponent_high: p.map(|p| p.exponent_range.1),
            power_law_chi2: p.map(|p| p.chi2),
        }
    }
}

/// φ(ε_a) and ε_v(ε_a) per study, and the caption; returns the number of figures.
fn write_figures(
    tests: &[StoredElementTest],
    campaign: Option<&str>,
    out: &Path,
) -> anyhow::Result<usize> {
    let mut studies: BTreeMap<&str, Vec<ElementCurve>> = BTreeMap::new();
    for t in tests {
        let r = &t.record;
        let from = r.final_strain * (1.0 - crate::pipeline::element::CRITICAL_FRACTION);
        studies.entry(&t.study).or_default().push(ElementCurve {
            label: format!(
                "{}σ₃ = {:.0} kPa, I = {:.0e}, replica {}",
                varied_other_than_stress_and_inertia(t),
                r.confining_stress / 1e3,
                r.inertial_number,
                t.replica
            ),
            axial_strain: r.samples.iter().map(|s| s.axial_strain).collect(),
            phi_deg: r.samples.iter().map(|s| s.phi_deg).collect(),
            volumetric_strain: r.samples.iter().map(|s| s.volumetric_strain).collect(),
            critical: r
                .phi_cs_deg
                .zip(r.phi_cs_error_deg)
                .map(|(phi, e)| (phi, e, from, r.final_strain)),
        });
    }
    for (study, curves) in &studies {
        let safe = file_stem_of(study);
        crate::plots::element::element_curves(
            &out.join(format!("element_{safe}")),
            &format!("triaxial element tests, study {study}"),
            curves,
        )?;
    }
    std::fs::write(
        out.join("element.caption.txt"),
        format!(
            "Triaxial element tests regenerated by kphi (`kphi elements`).\nCampaign: {}. Commit: {COMMIT}. Kernel model: {}. Date: {}.\nUpper panel: mobilised friction angle from the wall stresses, each point the mean over 0.2 % of axial strain; the bars at the right are φ_cs ± its error (block mean over the last third of the strain, five blocks). Lower panel: volumetric strain, compression positive (dilation downwards). One line per test: confining stress σ₃, prescribed inertial number I and replica.\n",
            campaign.unwrap_or("all campaigns"),
            crate::dem::MODEL_VERSION,
            today()
        ),
    )?;
    Ok(studies.len())
}
