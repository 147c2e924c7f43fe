//! Material and contact parameters of the kernel, all in SI units.
//!
//! The grain material is the paper's Table 1/2 set (ρ, G, ν, e); the intruder and the container
//! are rigid. Each surface pairing (grain–grain, grain–intruder, grain–wall) has its own sliding
//! and rolling friction. Derived effective moduli follow the general Hertz–Mindlin means
//! (`1/E* = Σ(1−ν²)/E`, `1/G* = Σ(2−ν)/G`), so the rigid partner contributes nothing.

/// Elastic and dissipative properties of the grains.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GrainMaterial {
    /// Density ρ \[kg/m³\]; paper Table 2: 2500.
    pub density: f64,
    /// Shear modulus G \[Pa\]; paper Table 2: 1 MPa.
    pub shear_modulus: f64,
    /// Poisson ratio ν (−1, 0.5); paper: 0.3.
    pub poisson_ratio: f64,
    /// Coefficient of restitution e in (0, 1]; paper: 0.8.
    pub restitution: f64,
}

impl GrainMaterial {
    pub fn youngs_modulus(&self) -> f64 {
        2.0 * self.shear_modulus * (1.0 + self.poisson_ratio)
    }
    /// β = ln e / √(ln² e + π²) (paper's λ), negative; zero for e = 1.
    pub fn damping_beta(&self) -> f64 {
        if self.restitution >= 1.0 {
            return 0.0;
        }
        let ln_e = self.restitution.ln();
        ln_e / (ln_e * ln_e + std::f64::consts::PI * std::f64::consts::PI).sqrt()
    }
    /// E* for two grains of this material: E / (2(1−ν²)).
    pub fn effective_youngs_grain_grain(&self) -> f64 {
        self.youngs_modulus() / (2.0 * (1.0 - self.poisson_ratio * self.poisson_ratio))
    }
    /// E* for a grain on a rigid body: E / (1−ν²).
    pub fn effective_youngs_grain_rigid(&self) -> f64 {
        self.youngs_modulus() / (1.0 - self.poisson_ratio * self.poisson_ratio)
    }
    /// G* for two grains: G / (2(2−ν)).
    pub fn effective_shear_grain_grain(&self) -> f64 {
        self.shear_modulus / (2.0 * (2.0 - self.poisson_ratio))
    }
    /// G* for a grain on a rigid body: G / (2−ν).
    pub fn effective_shear_grain_rigid(&self) -> f64 {
        self.shear_modulus / (2.0 - self.poisson_ratio)
    }
}

/// Friction of one surface pairing.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SurfaceFriction {
    /// Coulomb sliding friction μ ≥ 0.
    pub sliding: f64,
    /// Rolling friction μ_r ≥ 0 (dimensionless, multiplies F_n·R₀).
    pub rolling: f64,
}

/// Which rolling-resistance law to use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum RollingModel {
    /// Paper eq 4: τ_i = −μ_r F_n,el R₀ ω̂_i with the grain's own spin and R₀ the
    /// contact-to-centre distance; per-grain guard so it never reverses the spin in a step.
    OwnSpin,
    /// LIGGGHTS `rolling_friction cdt`: relative rolling spin, lever R*, capped per pair so one step
    /// at most stops the relative rolling.
    RelativeCdt,
}

/// Everything the contact laws need, shared by all contacts of a simulation.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ContactParams {
    pub material: GrainMaterial,
    pub grain_grain: SurfaceFriction,
    pub grain_intruder: SurfaceFriction,
    pub grain_wall: SurfaceFriction,
    pub rolling_model: RollingModel,
}

/// Numerical settings of the kernel.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct NumericsParams {
    /// Time step \[s\].
    pub dt: f64,
    /// Verlet skin \[m\]: neighbour cut-off is r_i + r_j + skin.
    pub skin: f64,
    /// Gravity vector \[m/s²\].
    pub gravity: [f64; 3],
    /// A contact overlap above this fraction of the smaller radius ends the run
    /// ([`DEFAULT_MAX_OVERLAP_FRACTION`]).
    pub max_overlap_fraction: f64,
    /// A grain faster than this ends the run \[m/s\].
    pub max_speed: f64,
    /// With at least this many grains, particles are re-sorted into linked-cell order at each
    /// neighbour rebuild (cache locality); `usize::MAX` keeps insertion order.
    pub spatial_sort_min_grains: usize,
}

/// Default of [`NumericsParams::spatial_sort_min_grains`].
pub const DEFAULT_SPATIAL_SORT_MIN_GRAINS: usize = 4096;

/// The hard overlap limit, δ/r = 0.8, for every grain shape: geometric sanity, not an
/// integration limit. dt·ω grows only as (δ/r)^{1/4} (1.8× from 0.05 r to 0.5 r, still below the
/// damped Verlet bound; `tests/stiffness_warning.rs`), and halving the step leaves the large
/// overlaps where they are: the trimer bed at ψ = 0.63 (`quick`, G = 1 MPa) reaches 0.52 r at
/// 0.2 T_R and 0.48 r at 0.1 T_R, with 99.9th percentiles 0.26–0.29 r both times (README
/// "Numerics"), so those contacts are physics of soft grains, not integration error. Below 1 r a
/// contact's geometry stays defined (a grain–wall contact's centre is still in front of the
/// wall, two spheres' centres outside each other); 0.8 r keeps a margin. Where Hertz theory is
/// stretched is the warning's business ([`OVERLAP_WARNING_FRACTION`]). The earlier 0.3 r and
/// 0.5 r stopped legitimate jobs of the paper's soft grains (a dense `reduced` bed at 18.7 mm,
/// one quick sphere bed in three, the quick trimers at ψ = 0.63 at 17 mm).
pub const DEFAULT_MAX_OVERLAP_FRACTION: f64 = 0.8;

/// Above this largest overlap a run is warned that Hertz theory is stretched, with the share of
/// contacts beyond [`HERTZ_STRETCHED_FRACTION`] from the sampled distribution.
pub const OVERLAP_WARNING_FRACTION: f64 = 0.3;

/// δ/r above which the Hertz contact (a = √(R* δ) > 0.22 r) is counted as stretched.
pub const HERTZ_STRETCHED_FRACTION: f64 = 0.1;
