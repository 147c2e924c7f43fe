//! The penetration experiment as a kernel-side scene: a cylindrical container, a bed poured in
//! layers around the standing intruder and settled (paper §2), then the intruder driven down the
//! axis at constant speed while the force–depth relation (FDR) is recorded.
//!
//! This type is deliberately not the sweep-file type: `sweep` resolves a file into a flat
//! parameter set, and a small conversion builds a [`SceneDescription`] from it.

use super::params::{GrainMaterial, RollingModel};
use super::shapes::{mass_properties, GrainShape};
use super::size_distribution::SizeDistribution;
use super::timestep;

/// How the bed and the intruder meet.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Protocol {
    /// The paper's: the intruder stands at its start position while grains are poured around it
    /// and settle; the grain count is adjusted so the surface lies 2–3 d above its bottom.
    Paper,
    /// Settle without the intruder, then lower it at a quarter of the penetration speed from
    /// above the surface to the start immersion (as in the experiment).
    Insert,
}

impl Protocol {
    pub fn name(&self) -> &'static str {
        match self {
            Protocol::Paper => "paper",
            Protocol::Insert => "insert",
        }
    }
}

/// Which kinetic energy the settle criterion compares with its post-pour value.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum SettleEnergy {
    /// Translational plus rotational (the criterion before the choice existed).
    #[default]
    Total,
    /// Translational only: a bed is settled when its grains stop moving, even if a few keep
    /// spinning in place (a spin about a contact normal meets no friction and no `relative-cdt`
    /// rolling torque, and would hold the total criterion at its cap forever).
    Translational,
}

impl SettleEnergy {
    pub fn name(&self) -> &'static str {
        match self {
            SettleEnergy::Total => "total",
            SettleEnergy::Translational => "translational",
        }
    }
}

/// Everything that defines one penetration job, in SI units.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SceneDescription {
    pub container_diameter: f64,
    /// Height of the container's side wall; grains above it at the end of preparation fail it.
    pub container_height: f64,
    /// Target bed height H before the immersion adjustment.
    pub bed_height: f64,
    pub intruder_diameter: f64,
    pub intruder_length: f64,
    pub grain_diameter: f64,
    pub material: GrainMaterial,
    pub friction_grain_grain: f64,
    pub friction_grain_intruder: f64,
    pub friction_grain_wall: f64,
    pub rolling_friction: f64,
    pub rolling_friction_wall: f64,
    pub rolling_model: RollingModel,
    pub intruder_speed: f64,
    pub target_depth: f64,
    pub dt_fraction: f64,
    pub protocol: Protocol,
    /// Intended immersion of the intruder bottom below the settled surface, in grain diameters.
    pub immersion_target: f64,
    pub seed: u64,
    /// Depth interval over which the FDR is averaged \[m\].
    pub fdr_interval: f64,
    /// Settled when the kinetic energy is below this fraction of its value after pouring.
    pub settle_energy_ratio: f64,
    /// Simulated-time cap of each settling stage \[s\]; hitting it is a warning, not a pass.
    pub settle_time_cap: f64,
    /// The kinetic energy the settle criterion reads. Not in the format-4 layout of this type:
    /// run checkpoints carry it after the state (format 6).
    #[serde(skip)]
    pub settle_energy: SettleEnergy,
    /// Verlet skin as a fraction of the grain diameter.
    pub skin_fraction: f64,
    /// Target ψ_core of the bed (0 = not controlled): the pour friction μ_prep is searched
    /// (protocol `friction-tuned`, see `penetration.rs`).
    pub packing_fraction_target: f64,
    /// Accepted |ψ_core − target| (0.002 from sweeps, the paper's spread; small beds whose core
    /// holds only ~100 grains fluctuate by ±0.005 between preparations and need more).
    pub packing_tolerance: f64,
    /// Spheres, or rigid dimers/trimers of spheres of diameter `grain_diameter`.
    pub grain_shape: GrainShape,
    /// Sphere diameters drawn by number (None: all `grain_diameter`; spheres only). With a
    /// distribution `grain_diameter` is its number mean, the unit of lengths given in d.
    pub size_distribution: Option<SizeDistribution>,
    /// Time step of lowering and penetration as a fraction of T_R, when it differs from
    /// `dt_fraction` (which the bed is prepared at): paired dt studies on one bed.
    pub penetration_dt_fraction: Option<f64>,
}

impl SceneDescription {
    pub fn grain_radius(&self) -> f64 {
        0.5 * self.grain_diameter
    }
    pub fn intruder_radius(&self) -> f64 {
        0.5 * self.intruder_diameter
    }
    pub fn rayleigh_time(&self) -> f64 {
        timestep::rayleigh_time(
            0.5 * self.smallest_diameter(),
            self.material.density,
            self.material.shear_modulus,
            self.material.poisson_ratio,
        )
    }
    /// With a discrete size list, `grain_diameter` becomes the list's number mean.
    pub fn with_mean_diameter(mut self) -> SceneDescription {
        if let Some(SizeDistribution::Discrete { .. }) = &self.size_distribution {
            let mean = self.size_distribution.as_ref().unwrap().moment(1);
            if mean.is_finite() && mean > 0.0 {
                self.grain_diameter = mean;
            }
        }
        self
    }
    /// The time step, from the Rayleigh time of the smallest grain.
    pub fn dt(&self) -> f64 {
        self.dt_fraction * self.rayleigh_time()
    }
    /// Time step of lowering and penetration.
    pub fn penetration_dt(&self) -> f64 {
        self.penetration_dt_fraction.unwrap_or(self.dt_fraction) * self.rayleigh_time()
    }
    pub fn smallest_diameter(&self) -> f64 {
        self.size_distribution
            .as_ref()
            .map_or(self.grain_diameter, |s| s.smallest())
    }
    pub fn largest_diameter(&self) -> f64 {
        self.size_distribution
            .as_ref()
            .map_or(self.grain_diameter, |s| s.largest())
    }
    /// The longest dimension of a grain: its largest diameter, or a clump's length.
    pub fn grain_extent(&self) -> f64 {
        self.largest_diameter() * self.grain_shape.aspect_ratio()
    }
    /// Mean volume of one grain (exact clump volume; E[πd³/6] by number for a distribution).
    pub fn mean_grain_volume(&self) -> f64 {
        match (&self.size_distribution, self.grain_shape) {
            (Some(s), _) => std::f64::consts::PI / 6.0 * s.moment(3),
            (None, shape) => mass_properties(shape, self.grain_radius(), 1.0).volume,
        }
    }
    /// Critical speed of quasi-static penetration, v_c ≈ √(2 g d)/10.
    pub fn critical_speed(&self) -> f64 {
        (2.0 * GRAVITY * self.grain_diameter).sqrt() / 10.0
    }
    /// Grain count for the target bed height at the poured packing estimate.
    pub fn estimated_grains(&self) -> usize {
        let container_area = std::f64::consts::PI * 0.25 * self.container_diameter.powi(2);
        let r1 = self.intruder_radius();
        let immersed = (self.immersion_target * self.grain_diameter).min(self.bed_height);
        let volume = container_area * self.bed_height
            - if self.protocol == Protocol::Paper {
                std::f64::consts::PI * r1 * r1 * immersed
            } else {
                0.0
            };
        (POURED_PACKING_ESTIMATE * volume / self.mean_grain_volume()).round() as usize
    }
    /// Steps of the penetration phase.
    pub fn penetration_steps(&self) -> u64 {
        (self.target_depth / (self.intruder_speed * self.penetration_dt())).ceil() as u64
    }
    /// A rough step count of pouring and settling, for cost estimates.
    pub fn preparation_steps(&self) -> u64 {
        let preparation_time = 0.6 + 4.0 * (2.0 * self.bed_height / GRAVITY).sqrt();
        (preparation_time / self.dt()) as u64
    }
    /// A rough total step count (pouring + settling + penetration), for cost estimates.
    pub fn estimated_steps(&self) -> u64 {
        self.preparation_steps()
            .saturating_add(self.penetration_steps())
    }
    /// Rough peak memory of the job \[bytes\].
    pub fn estimated_memory(&self) -> u64 {
        self.estimated_grains() as u64 * BYTES_PER_GRAIN_ESTIMATE
    }
}

pub const GRAVITY: f64 = 9.81;
/// Packing-fraction tolerance of sweep jobs: the paper's spread of ψ between its runs.
pub const PACKING_TOLERANCE: f64 = 0.002;
/// Packing fraction used to choose the grain count before the immersion adjustment.
pub const POURED_PACKING_ESTIMATE: f64 = 0.60;
/// Planning figure for memory per grain (measured by `kphi bench`, rounded up).
pub const BYTES_PER_GRAIN_ESTIMATE: u64 = 1200;

/// Table 2 materials of the paper (Fig. 2 system).
pub fn table2_material() -> GrainMaterial {
    GrainMaterial {
        density: 2500.0,
        shear_modulus: 1.0e6,
        poisson_ratio: 0.3,
        restitution: 0.8,
    }
}

/// Named presets; see the README for grain counts and run times.
pub fn preset(name: &str) -> Option<SceneDescription> {
    let base = SceneDescription {
        container_diameter: 0.2,
        container_height: 0.15,
        bed_height: 0.08,
        intruder_diameter: 0.03,
        intruder_length: 0.05,
        grain_diameter: 1.0e-3,
        material: table2_material(),
        friction_grain_grain: 0.5,
        friction_grain_intruder: 0.3,
        friction_grain_wall: 0.3,
        rolling_friction: 0.01,
        rolling_friction_wall: 0.01,
        rolling_model: RollingModel::OwnSpin,
        intruder_speed: 0.02,
        target_depth: 0.04,
        dt_fraction: timestep::DEFAULT_DT_FRACTION,
        protocol: Protocol::Paper,
        immersion_target: 2.5,
        seed: 1,
        fdr_interval: 1.0e-4,
        settle_energy_ratio: 1e-7,
        settle_time_cap: 2.0,
        settle_energy: SettleEnergy::Total,
        skin_fraction: 0.15,
        packing_fraction_target: 0.0,
        packing_tolerance: PACKING_TOLERANCE,
        grain_shape: GrainShape::Sphere,
        size_distribution: None,
        penetration_dt_fraction: None,
    };
    Some(match name {
        "paper-fig2" => base,
        "paper-experiment" => SceneDescription {
            container_diameter: 0.45,
            container_height: 0.30,
            bed_height: 0.21,
            intruder_diameter: 0.05,
            // Not given in the paper; long enough for 2.5 d immersion + 50 mm + 2 d clearance.
            intruder_length: 0.09,
            grain_diameter: 6.0e-3,
            material: GrainMaterial {
                shear_modulus: 10.0e6,
                ..table2_material()
            },
            rolling_friction: 0.02,
            rolling_friction_wall: 0.02,
            target_depth: 0.05,
            fdr_interval: 5.0e-4,
            ..base
        },
        "reduced" => SceneDescription {
            container_diameter: 0.12,
            container_height: 0.15,
            bed_height: 0.08,
            intruder_diameter: 0.03,
            intruder_length: 0.05,
            grain_diameter: 3.0e-3,
            target_depth: 0.03,
            fdr_interval: 2.0e-4,
            ..base
        },
        "quick" => SceneDescription {
            container_diameter: 0.08,
            container_height: 0.10,
            bed_height: 0.045,
            intruder_diameter: 0.02,
            intruder_length: 0.045,
            grain_diameter: 3.0e-3,
            target_depth: 0.025,
            fdr_interval: 2.5e-4,
            ..base
        },
        "smoke" => SceneDescription {
            container_diameter: 0.06,
            container_height: 0.07,
            bed_height: 0.03,
            intruder_diameter: 0.016,
            intruder_length: 0.04,
            grain_diameter: 4.0e-3,
            target_depth: 0.01,
            fdr_interval: 2.5e-4,
            settle_time_cap: 1.5,
            ..base
        },
        // Hidden (not in PRESET_NAMES): the crash tests' scene, ≈ 850 grains, seconds a job.
        "crash" => SceneDescription {
            container_diameter: 0.05,
            container_height: 0.05,
            bed_height: 0.024,
            intruder_diameter: 0.01,
            intruder_length: 0.03,
            grain_diameter: 4.0e-3,
            immersion_target: 1.5,
            target_depth: 0.005,
            fdr_interval: 2.5e-4,
            // Crash tests need a bed, not a well-settled one.
            settle_energy_ratio: 1e-5,
            settle_time_cap: 0.3,
            ..base
        },
        _ => return None,
    })
}

pub const PRESET_NAMES: [&str; 5] = [
    "smoke",
    "quick",
    "reduced",
    "paper-fig2",
    "paper-experiment",
];
