-- 0004: a covering index for `kphi status`. Job rows are large (params_json ≈ 1 KB), so counting
-- a campaign's jobs by probing the table itself reads hundreds of megabytes on a 100 000-job
-- database; the index holds just what status needs.
CREATE INDEX jobs_status_cover ON jobs(job_key, state, estimated_cost);
