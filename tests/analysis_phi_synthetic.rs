//! The φ estimators on synthetic fields with known answers, on kphi's own grid (cells of d/2,
//! the `reduced` scene's geometry) with its masks, frame cadence and a noise level calibrated to
//! the single-frame spread of κ seen in the simulations (≈ 0.13 per cell):
//! * a planted 28° yield zone is recovered by the averaged-field readings within ±1.5°;
//! * a field with no yield zone at all (κ = 1/3 everywhere, 19.47°) reads its own value;
//! * the paper's single-frame κ_max rule fails that no-yield case (the motivating test);
//! * one job's reading (≈ 5 configurations) is biased high by the noise, and the jackknife's
//!   bias estimate removes it.

use kphi::analysis::coarse_grain::{CellField, Estimator, FieldGrid, RingGrid};
use kphi::analysis::comoving::{accumulate_configurations, ComovingFrame, ComovingSums};
use kphi::analysis::friction_angle::{frame_phi, FrameGeometry, RuleSet};
use kphi::analysis::phi_readings::{read_phi, FlowScales, PhiReadings, ReadingSettings};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const D: f64 = 0.003;
const R: f64 = 0.015;
const V: f64 = 0.02;
const SURFACE: f64 = 0.080;
const CONTAINER_R: f64 = 0.060;
/// Per-component noise of one configuration's stress, relative to the local pressure.
const NOISE: f64 = 0.15;

fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    // Box–Muller; two uniforms in (0, 1].
    let u1: f64 = 1.0 - rng.gen::<f64>();
    let u2: f64 = rng.gen::<f64>();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

/// The synthetic flow: a stagnant cone under the intruder (apex angle π/2 − φ_cone) moving
/// with it, sheared against the still bed across a band of width δ = 3d.
struct Flow {
    cone_height: f64,
    band: f64,
    /// 1 for the sheared cone, 0 for a bed at rest (nothing deforms).
    amplitude: f64,
}

impl Flow {
    fn new() -> Flow {
        let half_apex = (std::f64::consts::FRAC_PI_2 - 28f64.to_radians()) / 2.0;
        Flow {
            cone_height: R / half_apex.tan(),
            band: 3.0 * D,
            amplitude: 1.0,
        }
    }
    fn signed_distance(&self, r: f64, z: f64) -> f64 {
        let h = self.cone_height;
        ((r - R) * h - z * R) / (h * h + R * R).sqrt()
    }
    /// (v_r, v_θ, v_z) at (r, z′).
    fn velocity(&self, r: f64, z: f64) -> [f64; 3] {
        let s = self.signed_distance(r, z);
        [
            0.0,
            0.0,
            -self.amplitude * V * 0.5 * (1.0 - (s / self.band).tanh()),
        ]
    }
    /// The deviatoric strain-rate norm |D′| of the analytic field.
    fn strain_rate(&self, r: f64, z: f64) -> f64 {
        let h = self.cone_height;
        let l = (h * h + R * R).sqrt();
        let s = self.signed_distance(r, z);
        let fp = -0.5 / self.band / (s / self.band).cosh().powi(2);
        let dvz_dr = -self.amplitude * V * fp * h / l;
        let dvz_dz = -self.amplitude * V * fp * (-R / l);
        let (a, b) = (0.5 * dvz_dr, dvz_dz);
        let t = b / 3.0;
        (2.0 * t * t + (b - t).powi(2) + 2.0 * a * a).sqrt()
    }
}

fn grid() -> RingGrid {
    let spacing = 0.5 * D;
    RingGrid {
        dr: spacing,
        dz: spacing,
        n_r: (CONTAINER_R / spacing).ceil() as usize,
        n_z: ((SURFACE + 3.0 * D) / spacing).ceil() as usize,
        z0: 0.0,
        azimuth_spacing: D,
    }
}

fn geometry(bottom: f64, depth: f64) -> FrameGeometry {
    FrameGeometry {
        depth,
        surface_height: SURFACE,
        intruder_bottom: bottom,
        intruder_radius: R,
        intruder_length: 0.09,
        container_radius: CONTAINER_R,
        grain_diameter: D,
        lithostatic_gradient: 2500.0 * 0.6 * 9.81,
    }
}

/// A stress with principal values p(1 + κ), p, p(1 − κ), the major axis tilted by `tilt` from z
/// in the (r, z) plane; row-major (r, θ, z).
fn stress_of(p: f64, kappa: f64, tilt: f64) -> [f64; 9] {
    let (s1, s2, s3) = (p * (1.0 + kappa), p, p * (1.0 - kappa));
    let (c, s) = (tilt.cos(), tilt.sin());
    // Major axis e1 = (s, 0, c), minor e3 = (c, 0, −s).
    let rr = s1 * s * s + s3 * c * c;
    let zz = s1 * c * c + s3 * s * s;
    let rz = (s1 - s3) * s * c;
    [rr, 0.0, rz, 0.0, s2, 0.0, rz, 0.0, zz]
}

/// κ of the planted field at (r, z′): `yield_kappa` where the flow deforms (|D′| above half the
/// zone threshold, so the detected zone lies inside), `background` elsewhere.
fn planted_kappa(flow: &Flow, r: f64, z: f64, yield_kappa: f64, background: f64) -> f64 {
    let threshold = ReadingSettings::default().strain_rate_threshold * V / D;
    if flow.strain_rate(r, z) >= 0.5 * threshold {
        yield_kappa
    } else {
        background
    }
}

/// One lab-frame field of the synthetic experiment at intruder bottom `bottom`, with noise drawn
/// from `config_rng` (shared by the frames of one configuration) and `frame_rng` (per frame,
/// smaller).
fn frame(
    flow: &Flow,
    bottom: f64,
    pressure: f64,
    yield_kappa: f64,
    background: f64,
    config_noise: &[[f64; 4]],
    frame_rng: &mut ChaCha8Rng,
) -> FieldGrid {
    let g = grid();
    let mut cells = Vec::with_capacity(g.cells());
    for l in 0..g.n_z {
        for k in 0..g.n_r {
            let (r, z) = (g.r_centre(k), g.z_centre(l));
            let zp = z - bottom;
            // Stresses scale with the intruder pressure and grow with depth below the surface.
            let p = pressure * (0.3 + 0.7 * ((SURFACE - z).max(0.0) / SURFACE));
            let kappa = planted_kappa(flow, r, zp, yield_kappa, background);
            let mut stress = stress_of(p, kappa, 0.4);
            let n = config_noise[l * g.n_r + k];
            let e = [
                n[0] + 0.3 * gaussian(frame_rng),
                n[1] + 0.3 * gaussian(frame_rng),
                n[2] + 0.3 * gaussian(frame_rng),
                n[3] + 0.3 * gaussian(frame_rng),
            ];
            stress[0] += NOISE * p * e[0];
            stress[4] += NOISE * p * e[1];
            stress[8] += NOISE * p * e[2];
            stress[2] += NOISE * p * e[3];
            stress[6] += NOISE * p * e[3];
            cells.push(CellField {
                stress,
                density: 1500.0,
                velocity: flow.velocity(r, zp),
                contacts: 20.0,
            });
        }
    }
    FieldGrid {
        grid: g,
        estimator: Estimator::Gauss { width: 0.5 * D },
        cells,
    }
}

/// `replicas` runs of `frames_per_run` frames every d/2 over the steady travel (each replica
/// starting 2 d deeper than the one before); one noise realisation per 1.8 d of travel (the unit
/// of independence).
fn experiment(yield_kappa: f64, background: f64, replicas: u64) -> (Vec<ComovingSums>, FieldGrid) {
    experiment_in(Flow::new(), yield_kappa, background, replicas)
}

fn experiment_in(
    flow: Flow,
    yield_kappa: f64,
    background: f64,
    replicas: u64,
) -> (Vec<ComovingSums>, FieldGrid) {
    experiment_seeded(flow, yield_kappa, background, replicas, 100)
}

fn experiment_seeded(
    flow: Flow,
    yield_kappa: f64,
    background: f64,
    replicas: u64,
    seed: u64,
) -> (Vec<ComovingSums>, FieldGrid) {
    let g = grid();
    let frames_per_run = 16;
    let mut configurations = Vec::new();
    let mut last = None;
    for replica in 0..replicas {
        let mut rng = ChaCha8Rng::seed_from_u64(seed + replica);
        let mut fields = Vec::new();
        let mut config_noise = Vec::new();
        let mut config_of_noise = usize::MAX;
        // Replicas start their steady travel at different depths, so their co-moving grids span
        // different rows and must be aligned before pooling.
        let start = 0.010 + replica as f64 * 2.0 * D;
        for f in 0..frames_per_run {
            let depth = start + f as f64 * 0.5 * D;
            let config = ((depth - start) / (1.8 * D) + 1e-9).floor() as usize;
            if config != config_of_noise {
                config_noise = (0..g.cells())
                    .map(|_| [0; 4].map(|_| gaussian(&mut rng)))
                    .collect();
                config_of_noise = config;
            }
            let bottom = 0.065 - depth;
            let pressure = 2000.0 * (1.0 + depth / R);
            let field = frame(
                &flow,
                bottom,
                pressure,
                yield_kappa,
                background,
                &config_noise,
                &mut rng,
            );
            fields.push((field, geometry(bottom, depth), pressure));
        }
        let frames: Vec<ComovingFrame> = fields
            .iter()
            .map(|(field, geometry, pressure)| ComovingFrame {
                field,
                geometry: *geometry,
                pressure: *pressure,
            })
            .collect();
        configurations.extend(accumulate_configurations(&frames, 0.5 * D).unwrap());
        last = Some(fields.swap_remove(fields.len() / 2).0);
    }
    (configurations, last.unwrap())
}

fn scales() -> FlowScales {
    FlowScales {
        intruder_speed: V,
        intruder_radius: R,
        grain_diameter: D,
        grain_density: 2500.0,
    }
}

fn readings(configurations: &[ComovingSums]) -> PhiReadings {
    read_phi(configurations, &scales(), &ReadingSettings::default())
        .unwrap()
        .expect("a field")
}

#[test]
fn a_planted_28_degree_yield_zone_is_recovered() {
    let yield_kappa = 28f64.to_radians().sin();
    let (configurations, _) = experiment(yield_kappa, 15f64.to_radians().sin(), 3);
    let r = readings(&configurations);
    eprintln!("{r:#?}");
    assert!(r.zone_cells >= 20 && r.zone_connected >= 20, "{r:?}");
    assert!(
        r.configurations >= 9,
        "independent configurations {}",
        r.configurations
    );
    let mc = r.mohr_coulomb.unwrap();
    let mk = r.mean_kappa.unwrap();
    assert!((mc.phi_deg - 28.0).abs() <= 1.5, "Mohr–Coulomb {mc:?}");
    assert!((mk.phi_deg - 28.0).abs() <= 1.5, "mean κ {mk:?}");
    // The error bar is honest: the truth lies within three of them.
    let e = mc.error_deg.unwrap();
    assert!(
        e > 0.0 && (mc.phi_deg - 28.0).abs() <= 3.0 * e + 0.3,
        "{mc:?}"
    );
    // Dividing each frame by its intruder pressure does not move φ beyond its error.
    let unscaled = r.mohr_coulomb_unscaled.unwrap();
    assert!(
        (unscaled.phi_deg - mc.phi_deg).abs() <= e,
        "{unscaled:?} vs {mc:?}"
    );
}

#[test]
fn a_field_without_a_yield_zone_reads_its_own_value() {
    let kappa: f64 = 1.0 / 3.0;
    let truth = kappa.asin().to_degrees();
    let (configurations, _) = experiment(kappa, kappa, 3);
    let r = readings(&configurations);
    eprintln!("{r:#?}");
    assert!(r.zone_cells >= 20, "{r:?}");
    let mc = r.mohr_coulomb.unwrap();
    let mk = r.mean_kappa.unwrap();
    assert!(
        (mc.phi_deg - truth).abs() <= 1.5,
        "Mohr–Coulomb {mc:?} vs {truth}"
    );
    assert!(
        (mk.phi_deg - truth).abs() <= 1.5,
        "mean κ {mk:?} vs {truth}"
    );
    let debiased = r.mohr_coulomb_debiased.unwrap();
    assert!(
        (debiased.phi_deg - truth).abs() <= 1.5,
        "debiased {debiased:?} vs {truth}"
    );
}

/// The motivating case, kept: one frame of the no-yield field, read by the paper's rule, comes
/// out far above its true 19.5°, because κ_max over ≈ 10³ noisy cells is an extreme value.
#[test]
fn the_single_frame_rule_fails_the_no_yield_field() {
    let kappa: f64 = 1.0 / 3.0;
    let truth = kappa.asin().to_degrees();
    let (_, one_frame) = experiment(kappa, kappa, 1);
    // The noise is the simulations' own: one cell's κ spreads by about 0.13.
    let kappas: Vec<f64> = one_frame
        .cells
        .iter()
        .map(|c| kphi::analysis::coarse_grain::principal(&c.stress).kappa)
        .filter(|k| k.is_finite())
        .collect();
    let mean = kappas.iter().sum::<f64>() / kappas.len() as f64;
    let spread =
        (kappas.iter().map(|k| (k - mean).powi(2)).sum::<f64>() / kappas.len() as f64).sqrt();
    eprintln!("single-cell κ: mean {mean:.3} (true 0.333), spread {spread:.3}");
    assert!(
        (0.09..=0.18).contains(&spread),
        "single-cell κ spread {spread}"
    );
    let bottom = 0.065 - 0.010 - 8.0 * 0.5 * D;
    let single = frame_phi(&one_frame, &geometry(bottom, 0.022), &RuleSet::default()).unwrap();
    eprintln!("single-frame rule: {single:?} (truth {truth:.2}°)");
    assert!(
        single.phi_deg > truth + 10.0,
        "the single-frame rule should fail here: {single:?}"
    );
    assert!(single.cells_yielding <= 3, "{single:?}");
}

/// The averaged field's own κ_max rule is reported but is still an extreme value: it reads high.
#[test]
fn the_kappa_max_rule_on_the_averaged_field_reads_high() {
    let yield_kappa = 28f64.to_radians().sin();
    let (configurations, _) = experiment(yield_kappa, 15f64.to_radians().sin(), 3);
    let band = readings(&configurations).kappa_max.unwrap();
    eprintln!("{band:?}");
    assert!(band.phi_deg > 28.0, "{band:?}");
}

/// Nothing there: a bed at rest has no plastic zone, and no reading pretends otherwise.
#[test]
fn a_bed_at_rest_has_no_plastic_zone_and_no_reading() {
    let still = Flow {
        amplitude: 0.0,
        ..Flow::new()
    };
    let (configurations, _) = experiment_in(still, 0.45, 0.2, 2);
    let r = readings(&configurations);
    assert_eq!(r.zone_cells, 0, "{r:?}");
    assert!(r.mohr_coulomb.is_none() && r.mean_kappa.is_none(), "{r:?}");
    assert!(r.mohr_coulomb_debiased.is_none(), "{r:?}");
}

/// The noise bias of one job's reading, and its removal. q is the length of a noisy deviator, so
/// a field pooled from few configurations reads φ high; the jackknife's bias estimate takes that
/// out. A hundred independent single-replica experiments (≈ 5 configurations each, as one `reduced`
/// job has 2–5) against the planted 24°.
#[test]
fn one_jobs_reading_is_biased_high_by_noise_and_the_jackknife_removes_it() {
    let truth = 24.0;
    let yield_kappa = f64::to_radians(truth).sin();
    let (mut plain, mut debiased, mut errors) = (Vec::new(), Vec::new(), Vec::new());
    for seed in 0..100 {
        let (configurations, _) = experiment_seeded(
            Flow::new(),
            yield_kappa,
            15f64.to_radians().sin(),
            1,
            1000 + 10 * seed,
        );
        let r = readings(&configurations);
        plain.push(r.mohr_coulomb.unwrap().phi_deg);
        let d = r.mohr_coulomb_debiased.unwrap();
        debiased.push(d.phi_deg);
        errors.push(d.error_deg.unwrap());
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let standard_error = |v: &[f64]| {
        let m = mean(v);
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() as f64 - 1.0) / v.len() as f64)
            .sqrt()
    };
    let (bias_plain, bias_debiased) = (mean(&plain) - truth, mean(&debiased) - truth);
    eprintln!(
        "plain {:.3} ± {:.3}, debiased {:.3} ± {:.3}, mean jackknife error {:.3}",
        bias_plain,
        standard_error(&plain),
        bias_debiased,
        standard_error(&debiased),
        mean(&errors)
    );
    // The plain reading is high, beyond its own scatter of the mean.
    assert!(bias_plain > 3.0 * standard_error(&plain), "{bias_plain}");
    // The debiased one is on the truth within two standard errors of the mean.
    assert!(
        bias_debiased.abs() <= 2.0 * standard_error(&debiased),
        "{bias_debiased} ± {}",
        standard_error(&debiased)
    );
}
