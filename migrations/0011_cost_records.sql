-- 0011: the cost of every attempt (Numerics issue). Beside the attempt's wall time: the CPU time
-- of the job's own threads, its thread count, the kernel's tracked memory and the process's peak
-- resident set; and one row per phase (pour, settle, lower, penetrate, field-frames, analysis,
-- triaxial) and per kernel section (drift, neighbours, pairs, gather, checks) of that attempt.
-- The cost model (`kphi submit --dry-run`, `kphi status`) is fitted to these rows.
ALTER TABLE attempts ADD COLUMN cpu_seconds REAL;
ALTER TABLE attempts ADD COLUMN threads INTEGER;
ALTER TABLE attempts ADD COLUMN tracked_memory INTEGER;
ALTER TABLE attempts ADD COLUMN peak_rss INTEGER;

CREATE TABLE attempt_costs (
    job_key        TEXT NOT NULL,
    attempt        INTEGER NOT NULL,
    scope          TEXT NOT NULL CHECK (scope IN ('phase', 'section')),
    name           TEXT NOT NULL,
    -- Steps of a phase, or frames for 'field-frames'; NULL for sections.
    steps          INTEGER,
    -- Grains × steps (grains × frames for 'field-frames').
    particle_steps INTEGER,
    wall_seconds   REAL NOT NULL,
    cpu_seconds    REAL,
    PRIMARY KEY (job_key, attempt, scope, name),
    FOREIGN KEY (job_key, attempt) REFERENCES attempts (job_key, attempt)
);
