//! The averaged stress field in the intruder's frame.
//!
//! A single frame's stress is too noisy for the paper's rules (a basic sphere holds ≈ 16 grain
//! centres; one cell's κ has a spread of ≈ 0.13), so frames of the steady regime are shifted
//! into the co-moving frame z′ = z − z_bottom (by whole cells, so no interpolation mixes cells)
//! and their *tensors* are averaged, never their κ. Each frame's tensor is divided by its
//! intruder pressure p_i = F/(πR²), so frames taken at different depths (the steady state's
//! stresses grow with depth) enter with equal weight; the unscaled sum is kept beside it, so the
//! choice can be checked (it must not move φ beyond its error) and the inertial number uses
//! absolute pressures.
//!
//! Frames are grouped into *configurations* of about [`INDEPENDENCE_TRAVEL_D`] grain
//! diameters of travel: successive frames inside one share most of their force network and add
//! little information. Sums are kept per configuration, so errors come from the spread between
//! independent configurations (a jackknife), and replicas of one parameter point pool by adding
//! their configurations.
//!
//! Masks are applied per frame, in the lab frame, before a cell enters the sum: the cell centre
//! at least 3w from the free surface, the floor, the container wall and the intruder, and at
//! least [`AXIS_EXCLUSION_D`] d from the axis (the innermost rings hold a handful of grains).

use super::coarse_grain::{CellField, FieldGrid};
use super::friction_angle::{intruder_distance, FrameGeometry};

/// Travel over which the force network renews itself (the unit of independence), in d.
pub const INDEPENDENCE_TRAVEL_D: f64 = 1.8;
/// Cells closer than this to the axis (in d) are excluded.
pub const AXIS_EXCLUSION_D: f64 = 2.0;
/// Boundary mask distance in units of the Gaussian width w.
pub const BOUNDARY_MASK_WIDTHS: f64 = 3.0;

/// Rings of cells around the axis in the intruder's frame: cell (k, j) covers r ∈ [k dr, (k+1) dr)
/// and z′ ∈ [(j_min + j) dz, (j_min + j + 1) dz) relative to the intruder bottom.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ComovingGrid {
    pub dr: f64,
    pub dz: f64,
    pub n_r: usize,
    pub j_min: i64,
    pub n_z: usize,
}

impl ComovingGrid {
    pub fn cells(&self) -> usize {
        self.n_r * self.n_z
    }
    pub fn r_centre(&self, k: usize) -> f64 {
        (k as f64 + 0.5) * self.dr
    }
    /// z′ of row j's centre (relative to the intruder bottom).
    pub fn z_centre(&self, j: usize) -> f64 {
        (self.j_min + j as i64) as f64 * self.dz + 0.5 * self.dz
    }
    pub fn index(&self, k: usize, j: usize) -> usize {
        j * self.n_r + k
    }
}

/// Sums of one configuration (or of a pool of them).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ComovingSums {
    pub grid: ComovingGrid,
    /// Σ σ / p_i (row-major r, θ, z).
    pub stress: Vec<[f64; 9]>,
    /// Σ σ \[Pa\].
    pub stress_raw: Vec<[f64; 9]>,
    /// Σ v \[m/s\].
    pub velocity: Vec<[f64; 3]>,
    /// Σ density \[kg/m³\].
    pub density: Vec<f64>,
    /// Σ contact points in the basic sphere (contact terms behind a cell).
    pub contacts: Vec<f64>,
    /// Frames that entered each cell.
    pub count: Vec<u32>,
    /// Frames in these sums.
    pub frames: u32,
    /// Configurations in these sums.
    pub configurations: u32,
    /// Depths (intruder bottom below the surface, m) of the first and last frame in these sums;
    /// NaN when unknown (blobs written before they were stored).
    pub first_depth: f64,
    pub last_depth: f64,
    /// Whether the job's own window rule (regime C, or the last third of the travel) chose
    /// this configuration for its stored readings.
    pub in_window: bool,
}

impl ComovingSums {
    pub fn new(grid: ComovingGrid) -> ComovingSums {
        let n = grid.cells();
        ComovingSums {
            grid,
            stress: vec![[0.0; 9]; n],
            stress_raw: vec![[0.0; 9]; n],
            velocity: vec![[0.0; 3]; n],
            density: vec![0.0; n],
            contacts: vec![0.0; n],
            count: vec![0; n],
            frames: 0,
            configurations: 0,
            first_depth: f64::NAN,
            last_depth: f64::NAN,
            in_window: true,
        }
    }

    /// Adds another set of sums on the same grid (pooling configurations or replicas).
    pub fn add(&mut self, other: &ComovingSums) -> Result<(), String> {
        if other.grid != self.grid {
            return Err("co-moving sums on different grids cannot be pooled".into());
        }
        for i in 0..self.grid.cells() {
            for a in 0..9 {
                self.stress[i][a] += other.stress[i][a];
                self.stress_raw[i][a] += other.stress_raw[i][a];
            }
            for a in 0..3 {
                self.velocity[i][a] += other.velocity[i][a];
            }
            self.density[i] += other.density[i];
            self.contacts[i] += other.contacts[i];
            self.count[i] += other.count[i];
        }
        self.frames += other.frames;
        self.configurations += other.configurations;
        self.first_depth = self.first_depth.min(other.first_depth);
        self.last_depth = self.last_depth.max(other.last_depth);
        Ok(())
    }

    /// These sums minus `other` (for the jackknife's leave-one-out pools).
    pub fn without(&self, other: &ComovingSums) -> ComovingSums {
        let mut out = self.clone();
        for i in 0..self.grid.cells() {
            for a in 0..9 {
                out.stress[i][a] -= other.stress[i][a];
                out.stress_raw[i][a] -= other.stress_raw[i][a];
            }
            for a in 0..3 {
                out.velocity[i][a] -= other.velocity[i][a];
            }
            out.density[i] -= other.density[i];
            out.contacts[i] -= other.contacts[i];
            out.count[i] -= other.count[i];
        }
        out.frames -= other.frames;
        out.configurations -= other.configurations;
        out
    }

    /// The averaged cell (None where fewer than `min_fraction` of the frames entered it).
    pub fn mean(&self, index: usize, min_fraction: f64) -> Option<MeanCell> {
        let n = self.count[index];
        if n == 0 || (n as f64) < min_fraction * self.frames as f64 {
            return None;
        }
        let inv = 1.0 / n as f64;
        Some(MeanCell {
            stress: self.stress[index].map(|x| x * inv),
            stress_raw: self.stress_raw[index].map(|x| x * inv),
            velocity: self.velocity[index].map(|x| x * inv),
            density: self.density[index] * inv,
            contact_terms: self.contacts[index],
            frames: n,
        })
    }
}

/// One cell of an averaged field.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MeanCell {
    pub stress: [f64; 9],
    pub stress_raw: [f64; 9],
    pub velocity: [f64; 3],
    pub density: f64,
    /// Contact points behind the cell, summed over its frames.
    pub contact_terms: f64,
    pub frames: u32,
}

/// Whether a lab-frame cell centre is far enough from every boundary of its frame.
pub fn cell_admissible(g: &FrameGeometry, r: f64, z: f64, width: f64) -> bool {
    let reach = BOUNDARY_MASK_WIDTHS * width;
    g.surface_height - z >= reach
        && z >= reach
        && g.container_radius - r >= reach
        && intruder_distance(g, r, z) >= reach
        && r >= AXIS_EXCLUSION_D * g.grain_diameter
}

/// The co-moving grid for lab grids of `field`'s shape: rows from the floor at the deepest
/// intruder position to the top of the lab grid at the shallowest.
pub fn comoving_grid_for(field: &FieldGrid, bottoms: &[f64]) -> ComovingGrid {
    let g = &field.grid;
    let shift = |b: f64| ((b - g.z0) / g.dz).round() as i64;
    let lowest = bottoms.iter().map(|b| shift(*b)).min().unwrap_or(0);
    let highest = bottoms.iter().map(|b| shift(*b)).max().unwrap_or(0);
    let j_min = -highest;
    let j_max = g.n_z as i64 - lowest;
    ComovingGrid {
        dr: g.dr,
        dz: g.dz,
        n_r: g.n_r,
        j_min,
        n_z: (j_max - j_min).max(0) as usize,
    }
}

/// Adds one frame to `sums`: every admissible lab cell goes to the co-moving cell whole cells
/// above or below the intruder bottom. `pressure` is the intruder's F/(πR²) at this frame and
/// `width` the Gaussian width the mask is measured in.
pub fn add_frame(
    sums: &mut ComovingSums,
    field: &FieldGrid,
    geometry: &FrameGeometry,
    pressure: f64,
    width: f64,
) -> Result<(), String> {
    let lab = &field.grid;
    let co = sums.grid;
    if lab.dr != co.dr || lab.dz != co.dz || lab.n_r != co.n_r {
        return Err("frame grid does not match the co-moving grid".into());
    }
    if !(pressure > 0.0 && pressure.is_finite()) {
        return Err(format!("intruder pressure {pressure} is not positive"));
    }
    let shift = ((geometry.intruder_bottom - lab.z0) / lab.dz).round() as i64;
    let inv_p = 1.0 / pressure;
    for l in 0..lab.n_z {
        let j = l as i64 - shift - co.j_min;
        if j < 0 || j >= co.n_z as i64 {
            continue;
        }
        for k in 0..lab.n_r {
            if !cell_admissible(geometry, lab.r_centre(k), lab.z_centre(l), width) {
                continue;
            }
            let cell: &CellField = field.cell(k, l);
            let i = co.index(k, j as usize);
            for a in 0..9 {
                sums.stress[i][a] += cell.stress[a] * inv_p;
                sums.stress_raw[i][a] += cell.stress[a];
            }
            for a in 0..3 {
                sums.velocity[i][a] += cell.velocity[a];
            }
            sums.density[i] += cell.density;
            sums.contacts[i] += cell.contacts;
            sums.count[i] += 1;
        }
    }
    sums.frames += 1;
    Ok(())
}

/// One frame to accumulate: its field, geometry and intruder pressure.
pub struct ComovingFrame<'a> {
    pub field: &'a FieldGrid,
    pub geometry: FrameGeometry,
    pub pressure: f64,
}

/// Groups frames (in depth order) into configurations of [`INDEPENDENCE_TRAVEL_D`] d of travel
/// and accumulates each into its own sums on one shared grid.
pub fn accumulate_configurations(
    frames: &[ComovingFrame],
    width: f64,
) -> Result<Vec<ComovingSums>, String> {
    let Some(first) = frames.first() else {
        return Ok(Vec::new());
    };
    let bottoms: Vec<f64> = frames.iter().map(|f| f.geometry.intruder_bottom).collect();
    let grid = comoving_grid_for(first.field, &bottoms);
    let d = first.geometry.grain_diameter;
    let start = first.geometry.depth;
    let mut groups: Vec<ComovingSums> = Vec::new();
    let mut current_group = usize::MAX;
    for f in frames {
        let group =
            ((f.geometry.depth - start) / (INDEPENDENCE_TRAVEL_D * d) + 1e-9).floor() as usize;
        if group != current_group {
            let mut sums = ComovingSums::new(grid);
            sums.configurations = 1;
            sums.first_depth = f.geometry.depth;
            groups.push(sums);
            current_group = group;
        }
        groups.last_mut().unwrap().last_depth = f.geometry.depth;
        add_frame(
            groups.last_mut().unwrap(),
            f.field,
            &f.geometry,
            f.pressure,
            width,
        )?;
    }
    Ok(groups)
}

impl ComovingSums {
    /// The same sums on a taller grid (rows `j_min .. j_min + n_z`, which must contain this
    /// grid's rows); the new rows are empty.
    pub fn regrid(&self, j_min: i64, n_z: usize) -> Result<ComovingSums, String> {
        let g = self.grid;
        if j_min > g.j_min || j_min + (n_z as i64) < g.j_min + g.n_z as i64 {
            return Err("the new co-moving grid must contain the old one".into());
        }
        let mut out = ComovingSums::new(ComovingGrid { j_min, n_z, ..g });
        out.frames = self.frames;
        out.configurations = self.configurations;
        out.first_depth = self.first_depth;
        out.last_depth = self.last_depth;
        out.in_window = self.in_window;
        let offset = (g.j_min - j_min) as usize;
        for j in 0..g.n_z {
            for k in 0..g.n_r {
                let (from, to) = (g.index(k, j), out.grid.index(k, j + offset));
                out.stress[to] = self.stress[from];
                out.stress_raw[to] = self.stress_raw[from];
                out.velocity[to] = self.velocity[from];
                out.density[to] = self.density[from];
                out.contacts[to] = self.contacts[from];
                out.count[to] = self.count[from];
            }
        }
        Ok(out)
    }
}

/// Puts configurations of different jobs (whose co-moving grids differ only in their row range,
/// as the intruder's travel differs) on one grid spanning all their rows. Cell sizes and radial
/// extent must agree.
pub fn align(configurations: &[ComovingSums]) -> Result<Vec<ComovingSums>, String> {
    let Some(first) = configurations.first() else {
        return Ok(Vec::new());
    };
    let g0 = first.grid;
    if configurations
        .iter()
        .any(|c| c.grid.dr != g0.dr || c.grid.dz != g0.dz || c.grid.n_r != g0.n_r)
    {
        return Err("co-moving sums with different cells cannot be pooled".into());
    }
    let j_min = configurations.iter().map(|c| c.grid.j_min).min().unwrap();
    let j_max = configurations
        .iter()
        .map(|c| c.grid.j_min + c.grid.n_z as i64)
        .max()
        .unwrap();
    let n_z = (j_max - j_min) as usize;
    configurations
        .iter()
        .map(|c| {
            if c.grid.j_min == j_min && c.grid.n_z == n_z {
                Ok(c.clone())
            } else {
                c.regrid(j_min, n_z)
            }
        })
        .collect()
}

/// Pools configurations into one set of sums.
pub fn pool(configurations: &[ComovingSums]) -> Result<Option<ComovingSums>, String> {
    let Some(first) = configurations.first() else {
        return Ok(None);
    };
    let mut total = ComovingSums::new(first.grid);
    for c in configurations {
        total.add(c)?;
    }
    Ok(Some(total))
}

/// The configurations whose frames all lie in `[start, end]` (depths in m; NaN depths, from
/// old blobs, never match): a φ window chosen at analysis time.
pub fn in_depth_window(configurations: &[ComovingSums], start: f64, end: f64) -> Vec<ComovingSums> {
    configurations
        .iter()
        .filter(|c| c.first_depth >= start && c.last_depth <= end)
        .cloned()
        .collect()
}

mod storage;
pub use storage::{decode_configurations, encode_configurations};
