"""Compare two kphi databases table by table (job keys, FDR samples, fits, results, beds, φ
estimates, field summaries). Floats compare exactly: "identical" means bit for bit.

Usage: python3 results/tools/compare_campaigns.py BEFORE.sqlite AFTER.sqlite
"""
import sqlite3, sys
a = sqlite3.connect(sys.argv[1]); b = sqlite3.connect(sys.argv[2])
def rows(c, q): return c.execute(q).fetchall()
qs = {
 'jobs': "SELECT job_key, kind, bed_key, params_json, state FROM jobs ORDER BY job_key",
 'fdr': "SELECT job_key, sample, depth_m, force_n, h, p, force_bottom_n, force_side_n, force_rim_n, force_lateral_n, steps FROM fdr_samples ORDER BY job_key, sample",
 'fits': "SELECT job_key, method, k_phi, k_phi_stderr, k_phi_stderr_naive, p0, r2, h_a, h_b, fit_h_min, fit_h_max, n_points, correlation_length, phi_deg, phi_spread_deg, k_theory, psi_used, k_a, delta, h_ss, rms_residual FROM fits ORDER BY job_key, method",
 'results': "SELECT job_key, grains, surface_height_m, intruder_start_m, psi_global, psi_core, steps, particle_steps, max_overlap_fraction FROM results ORDER BY job_key",
 'beds': "SELECT bed_key, grains, surface_height_m, psi_core, steps FROM beds ORDER BY bed_key",
 'phi_estimates': "SELECT job_key, estimator, threshold, window, phi_deg, spread_deg, frames FROM phi_estimates ORDER BY 1,2,3,4",
 'field_summaries': "SELECT * FROM field_summaries ORDER BY 1,2,3",
}
ok = True
for name, q in qs.items():
    ra, rb = rows(a, q), rows(b, q)
    same = ra == rb
    ok &= same
    print(f"{name:16s} rows {len(ra):6d} vs {len(rb):6d}  {'identical' if same else 'DIFFER'}")
print("ALL IDENTICAL" if ok else "DIFFERENCES FOUND")
