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
            critical_fraction: 1.0 / 3.0,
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
    progress: &'a mut dyn FnMut(&'static str, f64) -> bool,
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
                &sim.particles.position,
                self.analysis.bond_cutoff_diameters * self.diameter,
            ));
        }
        self.last_positions.clone_from(&sim.particles.position);
        self.comparisons.push(StressComparison {
            axial_strain,
            wall,
            coarse,
        });
    }

    fn progress(&mut self, phase: &'static str, fraction: f64) -> bool {
        (self.progress)(phase, fraction)
    }
}

/// Runs one element test on `threads` threads and reads it.
pub fn run_element_test(
    spec: &TriaxialSpec,
    analysis: &ElementAnalysis,
    threads: usize,
    progress: &mut dyn FnMut(&'static str, f64) -> bool,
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
        max_dilation: volumetric.iter().map(|v| -v).fold(f64::NEG_INFINITY, f64::max),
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
