-- 0001: the job store. Campaigns link to jobs through campaign_jobs, so the same parameter point
-- in two campaigns is one job. A job's key is the hash of its canonical resolved parameters and
-- the kernel model version. Leases: a running job has a lease_owner and a heartbeat (unix
-- seconds from the database clock); completion is fenced by the attempt number.

CREATE TABLE campaigns (
    name        TEXT PRIMARY KEY,
    description TEXT NOT NULL DEFAULT '',
    sweep_file  TEXT NOT NULL,
    sweep_text  TEXT NOT NULL,
    created_at  REAL NOT NULL
);

CREATE TABLE jobs (
    job_key            TEXT PRIMARY KEY,
    kind               TEXT NOT NULL DEFAULT 'penetration' CHECK (kind IN ('penetration', 'bed')),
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
    updated_at         REAL NOT NULL
);
CREATE INDEX jobs_by_state ON jobs(state, estimated_cost DESC);

CREATE TABLE campaign_jobs (
    campaign  TEXT NOT NULL REFERENCES campaigns(name),
    job_key   TEXT NOT NULL REFERENCES jobs(job_key),
    study     TEXT NOT NULL,
    parameter TEXT NOT NULL DEFAULT '',
    value     TEXT,
    replica   INTEGER NOT NULL DEFAULT 0,
    PRIMARY KEY (campaign, job_key, study, parameter)
);
CREATE INDEX campaign_jobs_by_job ON campaign_jobs(job_key);

CREATE TABLE attempts (
    job_key        TEXT NOT NULL REFERENCES jobs(job_key),
    attempt        INTEGER NOT NULL,
    worker         TEXT NOT NULL,
    started_at     REAL NOT NULL,
    ended_at       REAL,
    outcome        TEXT NOT NULL DEFAULT 'running'
                   CHECK (outcome IN ('running', 'done', 'failed', 'interrupted', 'lost')),
    error          TEXT,
    wall_seconds   REAL,
    steps          INTEGER,
    particle_steps INTEGER,
    estimated_cost REAL,
    peak_memory    INTEGER,
    kernel_version TEXT NOT NULL,
    resumed_from_step INTEGER,
    PRIMARY KEY (job_key, attempt)
);

-- One row per finished job: what the preparation produced and what the run cost.
CREATE TABLE results (
    job_key              TEXT PRIMARY KEY REFERENCES jobs(job_key),
    attempt              INTEGER NOT NULL,
    grains               INTEGER NOT NULL,
    surface_height_m     REAL,
    surface_footprint_m  REAL,
    intruder_start_m     REAL,
    immersion_d          REAL,
    psi_global           REAL,
    psi_core             REAL,
    settle_converged     INTEGER,
    kinetic_ratio        REAL,
    adjustments          INTEGER,
    steps                INTEGER,
    particle_steps       INTEGER,
    wall_seconds         REAL,
    pour_seconds         REAL,
    settle_seconds       REAL,
    penetrate_seconds    REAL,
    max_overlap_fraction REAL,
    max_stiffness_number REAL,
    warnings             TEXT NOT NULL DEFAULT '[]'
);

-- The force–depth relation: one row per depth interval, averaged over its steps.
-- h = depth / R and p = F / (ρ_g ψ_core g π R³) (paper eq 5).
CREATE TABLE fdr_samples (
    job_key         TEXT NOT NULL REFERENCES jobs(job_key),
    sample          INTEGER NOT NULL,
    depth_m         REAL NOT NULL,
    force_n         REAL NOT NULL,
    h               REAL NOT NULL,
    p               REAL NOT NULL,
    force_bottom_n  REAL,
    force_side_n    REAL,
    force_rim_n     REAL,
    force_lateral_n REAL,
    steps           INTEGER,
    PRIMARY KEY (job_key, sample)
);

CREATE TABLE fits (
    job_key            TEXT NOT NULL REFERENCES jobs(job_key),
    method             TEXT NOT NULL,
    k_phi              REAL,
    k_phi_stderr       REAL,
    k_phi_stderr_naive REAL,
    p0                 REAL,
    r2                 REAL,
    h_a                REAL,
    h_b                REAL,
    fit_h_min          REAL,
    fit_h_max          REAL,
    n_points           INTEGER,
    correlation_length REAL,
    phi_deg            REAL,
    phi_spread_deg     REAL,
    k_theory           REAL,
    psi_used           REAL,
    PRIMARY KEY (job_key, method)
);

CREATE TABLE checkpoints (
    job_key       TEXT PRIMARY KEY REFERENCES jobs(job_key),
    path          TEXT NOT NULL,
    phase         TEXT NOT NULL,
    step          INTEGER NOT NULL,
    model_version TEXT NOT NULL,
    written_at    REAL NOT NULL
);

CREATE VIEW fig7_points AS
SELECT cj.campaign, cj.job_key, cj.study, cj.parameter, cj.value, cj.replica,
       f.phi_deg, f.k_phi, f.k_phi_stderr, f.k_theory, f.method, f.psi_used
FROM campaign_jobs cj
JOIN fits f ON f.job_key = cj.job_key AND f.method = 'auto';
