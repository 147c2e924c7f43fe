-- 0017: the energy balance of a job's penetration, W_int + W_walls + W_g = ΔK + ΔU + D + R
-- (see src/dem/simulation/energy.rs): what the intruder put in, where it went, and the
-- integrator's residual R. One row per finished penetration job whose books covered the whole
-- penetration (none when it resumed from a checkpoint written before the books existed).
CREATE TABLE job_energy (
    job_key TEXT PRIMARY KEY REFERENCES jobs(job_key),
    steps INTEGER NOT NULL,
    intruder_work_j REAL NOT NULL,
    wall_work_j REAL NOT NULL,
    gravity_work_j REAL NOT NULL,
    kinetic_change_j REAL NOT NULL,
    elastic_change_j REAL NOT NULL,
    normal_damping_j REAL NOT NULL,
    tangential_damping_j REAL NOT NULL,
    sliding_j REAL NOT NULL,
    rolling_j REAL NOT NULL,
    stiffness_change_j REAL NOT NULL,
    residual_j REAL NOT NULL,
    -- |R| / |W_int|; flagged in the job's warnings above 0.01.
    relative_residual REAL
);
