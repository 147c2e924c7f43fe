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
    /// Residual evaluations of the solver over all its solves.
    pub iterations: usize,
    /// Why the last solve stopped (the solver's termination reason, e.g. `Converged`).
    pub termination: String,
    /// Standard errors of the fitted parameters from the covariance s²(JᵀJ)⁻¹ at the solution
    /// (white residuals; `None` for a parameter held fixed).
    pub errors: ParameterErrors,
    /// The error of K with the residuals' correlation (the HAC form of the linear fits, through
    /// the linearised fit's weights); FDR residuals are correlated over several samples, so
    /// this is the one to quote.
    pub k_stderr: Option<f64>,
}

/// One standard error per parameter of [`UnifiedParams`] the fit varies.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ParameterErrors {
    pub h_a: f64,
    pub h_b: f64,
    pub k_a: f64,
    pub delta: f64,
    pub p_start: f64,
    pub k: Option<f64>,
}

/// How K and H̃_ss are tied during the fit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Tie {
    /// K free; H̃_ss = tan(π/4 + φ/2) with φ = φ(K) from the MALT curve (its exact inverse; no
    /// stress φ needed).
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

/// Bounds of the fit: 0 < h̃_A, h̃_A + 10⁻³ < h̃_B < the last depth, 10⁻⁴ < Δ < 0.5.
const MIN_HINGE_GAP: f64 = 1e-3;
const MIN_DELTA: f64 = 1e-4;
const MAX_DELTA: f64 = 0.5;

fn sigmoid(u: f64) -> f64 {
    1.0 / (1.0 + (-u).exp())
}

fn logit(y: f64) -> Option<f64> {
    (y > 0.0 && y < 1.0).then(|| (y / (1.0 - y)).ln())
}

/// The least-squares problem in the solver's coordinates: the bounded parameters through
/// sigmoids (so every trial point is a valid model, which the solver requires: a residual it
/// cannot evaluate ends the minimisation), the others as they are. H̃_ss follows K through
/// its tangent at `h_ss_at` within one solve.
struct UnifiedProblem<'a> {
    h: &'a [f64],
    p: &'a [f64],
    reading: Reading,
    k_fixed: Option<f64>,
    /// H̃_ss(K) ≈ h_ss + h_ss_slope · (K − h_ss_at).
    h_ss: f64,
    h_ss_slope: f64,
    h_ss_at: f64,
    h_max: f64,
    u: nalgebra::DVector<f64>,
    evaluations: std::cell::Cell<usize>,
}

impl UnifiedProblem<'_> {
    fn model(&self, u: &[f64]) -> UnifiedParams {
        let h_a = (self.h_max - MIN_HINGE_GAP) * sigmoid(u[0]);
        let k = self.k_fixed.unwrap_or_else(|| u[5]);
        UnifiedParams {
            h_a,
            h_b: h_a + MIN_HINGE_GAP + (self.h_max - h_a - MIN_HINGE_GAP) * sigmoid(u[1]),
            k_a: u[2],
            delta: MIN_DELTA + (MAX_DELTA - MIN_DELTA) * sigmoid(u[3]),
            p_start: u[4],
            k,
            h_ss: self.h_ss + self.h_ss_slope * (k - self.h_ss_at),
            reading: self.reading,
            clamped: false,
        }
    }

    /// The solver coordinates of a model inside the bounds.
    fn coordinates(&self, q: &UnifiedParams) -> Option<Vec<f64>> {
        let mut u = vec![
            logit(q.h_a / (self.h_max - MIN_HINGE_GAP))?,
            logit((q.h_b - q.h_a - MIN_HINGE_GAP) / (self.h_max - q.h_a - MIN_HINGE_GAP))?,
            q.k_a,
            logit((q.delta - MIN_DELTA) / (MAX_DELTA - MIN_DELTA))?,
            q.p_start,
        ];
        if self.k_fixed.is_none() {
            u.push(q.k);
        }
        Some(u)
    }

    fn residuals_at(&self, model: &UnifiedParams) -> nalgebra::DVector<f64> {
        self.evaluations.set(self.evaluations.get() + 1);
        let curve = model.curve(self.h);
        nalgebra::DVector::from_iterator(self.h.len(), curve.iter().zip(self.p).map(|(m, d)| d - m))
    }
}

impl levenberg_marquardt::LeastSquaresProblem<f64, nalgebra::Dyn, nalgebra::Dyn>
    for UnifiedProblem<'_>
{
    type ResidualStorage = nalgebra::VecStorage<f64, nalgebra::Dyn, nalgebra::U1>;
    type JacobianStorage = nalgebra::VecStorage<f64, nalgebra::Dyn, nalgebra::Dyn>;
    type ParameterStorage = nalgebra::VecStorage<f64, nalgebra::Dyn, nalgebra::U1>;

    fn set_params(&mut self, u: &nalgebra::DVector<f64>) {
        self.u.copy_from(u);
    }
    fn params(&self) -> nalgebra::DVector<f64> {
        self.u.clone()
    }
    fn residuals(&self) -> Option<nalgebra::DVector<f64>> {
        let r = self.residuals_at(&self.model(self.u.as_slice()));
        r.iter().all(|v| v.is_finite()).then_some(r)
    }
    /// Forward differences in the solver's coordinates.
    fn jacobian(&self) -> Option<nalgebra::DMatrix<f64>> {
        let u = self.u.as_slice();
        let base = self.residuals_at(&self.model(u));
        let mut jacobian = nalgebra::DMatrix::zeros(self.h.len(), u.len());
        for j in 0..u.len() {
            let step = 1e-6 * u[j].abs().max(1e-3);
            let mut shifted = u.to_vec();
            shifted[j] += step;
            let r = self.residuals_at(&self.model(&shifted));
            jacobian.set_column(j, &((r - &base) / step));
        }
        jacobian.iter().all(|v| v.is_finite()).then_some(jacobian)
    }
}

/// Jacobian of the residuals in the physical parameters (h̃_A, h̃_B, K_A, Δ, p̃_start[, K]) at
/// an interior solution, by central differences: what the covariance needs.
fn physical_jacobian(problem: &UnifiedProblem, q: &UnifiedParams) -> nalgebra::DMatrix<f64> {
    let free_k = problem.k_fixed.is_none();
    let m = if free_k { 6 } else { 5 };
    let get = |q: &UnifiedParams, j: usize| [q.h_a, q.h_b, q.k_a, q.delta, q.p_start, q.k][j];
    let set = |q: &mut UnifiedParams, j: usize, v: f64| match j {
        0 => q.h_a = v,
        1 => q.h_b = v,
        2 => q.k_a = v,
        3 => q.delta = v,
        4 => q.p_start = v,
        _ => q.k = v,
    };
    let mut jacobian = nalgebra::DMatrix::zeros(problem.h.len(), m);
    for j in 0..m {
        let x = get(q, j);
        let step = 1e-6 * x.abs().max(1e-3);
        let (mut plus, mut minus) = (*q, *q);
        set(&mut plus, j, x + step);
        set(&mut minus, j, x - step);
        let column = (problem.residuals_at(&plus) - problem.residuals_at(&minus)) / (2.0 * step);
        jacobian.set_column(j, &column);
    }
    jacobian
}

/// Fits (h̃_A, h̃_B, K_A, Δ, p̃_start[, K]) with the MINPACK-style Levenberg–Marquardt of the
/// `levenberg-marquardt` crate, starting from `start` (which must lie inside the bounds above).
/// With K free and H̃_ss = H̃_ss(φ(K)) (tie [`Tie::KFree`]), each solve follows H̃_ss through
/// its tangent at the last K (the exact MALT inversion, ≈ 0.5 s each, is too costly for every
/// residual; its slope from ±0.5 % in K), and the tangent is moved to the fitted K until the
/// tangent and the curve agree there to 10⁻¹³ (two or three moves).
/// Returns `None` for fewer than 10 points, a start outside the bounds or a solve that fails.
pub fn fit_unified(
    h: &[f64],
    p: &[f64],
    reading: Reading,
    tie: Tie,
    start: UnifiedParams,
) -> Option<UnifiedFit> {
    let n = h.len();
    if n < 10 || p.len() != n {
        return None;
    }
    let k_fixed = match tie {
        Tie::Phi(phi) => Some(malt::k_of_phi_deg(phi).ok()?),
        Tie::KFree | Tie::KFreeHss(_) => None,
    };
    let h_ss_for = |k: f64| -> Option<f64> {
        Some(match tie {
            Tie::Phi(phi) | Tie::KFreeHss(phi) => h_ss_of_phi_deg(phi),
            Tie::KFree => h_ss_of_phi_deg(malt::phi_of_k_deg(k.clamp(1.0, 1800.0)).ok()?),
        })
    };
    // H̃_ss and its tangent at K (zero slope when H̃_ss does not follow K).
    let tangent = |k: f64| -> Option<(f64, f64)> {
        let value = h_ss_for(k)?;
        if !matches!(tie, Tie::KFree) {
            return Some((value, 0.0));
        }
        let dk = 0.005 * k;
        Some((value, (h_ss_for(k + dk)? - h_ss_for(k - dk)?) / (2.0 * dk)))
    };
    let k_start = k_fixed.unwrap_or(start.k);
    let (h_ss, h_ss_slope) = tangent(k_start)?;
    let mut problem = UnifiedProblem {
        h,
        p,
        reading,
        k_fixed,
        h_ss,
        h_ss_slope,
        h_ss_at: k_start,
        h_max: h[n - 1],
        u: nalgebra::DVector::zeros(0),
        evaluations: std::cell::Cell::new(0),
    };
    problem.u = nalgebra::DVector::from_vec(problem.coordinates(&start)?);
    let solver = levenberg_marquardt::LevenbergMarquardt::new().with_patience(200);
    let mut termination = String::new();
    for _ in 0..50 {
        let (solved, report) = solver.minimize(problem);
        problem = solved;
        termination = format!("{:?}", report.termination);
        if !report.termination.was_successful() {
            return None;
        }
        let fitted = problem.model(problem.u.as_slice());
        let (value, slope) = tangent(fitted.k)?;
        let off_curve = (value - fitted.h_ss).abs();
        problem.h_ss = value;
        problem.h_ss_slope = slope;
        problem.h_ss_at = fitted.k;
        if k_fixed.is_some() || off_curve <= 1e-13 {
            break;
        }
    }
    let params = problem.model(problem.u.as_slice());
    let residuals = problem.residuals_at(&params);
    let cost: f64 = residuals.iter().map(|r| r * r).sum();
    let mean = p.iter().sum::<f64>() / n as f64;
    let sst: f64 = p.iter().map(|v| (v - mean).powi(2)).sum();
    let (errors, k_stderr) = parameter_errors(&problem, &params, residuals.as_slice(), cost);
    Some(UnifiedFit {
        params,
        rms_residual: (cost / n as f64).sqrt(),
        r2: 1.0 - cost / sst.max(1e-300),
        iterations: problem.evaluations.get(),
        termination,
        errors,
        k_stderr,
    })
}

/// Standard errors from the covariance s²(JᵀJ)⁻¹ (s² = SSE/(n − m)), and K's error with the
/// residuals' correlation through the linearised fit's weights (`fdr_fit::hac_variance`).
/// All NaN when JᵀJ is singular (a parameter the data do not constrain).
fn parameter_errors(
    problem: &UnifiedProblem,
    params: &UnifiedParams,
    residuals: &[f64],
    cost: f64,
) -> (ParameterErrors, Option<f64>) {
    let jacobian = physical_jacobian(problem, params);
    let (n, m) = jacobian.shape();
    let jt = jacobian.transpose();
    let Some(inverse) = (&jt * &jacobian).try_inverse() else {
        let nan = f64::NAN;
        let errors = ParameterErrors {
            h_a: nan,
            h_b: nan,
            k_a: nan,
            delta: nan,
            p_start: nan,
            k: (m == 6).then_some(nan),
        };
        return (errors, (m == 6).then_some(nan));
    };
    let s2 = cost / (n as f64 - m as f64).max(1.0);
    let sigma = |j: usize| (s2 * inverse[(j, j)]).max(0.0).sqrt();
    let errors = ParameterErrors {
        h_a: sigma(0),
        h_b: sigma(1),
        k_a: sigma(2),
        delta: sigma(3),
        p_start: sigma(4),
        k: (m == 6).then(|| sigma(5)),
    };
    let k_stderr = (m == 6).then(|| {
        let weights = (inverse.row(5) * &jt).transpose();
        let (variance, _) = super::fdr_fit::hac_variance(weights.as_slice(), residuals, m);
        variance.max(0.0).sqrt()
    });
    (errors, k_stderr)
}
