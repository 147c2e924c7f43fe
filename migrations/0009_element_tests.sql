-- 0009: triaxial element tests. A job of kind 'triaxial' runs a box of the job's grains between
-- six walls (src/dem/triaxial.rs). `jobs.kind` had a CHECK of two values, so `jobs` is rebuilt
-- by SQLite's table-rebuild procedure (https://sqlite.org/lang_altertable.html#otheralter): the
-- migration runner turns foreign keys off around this file and runs PRAGMA foreign_key_check
-- before it commits. Every column, default and index is kept as before; the view that reads
-- `jobs` is dropped first and recreated unchanged.
-- kphi-migration: rebuild

DROP VIEW fig7_points;

CREATE TABLE jobs_rebuilt (
    job_key            TEXT PRIMARY KEY,
    kind               TEXT NOT NULL DEFAULT 'penetration' CHECK (kind IN ('penetration', 'bed', 'triaxial')),
    state              TEXT NOT NULL DEFAULT 'queued'
                       CHECK (state IN ('queued', 'running', 'done', 'failed', 'cancelled')),
    attempts           INTEGER NOT NULL DEFAULT 0,
    counted_failures   INTEGER NOT NULL DEFAULT 0,
    params_json        TEXT NOT NULL,
    model_version      TEXT NOT NULL,
    preset             TEXT,
    grain_shape        TEXT,
    grain_diameter     REAL,
    grain_density      REAL,
    shear_modulus      REAL,
    poisson_ratio      REAL,
    restitution        REAL,
    friction_gg        REAL,
    friction_gi        REAL,
    friction_gw        REAL,
    rolling_friction   REAL,
    container_diameter REAL,
    intruder_diameter  REAL,
    intruder_speed     REAL,
    target_depth       REAL,
    dt_fraction        REAL,
    protocol           TEXT,
    seed               INTEGER,
    estimated_cost     REAL NOT NULL DEFAULT 0,   -- grains × steps
    estimated_memory   INTEGER NOT NULL DEFAULT 0, -- bytes
    lease_owner        TEXT,
    heartbeat_at       REAL,
    last_error         TEXT,
    derived_from       TEXT REFERENCES jobs(job_key),
    bed_key            TEXT,
    created_at         REAL NOT NULL,
    updated_at         REAL NOT NULL,
    priority           REAL NOT NULL DEFAULT 0
);

INSERT INTO jobs_rebuilt (job_key, kind, state, attempts, counted_failures, params_json, model_version, preset,
    grain_shape, grain_diameter, grain_density, shear_modulus, poisson_ratio, restitution, friction_gg, friction_gi,
    friction_gw, rolling_friction, container_diameter, intruder_diameter, intruder_speed, target_depth, dt_fraction,
    protocol, seed, estimated_cost, estimated_memory, lease_owner, heartbeat_at, last_error, derived_from, bed_key,
    created_at, updated_at, priority)
SELECT job_key, kind, state, attempts, counted_failures, params_json, model_version, preset,
    grain_shape, grain_diameter, grain_density, shear_modulus, poisson_ratio, restitution, friction_gg, friction_gi,
    friction_gw, rolling_friction, container_diameter, intruder_diameter, intruder_speed, target_depth, dt_fraction,
    protocol, seed, estimated_cost, estimated_memory, lease_owner, heartbeat_at, last_error, derived_from, bed_key,
    created_at, updated_at, priority
FROM jobs;

DROP TABLE jobs;
ALTER TABLE jobs_rebuilt RENAME TO jobs;

CREATE INDEX jobs_by_state ON jobs(state, priority DESC);
CREATE INDEX jobs_by_bed ON jobs(bed_key);
CREATE INDEX jobs_status_cover ON jobs(job_key, state, estimated_cost);

-- As in 0008.
CREATE VIEW fig7_points AS
SELECT cj.campaign, cj.job_key, cj.study, cj.parameter, cj.value, cj.replica,
       f.phi_deg, f.phi_spread_deg, f.k_phi, f.k_phi_stderr, f.k_theory,
       f.k_phi - f.k_theory AS k_residual, f.h_a, f.h_b, f.method, f.psi_used,
       mc.phi_deg AS phi_mc_deg, mc.phi_spread_deg AS phi_mc_error_deg, mc.k_theory AS k_theory_mc,
       f.k_phi - mc.k_theory AS k_residual_mc, f.fit_hs_min, f.fit_hs_max, f.steady
FROM campaign_jobs cj
JOIN fits f ON f.job_key = cj.job_key AND f.method = 'auto'
LEFT JOIN fits mc ON mc.job_key = cj.job_key AND mc.method = 'auto-mc'
JOIN jobs j ON j.job_key = cj.job_key AND j.kind = 'penetration';

-- One row per finished element test. Stresses in Pa, compression positive; strains compression
-- positive (ε_v < 0 is dilation). `material_key` is shared with the penetration jobs of the same
-- grains and grain–grain contact law (sweep::material_identity).
CREATE TABLE element_tests (
    job_key                  TEXT PRIMARY KEY REFERENCES jobs(job_key),
    attempt                  INTEGER NOT NULL,
    material_key             TEXT NOT NULL,
    grains                   INTEGER NOT NULL,
    confining_stress         REAL NOT NULL,
    inertial_number          REAL NOT NULL,
    inertial_number_measured REAL,
    stiffness_number         REAL NOT NULL,
    final_strain             REAL NOT NULL,
    dt                       REAL NOT NULL,
    strain_rate              REAL NOT NULL,
    compression_steps        INTEGER NOT NULL,
    compression_converged    INTEGER NOT NULL,
    relaxation_steps         INTEGER NOT NULL,
    relaxation_converged     INTEGER NOT NULL,
    shear_steps              INTEGER NOT NULL,
    psi_interior             REAL,
    psi_global               REAL NOT NULL,
    phi_peak_deg             REAL,
    strain_at_peak           REAL,
    phi_cs_deg               REAL,
    phi_cs_error_deg         REAL,
    max_dilation             REAL,
    final_volumetric_strain  REAL,
    q6_before                REAL NOT NULL,
    q6_after                 REAL NOT NULL,
    q6_local_before          REAL NOT NULL,
    q6_local_after           REAL NOT NULL,
    coarse_over_wall_z       REAL,
    coarse_over_wall_x       REAL,
    coarse_over_wall_y       REAL,
    max_overlap_fraction     REAL NOT NULL,
    max_stiffness_number     REAL NOT NULL,
    steps                    INTEGER NOT NULL,
    particle_steps           REAL NOT NULL,
    wall_seconds             REAL NOT NULL
);
CREATE INDEX element_tests_by_material ON element_tests(material_key);

-- The stress–strain curve: wall stresses averaged over each sample interval of axial strain.
CREATE TABLE element_samples (
    job_key           TEXT NOT NULL REFERENCES jobs(job_key),
    sample            INTEGER NOT NULL,
    axial_strain      REAL NOT NULL,
    volumetric_strain REAL NOT NULL,
    sigma_axial       REAL NOT NULL,
    sigma_x           REAL NOT NULL,
    sigma_y           REAL NOT NULL,
    phi_deg           REAL NOT NULL,
    packing_fraction  REAL NOT NULL,
    coordination      REAL NOT NULL,
    agitation         REAL NOT NULL,
    PRIMARY KEY (job_key, sample)
);

-- Wall stress against the coarse-grained stress averaged over whole cross-sections of the
-- interior, at each snapshot (z = axial, then x and y).
CREATE TABLE element_stress_checks (
    job_key      TEXT NOT NULL REFERENCES jobs(job_key),
    snapshot     INTEGER NOT NULL,
    axial_strain REAL NOT NULL,
    wall_z       REAL NOT NULL,
    wall_x       REAL NOT NULL,
    wall_y       REAL NOT NULL,
    coarse_z     REAL NOT NULL,
    coarse_x     REAL NOT NULL,
    coarse_y     REAL NOT NULL,
    PRIMARY KEY (job_key, snapshot)
);
