-- 0016: the blow-up policy of a penetration job (`numerics.on_blowup`, never part of a key:
-- it decides what happens after a failure, not what the run does) and why a job was derived
-- from another (`derived_from` exists since 0001): a job that blew up under `halve-dt` fails,
-- and a job at half its penetration time step takes its place in the same studies.
ALTER TABLE jobs ADD COLUMN on_blowup TEXT NOT NULL DEFAULT 'fail' CHECK (on_blowup IN ('fail', 'halve-dt'));
ALTER TABLE jobs ADD COLUMN derived_reason TEXT;

-- The Fig. 7 view flags a point measured by a derived job (and why it was derived).
DROP VIEW fig7_points;
CREATE VIEW fig7_points AS
SELECT cj.campaign, cj.job_key, cj.study, cj.parameter, cj.value, cj.replica,
       f.phi_deg, f.phi_spread_deg, f.k_phi, f.k_phi_stderr, f.k_theory,
       f.k_phi - f.k_theory AS k_residual, f.h_a, f.h_b, f.method, f.psi_used,
       mc.phi_deg AS phi_mc_deg, mc.phi_spread_deg AS phi_mc_error_deg, mc.k_theory AS k_theory_mc,
       f.k_phi - mc.k_theory AS k_residual_mc, f.fit_hs_min, f.fit_hs_max, f.steady,
       j.derived_from, j.derived_reason
FROM campaign_jobs cj
JOIN fits f ON f.job_key = cj.job_key AND f.method = 'auto'
LEFT JOIN fits mc ON mc.job_key = cj.job_key AND mc.method = 'auto-mc'
JOIN jobs j ON j.job_key = cj.job_key AND j.kind = 'penetration';
