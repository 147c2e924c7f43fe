-- 0003: packing-fraction control. A bed may be prepared several times with different pour
-- frictions μ_prep until ψ_core reaches its target; each try (μ_prep, ψ_core) is kept as JSON.
ALTER TABLE beds ADD COLUMN packing_target REAL;
ALTER TABLE beds ADD COLUMN packing_tries TEXT NOT NULL DEFAULT '[]';
ALTER TABLE results ADD COLUMN packing_target REAL;
ALTER TABLE results ADD COLUMN packing_tries TEXT NOT NULL DEFAULT '[]';
