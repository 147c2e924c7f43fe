-- 0007: the Fig. 7 view with φ's spread, the residual and the regimes (0006 created the data).
-- Fig. 7 of the paper: one point per job and study, φ from the stress field (paper rule) against
-- the measured K_φ, with the theory value K(φ) and the residual K_φ − K(φ).
DROP VIEW fig7_points;
CREATE VIEW fig7_points AS
SELECT cj.campaign, cj.job_key, cj.study, cj.parameter, cj.value, cj.replica,
       f.phi_deg, f.phi_spread_deg, f.k_phi, f.k_phi_stderr, f.k_theory,
       f.k_phi - f.k_theory AS k_residual, f.h_a, f.h_b, f.method, f.psi_used
FROM campaign_jobs cj
JOIN fits f ON f.job_key = cj.job_key AND f.method = 'auto'
JOIN jobs j ON j.job_key = cj.job_key AND j.kind = 'penetration';
