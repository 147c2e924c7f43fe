-- 0014: the unified fit's parameter errors and its solver's termination (House issue: the fit
-- moved to the `levenberg-marquardt` crate). Standard errors from s²(JᵀJ)⁻¹ at the solution
-- (white residuals); `k_phi_stderr` of a unified fit is K's error with the residuals'
-- correlation (the linear fits' HAC form), `k_phi_stderr_naive` the white one. Empty for the
-- linear fits and for rows written before this migration.
ALTER TABLE fits ADD COLUMN h_a_stderr REAL;
ALTER TABLE fits ADD COLUMN h_b_stderr REAL;
ALTER TABLE fits ADD COLUMN k_a_stderr REAL;
ALTER TABLE fits ADD COLUMN delta_stderr REAL;
ALTER TABLE fits ADD COLUMN p0_stderr REAL;
ALTER TABLE fits ADD COLUMN termination TEXT;
