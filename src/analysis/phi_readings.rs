//! Readings of the friction angle φ from an averaged co-moving field (see `comoving`).
//!
//! The **plastic zone** is where the averaged flow deforms: the deviatoric strain rate
//! |D′| = (D′:D′)^½ at least `strain_rate_threshold` · v/d (v the intruder speed), computed from
//! the averaged velocity by central differences in cylindrical coordinates
//! (D_rr = ∂v_r/∂r, D_θθ = v_r/r, D_zz = ∂v_z/∂z, D_rz = ½(∂v_r/∂z + ∂v_z/∂r), and the v_θ
//! terms), excluding the stagnant zone (cells below the intruder face, r < R, moving with it to
//! within [`STAGNANT_SPEED_FRACTION`] v).
//!
//! Readings, each with a jackknife error over the independent configurations behind the field
//! (the zone fixed from the full pool):
//! * `mean-kappa` — sin φ = mean κ over the plastic zone, κ = (σ₁ − σ₃)/(σ₁ + σ₃);
//! * `mohr-coulomb` — a fit q = p sin φ through the origin over the zone's cells,
//!   q = (σ₁ − σ₃)/2, p = (σ₁ + σ₃)/2 (least squares: sin φ = Σpq/Σp²);
//! * `kappa-max` — the paper's rule (mean κ of the cells within 0.5 % of κ_max) on the averaged
//!   field over all admissible cells, with its band's size and place;
//! * `mohr-coulomb-unscaled` — the fit on the tensors not divided by the intruder pressure, to
//!   show that normalisation does not move φ;
//! * `mohr-coulomb-debiased` — the Mohr–Coulomb sin φ less its jackknife estimate of bias,
//!   n·s − (n − 1)·mean(s₋ᵢ). q is the length of a noisy deviator, so noise adds to it in
//!   quadrature: a field pooled from n configurations of per-component noise σ (relative to p)
//!   reads sin φ high by about σ²/(n sin φ), a bias of order 1/n that the jackknife removes.
//!
//! Also, over the zone: the Lode parameter b = (σ₂ − σ₃)/(σ₁ − σ₃), the angle between the major
//! principal stress and the most compressive principal strain rate, and the inertial number
//! I = γ̇ d / (P/ρ_g)^½ with γ̇ = √2 |D′| and P the mean pressure.

use super::comoving::{ComovingGrid, ComovingSums, MeanCell};
use nalgebra::{Matrix3, SymmetricEigen};

/// Below the intruder face, cells moving with the intruder to within this fraction of its speed
/// are the stagnant zone.
pub const STAGNANT_SPEED_FRACTION: f64 = 0.25;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReadingSettings {
    /// Plastic-zone threshold on |D′| in units of v/d (the default 0.02; report 0.01–0.05).
    pub strain_rate_threshold: f64,
    /// A co-moving cell counts when at least this fraction of the frames entered it.
    pub min_frame_fraction: f64,
    /// The paper's band: κ ≥ threshold · κ_max.
    pub band_threshold: f64,
}

impl Default for ReadingSettings {
    fn default() -> Self {
        ReadingSettings {
            strain_rate_threshold: 0.02,
            min_frame_fraction: 0.5,
            band_threshold: 0.995,
        }
    }
}

/// The physical scales of the run behind a field.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FlowScales {
    pub intruder_speed: f64,
    pub intruder_radius: f64,
    pub grain_diameter: f64,
    pub grain_density: f64,
}

/// One analysed cell of the averaged field.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AnalysedCell {
    pub k: usize,
    pub j: usize,
    pub r: f64,
    /// z′ relative to the intruder bottom.
    pub z: f64,
    pub kappa: f64,
    pub sigma: [f64; 3],
    pub strain_rate: f64,
    pub stagnant: bool,
    pub plastic: bool,
    pub mean: MeanCell,
    pub strain_rate_tensor: [[f64; 3]; 3],
}

/// The averaged field, cell by cell (None where too few frames entered).
pub struct AnalysedField {
    pub grid: ComovingGrid,
    pub cells: Vec<Option<AnalysedCell>>,
}

impl AnalysedField {
    pub fn zone(&self) -> impl Iterator<Item = &AnalysedCell> {
        self.cells.iter().flatten().filter(|c| c.plastic)
    }
    pub fn zone_mask(&self) -> Vec<bool> {
        self.cells
            .iter()
            .map(|c| c.is_some_and(|c| c.plastic))
            .collect()
    }
}

fn sorted_eigen(m: [[f64; 3]; 3]) -> ([f64; 3], [[f64; 3]; 3]) {
    let mat = Matrix3::from_fn(|i, j| m[i][j]);
    let e = SymmetricEigen::new(mat);
    let mut order = [0usize, 1, 2];
    order.sort_by(|a, b| e.eigenvalues[*b].total_cmp(&e.eigenvalues[*a]));
    let values = order.map(|i| e.eigenvalues[i]);
    let vectors = order.map(|i| {
        let c = e.eigenvectors.column(i);
        [c[0], c[1], c[2]]
    });
    (values, vectors)
}

fn symmetric(stress: &[f64; 9]) -> [[f64; 3]; 3] {
    let mut m = [[0.0; 3]; 3];
    for (a, row) in m.iter_mut().enumerate() {
        for (b, x) in row.iter_mut().enumerate() {
            *x = 0.5 * (stress[3 * a + b] + stress[3 * b + a]);
        }
    }
    m
}

/// Principal values (descending) of a symmetrised tensor.
pub fn principal_values(stress: &[f64; 9]) -> [f64; 3] {
    sorted_eigen(symmetric(stress)).0
}

/// Velocity gradient → strain-rate tensor of cell (k, j); None without neighbours to difference.
fn strain_rate(
    grid: &ComovingGrid,
    velocity: &dyn Fn(usize, usize) -> Option<[f64; 3]>,
    k: usize,
    j: usize,
) -> Option<[[f64; 3]; 3]> {
    let here = velocity(k, j)?;
    let derivative = |step: f64, lo: Option<[f64; 3]>, hi: Option<[f64; 3]>| -> Option<[f64; 3]> {
        match (lo, hi) {
            (Some(a), Some(b)) => Some([0, 1, 2].map(|i| (b[i] - a[i]) / (2.0 * step))),
            (None, Some(b)) => Some([0, 1, 2].map(|i| (b[i] - here[i]) / step)),
            (Some(a), None) => Some([0, 1, 2].map(|i| (here[i] - a[i]) / step)),
            (None, None) => None,
        }
    };
    let d_r = derivative(
        grid.dr,
        if k > 0 { velocity(k - 1, j) } else { None },
        if k + 1 < grid.n_r {
            velocity(k + 1, j)
        } else {
            None
        },
    )?;
    let d_z = derivative(
        grid.dz,
        if j > 0 { velocity(k, j - 1) } else { None },
        if j + 1 < grid.n_z {
            velocity(k, j + 1)
        } else {
            None
        },
    )?;
    let r = grid.r_centre(k);
    let [v_r, v_t, _] = here;
    let d_rr = d_r[0];
    let d_tt = v_r / r;
    let d_zz = d_z[2];
    let d_rz = 0.5 * (d_z[0] + d_r[2]);
    let d_rt = 0.5 * (d_r[1] - v_t / r);
    let d_tz = 0.5 * d_z[1];
    Some([[d_rr, d_rt, d_rz], [d_rt, d_tt, d_tz], [d_rz, d_tz, d_zz]])
}

fn deviatoric_norm(d: &[[f64; 3]; 3]) -> f64 {
    let trace = (d[0][0] + d[1][1] + d[2][2]) / 3.0;
    let mut s = 0.0;
    for (a, row) in d.iter().enumerate() {
        for (b, x) in row.iter().enumerate() {
            let v = x - if a == b { trace } else { 0.0 };
            s += v * v;
        }
    }
    s.sqrt()
}

/// Cells, strain rates, the stagnant zone and the plastic zone of averaged sums.
pub fn analyse_field(
    sums: &ComovingSums,
    scales: &FlowScales,
    settings: &ReadingSettings,
) -> AnalysedField {
    let grid = sums.grid;
    let means: Vec<Option<MeanCell>> = (0..grid.cells())
        .map(|i| sums.mean(i, settings.min_frame_fraction))
        .collect();
    let velocity = |k: usize, j: usize| means[grid.index(k, j)].map(|m| m.velocity);
    let v = scales.intruder_speed;
    let rate_threshold = settings.strain_rate_threshold * v / scales.grain_diameter;
    let mut cells = Vec::with_capacity(grid.cells());
    for j in 0..grid.n_z {
        for k in 0..grid.n_r {
            let Some(mean) = means[grid.index(k, j)] else {
                cells.push(None);
                continue;
            };
            let Some(rate) = strain_rate(&grid, &velocity, k, j) else {
                cells.push(None);
                continue;
            };
            let sigma = principal_values(&mean.stress);
            let sum = sigma[0] + sigma[2];
            let kappa = if sum > 0.0 {
                (sigma[0] - sigma[2]) / sum
            } else {
                f64::NAN
            };
            let (r, z) = (grid.r_centre(k), grid.z_centre(j));
            let relative = [mean.velocity[0], mean.velocity[1], mean.velocity[2] + v];
            let relative_speed = relative.iter().map(|x| x * x).sum::<f64>().sqrt();
            let stagnant = r < scales.intruder_radius
                && z < 0.0
                && relative_speed <= STAGNANT_SPEED_FRACTION * v;
            let strain = deviatoric_norm(&rate);
            let plastic =
                strain >= rate_threshold && !stagnant && sigma[2] > 0.0 && kappa.is_finite();
            cells.push(Some(AnalysedCell {
                k,
                j,
                r,
                z,
                kappa,
                sigma,
                strain_rate: strain,
                stagnant,
                plastic,
                mean,
                strain_rate_tensor: rate,
            }));
        }
    }
    AnalysedField { grid, cells }
}

/// Size of the largest 4-connected set of `true` cells.
pub fn largest_connected(grid: &ComovingGrid, mask: &[bool]) -> usize {
    let mut seen = vec![false; mask.len()];
    let mut best = 0;
    for start in 0..mask.len() {
        if !mask[start] || seen[start] {
            continue;
        }
        let mut stack = vec![start];
        seen[start] = true;
        let mut size = 0;
        while let Some(i) = stack.pop() {
            size += 1;
            let (k, j) = (i % grid.n_r, i / grid.n_r);
            let mut visit = |kk: usize, jj: usize| {
                let n = grid.index(kk, jj);
                if mask[n] && !seen[n] {
                    seen[n] = true;
                    stack.push(n);
                }
            };
            if k > 0 {
                visit(k - 1, j);
            }
            if k + 1 < grid.n_r {
                visit(k + 1, j);
            }
            if j > 0 {
                visit(k, j - 1);
            }
            if j + 1 < grid.n_z {
                visit(k, j + 1);
            }
        }
        best = best.max(size);
    }
    best
}

/// sin φ of the fixed zone `mask` on `sums`, by mean κ and by the Mohr–Coulomb fit (scaled and
/// unscaled tensors).
fn zone_sines(sums: &ComovingSums, mask: &[bool]) -> Option<[f64; 3]> {
    let (mut kappa_sum, mut n) = (0.0, 0usize);
    let (mut pq, mut pp, mut pq_raw, mut pp_raw) = (0.0, 0.0, 0.0, 0.0);
    for (i, &inside) in mask.iter().enumerate() {
        if !inside {
            continue;
        }
        // A leave-one-out pool may have lost every frame of a zone cell: skip it there.
        let Some(m) = sums.mean(i, 0.0) else {
            continue;
        };
        let s = principal_values(&m.stress);
        let (p, q) = (0.5 * (s[0] + s[2]), 0.5 * (s[0] - s[2]));
        if p <= 0.0 {
            continue;
        }
        kappa_sum += q / p;
        n += 1;
        pq += p * q;
        pp += p * p;
        let s = principal_values(&m.stress_raw);
        let (p, q) = (0.5 * (s[0] + s[2]), 0.5 * (s[0] - s[2]));
        pq_raw += p * q;
        pp_raw += p * p;
    }
    (n > 0 && pp > 0.0 && pp_raw > 0.0).then(|| [kappa_sum / n as f64, pq / pp, pq_raw / pp_raw])
}

/// A φ reading with its jackknife error (None with fewer than two configurations).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reading {
    pub phi_deg: f64,
    pub error_deg: Option<f64>,
}

/// The paper's rule applied to the averaged field.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BandReading {
    pub phi_deg: f64,
    pub kappa_max: f64,
    pub band_cells: usize,
    /// Mean (r, z′) of the band's cells \[m\].
    pub band_centre: (f64, f64),
}

/// Everything read off one averaged field.
#[derive(Clone, Debug, PartialEq)]
pub struct PhiReadings {
    pub mean_kappa: Option<Reading>,
    pub mohr_coulomb: Option<Reading>,
    pub mohr_coulomb_unscaled: Option<Reading>,
    /// The Mohr–Coulomb reading less its jackknife bias (None below two configurations).
    pub mohr_coulomb_debiased: Option<Reading>,
    pub kappa_max: Option<BandReading>,
    pub zone_cells: usize,
    pub zone_connected: usize,
    pub admissible_cells: usize,
    pub frames: u32,
    pub configurations: u32,
    /// Contact terms behind the zone's cells, the smallest of them.
    pub min_contact_terms: f64,
    pub lode: Option<f64>,
    pub misalignment_deg: Option<f64>,
    pub inertial_number: Option<f64>,
}

fn asin_deg(s: f64) -> f64 {
    s.clamp(-1.0, 1.0).asin().to_degrees()
}

fn mean_of(values: impl Iterator<Item = f64>) -> Option<f64> {
    let (mut s, mut n) = (0.0, 0usize);
    for v in values {
        if v.is_finite() {
            s += v;
            n += 1;
        }
    }
    (n > 0).then(|| s / n as f64)
}

/// The readings of a set of configurations (pooled), with jackknife errors over them.
pub fn read_phi(
    configurations: &[ComovingSums],
    scales: &FlowScales,
    settings: &ReadingSettings,
) -> Result<Option<PhiReadings>, String> {
    let aligned = super::comoving::align(configurations)?;
    let configurations = &aligned[..];
    let Some(pooled) = super::comoving::pool(configurations)? else {
        return Ok(None);
    };
    let field = analyse_field(&pooled, scales, settings);
    let mask = field.zone_mask();
    let zone: Vec<&AnalysedCell> = field.zone().collect();
    let admissible: Vec<&AnalysedCell> = field
        .cells
        .iter()
        .flatten()
        .filter(|c| c.sigma[2] > 0.0 && c.kappa.is_finite())
        .collect();
    let full = zone_sines(&pooled, &mask);
    let jackknife: Vec<[f64; 3]> = if configurations.len() >= 2 {
        configurations
            .iter()
            .filter_map(|c| zone_sines(&pooled.without(c), &mask))
            .collect()
    } else {
        Vec::new()
    };
    let reading = |which: usize| -> Option<Reading> {
        let s = full?[which];
        let error_deg =
            (jackknife.len() >= 2 && jackknife.len() == configurations.len()).then(|| {
                let n = jackknife.len() as f64;
                let phis: Vec<f64> = jackknife.iter().map(|j| asin_deg(j[which])).collect();
                let mean = phis.iter().sum::<f64>() / n;
                ((n - 1.0) / n * phis.iter().map(|p| (p - mean).powi(2)).sum::<f64>()).sqrt()
            });
        Some(Reading {
            phi_deg: asin_deg(s),
            error_deg,
        })
    };
    // The jackknife's bias estimate of sin φ, with the same jackknife error as the plain reading.
    let debiased = |which: usize| -> Option<Reading> {
        let plain = reading(which)?;
        let error_deg = plain.error_deg?;
        let n = jackknife.len() as f64;
        let leave_one_out = jackknife.iter().map(|j| j[which]).sum::<f64>() / n;
        let s = n * full?[which] - (n - 1.0) * leave_one_out;
        Some(Reading {
            phi_deg: asin_deg(s),
            error_deg: Some(error_deg),
        })
    };
    let kappa_max = admissible
        .iter()
        .map(|c| c.kappa)
        .fold(f64::NEG_INFINITY, f64::max);
    let band: Vec<&&AnalysedCell> = admissible
        .iter()
        .filter(|c| c.kappa >= settings.band_threshold * kappa_max)
        .collect();
    let band_reading = (!band.is_empty() && kappa_max.is_finite()).then(|| {
        let n = band.len() as f64;
        BandReading {
            phi_deg: asin_deg(band.iter().map(|c| c.kappa).sum::<f64>() / n),
            kappa_max,
            band_cells: band.len(),
            band_centre: (
                band.iter().map(|c| c.r).sum::<f64>() / n,
                band.iter().map(|c| c.z).sum::<f64>() / n,
            ),
        }
    });
    let lode = mean_of(zone.iter().map(|c| {
        let s = principal_values(&c.mean.stress);
        (s[1] - s[2]) / (s[0] - s[2])
    }));
    let misalignment_deg = mean_of(zone.iter().map(|c| {
        let (_, stress_axes) = sorted_eigen(symmetric(&c.mean.stress));
        let (_, rate_axes) = sorted_eigen(c.strain_rate_tensor);
        // Major compression (stress, compression positive) against the most negative strain rate.
        let a = stress_axes[0];
        let b = rate_axes[2];
        let cos = (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]).abs().min(1.0);
        cos.acos().to_degrees()
    }));
    let inertial_number = mean_of(zone.iter().map(|c| {
        let s = principal_values(&c.mean.stress_raw);
        let pressure = (s[0] + s[1] + s[2]) / 3.0;
        std::f64::consts::SQRT_2 * c.strain_rate * scales.grain_diameter
            / (pressure / scales.grain_density).sqrt()
    }));
    Ok(Some(PhiReadings {
        mean_kappa: reading(0),
        mohr_coulomb: reading(1),
        mohr_coulomb_unscaled: reading(2),
        mohr_coulomb_debiased: debiased(1),
        kappa_max: band_reading,
        zone_cells: zone.len(),
        zone_connected: largest_connected(&field.grid, &mask),
        admissible_cells: admissible.len(),
        frames: pooled.frames,
        configurations: pooled.configurations,
        min_contact_terms: zone
            .iter()
            .map(|c| c.mean.contact_terms)
            .fold(f64::INFINITY, f64::min),
        lode,
        misalignment_deg,
        inertial_number,
    }))
}
