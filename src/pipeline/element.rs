//! Running and reading one triaxial element test: the kernel's [`Triaxial`] run, the coarse-
//! grained cross-section stress of its snapshots (checked against the walls), Q₆ before and after
//! shear, and the summary the database keeps (φ_peak, φ_cs, dilatancy, inertial number).

use crate::analysis::bond_order::{bond_order, BondOrder};
use crate::analysis::element_test::{
    critical_state, cross_section_stress, mobilised_friction_angle, peak, Estimate,
};
use crate::dem::triaxial::{
    stiffness_number, BoxGeometry, Triaxial, TriaxialError, TriaxialObserver, TriaxialOutcome,
    TriaxialSpec,
};
use crate::dem::Simulation;

/// Analysis settings of an element test (never part of a key).
#[derive(Clone, Debug, PartialEq)]
pub struct ElementAnalysis {
    /// Coarse-grain a snapshot every this much axial strain.
    pub snapshot_strain: f64,
    /// Gaussian width of the cross-section stress, in mean diameters.
    pub width_diameters: f64,
    /// φ_cs is the mean over this last fraction of the strain.
    pub critical_fraction: f64,
    /// Bonds for Q₆ join centres closer than this many mean diameters.
    pub bond_cutoff_diameters: f64,
}

impl Default for ElementAnalysis {
    fn default() -> Self {
        ElementAnalysis {
            snapshot_strain: 0.0025,
            width_diameters: 0.5,
            critical_fraction: CRITICAL_FRACTION,
            bond_cutoff_diameters: 1.2,
        }
    }
}

/// Wall and coarse-grained stress at one snapshot: axial (z), x and y, compression positive.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StressComparison {
    pub axial_strain: f64,
    pub wall: [f64; 3],
    pub coarse: [f64; 3],
}

#[derive(Clone, Debug, PartialEq)]
pub struct ElementSummary {
    pub phi_peak: f64,
    pub strain_at_peak: f64,
    pub phi_critical: Estimate,
    /// Largest dilation (−ε_v) reached, and ε_v at the end.
    pub max_dilation: f64,
    pub final_volumetric_strain: f64,
    /// I = ε̇ d̄ / √(p/ρ) with p = (σ₁ + 2σ₃)/3 averaged over the critical-state samples.
    pub inertial_number_measured: f64,
    pub stiffness_number: f64,
    /// Mean over the last 2 % of strain of coarse-grained / wall stress, per axis (z, x, y).
    pub coarse_over_wall: [f64; 3],
}

#[derive(Clone, Debug, PartialEq)]
pub struct ElementRecord {
    pub outcome: TriaxialOutcome,
    pub comparisons: Vec<StressComparison>,
    pub order_before_shear: BondOrder,
    pub order_after_shear: BondOrder,
    pub summary: Option<ElementSummary>,
}

struct Observer<'a> {
    analysis: &'a ElementAnalysis,
    diameter: f64,
    comparisons: Vec<StressComparison>,
    order_before: Option<BondOrder>,
    /// Grain centres at the latest snapshot (Q₆ after shear).
    last_positions: Vec<[f64; 3]>,
    progress: &'a mut dyn FnMut(&'static str, f64, u64) -> bool,
}

impl TriaxialObserver for Observer<'_> {
    fn snapshot(
        &mut self,
        sim: &Simulation,
        geometry: &BoxGeometry,
        axial_strain: f64,
        wall_stresses: &[f64; 6],
    ) {
        let snapshot = super::contact_snapshot(sim);
        let width = self.analysis.width_diameters * self.diameter;
        // Sections at least 3w + d̄ inside the walls, where the cut Gaussian has no wall in reach.
        let margin = 3.0 * width + self.diameter;
        let mut coarse = [0.0; 3];
        // Output order z, x, y: axis 2 first.
        for (slot, axis) in [2usize, 0, 1].into_iter().enumerate() {
            let profile = cross_section_stress(
                &snapshot,
                axis,
                geometry.face_area(axis),
                width,
                geometry.lo[axis] + margin,
                geometry.hi[axis] - margin,
                9,
            );
            coarse[slot] = profile.mean(axis, axis);
        }
        let wall = [
            0.5 * (wall_stresses[4] + wall_stresses[5]),
            0.5 * (wall_stresses[0] + wall_stresses[1]),
            0.5 * (wall_stresses[2] + wall_stresses[3]),
        ];
        if self.order_before.is_none() {
            self.order_before = Some(bond_order(
                sim.particles().position(),
                self.analysis.bond_cutoff_diameters * self.diameter,
            ));
        }
        self.last_positions.clear();
        self.last_positions
            .extend_from_slice(sim.particles().position());
        self.comparisons.push(StressComparison {
            axial_strain,
            wall,
            coarse,
        });
    }

    fn progress(&mut self, phase: &'static str, fraction: f64, steps: u64) -> bool {
        (self.progress)(phase, fraction, steps)
    }
}

/// Runs one element test on `threads` threads and reads it.
pub fn run_element_test(
    spec: &TriaxialSpec,
    analysis: &ElementAnalysis,
    threads: usize,
    progress: &mut dyn FnMut(&'static str, f64, u64) -> bool,
) -> Result<ElementRecord, TriaxialError> {
    let test = Triaxial::new(spec.clone(), threads)?;
    let mut observer = Observer {
        analysis,
        diameter: spec.diameter,
        comparisons: Vec::new(),
        order_before: None,
        last_positions: Vec::new(),
        progress,
    };
    let outcome = test.run(analysis.snapshot_strain, &mut observer)?;
    let cutoff = analysis.bond_cutoff_diameters * spec.diameter;
    let order_after_shear = bond_order(&observer.last_positions, cutoff);
    let order_before_shear = observer.order_before.unwrap_or(order_after_shear);
    let summary = summarise(spec, analysis, &outcome, &observer.comparisons);
    Ok(ElementRecord {
        outcome,
        comparisons: observer.comparisons,
        order_before_shear,
        order_after_shear,
        summary,
    })
}

/// φ(ε) of the samples, from the wall stresses.
pub fn friction_angles(outcome: &TriaxialOutcome) -> Vec<f64> {
    outcome
        .samples
        .iter()
        .map(|s| {
            let lateral = 0.5 * (s.lateral_stress[0] + s.lateral_stress[1]);
            mobilised_friction_angle(s.axial_stress, lateral)
        })
        .collect()
}

fn summarise(
    spec: &TriaxialSpec,
    analysis: &ElementAnalysis,
    outcome: &TriaxialOutcome,
    comparisons: &[StressComparison],
) -> Option<ElementSummary> {
    let strains: Vec<f64> = outcome.samples.iter().map(|s| s.axial_strain).collect();
    let angles = friction_angles(outcome);
    let from = spec.final_axial_strain * (1.0 - analysis.critical_fraction);
    let phi_critical = critical_state(&strains, &angles, from)?;
    // Peak over a running mean of 1 % strain.
    let window = ((0.01 / spec.sample_strain).round() as usize).max(1);
    let (strain_at_peak, phi_peak) = peak(&strains, &angles, window)?;
    let tail: Vec<_> = outcome
        .samples
        .iter()
        .filter(|s| s.axial_strain >= from)
        .collect();
    let pressure = tail
        .iter()
        .map(|s| (s.axial_stress + s.lateral_stress[0] + s.lateral_stress[1]) / 3.0)
        .sum::<f64>()
        / tail.len() as f64;
    let material = &spec.contact.material;
    let inertial_number_measured =
        outcome.strain_rate * spec.diameter / (pressure / material.density).sqrt();
    let last = comparisons
        .iter()
        .filter(|c| c.axial_strain >= spec.final_axial_strain - 0.02)
        .collect::<Vec<_>>();
    let mut coarse_over_wall = [f64::NAN; 3];
    if !last.is_empty() {
        for (a, ratio) in coarse_over_wall.iter_mut().enumerate() {
            let coarse: f64 = last.iter().map(|c| c.coarse[a]).sum();
            let wall: f64 = last.iter().map(|c| c.wall[a]).sum();
            *ratio = coarse / wall;
        }
    }
    let volumetric: Vec<f64> = outcome
        .samples
        .iter()
        .map(|s| s.volumetric_strain)
        .collect();
    Some(ElementSummary {
        phi_peak,
        strain_at_peak,
        phi_critical,
        max_dilation: volumetric
            .iter()
            .map(|v| -v)
            .fold(f64::NEG_INFINITY, f64::max),
        final_volumetric_strain: *volumetric.last()?,
        inertial_number_measured,
        stiffness_number: stiffness_number(
            material.youngs_modulus(),
            material.poisson_ratio,
            spec.confining_stress,
        ),
        coarse_over_wall,
    })
}

/// The element test a resolved parameter set describes.
pub fn spec_from_params(params: &crate::sweep::params::Params) -> TriaxialSpec {
    use crate::dem::params::{ContactParams, SurfaceFriction};
    let scene = crate::sweep::params::scene_from_params(params);
    let n = |k: &str| params[k].as_f64();
    let grain_grain = SurfaceFriction {
        sliding: scene.friction_grain_grain,
        rolling: scene.rolling_friction,
    };
    TriaxialSpec {
        grains: n("triaxial.grains") as usize,
        diameter: scene.grain_diameter,
        size_spread: n("triaxial.size_spread"),
        contact: ContactParams {
            material: scene.material.clone(),
            grain_grain,
            // Element-test walls are frictionless; these pairings do not occur.
            grain_intruder: grain_grain,
            grain_wall: grain_grain,
            rolling_model: scene.rolling_model,
        },
        preparation_friction: n("triaxial.preparation_friction"),
        confining_stress: n("triaxial.confining_stress"),
        inertial_number: n("triaxial.inertial_number"),
        final_axial_strain: n("triaxial.final_strain"),
        sample_strain: SAMPLE_STRAIN,
        dt_fraction: scene.dt_fraction,
        max_preparation_steps: MAX_PREPARATION_STEPS,
        seed: scene.seed,
    }
}

/// φ_cs is the mean over this last fraction of the strain.
pub const CRITICAL_FRACTION: f64 = 1.0 / 3.0;
/// Wall stresses are averaged and stored every this much axial strain.
pub const SAMPLE_STRAIN: f64 = 0.002;
/// Longest isotropic phase in steps (compression and relaxation each) before it is reported
/// unconverged; a 2 000-grain box at G = 1 MPa needs about 11 000.
pub const MAX_PREPARATION_STEPS: u64 = 400_000;
/// Steps of both isotropic phases assumed by cost estimates.
pub const ESTIMATED_PREPARATION_STEPS: f64 = 15_000.0;

/// The database record of a finished test.
pub fn record_of(
    spec: &TriaxialSpec,
    material_key: String,
    record: &ElementRecord,
    wall_seconds: f64,
) -> crate::db::ElementTestRecord {
    use crate::db::{ElementSampleRow, ElementStressCheckRow, ElementTestRecord};
    let o = &record.outcome;
    let s = record.summary.as_ref();
    let steps = o.compression.steps + o.relaxation.steps + o.shear_steps;
    let finite = |x: f64| x.is_finite().then_some(x);
    ElementTestRecord {
        material_key,
        grains: spec.grains as i64,
        confining_stress: spec.confining_stress,
        inertial_number: spec.inertial_number,
        inertial_number_measured: s.map(|s| s.inertial_number_measured),
        stiffness_number: stiffness_number(
            spec.contact.material.youngs_modulus(),
            spec.contact.material.poisson_ratio,
            spec.confining_stress,
        ),
        final_strain: spec.final_axial_strain,
        dt: o.dt,
        strain_rate: o.strain_rate,
        compression_steps: o.compression.steps as i64,
        compression_converged: o.compression.converged,
        relaxation_steps: o.relaxation.steps as i64,
        relaxation_converged: o.relaxation.converged,
        shear_steps: o.shear_steps as i64,
        psi_interior: finite(o.packing_interior),
        psi_global: o.packing_global,
        phi_peak_deg: s.map(|s| s.phi_peak),
        strain_at_peak: s.map(|s| s.strain_at_peak),
        phi_cs_deg: s.map(|s| s.phi_critical.value),
        phi_cs_error_deg: s.map(|s| s.phi_critical.error),
        max_dilation: s.map(|s| s.max_dilation),
        final_volumetric_strain: s.map(|s| s.final_volumetric_strain),
        q6_before: record.order_before_shear.global_q6,
        q6_after: record.order_after_shear.global_q6,
        q6_local_before: record.order_before_shear.mean_local_q6,
        q6_local_after: record.order_after_shear.mean_local_q6,
        coarse_over_wall: s
            .map(|s| s.coarse_over_wall.map(finite))
            .unwrap_or([None; 3]),
        max_overlap_fraction: o.max_overlap_fraction,
        max_stiffness_number: o.max_stiffness_number,
        steps: steps as i64,
        particle_steps: steps as f64 * spec.grains as f64,
        wall_seconds,
        samples: o
            .samples
            .iter()
            .zip(friction_angles(o))
            .map(|(s, phi)| ElementSampleRow {
                axial_strain: s.axial_strain,
                volumetric_strain: s.volumetric_strain,
                sigma_axial: s.axial_stress,
                sigma_x: s.lateral_stress[0],
                sigma_y: s.lateral_stress[1],
                phi_deg: phi,
                packing_fraction: s.packing_fraction,
                coordination: s.coordination,
                agitation: s.agitation,
            })
            .collect(),
        stress_checks: record
            .comparisons
            .iter()
            .map(|c| ElementStressCheckRow {
                axial_strain: c.axial_strain,
                wall: c.wall,
                coarse: c.coarse,
            })
            .collect(),
    }
}

/// Runs an element-test job for the scheduler: no checkpoints (a test lasts minutes and reruns
/// from its seed to the same bits), cancellation polled at every progress report.
pub(super) fn run_element_job(
    ticket: &crate::sched::JobTicket,
    context: &crate::sched::ExecContext,
) -> crate::sched::ExecOutcome {
    use crate::sched::{Event, ExecOutcome, JobProgress};
    use std::sync::atomic::Ordering;
    let params = match crate::sweep::params::params_from_json(&ticket.params_json) {
        Ok(p) => p,
        Err(e) => {
            return ExecOutcome::Failed {
                error: e,
                deterministic: true,
            }
        }
    };
    let spec = spec_from_params(&params);
    let (material_key, _) = crate::sweep::material_identity(&params);
    let threads = context.threads.load(Ordering::Relaxed).max(1);
    let started = std::time::Instant::now();
    let events = context.events.clone();
    let cancel = context.cancel.clone();
    let key = ticket.job_key.clone();
    let grains = spec.grains;
    let mut progress = |phase: &'static str, fraction: f64, steps: u64| {
        let seconds = started.elapsed().as_secs_f64().max(1e-9);
        let _ = events.send(Event::Progress {
            job_key: key.clone(),
            progress: JobProgress {
                phase: phase.to_string(),
                phase_fraction: fraction.clamp(0.0, 1.0),
                depth: 0.0,
                target_depth: 0.0,
                grains,
                particle_steps_per_second: steps as f64 * grains as f64 / seconds,
            },
        });
        !cancel.load(Ordering::Relaxed)
    };
    let outcome = run_element_test(&spec, &ElementAnalysis::default(), threads, &mut progress);
    // The element test owns its pool; only its wall time and the steps are recorded.
    let wall = started.elapsed().as_secs_f64();
    let steps = outcome.as_ref().ok().map(|r| {
        let o = &r.outcome;
        (o.compression.steps + o.relaxation.steps + o.shear_steps) as i64
    });
    let cost = super::cost::attempt_cost(
        vec![crate::db::CostItem {
            name: super::cost::TRIAXIAL.into(),
            steps,
            particle_steps: steps.map(|s| s * grains as i64),
            wall_seconds: wall,
            cpu_seconds: None,
        }],
        &crate::dem::simulation::SectionSeconds::default(),
        wall,
        threads,
        None,
        None,
    );
    {
        let mut db = context.db.lock().unwrap_or_else(|p| p.into_inner());
        let _ = db.record_attempt_cost(&ticket.job_key, ticket.attempt, &cost);
    }
    match outcome {
        Ok(record) => {
            ExecOutcome::ElementDone(Box::new(record_of(&spec, material_key, &record, wall)))
        }
        Err(TriaxialError::Stopped) => ExecOutcome::Interrupted,
        Err(e) => ExecOutcome::Failed {
            error: format!("numerical failure: {e}"),
            deterministic: true,
        },
    }
}
