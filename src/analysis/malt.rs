//! The modified Archimedes' law theory (MALT) curve K_φ(φ), paper eqs 10–11, with every length
//! in units of the intruder radius (R = 1), and its inverse φ(K).
//!
//! ```text
//! K_φ = 2(1 + sin φ)/(1 − sin φ) · e^{π tan φ} · ∫₀¹ η A(η, φ) dη
//! A   = (r₁^{1+tan²β} / (r₂^{2 tan²β} r₃))^{sin φ} · e^{sin φ tan β Z(η, φ)}
//! β = π/4 − φ/2,  r₁ = 1 + 2(1−η) e^{(π/2) tan φ}/tan β,  r₂ = 1 + (1−η) e^{(π/2) tan φ}/tan β,  r₃ = η
//! Z = ∫₀^{π/2} −(1−η) e^{θ tan φ} cos(θ + β) / (cos φ [sin β + (1−η) e^{θ tan φ} sin(θ − β)]) dθ
//! ```
//!
//! Transcribed from Feng, Blumenfeld & Liu (2019), not re-derived from Kang et al. (2018); the
//! 1e-9 is precision, not accuracy of the theory.
//!
//! Numerics: as η → 0 the bracket of Z tends to η sin β at θ = 0, so Z → −∞ like ln η while
//! r₃^{−sin φ} → ∞: A stays finite (A(0, 27°) = 3.549252328270). A is evaluated in logarithms, the
//! bracket is rewritten without cancellation,
//! sin β [η e^{θt} cos θ − expm1(θt) cos θ + 2 sin²(θ/2)] + (1−η) e^{θt} cos β sin θ (t = tan φ),
//! and both integrals use tanh–sinh quadrature that knows θ, η and 1 − η to full precision.

use super::quadrature::tanh_sinh;

/// Largest φ the curve is tabulated and inverted over.
pub const MAX_PHI_DEG: f64 = 50.0;

const TOLERANCE: f64 = 1e-14;

/// ln A(η, φ) for η in (0, 1]; `eta` and `one_minus_eta` are both given to full precision.
fn log_a(eta: f64, one_minus_eta: f64, phi: f64) -> f64 {
    let beta = std::f64::consts::FRAC_PI_4 - 0.5 * phi;
    let (sin_phi, cos_phi) = phi.sin_cos();
    let t = phi.tan();
    let (sin_b, cos_b) = beta.sin_cos();
    let tan_b = sin_b / cos_b;
    let growth = (std::f64::consts::FRAC_PI_2 * t).exp() / tan_b;
    let r1 = 1.0 + 2.0 * one_minus_eta * growth;
    let r2 = 1.0 + one_minus_eta * growth;
    let z = tanh_sinh(
        |theta, to_end| {
            // θ near π/2 is harmless; θ near 0 needs the cancellation-free bracket.
            let _ = to_end;
            let e = (theta * t).exp();
            let (sin_t, cos_t) = theta.sin_cos();
            let half = (0.5 * theta).sin();
            let bracket = sin_b
                * (eta * e * cos_t - (theta * t).exp_m1() * cos_t + 2.0 * half * half)
                + one_minus_eta * e * cos_b * sin_t;
            let numerator = -one_minus_eta * e * (theta + beta).cos();
            numerator / (cos_phi * bracket)
        },
        0.0,
        std::f64::consts::FRAC_PI_2,
        TOLERANCE,
    )
    .0;
    sin_phi
        * ((1.0 + tan_b * tan_b) * r1.ln() - 2.0 * tan_b * tan_b * r2.ln() - eta.ln() + tan_b * z)
}

/// A(η, φ) (exposed for tests of the η → 0 limit).
pub fn a_function(eta: f64, phi_rad: f64) -> f64 {
    log_a(eta, 1.0 - eta, phi_rad).exp()
}

/// K_φ(φ) for φ in radians, φ ∈ [0, 50°].
pub fn k_of_phi(phi_rad: f64) -> f64 {
    if phi_rad == 0.0 {
        return 1.0;
    }
    let sin_phi = phi_rad.sin();
    let prefactor =
        2.0 * (1.0 + sin_phi) / (1.0 - sin_phi) * (std::f64::consts::PI * phi_rad.tan()).exp();
    let integral = tanh_sinh(
        |eta, one_minus| eta * log_a(eta, one_minus, phi_rad).exp(),
        0.0,
        1.0,
        TOLERANCE,
    )
    .0;
    prefactor * integral
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum TheoryError {
    #[error("K = {value} is outside the range of the MALT curve [1, {max:.4}] (φ from 0° to {MAX_PHI_DEG}°)")]
    KOutOfRange { value: f64, max: f64 },
    #[error("φ = {value}° is outside [0°, {MAX_PHI_DEG}°]")]
    PhiOutOfRange { value: f64 },
}

pub fn k_of_phi_deg(phi_deg: f64) -> Result<f64, TheoryError> {
    if !(0.0..=MAX_PHI_DEG).contains(&phi_deg) {
        return Err(TheoryError::PhiOutOfRange { value: phi_deg });
    }
    Ok(k_of_phi(phi_deg.to_radians()))
}

/// φ(K) in degrees: bracketed secant–bisection (Illinois) on the monotone K(φ), to
/// |Δφ| ≤ 1e-12 rad.
pub fn phi_of_k_deg(k: f64) -> Result<f64, TheoryError> {
    let max_phi = MAX_PHI_DEG.to_radians();
    static K_MAX: std::sync::OnceLock<f64> = std::sync::OnceLock::new();
    let k_max = *K_MAX.get_or_init(|| k_of_phi(max_phi));
    if !(1.0..=k_max).contains(&k) || !k.is_finite() {
        return Err(TheoryError::KOutOfRange {
            value: k,
            max: k_max,
        });
    }
    if k == 1.0 {
        return Ok(0.0);
    }
    // Work with ln K, nearly linear in φ.
    let target = k.ln();
    let (mut lo, mut hi) = (0.0f64, max_phi);
    let (mut f_lo, mut f_hi) = (-target, k_max.ln() - target);
    let mut side = 0i32;
    let mut phi = 0.5 * (lo + hi);
    for _ in 0..200 {
        phi = (lo * f_hi - hi * f_lo) / (f_hi - f_lo);
        if !(phi > lo && phi < hi) {
            phi = 0.5 * (lo + hi);
        }
        let f = k_of_phi(phi).ln() - target;
        if f == 0.0 || (hi - lo) < 1e-13 {
            break;
        }
        if f * f_hi > 0.0 {
            hi = phi;
            f_hi = f;
            if side == -1 {
                f_lo *= 0.5;
            }
            side = -1;
        } else {
            lo = phi;
            f_lo = f;
            if side == 1 {
                f_hi *= 0.5;
            }
            side = 1;
        }
        if (hi - lo).abs() < 1e-13 {
            break;
        }
    }
    Ok(phi.to_degrees())
}
