-- 0010: a lease lost because its runner's process died is not evidence against the job. Such
-- losses are recorded as attempts 'lost' without counting towards the failure limit; only a job
-- whose process dies again and again without progress (no newer checkpoint than at its previous
-- death) fails, after three such deaths, so an OOM-killed job cannot loop for ever.
ALTER TABLE jobs ADD COLUMN deaths_without_progress INTEGER NOT NULL DEFAULT 0;
ALTER TABLE jobs ADD COLUMN death_checkpoint_step INTEGER;
