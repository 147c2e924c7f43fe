-- 0015: campaigns handed to Slurm job arrays (the Slurm issue). One manifest is one sbatch
-- array: its tasks, its work directory on the shared file system, the binary that must run it
-- and the array id sbatch answered (NULL between writing the manifest and that answer). Each
-- dispatched attempt is one `slurm_dispatch` row, closed when `kphi slurm collect` ingests its
-- result or reconciles it as lost; the job itself is `running` under the lease
-- `external:slurm:<array>_<task>` meanwhile, which no local runner reaps or claims.
CREATE TABLE slurm_manifests (
    manifest_id  TEXT PRIMARY KEY,
    campaign     TEXT,
    work_dir     TEXT NOT NULL,
    manifest     TEXT NOT NULL,          -- path of the manifest file
    binary_hash  TEXT NOT NULL,
    tasks        INTEGER NOT NULL,
    depends_on   TEXT,                   -- manifests whose arrays must succeed first (comma-separated)
    array_id     TEXT,
    created_at   REAL NOT NULL,
    submitted_at REAL
);

CREATE TABLE slurm_dispatch (
    job_key        TEXT NOT NULL REFERENCES jobs(job_key),
    attempt        INTEGER NOT NULL,
    manifest_id    TEXT NOT NULL REFERENCES slurm_manifests(manifest_id),
    task           INTEGER NOT NULL,
    time_limit_s   REAL NOT NULL,
    mem_bytes      INTEGER NOT NULL,
    -- 'done', 'failed', 'interrupted', 'lost', 'duplicate', 'determinism-error'; NULL while out
    collected      TEXT,
    slurm_state    TEXT,
    result_checksum TEXT,
    collected_at   REAL,
    PRIMARY KEY (job_key, attempt)
);
CREATE INDEX slurm_dispatch_open ON slurm_dispatch(collected, manifest_id);
