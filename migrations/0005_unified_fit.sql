-- 0005: columns of the unified FDR fit (paper eqs 12–16), stored as methods 'unified-printed'
-- (eq 14 as printed) and 'unified-plus-k' (the derivative of eq 12) in `fits`.
ALTER TABLE fits ADD COLUMN k_a REAL;
ALTER TABLE fits ADD COLUMN delta REAL;
ALTER TABLE fits ADD COLUMN h_ss REAL;
ALTER TABLE fits ADD COLUMN rms_residual REAL;
