//! Steady-state fit of the FDR, p̃ = K_φ h̃ + p̃₀, with an error bar that respects correlated noise,
//! and automatic detection of the regime boundaries h̃_A and h̃_B.
//!
//! **Error bar.** DEM force signals are strongly autocorrelated (force chains build and break
//! over many samples), so the naive regression error underestimates the uncertainty. The slope
//! estimator is β̂ − β = Σ wᵢ εᵢ with wᵢ = (xᵢ − x̄)/Sₓₓ, so Var β̂ = Σᵢⱼ wᵢ wⱼ C(i − j). Two
//! estimates of C are used and the larger variance is reported:
//! 1. non-parametric: residual autocovariances up to a window W chosen by Sokal's rule (smallest
//!    W ≥ 5 τ_int(W)), flat kernel, × n/(n − 2) and × n_eff/(n_eff − 3), n_eff = n/(2τ_int);
//! 2. AR(1): C(k) = s² ρᵏ with ρ̂ the coefficient whose ρ̂ᵏ falls to 1/e where the residuals'
//!    autocorrelation does (the lag-1 value when that is already below 1/e), bias-corrected for
//!    trend residuals (ρ̂ + (1 + 4ρ̂)/n at lag 1, (e − 1)ρ̂ times that at the 1/e lag), s² inflated
//!    by (1 + 2τ/n), and the same n_eff factor. For AR(1) noise both lags estimate the same ρ; a
//!    force sampled finer than it varies (lag-1 correlation 0.9–0.93 at `reduced` scale, falling
//!    like a Gaussian, not like 0.93ᵏ) read ρ ≈ 0.995 from lag 1 and overstated the slope error
//!    2–5× — on five `reduced` seeds 2.8× their scatter (`tests/analysis_fdr_fit.rs`).
//!
//! Short correlated series underestimate their own correlation; without these corrections the
//! ±2σ̂ interval covers the true slope in only ~85 % of AR(1) trials at ρ = 0.85, n = 200
//! (`tests/analysis_fdr_fit.rs` checks 90–98 %).
//!
//! **Regimes.** A continuous three-segment piecewise-linear model (hinges at h̃_A < h̃_B) is fitted
//! by exhaustive search over candidate hinge pairs; each candidate is a 4-parameter linear least
//! squares. The boundaries are reported when the slope changes at both hinges exceed three of
//! their correlation-corrected standard errors; otherwise "not detected". The automatic K_φ fit
//! uses h̃ ≥ h̃_B when detected, else h̃ ≥ 0.8 (the paper's h̃_B ≈ 0.61 plus a margin).

/// Result of a straight-line fit with correlated-noise error.
#[derive(Clone, Debug, PartialEq)]
pub struct LineFit {
    pub slope: f64,
    pub intercept: f64,
    pub slope_stderr: f64,
    pub slope_stderr_naive: f64,
    pub r2: f64,
    pub n: usize,
    /// Integrated autocorrelation time of the residuals, in samples.
    pub tau_int: f64,
}

/// Ordinary least squares of `y` on `x` with the HAC slope error described above.
pub fn fit_line(x: &[f64], y: &[f64]) -> Option<LineFit> {
    let n = x.len();
    if n < 4 || y.len() != n {
        return None;
    }
    let nf = n as f64;
    let mean_x = x.iter().sum::<f64>() / nf;
    let mean_y = y.iter().sum::<f64>() / nf;
    let sxx: f64 = x.iter().map(|v| (v - mean_x).powi(2)).sum();
    if sxx <= 0.0 {
        return None;
    }
    let sxy: f64 = x
        .iter()
        .zip(y)
        .map(|(a, b)| (a - mean_x) * (b - mean_y))
        .sum();
    let slope = sxy / sxx;
    let intercept = mean_y - slope * mean_x;
    let residuals: Vec<f64> = x
        .iter()
        .zip(y)
        .map(|(a, b)| b - (intercept + slope * a))
        .collect();
    let sse: f64 = residuals.iter().map(|r| r * r).sum();
    let sst: f64 = y.iter().map(|b| (b - mean_y).powi(2)).sum();
    let r2 = if sst > 0.0 { 1.0 - sse / sst } else { 1.0 };
    let naive = (sse / (nf - 2.0) / sxx).sqrt();
    let (variance, tau_int) = hac_slope_variance(x, &residuals, mean_x, sxx);
    Some(LineFit {
        slope,
        intercept,
        slope_stderr: variance.max(naive * naive).sqrt(),
        slope_stderr_naive: naive,
        r2,
        n,
        tau_int,
    })
}

/// Autocovariance of `e` at lag k, normalised by n.
fn autocovariance(e: &[f64], k: usize) -> f64 {
    let n = e.len();
    if k >= n {
        return 0.0;
    }
    (0..n - k).map(|i| e[i] * e[i + k]).sum::<f64>() / n as f64
}

/// Sokal-window integrated autocorrelation time of a series and the window used.
pub fn integrated_autocorrelation(e: &[f64]) -> (f64, usize) {
    let n = e.len();
    let c0 = autocovariance(e, 0);
    if c0 <= 0.0 {
        return (0.5, 0);
    }
    let mut tau = 0.5;
    let max_window = (n / 3).max(1);
    for w in 1..=max_window {
        tau += autocovariance(e, w) / c0;
        if (w as f64) >= 5.0 * tau.max(0.5) {
            return (tau.max(0.5), w);
        }
    }
    (tau.max(0.5), max_window)
}

/// The AR(1) coefficient of the residuals `e`, bias-corrected for a fitted trend. When the lag-1
/// autocorrelation r₁ is above 1/e, ρ̂ = exp(−1/ℓ) with ℓ the lag where the autocorrelation falls
/// to 1/e (linearly interpolated): for AR(1) noise the lag-1 estimate's target, for noise smoother
/// than the sampling far below r₁. Trend residuals bias every r_k low by about B(1 − r_k), which
/// moves the lag-1 estimate by B(1 − ρ) ≈ (1 + 4ρ)/n and, through the slope of ρᵏ at its 1/e
/// crossing, the 1/e estimate by (e − 1)ρ times that; each is corrected by its own amount. At
/// r₁ ≤ 1/e (white and weakly correlated noise) the lag-1 estimate is used, as before. Returns
/// 1 when the autocorrelation stays above 1/e over the Sokal range (the caller's clamp applies).
fn ar1_coefficient(e: &[f64], c0: f64) -> f64 {
    let nf = e.len() as f64;
    let threshold = (-1.0f64).exp();
    let first = autocovariance(e, 1) / c0;
    if first <= threshold {
        return first + (1.0 + 4.0 * first) / nf;
    }
    let mut previous = first;
    for k in 2..=(e.len() / 3).max(2) {
        let current = autocovariance(e, k) / c0;
        if current <= threshold {
            let lag = (k - 1) as f64 + (previous - threshold) / (previous - current);
            let rho = (-1.0 / lag).exp();
            return rho + (std::f64::consts::E - 1.0) * rho * (1.0 + 4.0 * rho) / nf;
        }
        previous = current;
    }
    1.0
}

/// Small-sample factor n_eff/(n_eff − 3) for n_eff = n/(2τ) (floored at 4 samples): one more
/// than the t distribution's ν/(ν − 2), for the estimated correlation time (calibrated so ±2σ̂
/// covers 90–98 % from n_eff ≈ 5 to 16, `tests/analysis_fdr_fit.rs`).
fn effective_dof_factor(n: usize, tau: f64) -> f64 {
    let n_eff = (n as f64 / (2.0 * tau)).max(4.0);
    n_eff / (n_eff - 3.0)
}

fn hac_slope_variance(x: &[f64], residuals: &[f64], mean_x: f64, sxx: f64) -> (f64, f64) {
    let weights: Vec<f64> = x.iter().map(|v| (v - mean_x) / sxx).collect();
    hac_variance(&weights, residuals, 2)
}

/// Variance of an estimate that is, to first order, the weighted sum Σ wᵢ eᵢ of correlated
/// residuals (the OLS slope; a nonlinear fit's parameter through its linearisation, whose
/// weights are a row of (JᵀJ)⁻¹Jᵀ), for a fit of `parameters` parameters: the larger of a
/// Sokal-window sum of autocovariances and an AR(1) model of the residuals, each with the
/// small-sample factor above; and the correlation time used, in samples.
pub fn hac_variance(weights: &[f64], residuals: &[f64], parameters: usize) -> (f64, f64) {
    let n = weights.len();
    let nf = n as f64;
    let dof = nf - parameters as f64;
    let (tau, window) = integrated_autocorrelation(residuals);
    let c0 = autocovariance(residuals, 0);
    let mut flat = weights.iter().map(|w| w * w).sum::<f64>() * c0;
    for k in 1..=window {
        let cross: f64 = (0..n - k).map(|i| weights[i] * weights[i + k]).sum();
        flat += 2.0 * autocovariance(residuals, k) * cross;
    }
    let flat = flat * nf / dof * effective_dof_factor(n, tau);

    let rho = if c0 > 0.0 {
        ar1_coefficient(residuals, c0)
    } else {
        1.0 / nf
    }
    .clamp(0.0, 0.995);
    let tau_ar = 0.5 * (1.0 + rho) / (1.0 - rho);
    // Σᵢⱼ wᵢ wⱼ ρ^|i−j| in O(n) with forward and backward filters.
    let mut forward = vec![0.0; n];
    let mut backward = vec![0.0; n];
    for i in 0..n {
        forward[i] = weights[i] + if i > 0 { rho * forward[i - 1] } else { 0.0 };
    }
    for i in (0..n).rev() {
        backward[i] = weights[i]
            + if i + 1 < n {
                rho * backward[i + 1]
            } else {
                0.0
            };
    }
    let quadratic: f64 = (0..n)
        .map(|i| weights[i] * (forward[i] + backward[i] - weights[i]))
        .sum();
    let ar1 =
        quadratic * c0 * nf / dof * (1.0 + 2.0 * tau_ar / nf) * effective_dof_factor(n, tau_ar);
    (flat.max(ar1), tau.max(tau_ar))
}

/// Detected regime boundaries (None = not detected).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Regimes {
    pub h_a: Option<f64>,
    pub h_b: Option<f64>,
}

/// Search bounds of the hinges: the paper finds h̃_A ≈ 0.16 and h̃_B ≈ 0.6–0.7; a late hinge
/// is more likely the floor or the container than the end of stagnant-zone growth.
pub const MAX_H_A: f64 = 0.6;
pub const MAX_H_B: f64 = 1.5;

/// Solves the small normal equations of a linear least-squares problem; returns the SSE.
fn least_squares_sse(rows: &[[f64; 4]], y: &[f64]) -> Option<(f64, [f64; 4])> {
    let mut ata = nalgebra::Matrix4::<f64>::zeros();
    let mut aty = nalgebra::Vector4::<f64>::zeros();
    for (r, &t) in rows.iter().zip(y) {
        let v = nalgebra::Vector4::new(r[0], r[1], r[2], r[3]);
        ata += v * v.transpose();
        aty += v * t;
    }
    let solution = ata.cholesky()?.solve(&aty);
    let sse = rows
        .iter()
        .zip(y)
        .map(|(r, &t)| {
            let fit =
                r[0] * solution[0] + r[1] * solution[1] + r[2] * solution[2] + r[3] * solution[3];
            (t - fit).powi(2)
        })
        .sum();
    Some((sse, [solution[0], solution[1], solution[2], solution[3]]))
}

/// Finds h̃_A and h̃_B by the continuous three-segment fit (see the module docs).
pub fn detect_regimes(h: &[f64], p: &[f64]) -> Regimes {
    let n = h.len();
    if n < 24 {
        return Regimes::default();
    }
    let h_max = h[n - 1];
    let candidates: Vec<f64> = (1..60)
        .map(|k| h[0] + (h_max - h[0]) * k as f64 / 60.0)
        .collect();
    let min_points = 4usize;
    let mut best: Option<(f64, f64, f64, [f64; 4])> = None;
    for (ia, &ha) in candidates.iter().enumerate() {
        if ha > MAX_H_A {
            break;
        }
        for &hb in &candidates[ia + 1..] {
            if hb > MAX_H_B {
                break;
            }
            let left = h.iter().filter(|&&v| v < ha).count();
            let middle = h.iter().filter(|&&v| v >= ha && v < hb).count();
            let right = n - left - middle;
            if left < min_points || middle < min_points || right < (3 * n) / 10 {
                continue;
            }
            let rows: Vec<[f64; 4]> = h
                .iter()
                .map(|&v| [1.0, v, (v - ha).max(0.0), (v - hb).max(0.0)])
                .collect();
            if let Some((sse, coef)) = least_squares_sse(&rows, p) {
                if best.as_ref().is_none_or(|b| sse < b.0) {
                    best = Some((sse, ha, hb, coef));
                }
            }
        }
    }
    let Some((sse, ha, hb, coef)) = best else {
        return Regimes::default();
    };
    // Significance of the two slope changes, with the residuals' correlation time.
    let rows: Vec<[f64; 4]> = h
        .iter()
        .map(|&v| [1.0, v, (v - ha).max(0.0), (v - hb).max(0.0)])
        .collect();
    let residuals: Vec<f64> = rows
        .iter()
        .zip(p)
        .map(|(r, &t)| t - (r[0] * coef[0] + r[1] * coef[1] + r[2] * coef[2] + r[3] * coef[3]))
        .collect();
    let (tau, _) = integrated_autocorrelation(&residuals);
    let sigma2 = sse / (n as f64 - 4.0) * (2.0 * tau).max(1.0);
    let mut ata = nalgebra::Matrix4::<f64>::zeros();
    for r in &rows {
        let v = nalgebra::Vector4::new(r[0], r[1], r[2], r[3]);
        ata += v * v.transpose();
    }
    let Some(inverse) = ata.try_inverse() else {
        return Regimes::default();
    };
    let z_a = coef[2].abs() / (sigma2 * inverse[(2, 2)]).sqrt();
    let z_b = coef[3].abs() / (sigma2 * inverse[(3, 3)]).sqrt();
    if z_a > 3.0 && z_b > 3.0 {
        Regimes {
            h_a: Some(ha),
            h_b: Some(hb),
        }
    } else {
        Regimes::default()
    }
}

/// How far (in R) outside a window's edge a sample still counts as on it. The profile's windows
/// step by 0.1 R over samples 1/75 R apart, so every other edge falls on a sample, whose
/// membership rounding alone decided: one ulp of h_s (a CSV round trip, a different offset)
/// flipped a `reduced` job's regime C between "from h_s = 0.98" and "not reached".
pub const WINDOW_EDGE_TOLERANCE: f64 = 1e-9;

/// Whether `x` lies in [lo, hi], a sample on either edge (to [`WINDOW_EDGE_TOLERANCE`]) included.
pub fn within(x: f64, lo: f64, hi: f64) -> bool {
    x >= lo - WINDOW_EDGE_TOLERANCE && x <= hi + WINDOW_EDGE_TOLERANCE
}

/// The automatic steady-state fit: regimes, then the line over regime C.
#[derive(Clone, Debug, PartialEq)]
pub struct SteadyFit {
    pub line: LineFit,
    pub regimes: Regimes,
    pub h_min: f64,
    pub h_max: f64,
}

/// Fallback start of the steady regime when h̃_B is not detected.
pub const FALLBACK_STEADY_START: f64 = 0.8;

pub fn fit_steady_state(h: &[f64], p: &[f64], range: Option<(f64, f64)>) -> Option<SteadyFit> {
    let regimes = detect_regimes(h, p);
    let h_end = h.last().copied()?;
    let (h_min, h_max) = match range {
        Some(r) => r,
        None => (
            regimes
                .h_b
                .unwrap_or(FALLBACK_STEADY_START)
                .min(0.7 * h_end),
            h_end,
        ),
    };
    let (x, y): (Vec<f64>, Vec<f64>) = h
        .iter()
        .zip(p)
        .filter(|(v, _)| within(**v, h_min, h_max))
        .map(|(a, b)| (*a, *b))
        .unzip();
    let line = fit_line(&x, &y)?;
    Some(SteadyFit {
        line,
        regimes,
        h_min,
        h_max,
    })
}
