//! Row types: what goes into and comes out of the database, as plain Rust values.

use super::states::{Cell, JobKey, JobKind};

/// A claimed job: the fencing token is `attempt`.
#[derive(Clone, Debug, PartialEq)]
pub struct Claim {
    pub job_key: JobKey,
    pub kind: JobKind,
    /// The bed a penetration job starts from.
    pub bed_key: Option<String>,
    pub attempt: i64,
    pub params_json: String,
    pub estimated_cost: f64,
    pub estimated_memory: i64,
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct SubmitSummary {
    pub new_jobs: usize,
    pub new_beds: usize,
    pub existing_jobs: usize,
    pub new_links: usize,
    pub campaign_created: bool,
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct FdrRow {
    pub depth_m: f64,
    pub force_n: f64,
    pub h: f64,
    pub p: f64,
    pub force_bottom_n: f64,
    pub force_side_n: f64,
    pub force_rim_n: f64,
    pub force_lateral_n: f64,
    pub steps: i64,
    /// Depth of the intruder bottom below the settled surface \[R\].
    pub h_s: Option<f64>,
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct FitRow {
    pub method: String,
    pub k_phi: Option<f64>,
    pub k_phi_stderr: Option<f64>,
    pub k_phi_stderr_naive: Option<f64>,
    pub p0: Option<f64>,
    pub r2: Option<f64>,
    pub h_a: Option<f64>,
    pub h_b: Option<f64>,
    pub fit_h_min: Option<f64>,
    pub fit_h_max: Option<f64>,
    pub n_points: Option<i64>,
    pub correlation_length: Option<f64>,
    pub phi_deg: Option<f64>,
    pub phi_spread_deg: Option<f64>,
    pub k_theory: Option<f64>,
    pub psi_used: Option<f64>,
    pub k_a: Option<f64>,
    pub delta: Option<f64>,
    pub h_ss: Option<f64>,
    pub rms_residual: Option<f64>,
    /// The fit window in h_s \[R\].
    pub fit_hs_min: Option<f64>,
    pub fit_hs_max: Option<f64>,
    /// Whether the window's two halves agree within their errors.
    pub steady: Option<bool>,
    /// Standard errors of a unified fit's other parameters (white residuals).
    pub h_a_stderr: Option<f64>,
    pub h_b_stderr: Option<f64>,
    pub k_a_stderr: Option<f64>,
    pub delta_stderr: Option<f64>,
    pub p0_stderr: Option<f64>,
    /// Why a unified fit's solver stopped.
    pub termination: Option<String>,
}

/// One window of a job's local-slope profile.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SlopeRow {
    pub h_s: f64,
    pub slope: f64,
    pub stderr: f64,
    pub points: i64,
}

/// One φ reading of an averaged co-moving field (see `analysis::phi_readings`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PhiReadingRow {
    pub reading: String,
    pub estimator: String,
    pub width_d: f64,
    pub strain_rate_threshold: f64,
    pub configurations: i64,
    pub all_configurations: i64,
    pub phi_deg: Option<f64>,
    pub error_deg: Option<f64>,
    pub zone_cells: i64,
    pub zone_connected: i64,
    pub band_cells: Option<i64>,
    pub band_r_m: Option<f64>,
    pub band_z_m: Option<f64>,
    pub frames: i64,
    pub lode: Option<f64>,
    pub misalignment_deg: Option<f64>,
    pub inertial_number: Option<f64>,
    pub regime_c_reached: bool,
    pub window_h_min: Option<f64>,
    pub window_h_max: Option<f64>,
    pub converged: Option<bool>,
    pub note: Option<String>,
}

/// Estimates of one penetration job and its bed.
/// One recorded field frame: where it was taken, the per-estimator κ summary, and (optionally)
/// the encoded grids.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FieldFrameRow {
    pub frame: i64,
    pub depth_m: f64,
    pub h: f64,
    pub surface_m: f64,
    pub intruder_bottom_m: f64,
    pub grid: Option<Vec<u8>>,
    pub summaries: Vec<FieldSummaryRow>,
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct FieldSummaryRow {
    pub estimator: String,
    pub kappa_max: Option<f64>,
    pub sin_phi: Option<f64>,
    pub phi_deg: Option<f64>,
    pub cells_yielding: Option<i64>,
    pub cells_admissible: Option<i64>,
    pub max_speed: Option<f64>,
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct PhiRow {
    pub estimator: String,
    pub threshold: f64,
    pub window: i64,
    pub phi_deg: f64,
    pub spread_deg: f64,
    pub frames: i64,
    pub k_theory: Option<f64>,
    pub regime_c_start_h: f64,
}

#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct JobEstimate {
    /// grains × penetration steps
    pub cost: f64,
    /// grains × preparation steps
    pub bed_cost: f64,
    /// bytes
    pub memory: i64,
}

/// A prepared bed, stored when a bed job finishes.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BedRecord {
    pub path: String,
    pub grains: i64,
    pub surface_height_m: f64,
    pub intruder_start_m: f64,
    pub immersion_d: f64,
    pub psi_global: f64,
    pub psi_core: f64,
    pub settle_converged: bool,
    pub kinetic_ratio: f64,
    pub adjustments: i64,
    pub steps: i64,
    pub particle_steps: i64,
    pub wall_seconds: f64,
    pub warnings: Vec<String>,
    pub packing_target: Option<f64>,
    /// (μ_prep, ψ_core) of each preparation try.
    pub packing_tries: Vec<(f64, f64)>,
}

/// Everything stored when a job finishes.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ResultRecord {
    pub grains: i64,
    pub surface_height_m: f64,
    pub surface_footprint_m: Option<f64>,
    pub intruder_start_m: f64,
    pub immersion_d: f64,
    pub psi_global: f64,
    pub psi_core: f64,
    pub settle_converged: bool,
    pub kinetic_ratio: f64,
    pub adjustments: i64,
    pub steps: i64,
    pub particle_steps: i64,
    pub wall_seconds: f64,
    pub pour_seconds: f64,
    pub settle_seconds: f64,
    pub penetrate_seconds: f64,
    pub max_overlap_fraction: f64,
    pub max_stiffness_number: f64,
    pub warnings: Vec<String>,
    pub packing_target: Option<f64>,
    pub packing_tries: Vec<(f64, f64)>,
    pub fdr: Vec<FdrRow>,
    pub fits: Vec<FitRow>,
    pub field_frames: Vec<FieldFrameRow>,
    pub phi_estimates: Vec<PhiRow>,
    pub slope_profile: Vec<SlopeRow>,
    pub phi_readings: Vec<PhiReadingRow>,
    /// (estimator label, encoded co-moving configurations).
    pub comoving: Vec<(String, Vec<u8>)>,
    pub energy: Option<EnergyRow>,
}

/// The penetration's energy balance \[J\] (`job_energy`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EnergyRow {
    pub steps: i64,
    pub intruder_work_j: f64,
    pub wall_work_j: f64,
    pub gravity_work_j: f64,
    pub kinetic_change_j: f64,
    pub elastic_change_j: f64,
    pub normal_damping_j: f64,
    pub tangential_damping_j: f64,
    pub sliding_j: f64,
    pub rolling_j: f64,
    pub stiffness_change_j: f64,
    pub residual_j: f64,
    pub relative_residual: Option<f64>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct RunningJob {
    pub job_key: String,
    pub campaign: String,
    pub kind: JobKind,
    pub owner: String,
    pub seconds_since_heartbeat: f64,
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct CampaignStatus {
    pub campaign: String,
    pub queued: i64,
    pub running: i64,
    pub done: i64,
    pub failed: i64,
    pub cancelled: i64,
    /// How many of the counted jobs are prepared beds (kind `bed`).
    pub beds: i64,
    /// Wall seconds spent on finished attempts.
    pub spent_seconds: f64,
    /// Estimated cost (grains × steps) of the jobs not yet done.
    pub remaining_cost: f64,
    /// Measured particle-steps per wall second over finished attempts (None before the first).
    pub throughput: Option<f64>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct FailedJob {
    pub job_key: String,
    pub campaign: String,
    pub error: String,
    pub attempts: i64,
}

/// Which study of which campaign asked for a job (`parameter` empty for a baseline).
#[derive(Clone, Debug, PartialEq)]
pub struct JobLink {
    pub campaign: String,
    pub study: String,
    pub parameter: String,
    pub value: String,
    pub replica: i64,
}

/// A query result: column names and typed cells.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct QueryResult {
    pub columns: Vec<String>,
    pub rows: Vec<Vec<Cell>>,
}

/// One finished triaxial element test (table `element_tests`), with its curve and stress checks.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ElementTestRecord {
    pub material_key: String,
    pub grains: i64,
    pub confining_stress: f64,
    pub inertial_number: f64,
    pub inertial_number_measured: Option<f64>,
    pub stiffness_number: f64,
    pub final_strain: f64,
    pub dt: f64,
    pub strain_rate: f64,
    pub compression_steps: i64,
    pub compression_converged: bool,
    pub relaxation_steps: i64,
    pub relaxation_converged: bool,
    pub shear_steps: i64,
    pub psi_interior: Option<f64>,
    pub psi_global: f64,
    pub phi_peak_deg: Option<f64>,
    pub strain_at_peak: Option<f64>,
    pub phi_cs_deg: Option<f64>,
    pub phi_cs_error_deg: Option<f64>,
    pub max_dilation: Option<f64>,
    pub final_volumetric_strain: Option<f64>,
    pub q6_before: f64,
    pub q6_after: f64,
    pub q6_local_before: f64,
    pub q6_local_after: f64,
    /// Coarse-grained over wall stress, z, x, y (last 2 % of strain).
    pub coarse_over_wall: [Option<f64>; 3],
    pub max_overlap_fraction: f64,
    pub max_stiffness_number: f64,
    pub steps: i64,
    pub particle_steps: f64,
    pub wall_seconds: f64,
    pub samples: Vec<ElementSampleRow>,
    pub stress_checks: Vec<ElementStressCheckRow>,
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct ElementSampleRow {
    pub axial_strain: f64,
    pub volumetric_strain: f64,
    pub sigma_axial: f64,
    pub sigma_x: f64,
    pub sigma_y: f64,
    pub phi_deg: f64,
    pub packing_fraction: f64,
    pub coordination: f64,
    pub agitation: f64,
}

/// Wall stress and cross-section coarse-grained stress at one snapshot: z, x, y.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ElementStressCheckRow {
    pub axial_strain: f64,
    pub wall: [f64; 3],
    pub coarse: [f64; 3],
}

/// A job derived from a failed one (`numerics.on_blowup = "halve-dt"`): its key, its canonical
/// parameters, and why.
#[derive(Clone, Debug, PartialEq)]
pub struct DerivedJob {
    pub job_key: String,
    pub params_json: String,
    pub reason: String,
}
