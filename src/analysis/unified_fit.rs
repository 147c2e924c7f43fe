//! The unified FDR model of the paper (eqs 12–16) and its nonlinear least-squares fit.
//!
//! ```text
//! H̃(h̃)  = H̃_ss [1 − exp(−((h̃ − h̃_A)/(h̃_B − h̃_A))²)]                              (13)
//! f(h̃)  = 2 K H̃_ss (h̃ − h̃_A) e^{−((h̃−h̃_A)/(h̃_B−h̃_A))²} / (3 (h̃_B − h̃_A)²)        (14, printed)
//! G(a, b, h̃₀, Δ) = (b + a)/2 + (b − a)/2 · tanh((h̃ − h̃₀)/Δ)                          (15)
//! dp̃/dh̃ = G(K_A, f, h̃_A, Δ) for h̃ < h̃_m = (h̃_A + h̃_B)/2, else G(f, K, h̃_B, Δ)        (16)
//! p̃(h̃)  = p̃_start + ∫₀^h̃ dp̃/dh̃
//! ```
//!
//! Eq 14 as printed is K·dH̃/dh̃/3 alone; differentiating eq 12, p̃ = K (V/(πR³) + h̃) with
//! V = πR³H̃/3, gives f + K. The paper's description of regime B ("much lower than either A or C")
//! matches the printed form, so that is what it fitted; both readings are implemented
//! ([`Reading`]) and fitted, and the residuals say which describes a DEM curve better. The
//! `clamped` variant sets f = 0 below h̃_A. Reference curves: shared/reference/
//! fdr_unified_reference.csv (tests reproduce them to 1e-12 in p̃).

use super::malt;
use super::quadrature::gauss_legendre_24;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reading {
    /// Eq 14 as printed: f.
    Printed,
    /// What eq 12 implies: f + K.
    PlusK,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UnifiedParams {
    pub h_a: f64,
    pub h_b: f64,
    pub k_a: f64,
    pub k: f64,
    pub delta: f64,
    pub h_ss: f64,
    pub p_start: f64,
    pub reading: Reading,
    /// f = 0 below h̃_A.
    pub clamped: bool,
}

impl UnifiedParams {
    fn f(&self, h: f64) -> f64 {
        if self.clamped && h < self.h_a {
            return if self.reading == Reading::PlusK {
                self.k
            } else {
                0.0
            };
        }
        let width = self.h_b - self.h_a;
        let x = (h - self.h_a) / width;
        let core =
            2.0 * self.k * self.h_ss * (h - self.h_a) * (-x * x).exp() / (3.0 * width * width);
        match self.reading {
            Reading::Printed => core,
            Reading::PlusK => core + self.k,
        }
    }

    /// dp̃/dh̃ (eq 16).
    pub fn slope(&self, h: f64) -> f64 {
        let g = |a: f64, b: f64, h0: f64| {
            0.5 * (b + a) + 0.5 * (b - a) * ((h - h0) / self.delta).tanh()
        };
        let f = self.f(h);
        if h < 0.5 * (self.h_a + self.h_b) {
            g(self.k_a, f, self.h_a)
        } else {
            g(f, self.k, self.h_b)
        }
    }

    /// p̃ at every h̃ of `grid` (ascending, from ≥ 0): the slope integrated cell by cell, with
    /// breakpoints at h̃_A, h̃_m and h̃_B.
    pub fn curve(&self, grid: &[f64]) -> Vec<f64> {
        let h_m = 0.5 * (self.h_a + self.h_b);
        let mut breaks = [self.h_a, h_m, self.h_b];
        breaks.sort_by(|a, b| a.partial_cmp(b).unwrap());
        let mut out = Vec::with_capacity(grid.len());
        let mut p = self.p_start;
        let mut at = 0.0;
        for &h in grid {
            let mut lo = at;
            for &b in breaks.iter().filter(|&&b| b > at && b < h) {
                p += integrate(self, lo, b);
                lo = b;
            }
            p += integrate(self, lo, h);
            at = h;
            out.push(p);
        }
        out
    }
}

/// The slope is smooth between breakpoints (its tanh steps have width Δ ≈ 0.02, the FDR grid
/// 0.005), so 24-point Gauss–Legendre per piece is exact to rounding; pieces longer than 0.01
/// are split.
fn integrate(model: &UnifiedParams, a: f64, b: f64) -> f64 {
    if b <= a {
        return 0.0;
    }
    let pieces = ((b - a) / 0.01).ceil().max(1.0) as usize;
    let width = (b - a) / pieces as f64;
    (0..pieces)
        .map(|k| {
            gauss_legendre_24(
                |x| model.slope(x),
                a + k as f64 * width,
                a + (k + 1) as f64 * width,
            )
        })
        .sum()
}

/// Result of a unified fit.
#[derive(Clone, Debug, PartialEq)]
pub struct UnifiedFit {
    pub params: UnifiedParams,
    pub rms_residual: f64,
    pub r2: f64,
    pub iterations: usize,
}

/// How K and H̃_ss are tied during the fit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Tie {
    /// K free; H̃_ss = tan(π/4 + φ/2) with φ = φ(K) from the MALT curve (tabulated inverse, to
    /// 1e-4°; no stress φ needed).
    KFree,
    /// K = K(φ) and H̃_ss = tan(π/4 + φ/2) for a given φ (degrees), e.g. from the stress field.
    Phi(f64),
    /// K free; H̃_ss = tan(π/4 + φ/2) for a given φ (degrees): the default when the stress field
    /// gave φ.
    KFreeHss(f64),
}

fn h_ss_of_phi_deg(phi_deg: f64) -> f64 {
    (std::f64::consts::FRAC_PI_4 + 0.5 * phi_deg.to_radians()).tan()
}

/// Fits (h̃_A, h̃_B, K_A, Δ, p̃_start[, K]) by Levenberg–Marquardt with a finite-difference
/// Jacobian, starting from `start`.
pub fn fit_unified(
    h: &[f64],
    p: &[f64],
    reading: Reading,
    tie: Tie,
    start: UnifiedParams,
) -> Option<UnifiedFit> {
    let n = h.len();
    if n < 10 {
        return None;
    }
    let k_fixed = match tie {
        Tie::Phi(phi) => Some(malt::k_of_phi_deg(phi).ok()?),
        Tie::KFree | Tie::KFreeHss(_) => None,
    };
    let h_max = h[n - 1];
    // With K free, H̃_ss follows φ(K); the MALT inversion is costly, so H̃_ss is refreshed once
    // per iteration (the fixed point is self-consistent at convergence).
    let h_ss_for = |k: f64| -> Option<f64> {
        Some(match tie {
            Tie::Phi(phi) | Tie::KFreeHss(phi) => h_ss_of_phi_deg(phi),
            Tie::KFree => h_ss_of_phi_deg(malt::phi_of_k_deg_fast(k.clamp(1.0, 1800.0)).ok()?),
        })
    };
    let h_ss_now = std::cell::Cell::new(h_ss_for(k_fixed.unwrap_or(start.k))?);
    let k_of_h_ss = std::cell::Cell::new(k_fixed.unwrap_or(start.k));
    let build = |x: &[f64]| -> Option<UnifiedParams> {
        let k = k_fixed.unwrap_or_else(|| x[5]);
        let h_ss = h_ss_now.get();
        let params = UnifiedParams {
            h_a: x[0],
            h_b: x[1],
            k_a: x[2],
            delta: x[3],
            p_start: x[4],
            k,
            h_ss,
            reading,
            clamped: false,
        };
        (params.h_a > 0.0
            && params.h_b > params.h_a + 1e-3
            && params.h_b < h_max
            && params.delta > 1e-4
            && params.delta < 0.5)
            .then_some(params)
    };
    let residuals = |x: &[f64]| -> Option<Vec<f64>> {
        let model = build(x)?;
        Some(model.curve(h).iter().zip(p).map(|(m, d)| d - m).collect())
    };
    let mut x = vec![start.h_a, start.h_b, start.k_a, start.delta, start.p_start];
    if k_fixed.is_none() {
        x.push(start.k);
    }
    let m = x.len();
    let sse = |r: &[f64]| r.iter().map(|v| v * v).sum::<f64>();
    let mut r = residuals(&x)?;
    let mut cost = sse(&r);
    let mut lambda = 1e-3;
    let mut iterations = 0;
    for _ in 0..200 {
        iterations += 1;
        let mut h_ss_moved = false;
        if k_fixed.is_none() && (x[5] - k_of_h_ss.get()).abs() > 1e-10 * x[5].abs() {
            let refreshed = h_ss_for(x[5])?;
            k_of_h_ss.set(x[5]);
            h_ss_moved = (refreshed - h_ss_now.get()).abs() > 1e-13;
            if h_ss_moved {
                h_ss_now.set(refreshed);
                r = residuals(&x)?;
                cost = sse(&r);
            }
        }
        // Jacobian of the model (= −∂r/∂x) by forward differences.
        let mut jac = nalgebra::DMatrix::<f64>::zeros(n, m);
        for j in 0..m {
            let step = 1e-6 * x[j].abs().max(1e-3);
            let mut xp = x.clone();
            xp[j] += step;
            let rp = match residuals(&xp) {
                Some(v) => v,
                None => {
                    xp[j] = x[j] - step;
                    let rm = residuals(&xp)?;
                    for i in 0..n {
                        jac[(i, j)] = (r[i] - rm[i]) / step;
                    }
                    continue;
                }
            };
            for i in 0..n {
                jac[(i, j)] = (r[i] - rp[i]) / step;
            }
        }
        let jt = jac.transpose();
        let jtj = &jt * &jac;
        let rv = nalgebra::DVector::from_vec(r.clone());
        let jtr = &jt * rv;
        let mut improved = false;
        for _ in 0..20 {
            let mut a = jtj.clone();
            for d in 0..m {
                a[(d, d)] += lambda * jtj[(d, d)].max(1e-12);
            }
            let Some(delta) = a.lu().solve(&jtr) else {
                lambda *= 10.0;
                continue;
            };
            let candidate: Vec<f64> = x.iter().zip(delta.iter()).map(|(a, b)| a + b).collect();
            if let Some(rc) = residuals(&candidate) {
                let c = sse(&rc);
                if c < cost {
                    let relative = (cost - c) / cost.max(1e-300);
                    x = candidate;
                    r = rc;
                    cost = c;
                    lambda = (lambda * 0.3).max(1e-12);
                    improved = relative > 1e-15;
                    break;
                }
            }
            lambda *= 10.0;
        }
        if (!improved && !h_ss_moved) || cost < 1e-28 {
            break;
        }
    }
    let params = build(&x)?;
    let mean = p.iter().sum::<f64>() / n as f64;
    let sst: f64 = p.iter().map(|v| (v - mean).powi(2)).sum();
    Some(UnifiedFit {
        params,
        rms_residual: (cost / n as f64).sqrt(),
        r2: 1.0 - cost / sst.max(1e-300),
        iterations,
    })
}
