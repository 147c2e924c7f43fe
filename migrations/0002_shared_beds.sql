-- 0002: prepared beds are jobs of kind 'bed' in the jobs table; a penetration job names its bed in
-- jobs.bed_key and is claimable once that bed is done. The bed artifact (a kernel checkpoint taken
-- when preparation ends) is recorded here. `priority` orders claims: a penetration job's is its
-- cost; a bed's is its cost plus its costliest dependant's (critical path first).

ALTER TABLE jobs ADD COLUMN priority REAL NOT NULL DEFAULT 0;
UPDATE jobs SET priority = estimated_cost;
DROP INDEX jobs_by_state;
CREATE INDEX jobs_by_state ON jobs(state, priority DESC);
CREATE INDEX jobs_by_bed ON jobs(bed_key);

CREATE TABLE beds (
    bed_key             TEXT PRIMARY KEY REFERENCES jobs(job_key),
    path                TEXT NOT NULL,
    grains              INTEGER NOT NULL,
    surface_height_m    REAL,
    intruder_start_m    REAL,
    immersion_d         REAL,
    psi_global          REAL,
    psi_core            REAL,
    settle_converged    INTEGER,
    kinetic_ratio       REAL,
    adjustments         INTEGER,
    steps               INTEGER,
    particle_steps      INTEGER,
    wall_seconds        REAL,
    warnings            TEXT NOT NULL DEFAULT '[]',
    created_at          REAL NOT NULL
);
