//! Rigid clumps of equal spheres on a line (the paper's Fig. 3f shapes): `Dimer` (two spheres of
//! radius r, centres r apart, aspect ratio 1.5) and `Trimer` (three in a line, neighbours r apart,
//! aspect ratio 2). Mass, centre of mass and principal moments come from the exact volume of the
//! union (overlaps counted once).
//!
//! Derivation. All centres lie on the body z axis, so every cross-section z = const of the union
//! is a disc centred on the axis whose radius is the largest of the member discs:
//! ρ²(z) = max_k (r² − (z − c_k)²). Between the breakpoints c_k ± r and the midpoints between
//! neighbouring centres (where two member discs are equal) ρ² is one quadratic in z, so
//!   V = π∫ρ² dz,  z_c = (π/V)∫ρ² z dz,
//!   I_axis = (πρ_m/2)∫ρ⁴ dz,  I_⊥ = πρ_m ∫(ρ⁴/4 + ρ²(z − z_c)²) dz
//! (a disc's moments: (1/2)ρ² dm about its axis, (1/4)ρ² dm about a diameter, plus the parallel
//! axis term). Each integrand is a polynomial of degree ≤ 4 on each piece, so three-point
//! Gauss–Legendre per piece is exact to rounding. For the dimer this gives V = (9/4)πr³,
//! I_axis = 17/40 m r², I_⊥ = 59/80 m r²; for the trimer V = (19/6)πr³, I_axis = 331/760 m r²,
//! I_⊥ = 1877/1520 m r² (tests compare with these fractions and with Monte Carlo).

#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum GrainShape {
    Sphere,
    Dimer,
    Trimer,
}

impl GrainShape {
    pub fn name(&self) -> &'static str {
        match self {
            GrainShape::Sphere => "sphere",
            GrainShape::Dimer => "dimer",
            GrainShape::Trimer => "trimer",
        }
    }
    pub fn from_name(name: &str) -> Option<GrainShape> {
        Some(match name {
            "sphere" => GrainShape::Sphere,
            "dimer" => GrainShape::Dimer,
            "trimer" => GrainShape::Trimer,
            _ => return None,
        })
    }
    /// Member centres along the body z axis, relative to the centre of mass, for radius r.
    pub fn member_offsets(&self, r: f64) -> Vec<f64> {
        match self {
            GrainShape::Sphere => vec![0.0],
            GrainShape::Dimer => vec![-0.5 * r, 0.5 * r],
            GrainShape::Trimer => vec![-r, 0.0, r],
        }
    }
    /// Length along the axis over width.
    pub fn aspect_ratio(&self) -> f64 {
        let offsets = self.member_offsets(1.0);
        (offsets[offsets.len() - 1] - offsets[0] + 2.0) / 2.0
    }
}

/// Mass properties of a clump of spheres of radius `r` and density `density`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MassProperties {
    pub volume: f64,
    pub mass: f64,
    /// Centre of mass on the body axis, relative to the mean of the member centres.
    pub centre: f64,
    /// Principal moments about the centre of mass: (I_⊥, I_⊥, I_axis).
    pub inertia: [f64; 3],
}

pub fn mass_properties(shape: GrainShape, r: f64, density: f64) -> MassProperties {
    let centres = shape.member_offsets(r);
    let rho2 = |z: f64| -> f64 {
        centres
            .iter()
            .map(|c| r * r - (z - c) * (z - c))
            .fold(0.0, f64::max)
    };
    let mut breaks: Vec<f64> = centres.iter().flat_map(|c| [c - r, c + r]).collect();
    breaks.extend(centres.windows(2).map(|w| 0.5 * (w[0] + w[1])));
    breaks.sort_by(f64::total_cmp);
    breaks.dedup();
    let nodes = [-(0.6f64).sqrt(), 0.0, (0.6f64).sqrt()];
    let weights = [5.0 / 9.0, 8.0 / 9.0, 5.0 / 9.0];
    let integrate = |f: &dyn Fn(f64) -> f64| -> f64 {
        let mut total = 0.0;
        for w in breaks.windows(2) {
            let (a, b) = (w[0], w[1]);
            let half = 0.5 * (b - a);
            let mid = 0.5 * (a + b);
            for (x, wt) in nodes.iter().zip(weights) {
                total += wt * half * f(mid + half * x);
            }
        }
        total
    };
    let pi = std::f64::consts::PI;
    let volume = pi * integrate(&|z| rho2(z));
    let centre = pi * integrate(&|z| rho2(z) * z) / volume;
    let axis = 0.5 * pi * density * integrate(&|z| rho2(z) * rho2(z));
    let perpendicular = pi
        * density
        * integrate(&|z| 0.25 * rho2(z) * rho2(z) + rho2(z) * (z - centre) * (z - centre));
    MassProperties {
        volume,
        mass: density * volume,
        centre,
        inertia: [perpendicular, perpendicular, axis],
    }
}
