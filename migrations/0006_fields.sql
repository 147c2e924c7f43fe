-- 0006: coarse-grained fields recorded during penetration (paper §3) and the friction angle φ.
-- One row per recorded frame; `grid` holds the full (r, z) grids of every estimator in the
-- kphi field-frame format (see src/analysis/field_frame.rs) only when the run was asked to keep
-- them (`kphi run --field-grids`): a reduced job's grids are ~1 MB a frame.
CREATE TABLE field_frames (
    job_key           TEXT NOT NULL REFERENCES jobs(job_key),
    frame             INTEGER NOT NULL,
    depth_m           REAL NOT NULL,
    h                 REAL NOT NULL,
    surface_m         REAL NOT NULL,
    intruder_bottom_m REAL NOT NULL,
    grid              BLOB,
    PRIMARY KEY (job_key, frame)
);

-- The paper's κ rule on each frame and estimator (threshold 0.995, no time averaging).
CREATE TABLE field_summaries (
    job_key          TEXT NOT NULL REFERENCES jobs(job_key),
    frame            INTEGER NOT NULL,
    estimator        TEXT NOT NULL,
    kappa_max        REAL,
    sin_phi          REAL,
    phi_deg          REAL,
    cells_yielding   INTEGER,
    cells_admissible INTEGER,
    max_speed        REAL,
    PRIMARY KEY (job_key, frame, estimator)
);

-- φ over the frames of regime C for each estimator, threshold and averaging window: the
-- sensitivity table. The row (paper, 0.995, 1) is the one copied into fits.phi_deg.
CREATE TABLE phi_estimates (
    job_key          TEXT NOT NULL REFERENCES jobs(job_key),
    estimator        TEXT NOT NULL,
    threshold        REAL NOT NULL,
    window           INTEGER NOT NULL,
    phi_deg          REAL NOT NULL,
    spread_deg       REAL NOT NULL,
    frames           INTEGER NOT NULL,
    k_theory         REAL,
    regime_c_start_h REAL NOT NULL,
    PRIMARY KEY (job_key, estimator, threshold, window)
);

