-- 0018: the distribution of the stiffness number dt·ω of every attempt (Numerics issue), per
-- contact class and component — `normal` dt √(S_n/m*) and `tangential` (tangential–rotational)
-- dt √(k_t (1/m_i + 1/m_j + l_i²/I_i + l_j²/I_j)) — sampled with the overlaps, every 8 steps,
-- from a log-binned histogram (values are upper edges of 1.1 % bins). `above_warning` = the
-- share of samples above the scene's dt·ω warning (0.55 of the damped Verlet bound).
CREATE TABLE attempt_stiffness (
    job_key   TEXT NOT NULL,
    attempt   INTEGER NOT NULL,
    class     TEXT NOT NULL CHECK (class IN ('grain-grain', 'grain-wall', 'grain-intruder')),
    component TEXT NOT NULL CHECK (component IN ('normal', 'tangential')),
    samples   INTEGER NOT NULL,
    median    REAL,
    p99       REAL,
    p999      REAL,
    above_warning REAL,
    PRIMARY KEY (job_key, attempt, class, component),
    FOREIGN KEY (job_key, attempt) REFERENCES attempts (job_key, attempt)
);
