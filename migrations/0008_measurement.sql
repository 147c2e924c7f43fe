-- 0008: measurements that state their windows (K_φ in h_s, local slopes) and φ from the averaged
-- co-moving stress field (readings side by side, per job and pooled per parameter point).

-- Depth of the intruder bottom below the settled surface, in R (see src/analysis/slope_profile.rs);
-- rows stored before this migration get it from their job's surface and start height.
ALTER TABLE fdr_samples ADD COLUMN h_s REAL;
UPDATE fdr_samples SET h_s = h + (
    SELECT (r.surface_height_m - r.intruder_start_m) / (0.5 * j.intruder_diameter)
    FROM results r JOIN jobs j USING (job_key) WHERE r.job_key = fdr_samples.job_key);

-- Every fit's window in h_s, and whether the two halves of the window agree (steady).
ALTER TABLE fits ADD COLUMN fit_hs_min REAL;
ALTER TABLE fits ADD COLUMN fit_hs_max REAL;
ALTER TABLE fits ADD COLUMN steady INTEGER;

-- The local slope dp̃/dh_s in sliding windows (centre h_s, width 0.4 R), with its
-- correlation-aware error.
CREATE TABLE slope_profiles (
    job_key  TEXT NOT NULL REFERENCES jobs(job_key),
    h_s      REAL NOT NULL,
    slope    REAL NOT NULL,
    stderr   REAL NOT NULL,
    points   INTEGER NOT NULL,
    PRIMARY KEY (job_key, h_s)
);

-- φ readings of the averaged co-moving field. `subject` is a job key (subject_kind 'job') or a
-- point key (the hash of the canonical parameters without the seed; subject_kind 'point',
-- pooled over the point's replicas). `reading`: mean-kappa, mohr-coulomb, mohr-coulomb-unscaled,
-- kappa-max. `configurations`: the independent configurations used (all of them, or the first
-- 1, 4, 16 for the convergence table).
CREATE TABLE phi_readings (
    subject               TEXT NOT NULL,
    subject_kind          TEXT NOT NULL CHECK (subject_kind IN ('job', 'point')),
    reading               TEXT NOT NULL,
    estimator             TEXT NOT NULL,
    width_d               REAL NOT NULL,
    strain_rate_threshold REAL NOT NULL,
    configurations        INTEGER NOT NULL,
    all_configurations    INTEGER NOT NULL,
    phi_deg               REAL,
    error_deg             REAL,
    zone_cells            INTEGER NOT NULL,
    zone_connected        INTEGER NOT NULL,
    band_cells            INTEGER,
    band_r_m              REAL,
    band_z_m              REAL,
    frames                INTEGER NOT NULL,
    lode                  REAL,
    misalignment_deg      REAL,
    inertial_number       REAL,
    regime_c_reached      INTEGER NOT NULL,
    window_h_min          REAL,
    window_h_max          REAL,
    converged             INTEGER,
    note                  TEXT,
    PRIMARY KEY (subject, reading, estimator, strain_rate_threshold, configurations)
);
CREATE INDEX phi_readings_by_kind ON phi_readings (subject_kind, reading);

-- The co-moving sums behind a job's readings (per configuration, analysis/comoving.rs format),
-- so replicas can be pooled later without re-running.
CREATE TABLE comoving_fields (
    job_key   TEXT NOT NULL REFERENCES jobs(job_key),
    estimator TEXT NOT NULL,
    sums      BLOB NOT NULL,
    PRIMARY KEY (job_key, estimator)
);

-- Analysis settings recorded on a campaign (e.g. fit_window_hs = "1.0,2.0"); never in a key.
CREATE TABLE campaign_settings (
    campaign TEXT NOT NULL REFERENCES campaigns(name),
    key      TEXT NOT NULL,
    value    TEXT NOT NULL,
    PRIMARY KEY (campaign, key)
);

-- Fig. 7 with both φ: the single-frame rule as before (phi_deg) and the Mohr–Coulomb reading of
-- the averaged field (fits method 'auto-mc': phi_mc_deg ± its jackknife error), each with K(φ).
DROP VIEW fig7_points;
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
