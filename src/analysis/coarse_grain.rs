//! Coarse-grained continuum fields of one DEM snapshot (paper §3, eqs 6–9): density and velocity
//! with a Gaussian kernel, stress with two estimators, on an axisymmetric (r, z) grid — every
//! cell is the average over probe points spread around its ring, each probe's tensor rotated into
//! the local cylindrical frame (r̂, θ̂, ẑ) before averaging.
//!
//! Stress convention: **compression positive**. A contact whose force on grain i is `f` and whose
//! branch runs from the other end (grain j's centre, or the contact point on a wall or the
//! intruder) to grain i's centre contributes `f ⊗ b`; a repulsive contact gives `f·b > 0`.
//! Kinetic stress `Σ m v′⊗v′` (fluctuation about the local mean velocity) is added.
//!
//! Estimators:
//! * `Paper` — eq 9 literally: a top-hat over the basic sphere of diameter 3d; only grains whose
//!   centres lie within d of the probe (fully inside the sphere) count, each with all its contacts
//!   in the per-grain (Love) form `f ⊗ (x_i − x_c)`. For a contact between two contained grains
//!   this sums to the branch vector `f ⊗ (x_i − x_j)` counted once; a contact with an outside grain
//!   counts its inner half. Divided by V_b = π(3d)³/6 as printed, so the absolute scale is the
//!   volume fraction of centres, (4/3)πd³ / V_b = 8/27 of the continuum stress (and density):
//!   ratios such as κ are unaffected, and [`PAPER_SCALE`] maps thresholds.
//! * `Gauss { width }` — the line-integral Gaussian of MercuryCG (Weinhart et al. 2012): each
//!   contact's `f ⊗ b` is spread along its branch with ψ(r) = ∫₀¹ W(r − x_j − s b) ds (closed form
//!   with two erfs), the kernel cut at 3w and renormalised — the same cut kernel for density. It satisfies the momentum balance
//!   ∂ⱼσᵢⱼ = ρgᵢ + tᵢ identically (boundary contacts included), which the σ_zz test checks. The
//!   basic sphere's second moment (3/5)(1.5d)² equals a Gaussian's 3w² at w = 1.5d/√5 ≈ 0.67 d
//!   ([`paper_equivalent_width`]); the default is w = d/2.
//!
//! Velocity (eqs 6–7): mass-weighted Gaussian average; for `Paper` over the grains inside the
//! basic sphere with the equivalent width, for `Gauss` over the kernel's support.

use nalgebra::{Matrix3, SymmetricEigen};
use rayon::prelude::*;

/// Absolute scale of the `Paper` estimator relative to the continuum stress: (4/3)πd³ / V_b.
pub const PAPER_SCALE: f64 = 8.0 / 27.0;
/// The Gaussian is cut at this many widths (and renormalised).
pub const GAUSS_CUTOFF: f64 = 3.0;

/// The Gaussian width whose second moment equals that of a uniform ball of diameter 3d.
pub fn paper_equivalent_width(grain_diameter: f64) -> f64 {
    1.5 * grain_diameter / 5f64.sqrt()
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Grain {
    pub position: [f64; 3],
    pub velocity: [f64; 3],
    pub mass: f64,
    pub radius: f64,
}

/// One contact as seen from grain `grain`: the force on it, and where the force acts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Contact {
    pub grain: u32,
    /// The other grain, or `None` for a wall or the intruder.
    pub other: Option<u32>,
    /// Contact point (used for boundary branches and the per-grain form of `Paper`).
    pub point: [f64; 3],
    /// Force on `grain` \[N\]. A pair contact is listed once; the other grain gets `−force`.
    pub force: [f64; 3],
}

#[derive(Clone, Debug, Default)]
pub struct Snapshot {
    pub grains: Vec<Grain>,
    pub contacts: Vec<Contact>,
}

#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Estimator {
    Paper { grain_diameter: f64 },
    Gauss { width: f64 },
}

impl Estimator {
    pub fn label(&self, grain_diameter: f64) -> String {
        match self {
            Estimator::Paper { .. } => "paper".into(),
            Estimator::Gauss { width } => format!("gauss-w{:.3}d", width / grain_diameter),
        }
    }
    /// Scale of this estimator's stress and density relative to the continuum values.
    pub fn scale(&self) -> f64 {
        match self {
            Estimator::Paper { .. } => PAPER_SCALE,
            Estimator::Gauss { .. } => 1.0,
        }
    }
    /// Distance over which the estimator feels a boundary (masking rule of the φ analysis).
    pub fn reach(&self) -> f64 {
        match self {
            Estimator::Paper { grain_diameter } => 2.0 * grain_diameter,
            Estimator::Gauss { width } => GAUSS_CUTOFF * width,
        }
    }
}

/// Rings of cells around the z axis: cell (k, l) is r ∈ [k dr, (k+1) dr), z ∈ [z0 + l dz, z0 + (l+1) dz),
/// probed at its centre by `max(1, round(2π r_k / azimuth_spacing))` points around the ring.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RingGrid {
    pub dr: f64,
    pub dz: f64,
    pub n_r: usize,
    pub n_z: usize,
    pub z0: f64,
    pub azimuth_spacing: f64,
}

impl RingGrid {
    pub fn r_centre(&self, k: usize) -> f64 {
        (k as f64 + 0.5) * self.dr
    }
    pub fn z_centre(&self, l: usize) -> f64 {
        self.z0 + (l as f64 + 0.5) * self.dz
    }
    pub fn cells(&self) -> usize {
        self.n_r * self.n_z
    }
    /// Area of ring k (the weight of its cells in a cross-section average).
    pub fn ring_area(&self, k: usize) -> f64 {
        std::f64::consts::PI * self.dr * self.dr * ((2 * k + 1) as f64)
    }
    fn probes(&self, k: usize) -> usize {
        let r = self.r_centre(k);
        ((2.0 * std::f64::consts::PI * r / self.azimuth_spacing).round() as usize).max(1)
    }
}

/// Fields of one cell, averaged around its ring, in the cylindrical frame (r, θ, z).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CellField {
    /// Row-major 3×3 stress (r, θ, z), compression positive, not symmetrised \[Pa\].
    pub stress: [f64; 9],
    /// Mass density \[kg/m³\] (times [`Estimator::scale`]).
    pub density: f64,
    /// (v_r, v_θ, v_z) \[m/s\].
    pub velocity: [f64; 3],
    /// Mean number of contact points within the basic sphere (radius 1.5 d) of a probe.
    pub contacts: f64,
}

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FieldGrid {
    pub grid: RingGrid,
    pub estimator: Estimator,
    /// Index `l * n_r + k`.
    pub cells: Vec<CellField>,
}

impl FieldGrid {
    pub fn cell(&self, k: usize, l: usize) -> &CellField {
        &self.cells[l * self.grid.n_r + k]
    }
}

/// Principal values of the symmetrised stress and κ = (σ₁ − σ₃)/(σ₁ + σ₃).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Principal {
    pub sigma1: f64,
    pub sigma2: f64,
    pub sigma3: f64,
    pub kappa: f64,
    /// Frobenius norm of the antisymmetric part relative to that of the symmetric part.
    pub antisymmetry: f64,
}

pub fn principal(stress: &[f64; 9]) -> Principal {
    let m = Matrix3::from_row_slice(stress);
    let sym = (m + m.transpose()) * 0.5;
    let anti = (m - m.transpose()) * 0.5;
    let eig = SymmetricEigen::new(sym).eigenvalues;
    let mut v = [eig[0], eig[1], eig[2]];
    v.sort_by(|a, b| b.total_cmp(a));
    let sum = v[0] + v[2];
    Principal {
        sigma1: v[0],
        sigma2: v[1],
        sigma3: v[2],
        kappa: if sum != 0.0 {
            (v[0] - v[2]) / sum
        } else {
            f64::NAN
        },
        antisymmetry: anti.norm() / sym.norm().max(f64::MIN_POSITIVE),
    }
}

/// A uniform hash of points for radius queries (cell size ≥ the query radius).
struct SpatialHash {
    origin: [f64; 3],
    cell: f64,
    dims: [usize; 3],
    start: Vec<u32>,
    items: Vec<u32>,
}

impl SpatialHash {
    fn new(points: &[[f64; 3]], cell: f64) -> SpatialHash {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for p in points {
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        if points.is_empty() {
            lo = [0.0; 3];
            hi = [0.0; 3];
        }
        let dims = [0, 1, 2].map(|a| (((hi[a] - lo[a]) / cell).floor() as usize + 1).min(4096));
        let mut counts = vec![0u32; dims[0] * dims[1] * dims[2] + 1];
        let index_of = |p: &[f64; 3]| -> usize {
            let c = [0, 1, 2].map(|a| (((p[a] - lo[a]) / cell) as usize).min(dims[a] - 1));
            (c[2] * dims[1] + c[1]) * dims[0] + c[0]
        };
        for p in points {
            counts[index_of(p) + 1] += 1;
        }
        for i in 1..counts.len() {
            counts[i] += counts[i - 1];
        }
        let mut fill = counts.clone();
        let mut items = vec![0u32; points.len()];
        for (i, p) in points.iter().enumerate() {
            let slot = &mut fill[index_of(p)];
            items[*slot as usize] = i as u32;
            *slot += 1;
        }
        SpatialHash {
            origin: lo,
            cell,
            dims,
            start: counts,
            items,
        }
    }

    /// Calls `visit` with every point index in the cells overlapping the ball (p, radius).
    fn for_each_near(&self, p: [f64; 3], radius: f64, mut visit: impl FnMut(usize)) {
        let mut lo = [0usize; 3];
        let mut hi = [0usize; 3];
        for a in 0..3 {
            let l = ((p[a] - radius - self.origin[a]) / self.cell).floor();
            let h = ((p[a] + radius - self.origin[a]) / self.cell).floor();
            if h < 0.0 || l > (self.dims[a] - 1) as f64 {
                return;
            }
            lo[a] = l.max(0.0) as usize;
            hi[a] = (h as usize).min(self.dims[a] - 1);
        }
        for z in lo[2]..=hi[2] {
            for y in lo[1]..=hi[1] {
                let row = (z * self.dims[1] + y) * self.dims[0];
                let (s, e) = (self.start[row + lo[0]], self.start[row + hi[0] + 1]);
                for &item in &self.items[s as usize..e as usize] {
                    visit(item as usize);
                }
            }
        }
    }
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn add_outer(t: &mut [f64; 9], f: [f64; 3], b: [f64; 3], weight: f64) {
    for i in 0..3 {
        for j in 0..3 {
            t[3 * i + j] += weight * f[i] * b[j];
        }
    }
}

/// Normalisation of the Gaussian cut at [`GAUSS_CUTOFF`] widths: 1 / P(|X| < c) for a 3-D normal.
fn cut_gaussian_norm() -> f64 {
    let c = GAUSS_CUTOFF;
    let inside = libm::erf(c / std::f64::consts::SQRT_2)
        - (2.0 / std::f64::consts::PI).sqrt() * c * (-0.5 * c * c).exp();
    1.0 / inside
}

/// ∫₀¹ W_c(p − a − s(b − a)) ds for the Gaussian of width w (eq 6) cut at radius `cutoff`
/// (not renormalised here): the part of the segment inside the ball is an interval along it, and
/// the Gaussian integral over it is a difference of two erfs. Using the cut kernel on both the
/// point (density) and the line (stress) terms keeps the momentum balance exact.
fn segment_weight(p: [f64; 3], a: [f64; 3], b: [f64; 3], w: f64, cutoff: f64) -> f64 {
    let ab = sub(b, a);
    let len2 = dot(ab, ab);
    let ap = sub(p, a);
    let two_w2 = 2.0 * w * w;
    let c3 = 1.0 / ((2.0 * std::f64::consts::PI).powf(1.5) * w * w * w);
    if len2 < 1e-24 * w * w {
        let r2 = dot(ap, ap);
        return if r2 < cutoff * cutoff {
            c3 * (-r2 / two_w2).exp()
        } else {
            0.0
        };
    }
    let len = len2.sqrt();
    let s0 = dot(ap, ab) / len;
    let t2 = (dot(ap, ap) - s0 * s0).max(0.0);
    if t2 >= cutoff * cutoff {
        return 0.0;
    }
    let half = (cutoff * cutoff - t2).sqrt();
    let (l1, l2) = ((s0 - half).max(0.0), (s0 + half).min(len));
    if l2 <= l1 {
        return 0.0;
    }
    let scale = std::f64::consts::SQRT_2 * w;
    c3 * (-t2 / two_w2).exp()
        * w
        * (0.5 * std::f64::consts::PI).sqrt()
        * (libm::erf((l2 - s0) / scale) - libm::erf((l1 - s0) / scale))
        / len
}

/// Squared distance from p to the segment a–b.
fn segment_distance2(p: [f64; 3], a: [f64; 3], b: [f64; 3]) -> f64 {
    let ab = sub(b, a);
    let ap = sub(p, a);
    let len2 = dot(ab, ab);
    let s = if len2 > 0.0 {
        (dot(ap, ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let q = sub(ap, [ab[0] * s, ab[1] * s, ab[2] * s]);
    dot(q, q)
}

/// A worker's scratch lists for its probes, reused from probe to probe (no allocation per
/// probe or cell).
#[derive(Default)]
struct ProbeBuffers {
    inside: Vec<usize>,
    near: Vec<(usize, f64)>,
    hits: Vec<usize>,
}

/// Per-probe Cartesian sums before rotation into the ring frame.
#[derive(Default)]
struct ProbeSums {
    stress: [f64; 9],
    density: f64,
    momentum: [f64; 3],
    contacts: f64,
}

/// Coarse-grains one snapshot onto the grid. Each cell is computed independently (in parallel,
/// each sum in a fixed order), so the result does not depend on the thread count.
pub fn coarse_grain(
    snapshot: &Snapshot,
    grid: &RingGrid,
    estimator: Estimator,
    grain_diameter: f64,
) -> FieldGrid {
    let grains = &snapshot.grains;
    let positions: Vec<[f64; 3]> = grains.iter().map(|g| g.position).collect();
    // Contacts per grain (both ends of a pair), for the per-grain form.
    let mut per_grain_start = vec![0u32; grains.len() + 1];
    for c in &snapshot.contacts {
        per_grain_start[c.grain as usize + 1] += 1;
        if let Some(o) = c.other {
            per_grain_start[o as usize + 1] += 1;
        }
    }
    for i in 1..per_grain_start.len() {
        per_grain_start[i] += per_grain_start[i - 1];
    }
    let mut fill = per_grain_start.clone();
    let mut per_grain: Vec<([f64; 3], [f64; 3])> =
        vec![([0.0; 3], [0.0; 3]); per_grain_start[grains.len()] as usize];
    for c in &snapshot.contacts {
        let i = c.grain as usize;
        per_grain[fill[i] as usize] = (c.force, c.point);
        fill[i] += 1;
        if let Some(o) = c.other {
            let o = o as usize;
            per_grain[fill[o] as usize] = (c.force.map(|x| -x), c.point);
            fill[o] += 1;
        }
    }
    let contact_points: Vec<[f64; 3]> = snapshot.contacts.iter().map(|c| c.point).collect();
    let basic_radius = 1.5 * grain_diameter;
    let largest_radius = grains.iter().map(|g| g.radius).fold(0.0, f64::max);
    let (grain_hash, contact_hash) = match estimator {
        Estimator::Paper { .. } => (
            SpatialHash::new(&positions, basic_radius),
            SpatialHash::new(&contact_points, basic_radius),
        ),
        Estimator::Gauss { width } => {
            let reach = GAUSS_CUTOFF * width;
            (
                SpatialHash::new(&positions, 0.5 * reach.max(basic_radius)),
                // Segments are found by their contact point: every point of a branch lies
                // within the larger radius of it, so a segment within `reach` of a probe has its
                // contact point within reach + r_max. Cells of half that keep the candidate
                // volume small.
                SpatialHash::new(&contact_points, 0.5 * (reach + largest_radius)),
            )
        }
    };
    let norm = cut_gaussian_norm();
    let probe = |p: [f64; 3], buffers: &mut ProbeBuffers| -> ProbeSums {
        let mut sums = ProbeSums::default();
        // Contacts within 1.5 d of the probe, counted (whole numbers: any order sums alike).
        // The Gaussian counts them in its own visit of the contacts below.
        let count_contacts = |sums: &mut ProbeSums| {
            contact_hash.for_each_near(p, basic_radius, |q| {
                let d = sub(contact_points[q], p);
                if dot(d, d) < basic_radius * basic_radius {
                    sums.contacts += 1.0;
                }
            })
        };
        match estimator {
            Estimator::Paper { grain_diameter: d } => {
                count_contacts(&mut sums);
                let volume = std::f64::consts::PI * (3.0 * d).powi(3) / 6.0;
                let w = paper_equivalent_width(d);
                let inside = &mut buffers.inside;
                inside.clear();
                let mut weight_sum = 0.0;
                grain_hash.for_each_near(p, basic_radius, |i| {
                    let r = sub(positions[i], p);
                    let r2 = dot(r, r);
                    if r2 <= basic_radius * basic_radius {
                        let weight = grains[i].mass * (-r2 / (2.0 * w * w)).exp();
                        weight_sum += weight;
                        for a in 0..3 {
                            sums.momentum[a] += weight * grains[i].velocity[a];
                        }
                    }
                    if r2 <= d * d {
                        inside.push(i);
                    }
                });
                let mean_velocity = if weight_sum > 0.0 {
                    sums.momentum.map(|m| m / weight_sum)
                } else {
                    [0.0; 3]
                };
                inside.sort_unstable();
                for &i in inside.iter() {
                    let g = &grains[i];
                    sums.density += g.mass / volume;
                    for &(force, point) in
                        &per_grain[per_grain_start[i] as usize..per_grain_start[i + 1] as usize]
                    {
                        add_outer(
                            &mut sums.stress,
                            force,
                            sub(g.position, point),
                            1.0 / volume,
                        );
                    }
                    let dv = sub(g.velocity, mean_velocity);
                    add_outer(&mut sums.stress, dv, dv, g.mass / volume);
                }
                sums.momentum = mean_velocity.map(|v| v * sums.density);
            }
            Estimator::Gauss { width } => {
                let reach = GAUSS_CUTOFF * width;
                let c3 = norm / ((2.0 * std::f64::consts::PI).powf(1.5) * width.powi(3));
                let near = &mut buffers.near;
                near.clear();
                grain_hash.for_each_near(p, reach, |i| {
                    let r = sub(positions[i], p);
                    let r2 = dot(r, r);
                    if r2 < reach * reach {
                        near.push((i, c3 * (-r2 / (2.0 * width * width)).exp()));
                    }
                });
                near.sort_unstable_by_key(|x| x.0);
                for &(i, weight) in near.iter() {
                    sums.density += grains[i].mass * weight;
                    for a in 0..3 {
                        sums.momentum[a] += grains[i].mass * weight * grains[i].velocity[a];
                    }
                }
                let mean_velocity = if sums.density > 0.0 {
                    sums.momentum.map(|m| m / sums.density)
                } else {
                    [0.0; 3]
                };
                for &(i, weight) in near.iter() {
                    let dv = sub(grains[i].velocity, mean_velocity);
                    add_outer(&mut sums.stress, dv, dv, grains[i].mass * weight);
                }
                let branch = |q: usize| {
                    let c = &snapshot.contacts[q];
                    let end = positions[c.grain as usize];
                    let start = match c.other {
                        Some(o) => positions[o as usize],
                        None => c.point,
                    };
                    (c, start, end)
                };
                // Only the segments within reach are sorted and summed (in index order, as
                // before: the same terms in the same order). A contact point beyond
                // reach + r_max cannot have its segment within reach (see the hash above).
                let hits = &mut buffers.hits;
                hits.clear();
                // (with a margin far above rounding, so no segment within reach is dropped)
                let candidate_radius = (reach + largest_radius) * (1.0 + 1e-9);
                let candidate_radius2 = candidate_radius * candidate_radius;
                // One visit serves the count too when its ball holds the count's 1.5 d.
                let counted_here = reach + largest_radius >= basic_radius;
                if !counted_here {
                    count_contacts(&mut sums);
                }
                let contacts = &mut sums.contacts;
                contact_hash.for_each_near(p, reach + largest_radius, |q| {
                    let d = sub(contact_points[q], p);
                    let distance2 = dot(d, d);
                    if counted_here && distance2 < basic_radius * basic_radius {
                        *contacts += 1.0;
                    }
                    if distance2 > candidate_radius2 {
                        return;
                    }
                    let (_, start, end) = branch(q);
                    if segment_distance2(p, start, end) < reach * reach {
                        hits.push(q);
                    }
                });
                hits.sort_unstable();
                for &q in hits.iter() {
                    let (c, start, end) = branch(q);
                    let weight = norm * segment_weight(p, start, end, width, reach);
                    add_outer(&mut sums.stress, c.force, sub(end, start), weight);
                }
            }
        }
        sums
    };
    let cells: Vec<CellField> = (0..grid.cells())
        .into_par_iter()
        .map_init(ProbeBuffers::default, |buffers, index| {
            let k = index % grid.n_r;
            let l = index / grid.n_r;
            let r = grid.r_centre(k);
            let z = grid.z_centre(l);
            let m = grid.probes(k);
            let mut cell = CellField::default();
            for a in 0..m {
                let theta = 2.0 * std::f64::consts::PI * (a as f64 + 0.5) / m as f64;
                let (s, c) = theta.sin_cos();
                let sums = probe([r * c, r * s, z], buffers);
                // Rows of the rotation: r̂, θ̂, ẑ.
                let rot = [[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]];
                for i in 0..3 {
                    for j in 0..3 {
                        let mut v = 0.0;
                        for p in 0..3 {
                            for q in 0..3 {
                                v += rot[i][p] * sums.stress[3 * p + q] * rot[j][q];
                            }
                        }
                        cell.stress[3 * i + j] += v;
                    }
                    cell.velocity[i] += rot[i][0] * sums.momentum[0]
                        + rot[i][1] * sums.momentum[1]
                        + rot[i][2] * sums.momentum[2];
                }
                cell.density += sums.density;
                cell.contacts += sums.contacts;
            }
            let inv = 1.0 / m as f64;
            for v in cell.stress.iter_mut() {
                *v *= inv;
            }
            cell.density *= inv;
            cell.contacts *= inv;
            // The ring's mean velocity is its mean momentum over its mean density.
            for v in cell.velocity.iter_mut() {
                *v = if cell.density > 0.0 {
                    *v * inv / cell.density
                } else {
                    0.0
                };
            }
            cell
        })
        .collect();
    FieldGrid {
        grid: *grid,
        estimator,
        cells,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segment_weight_integrates_to_one() {
        // Sum over a fine cubic lattice of the line-smeared kernel of a segment of length 2w.
        let w = 1.0;
        let a = [0.0, 0.0, -1.0];
        let b = [0.0, 0.0, 1.0];
        let h = 0.25;
        let mut total = 0.0;
        for i in -40..=40 {
            for j in -40..=40 {
                for k in -48..=48 {
                    let p = [i as f64 * h, j as f64 * h, k as f64 * h];
                    total += segment_weight(p, a, b, w, 20.0) * h * h * h;
                }
            }
        }
        assert!((total - 1.0).abs() < 1e-6, "{total}");
        // The cut kernel of a point integrates to P(|X| < 3w) before renormalisation.
        let mut cut = 0.0;
        for i in -16..=16 {
            for j in -16..=16 {
                for k in -16..=16 {
                    let p = [i as f64 * h, j as f64 * h, k as f64 * h];
                    cut += segment_weight(p, [0.0; 3], [0.0; 3], w, 3.0) * h * h * h;
                }
            }
        }
        assert!((cut * cut_gaussian_norm() - 1.0).abs() < 2e-3, "{cut}");
    }

    #[test]
    fn principal_of_a_diagonal_tensor() {
        let p = principal(&[3.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 2.0]);
        assert_eq!((p.sigma1, p.sigma2, p.sigma3), (3.0, 2.0, 1.0));
        assert!((p.kappa - 0.5).abs() < 1e-15);
        assert_eq!(p.antisymmetry, 0.0);
    }
}
