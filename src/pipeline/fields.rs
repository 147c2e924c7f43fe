//! Field frames of a penetration job: when they are taken (every 0.1 R for the paper's
//! single-frame rule, every d/2 of travel for the averaged co-moving field, both from h̃ = 0.2),
//! which estimators each carries, the contact snapshot the coarse-graining reads, and the
//! single-frame summaries and φ sensitivity table stored per job.

use crate::analysis::coarse_grain::Contact;
use crate::analysis::coarse_grain::{
    coarse_grain, Estimator, FieldGrid, Grain, RingGrid, Snapshot,
};
use crate::analysis::field_frame::FieldFrame;
use crate::analysis::friction_angle::{frame_phi, friction_angle, FrameGeometry, RuleSet};
use crate::db::{FieldFrameRow, FieldSummaryRow, PhiRow};
use crate::dem::measure::measure_bed;
use crate::dem::scene::{SceneDescription, GRAVITY};
use crate::dem::Simulation;

/// Depths of the paper's single-frame rule: h̃ = 0.2, 0.3, … up to the target depth.
pub fn rule_depths(scene: &SceneDescription) -> Vec<f64> {
    let radius = scene.intruder_radius();
    (0..)
        .map(|k| (0.2 + 0.1 * k as f64) * radius)
        .take_while(|h| *h <= scene.target_depth * (1.0 + 1e-9))
        .collect()
}

/// Depths of the co-moving average: from h̃ = 0.2 every d/2 of travel (one cell of its grid).
pub fn comoving_depths(scene: &SceneDescription) -> Vec<f64> {
    let start = 0.2 * scene.intruder_radius();
    let step = 0.5 * scene.grain_diameter;
    (0..)
        .map(|k| start + step * k as f64)
        .take_while(|h| *h <= scene.target_depth * (1.0 + 1e-9))
        .collect()
}

/// Two schedule depths closer than this (relative to R) are one frame.
const SAME_DEPTH: f64 = 1e-6;

/// Every frame depth: the union of [`rule_depths`] and [`comoving_depths`], sorted. Where
/// d/2 = 0.1 R (R/d = 5, the `reduced` scene) the two coincide.
pub fn field_depths(scene: &SceneDescription) -> Vec<f64> {
    let tolerance = SAME_DEPTH * scene.intruder_radius();
    let mut all = rule_depths(scene);
    all.extend(comoving_depths(scene));
    all.sort_by(f64::total_cmp);
    all.dedup_by(|a, b| (*a - *b).abs() <= tolerance);
    all
}

/// Which schedules the frame taken at `depth` serves (the schedule depth is the largest one at
/// or below `depth`: a frame is taken on the first step that reaches its depth).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FrameRole {
    pub rule: bool,
    pub comoving: bool,
}

pub fn frame_role(scene: &SceneDescription, depth: f64) -> FrameRole {
    let tolerance = SAME_DEPTH * scene.intruder_radius();
    let scheduled = field_depths(scene)
        .into_iter()
        .rfind(|h| *h <= depth + tolerance)
        .unwrap_or(0.0);
    let on = |list: Vec<f64>| list.iter().any(|h| (h - scheduled).abs() <= tolerance);
    FrameRole {
        rule: on(rule_depths(scene)),
        comoving: on(comoving_depths(scene)),
    }
}

/// The Gaussian widths of the sensitivity study, in d (besides the default d/2).
pub const SENSITIVITY_WIDTHS_D: [f64; 3] = [0.25, 0.670_820_393_249_936_9, 1.0];

/// The estimators of the frame at `depth`: `paper` (eq 9) on the rule's frames; `gauss` at
/// w = d/2 on every frame (the default co-moving field, and the rule's Gaussian series); with
/// `sensitivity`, `gauss` at d/4, 1.5d/√5 ≈ 0.67 d and d on the co-moving frames.
pub fn field_estimators(scene: &SceneDescription, depth: f64, sensitivity: bool) -> Vec<Estimator> {
    let d = scene.grain_diameter;
    let role = frame_role(scene, depth);
    let mut estimators = Vec::new();
    if role.rule {
        estimators.push(Estimator::Paper { grain_diameter: d });
    }
    estimators.push(Estimator::Gauss { width: 0.5 * d });
    if sensitivity && role.comoving {
        estimators.extend(
            SENSITIVITY_WIDTHS_D
                .iter()
                .map(|w| Estimator::Gauss { width: w * d }),
        );
    }
    estimators
}

/// The kernel's state as the coarse-graining sees it: grains, pair contacts (force on the first
/// grain, acting at the middle of the overlap) and boundary contacts of the last step (which
/// must have run with `record_boundary_contacts`).
pub fn contact_snapshot(sim: &Simulation) -> Snapshot {
    let p = sim.particles();
    let grains = (0..p.len())
        .map(|i| Grain {
            position: p.position()[i],
            velocity: p.velocity()[i],
            mass: if p.mass()[i].is_finite() {
                p.mass()[i]
            } else {
                0.0
            },
            radius: p.radius()[i],
        })
        .collect();
    let mut contacts: Vec<Contact> = sim
        .pair_contacts()
        .map(|(i, j, force, overlap)| {
            let (xi, xj) = (p.position()[i], p.position()[j]);
            let d = [xj[0] - xi[0], xj[1] - xi[1], xj[2] - xi[2]];
            let dist = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            let to_point = (p.radius()[i] - 0.5 * overlap) / dist;
            Contact {
                grain: i as u32,
                other: Some(j as u32),
                point: [
                    xi[0] + to_point * d[0],
                    xi[1] + to_point * d[1],
                    xi[2] + to_point * d[2],
                ],
                force,
            }
        })
        .collect();
    contacts.extend(sim.boundary_contacts().iter().map(|b| Contact {
        grain: b.grain as u32,
        other: None,
        point: b.point,
        force: b.force,
    }));
    Snapshot { grains, contacts }
}

/// Coarse-grains the current state of a penetration run into one frame.
pub fn record_field_frame(
    sim: &Simulation,
    scene: &SceneDescription,
    depth: f64,
    sensitivity: bool,
) -> FieldFrame {
    let d = scene.grain_diameter;
    let container_radius = 0.5 * scene.container_diameter;
    let (bottom, radius, length) = sim
        .intruder()
        .map(|b| (b.bottom_centre[2], b.radius, b.length))
        .unwrap_or((f64::INFINITY, 0.0, 0.0));
    let scale = sim.volume_scale();
    let bed = measure_bed(
        sim.particles(),
        container_radius,
        radius,
        Some(bottom),
        d,
        scale.as_deref(),
    );
    let spacing = 0.5 * d;
    let grid = RingGrid {
        dr: spacing,
        dz: spacing,
        n_r: (container_radius / spacing).ceil() as usize,
        n_z: ((scene.bed_height + 3.0 * d) / spacing).ceil() as usize,
        z0: 0.0,
        azimuth_spacing: d,
    };
    let snapshot = contact_snapshot(sim);
    let fields = field_estimators(scene, depth, sensitivity)
        .into_iter()
        .map(|e| coarse_grain(&snapshot, &grid, e, d))
        .collect();
    FieldFrame {
        geometry: FrameGeometry {
            depth,
            surface_height: bed.surface_height,
            intruder_bottom: bottom,
            intruder_radius: radius,
            intruder_length: length,
            container_radius,
            grain_diameter: d,
            lithostatic_gradient: scene.material.density * bed.psi_core.max(0.5) * GRAVITY,
        },
        fields,
    }
}

/// Thresholds and averaging windows of the φ sensitivity table.
pub const PHI_THRESHOLDS: [f64; 3] = [0.995, 0.99, 0.98];
pub const PHI_WINDOWS: [i64; 2] = [1, 3];

/// Frame summaries and φ estimates from the recorded frames; regime C starts at
/// `regime_c_start` (m of intruder displacement).
pub fn analyse_field_frames(
    frames: &[FieldFrame],
    regime_c_start: f64,
    scene: &SceneDescription,
    store_grids: bool,
    encoded: &[Vec<u8>],
) -> (Vec<FieldFrameRow>, Vec<PhiRow>) {
    let radius = scene.intruder_radius();
    let d = scene.grain_diameter;
    let rules = RuleSet::default();
    let rows = frames
        .iter()
        .enumerate()
        .map(|(index, frame)| FieldFrameRow {
            frame: index as i64,
            depth_m: frame.geometry.depth,
            h: frame.geometry.depth / radius,
            surface_m: frame.geometry.surface_height,
            intruder_bottom_m: frame.geometry.intruder_bottom,
            grid: store_grids.then(|| encoded[index].clone()),
            summaries: frame
                .fields
                .iter()
                .map(|field| {
                    let phi = frame_phi(field, &frame.geometry, &rules);
                    FieldSummaryRow {
                        estimator: field.estimator.label(d),
                        kappa_max: phi.map(|f| f.kappa_max),
                        sin_phi: phi.map(|f| f.sin_phi),
                        phi_deg: phi.map(|f| f.phi_deg),
                        cells_yielding: phi.map(|f| f.cells_yielding as i64),
                        cells_admissible: phi.map(|f| f.cells_admissible as i64),
                        max_speed: field
                            .cells
                            .iter()
                            .map(|c| c.velocity.iter().map(|v| v * v).sum::<f64>().sqrt())
                            .reduce(f64::max),
                    }
                })
                .collect(),
        })
        .collect();
    let mut estimates = Vec::new();
    // Estimators in order of first appearance; each series holds the frames that carry it.
    let mut labels: Vec<String> = Vec::new();
    for frame in frames {
        for field in &frame.fields {
            let label = field.estimator.label(d);
            if !labels.contains(&label) {
                labels.push(label);
            }
        }
    }
    for label in &labels {
        // The single-frame rule reads the 0.1 R frames only, as it always has.
        let series: Vec<(&FieldGrid, FrameGeometry)> = frames
            .iter()
            .filter(|f| frame_role(scene, f.geometry.depth).rule)
            .filter_map(|f| {
                f.fields
                    .iter()
                    .find(|g| g.estimator.label(d) == *label)
                    .map(|g| (g, f.geometry))
            })
            .collect();
        for threshold in PHI_THRESHOLDS {
            for window in PHI_WINDOWS {
                let rules = RuleSet {
                    threshold,
                    ..RuleSet::default()
                };
                if let Some(e) = friction_angle(&series, regime_c_start, window as usize, &rules) {
                    estimates.push(PhiRow {
                        estimator: label.clone(),
                        threshold,
                        window,
                        phi_deg: e.phi_deg,
                        spread_deg: e.spread_deg,
                        frames: e.frames.len() as i64,
                        k_theory: crate::analysis::malt::k_of_phi_deg(e.phi_deg).ok(),
                        regime_c_start_h: regime_c_start / radius,
                    });
                }
            }
        }
    }
    (rows, estimates)
}
