-- 0012: the distribution of contact overlaps of every attempt (Numerics issue), per contact
-- class, sampled every 8 steps from a log-binned histogram (1.1 % bins in δ/r; values are
-- upper bin edges). What the overlap limit (0.5 r) and its warning band (above 0.3 r) are
-- set from. `stretched` = the share of sampled contacts beyond 0.1 r, where the Hertz contact
-- radius exceeds 0.22 r.
CREATE TABLE attempt_overlaps (
    job_key   TEXT NOT NULL,
    attempt   INTEGER NOT NULL,
    class     TEXT NOT NULL CHECK (class IN ('grain-grain', 'grain-wall', 'grain-intruder')),
    samples   INTEGER NOT NULL,
    median    REAL,
    p99       REAL,
    p999      REAL,
    stretched REAL,
    PRIMARY KEY (job_key, attempt, class),
    FOREIGN KEY (job_key, attempt) REFERENCES attempts (job_key, attempt)
);
