//! Bed measurements: surface height, packing fractions and their exact sphere–region volumes.
//!
//! Surface height: the container is tiled with square columns of side 2d; in each column the
//! highest grain top (z + r) is taken, and the surface is the mean over occupied columns. It is
//! reported overall (the annulus between the intruder + 2d and the wall − 2d) and in the
//! intruder's footprint (ρ < R₁ − d).
//!
//! ψ_global = grain volume below the surface / (container volume below the surface − the
//! intruder's immersed volume). ψ_core = grain volume inside the core region (ρ < D/2 − 3d,
//! 3d above the floor, 3d below the surface) / core volume, with each sphere's share of the
//! region computed exactly for spheres inside it and by 24-point Gauss–Legendre quadrature over
//! z of the circle–disc intersection area for the few spheres crossing the core's side. p̃ uses
//! ψ_core.

use super::particles::Particles;
use std::f64::consts::PI;

/// Volume of a sphere (centre height `zc`, radius `r`) below the plane z = `s`.
pub fn sphere_volume_below(zc: f64, r: f64, s: f64) -> f64 {
    if zc + r <= s {
        return 4.0 / 3.0 * PI * r * r * r;
    }
    if zc - r >= s {
        return 0.0;
    }
    let h = s - (zc - r);
    PI * h * h * (3.0 * r - h) / 3.0
}

/// Area of the intersection of a circle of radius `a` whose centre is `d` from the centre of a
/// disc of radius `big`.
pub fn circle_disc_intersection(a: f64, d: f64, big: f64) -> f64 {
    if a <= 0.0 {
        return 0.0;
    }
    if d + a <= big {
        return PI * a * a;
    }
    if d >= a + big {
        return 0.0;
    }
    if d + big <= a {
        return PI * big * big;
    }
    let alpha = ((d * d + a * a - big * big) / (2.0 * d * a))
        .clamp(-1.0, 1.0)
        .acos();
    let beta = ((d * d + big * big - a * a) / (2.0 * d * big))
        .clamp(-1.0, 1.0)
        .acos();
    a * a * (alpha - alpha.sin() * alpha.cos()) + big * big * (beta - beta.sin() * beta.cos())
}

const GAUSS_24: [(f64, f64); 12] = [
    (0.0640568928626056, 0.1279381953467522),
    (0.1911188674736163, 0.1258374563468283),
    (0.3150426796961634, 0.1216704729278034),
    (0.4337935076260451, 0.1155056680537256),
    (0.5454214713888396, 0.1074442701159656),
    (0.6480936519369755, 0.0976186521041139),
    (0.7401241915785544, 0.0861901615319533),
    (0.820_001_985_973_903, 0.0733464814110803),
    (0.8864155270044011, 0.0592985849154368),
    (0.9382745520027328, 0.0442774388174198),
    (0.9747285559713095, 0.0285313886289337),
    (0.9951872199970213, 0.0123412297999872),
];

/// Volume of a sphere inside the vertical cylinder ρ < `core_radius`, z ∈ [`z_low`, `z_high`].
pub fn sphere_volume_in_cylinder(
    centre: [f64; 3],
    r: f64,
    core_radius: f64,
    z_low: f64,
    z_high: f64,
) -> f64 {
    let rho = (centre[0] * centre[0] + centre[1] * centre[1]).sqrt();
    let lo = z_low.max(centre[2] - r);
    let hi = z_high.min(centre[2] + r);
    if hi <= lo || rho >= core_radius + r {
        return 0.0;
    }
    if rho + r <= core_radius {
        return sphere_volume_below(centre[2], r, hi) - sphere_volume_below(centre[2], r, lo);
    }
    let mid = 0.5 * (lo + hi);
    let half = 0.5 * (hi - lo);
    let mut total = 0.0;
    for &(x, w) in &GAUSS_24 {
        for z in [mid - half * x, mid + half * x] {
            let a2 = r * r - (z - centre[2]) * (z - centre[2]);
            total += w * circle_disc_intersection(a2.max(0.0).sqrt(), rho, core_radius);
        }
    }
    total * half
}

#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BedMeasurement {
    pub surface_height: f64,
    pub surface_height_footprint: Option<f64>,
    pub psi_global: f64,
    pub psi_core: f64,
    pub grains: usize,
}

/// The highest grain top (z + r) among the grains that overlap the disc of radius `radius`
/// around the axis in plan view: where an intruder of that radius lowered from above first
/// meets the bed. None for an empty set.
pub fn highest_top_in_footprint(particles: &Particles, radius: f64) -> Option<f64> {
    (0..particles.len())
        .filter(|&i| {
            let [x, y, _] = particles.position[i];
            (x * x + y * y).sqrt() < radius + particles.radius[i]
        })
        .map(|i| particles.position[i][2] + particles.radius[i])
        .reduce(f64::max)
}

/// Measures the bed; the container axis is the z axis, the floor at z = 0.
/// `volume_scale[i]`, when given, is the share of its grain's volume that sphere i stands for
/// (clump members: V_clump / Σ V_members, so overlaps are not counted twice).
pub fn measure_bed(
    particles: &Particles,
    container_radius: f64,
    intruder_radius: f64,
    intruder_bottom: Option<f64>,
    grain_diameter: f64,
    volume_scale: Option<&[f64]>,
) -> BedMeasurement {
    let column = 2.0 * grain_diameter;
    let columns_across = (2.0 * container_radius / column).ceil() as usize + 1;
    let mut overall = vec![f64::NEG_INFINITY; columns_across * columns_across];
    let mut footprint = vec![f64::NEG_INFINITY; columns_across * columns_across];
    for i in 0..particles.len() {
        let p = particles.position[i];
        let rho = (p[0] * p[0] + p[1] * p[1]).sqrt();
        let cx = ((p[0] + container_radius) / column)
            .floor()
            .clamp(0.0, (columns_across - 1) as f64) as usize;
        let cy = ((p[1] + container_radius) / column)
            .floor()
            .clamp(0.0, (columns_across - 1) as f64) as usize;
        let top = p[2] + particles.radius[i];
        let slot = cy * columns_across + cx;
        if rho > intruder_radius + grain_diameter && rho < container_radius - grain_diameter {
            overall[slot] = overall[slot].max(top);
        }
        if rho < intruder_radius - 0.5 * grain_diameter {
            footprint[slot] = footprint[slot].max(top);
        }
    }
    let mean = |values: &[f64]| -> Option<f64> {
        let occupied: Vec<f64> = values.iter().cloned().filter(|v| v.is_finite()).collect();
        (!occupied.is_empty()).then(|| occupied.iter().sum::<f64>() / occupied.len() as f64)
    };
    let surface = mean(&overall).unwrap_or(0.0);
    let footprint_surface = mean(&footprint);

    let mut grain_volume_below = 0.0;
    let core_radius = container_radius - 3.0 * grain_diameter;
    let core_low = 3.0 * grain_diameter;
    let core_high = surface - 3.0 * grain_diameter;
    let mut core_volume_of_grains = 0.0;
    for i in 0..particles.len() {
        let p = particles.position[i];
        let r = particles.radius[i];
        let scale = volume_scale.map_or(1.0, |s| s[i]);
        grain_volume_below += scale * sphere_volume_below(p[2], r, surface);
        if core_high > core_low {
            core_volume_of_grains +=
                scale * sphere_volume_in_cylinder(p, r, core_radius, core_low, core_high);
        }
    }
    let immersed = intruder_bottom.map_or(0.0, |bottom| (surface - bottom).max(0.0));
    let container_volume = PI * container_radius * container_radius * surface
        - PI * intruder_radius * intruder_radius * immersed;
    let core_volume = PI * core_radius * core_radius * (core_high - core_low);
    BedMeasurement {
        surface_height: surface,
        surface_height_footprint: footprint_surface,
        psi_global: if container_volume > 0.0 {
            grain_volume_below / container_volume
        } else {
            0.0
        },
        psi_core: if core_volume > 0.0 {
            core_volume_of_grains / core_volume
        } else {
            0.0
        },
        grains: particles.len(),
    }
}

/// The start rule of protocol `paper`: the intruder's bottom must lie 1.5–3.5 grain diameters
/// below the settled surface. Returns the immersion in diameters or an explanation.
pub fn check_immersion(
    surface_height: f64,
    intruder_bottom: f64,
    grain_diameter: f64,
) -> Result<f64, String> {
    let immersion = (surface_height - intruder_bottom) / grain_diameter;
    if (1.5..=3.5).contains(&immersion) {
        Ok(immersion)
    } else {
        Err(format!(
            "intruder bottom is {immersion:.2} grain diameters below the settled surface (allowed 1.5–3.5): surface {:.2} mm, intruder bottom {:.2} mm",
            surface_height * 1e3,
            intruder_bottom * 1e3
        ))
    }
}
