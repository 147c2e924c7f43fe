//! The internal friction angle φ from the coarse-grained stress field (paper §3, eq 8): in each
//! recorded frame of regime C, κ_max over the admissible cells, sin φ = mean κ over the cells
//! with κ ≥ threshold·κ_max; φ is the mean over frames with its spread.
//!
//! Admissible cells (without masks κ → 1 at the free surface and the walls, where σ₁ + σ₃ → 0,
//! and φ → 90°): at least the estimator's reach (2d for `paper`, 3w for `gauss`) from the free
//! surface, the container wall, the floor and the intruder surface; mean stress (σ₁+σ₂+σ₃)/3 at
//! least [`RuleSet::min_stress_fraction`] of the lithostatic ρ_g ψ g h_cell (h_cell the cell's
//! depth below the surface, times the estimator's scale); at least `min_contacts` contact points
//! in the basic sphere; σ₃ > 0 (a tensile cell has κ > 1 and no Mohr–Coulomb meaning).

use super::coarse_grain::{principal, FieldGrid};

/// Where the boundaries were when a frame was recorded.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FrameGeometry {
    /// Intruder displacement since the start of penetration \[m\].
    pub depth: f64,
    pub surface_height: f64,
    pub intruder_bottom: f64,
    pub intruder_radius: f64,
    pub intruder_length: f64,
    pub container_radius: f64,
    pub grain_diameter: f64,
    /// ρ_g ψ g \[Pa/m\].
    pub lithostatic_gradient: f64,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RuleSet {
    /// The paper's 0.995.
    pub threshold: f64,
    pub min_stress_fraction: f64,
    pub min_contacts: f64,
}

impl Default for RuleSet {
    fn default() -> Self {
        RuleSet {
            threshold: 0.995,
            min_stress_fraction: 0.1,
            min_contacts: 8.0,
        }
    }
}

/// One cell after masking.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CellKappa {
    pub k: usize,
    pub l: usize,
    pub kappa: f64,
    pub admissible: bool,
}

/// Distance from (r, z) to the solid intruder cylinder (0 inside).
pub(crate) fn intruder_distance(g: &FrameGeometry, r: f64, z: f64) -> f64 {
    let dr = (r - g.intruder_radius).max(0.0);
    let top = g.intruder_bottom + g.intruder_length;
    let dz = (g.intruder_bottom - z).max(z - top).max(0.0);
    (dr * dr + dz * dz).sqrt()
}

/// κ of every cell and whether it is admissible.
pub fn cell_kappas(field: &FieldGrid, geometry: &FrameGeometry, rules: &RuleSet) -> Vec<CellKappa> {
    let grid = &field.grid;
    let reach = field.estimator.reach();
    let scale = field.estimator.scale();
    let mut out = Vec::with_capacity(grid.cells());
    for l in 0..grid.n_z {
        for k in 0..grid.n_r {
            let r = grid.r_centre(k);
            let z = grid.z_centre(l);
            let cell = field.cell(k, l);
            let p = principal(&cell.stress);
            let depth_below_surface = geometry.surface_height - z;
            let mean = (p.sigma1 + p.sigma2 + p.sigma3) / 3.0;
            let admissible = depth_below_surface >= reach
                && z >= reach
                && geometry.container_radius - r >= reach
                && intruder_distance(geometry, r, z) >= reach
                && mean
                    >= rules.min_stress_fraction
                        * scale
                        * geometry.lithostatic_gradient
                        * depth_below_surface
                && cell.contacts >= rules.min_contacts
                && p.sigma3 > 0.0
                && p.kappa.is_finite();
            out.push(CellKappa {
                k,
                l,
                kappa: p.kappa,
                admissible,
            });
        }
    }
    out
}

/// The paper's rule on one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FramePhi {
    pub depth: f64,
    pub kappa_max: f64,
    pub sin_phi: f64,
    pub phi_deg: f64,
    /// Cells in the top band (κ ≥ threshold κ_max).
    pub cells_yielding: usize,
    pub cells_admissible: usize,
}

pub fn frame_phi(field: &FieldGrid, geometry: &FrameGeometry, rules: &RuleSet) -> Option<FramePhi> {
    let cells = cell_kappas(field, geometry, rules);
    let admissible: Vec<f64> = cells
        .iter()
        .filter(|c| c.admissible)
        .map(|c| c.kappa)
        .collect();
    let kappa_max = admissible.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    if !kappa_max.is_finite() {
        return None;
    }
    let top: Vec<f64> = admissible
        .iter()
        .cloned()
        .filter(|&k| k >= rules.threshold * kappa_max)
        .collect();
    let sin_phi = top.iter().sum::<f64>() / top.len() as f64;
    Some(FramePhi {
        depth: geometry.depth,
        kappa_max,
        sin_phi,
        phi_deg: sin_phi.clamp(-1.0, 1.0).asin().to_degrees(),
        cells_yielding: top.len(),
        cells_admissible: admissible.len(),
    })
}

/// Averages `window` consecutive frames' tensors (a time average over a depth window) into one.
pub fn average_frames(frames: &[&FieldGrid]) -> Option<FieldGrid> {
    let first = frames.first()?;
    let mut out = (*first).clone();
    for f in &frames[1..] {
        if f.grid != first.grid {
            return None;
        }
        for (o, c) in out.cells.iter_mut().zip(&f.cells) {
            for a in 0..9 {
                o.stress[a] += c.stress[a];
            }
            for a in 0..3 {
                o.velocity[a] += c.velocity[a];
            }
            o.density += c.density;
            o.contacts += c.contacts;
        }
    }
    let inv = 1.0 / frames.len() as f64;
    for o in out.cells.iter_mut() {
        o.stress.iter_mut().for_each(|v| *v *= inv);
        o.velocity.iter_mut().for_each(|v| *v *= inv);
        o.density *= inv;
        o.contacts *= inv;
    }
    Some(out)
}

#[derive(Clone, Debug, PartialEq)]
pub struct PhiEstimate {
    pub phi_deg: f64,
    /// Standard deviation of φ over the frames (0 for a single frame).
    pub spread_deg: f64,
    pub frames: Vec<FramePhi>,
}

/// φ over the frames whose depth is at least `regime_c_start` \[m\]; `window` consecutive
/// frames are averaged before the rule is applied (1 = every frame on its own).
pub fn friction_angle(
    frames: &[(&FieldGrid, FrameGeometry)],
    regime_c_start: f64,
    window: usize,
    rules: &RuleSet,
) -> Option<PhiEstimate> {
    let chosen: Vec<&(&FieldGrid, FrameGeometry)> = frames
        .iter()
        .filter(|(_, g)| g.depth >= regime_c_start)
        .collect();
    let window = window.max(1);
    let mut results = Vec::new();
    for group in chosen.chunks(window) {
        if group.len() < window {
            break;
        }
        let grids: Vec<&FieldGrid> = group.iter().map(|(f, _)| *f).collect();
        let averaged = average_frames(&grids)?;
        let mut geometry = group[group.len() / 2].1;
        geometry.depth = group.iter().map(|(_, g)| g.depth).sum::<f64>() / group.len() as f64;
        if let Some(fp) = frame_phi(&averaged, &geometry, rules) {
            results.push(fp);
        }
    }
    if results.is_empty() {
        return None;
    }
    let n = results.len() as f64;
    let mean = results.iter().map(|f| f.phi_deg).sum::<f64>() / n;
    let spread = if results.len() > 1 {
        (results
            .iter()
            .map(|f| (f.phi_deg - mean).powi(2))
            .sum::<f64>()
            / (n - 1.0))
            .sqrt()
    } else {
        0.0
    };
    Some(PhiEstimate {
        phi_deg: mean,
        spread_deg: spread,
        frames: results,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::coarse_grain::{CellField, Estimator, RingGrid};

    /// A synthetic axisymmetric field: lithostatic σ_zz = γ(H − z), σ_rr = σ_θθ = K₀σ_zz, plus a
    /// shear band of known κ in the bulk; the surface layer has κ → 1 and must be masked.
    #[test]
    fn the_rule_finds_the_planted_band_and_ignores_the_surface() {
        let d = 1.0e-3;
        let grid = RingGrid {
            dr: d,
            dz: d,
            n_r: 40,
            n_z: 40,
            z0: 0.0,
            azimuth_spacing: d,
        };
        let gamma = 2500.0 * 0.6 * 9.81;
        let surface = 38.0 * d;
        let mut cells = Vec::new();
        for l in 0..grid.n_z {
            for k in 0..grid.n_r {
                let z = grid.z_centre(l);
                let depth = (surface - z).max(0.0);
                let szz = gamma * depth;
                let mut stress = [0.0; 9];
                if depth < 1.5 * d {
                    // Near the free surface: a uniaxial, κ = 1 state.
                    stress[8] = szz;
                } else {
                    stress[0] = 0.5 * szz;
                    stress[4] = 0.5 * szz;
                    stress[8] = szz;
                    if (10..13).contains(&k) && (10..14).contains(&l) {
                        // κ = (σ₁ − σ₃)/(σ₁ + σ₃) = 0.5 exactly: σ₃ = σ₁/3.
                        stress[0] = szz / 3.0;
                    }
                }
                cells.push(CellField {
                    stress,
                    density: 1500.0,
                    velocity: [0.0; 3],
                    contacts: 20.0,
                });
            }
        }
        let field = FieldGrid {
            grid,
            estimator: Estimator::Gauss { width: 0.5 * d },
            cells,
        };
        let geometry = FrameGeometry {
            depth: 0.01,
            surface_height: surface,
            intruder_bottom: 30.0 * d,
            intruder_radius: 5.0 * d,
            intruder_length: 20.0 * d,
            container_radius: 40.0 * d,
            grain_diameter: d,
            lithostatic_gradient: gamma,
        };
        let rules = RuleSet::default();
        let phi = frame_phi(&field, &geometry, &rules).unwrap();
        assert!((phi.sin_phi - 0.5).abs() < 1e-12, "{phi:?}");
        assert_eq!(phi.cells_yielding, 12);
        assert!((phi.phi_deg - 30.0).abs() < 1e-9);
        // Unmasked, the surface layer would win with κ = 1.
        let all = cell_kappas(&field, &geometry, &rules);
        assert!(all
            .iter()
            .any(|c| !c.admissible && (c.kappa - 1.0).abs() < 1e-12));
        // Averaging a frame with itself changes nothing; φ over two frames has zero spread.
        let frames = [
            (&field, geometry),
            (
                &field,
                FrameGeometry {
                    depth: 0.02,
                    ..geometry
                },
            ),
        ];
        let e = friction_angle(&frames, 0.0, 1, &rules).unwrap();
        assert_eq!(e.frames.len(), 2);
        assert!(e.spread_deg.abs() < 1e-9 && (e.phi_deg - 30.0).abs() < 1e-9);
        assert!(
            friction_angle(&frames, 0.015, 1, &rules)
                .unwrap()
                .frames
                .len()
                == 1
        );
    }
}
