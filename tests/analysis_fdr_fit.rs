//! The steady-state fit on synthetic FDRs with known K_φ, h̃_A, h̃_B and correlated (AR(1))
//! noise: recovery within the stated errors, and coverage of the ±2σ̂ interval.

use kphi::analysis::fdr_fit::{detect_regimes, fit_line, fit_steady_state};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn normal(rng: &mut ChaCha8Rng) -> f64 {
    // Box–Muller.
    let u1: f64 = rng.gen_range(f64::MIN_POSITIVE..1.0);
    let u2: f64 = rng.gen_range(0.0..1.0);
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

/// AR(1) noise with lag-1 correlation `rho` and marginal standard deviation `sigma`.
fn ar1(rng: &mut ChaCha8Rng, n: usize, rho: f64, sigma: f64) -> Vec<f64> {
    let mut out = Vec::with_capacity(n);
    let mut x = sigma * normal(rng);
    for _ in 0..n {
        out.push(x);
        x = rho * x + sigma * (1.0 - rho * rho).sqrt() * normal(rng);
    }
    out
}

/// Three regimes: steep compression, slow SZ growth, steady slope `k`, continuous.
fn three_regime_curve(h: &[f64], h_a: f64, h_b: f64, k_a: f64, k_b: f64, k: f64) -> Vec<f64> {
    h.iter()
        .map(|&x| {
            if x < h_a {
                k_a * x
            } else if x < h_b {
                k_a * h_a + k_b * (x - h_a)
            } else {
                k_a * h_a + k_b * (h_b - h_a) + k * (x - h_b)
            }
        })
        .collect()
}

#[test]
fn regimes_and_slope_are_recovered_from_a_noisy_three_regime_curve() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let n = 300;
    let h: Vec<f64> = (0..n).map(|i| (i as f64 + 0.5) * 2.5 / n as f64).collect();
    let (h_a, h_b, k) = (0.16, 0.61, 23.0);
    let clean = three_regime_curve(&h, h_a, h_b, 60.0, 5.0, k);
    let noise = ar1(&mut rng, n, 0.8, 0.4);
    let p: Vec<f64> = clean.iter().zip(&noise).map(|(a, b)| a + b).collect();
    let regimes = detect_regimes(&h, &p);
    let (found_a, found_b) = (
        regimes.h_a.expect("h_A detected"),
        regimes.h_b.expect("h_B detected"),
    );
    assert!((found_a - h_a).abs() < 0.06, "h_A {found_a}");
    assert!((found_b - h_b).abs() < 0.06, "h_B {found_b}");
    let fit = fit_steady_state(&h, &p, None).unwrap();
    assert!(
        (fit.line.slope - k).abs() < 2.0 * fit.line.slope_stderr,
        "K {} ± {}",
        fit.line.slope,
        fit.line.slope_stderr
    );
    assert!(
        fit.line.slope_stderr > fit.line.slope_stderr_naive,
        "correlated noise must widen the error"
    );
    // A straight line has no regimes to find.
    let line: Vec<f64> = h
        .iter()
        .zip(ar1(&mut rng, n, 0.8, 0.4))
        .map(|(x, e)| 23.0 * x + e)
        .collect();
    assert_eq!(detect_regimes(&h, &line), Default::default());
    // A user-chosen range is honoured.
    let ranged = fit_steady_state(&h, &p, Some((1.0, 2.0))).unwrap();
    assert_eq!((ranged.h_min, ranged.h_max), (1.0, 2.0));
}

/// precision-notes §4.2: AR(1) noise with a correlation length of 20 samples; 1000 curves (not the
/// note's 200) so the coverage is known to ±1 %, as the estimate sits near the 90 % edge here.
#[test]
fn coverage_holds_for_long_correlations() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let (trials, n, k) = (1000, 200, 23.0);
    let rho = (-1.0f64 / 20.0).exp();
    let h: Vec<f64> = (0..n).map(|i| 0.8 + 1.7 * i as f64 / n as f64).collect();
    let (mut two, mut one) = (0, 0);
    for _ in 0..trials {
        let noise = ar1(&mut rng, n, rho, 0.5);
        let p: Vec<f64> = h.iter().zip(&noise).map(|(x, e)| k * x + 4.0 + e).collect();
        let fit = fit_line(&h, &p).unwrap();
        two += ((fit.slope - k).abs() <= 2.0 * fit.slope_stderr) as usize;
        one += ((fit.slope - k).abs() <= fit.slope_stderr) as usize;
    }
    let (two, one) = (two as f64 / trials as f64, one as f64 / trials as f64);
    println!("correlation length 20: ±2σ̂ {two:.3}, ±1σ̂ {one:.3}");
    assert!((0.90..=0.98).contains(&two), "±2σ̂ coverage {two}");
    assert!((0.60..=0.76).contains(&one), "±1σ̂ coverage {one}");
}

#[test]
fn two_sigma_interval_covers_the_true_slope_at_the_nominal_rate() {
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let trials = 400;
    let n = 200;
    let k = 23.0;
    let h: Vec<f64> = (0..n).map(|i| 0.8 + 1.7 * i as f64 / n as f64).collect();
    let (mut covered, mut covered_naive, mut covered_one) = (0, 0, 0);
    for _ in 0..trials {
        let noise = ar1(&mut rng, n, 0.85, 0.5);
        let p: Vec<f64> = h.iter().zip(&noise).map(|(x, e)| k * x + 4.0 + e).collect();
        let fit = fit_line(&h, &p).unwrap();
        covered += ((fit.slope - k).abs() <= 2.0 * fit.slope_stderr) as usize;
        covered_naive += ((fit.slope - k).abs() <= 2.0 * fit.slope_stderr_naive) as usize;
        covered_one += ((fit.slope - k).abs() <= fit.slope_stderr) as usize;
    }
    let rate = covered as f64 / trials as f64;
    let naive = covered_naive as f64 / trials as f64;
    let one = covered_one as f64 / trials as f64;
    println!("±2σ̂ coverage: {rate:.3} (naive regression error: {naive:.3}); ±1σ̂: {one:.3}");
    assert!((0.60..=0.76).contains(&one), "±1σ̂ coverage {one}");
    assert!((0.90..=0.98).contains(&rate), "coverage {rate}");
    assert!(
        naive < 0.85,
        "the naive error should fail by design, covered {naive}"
    );
}

/// Noise smoother than the sampling (white noise through a Gaussian filter of 3 samples: lag-1
/// correlation 0.97, falling like a Gaussian, as a `reduced` force curve's residuals do at
/// 0.2 mm spacing). Its lag-1 value made the AR(1) branch read ρ ≈ 0.995 and overstate the slope
/// error 3.4× here (2.4–4.7× over filter widths); the 1/e-lag coefficient must keep σ̂ within
/// 0.8–2.2× the slopes' actual scatter (at 66 samples n_eff ≈ 5, where the small-sample factor
/// alone is 1.6× in σ̂), and ±2σ̂ must still cover. Windows: the `reduced` fit's 66 samples, 200.
#[test]
fn smooth_noise_gets_an_error_bar_near_its_scatter() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let width = 3.0f64;
    let half = (5.0 * width) as usize;
    let kernel: Vec<f64> = (0..=2 * half)
        .map(|i| (-0.5 * ((i as f64 - half as f64) / width).powi(2)).exp())
        .collect();
    for n in [66usize, 200] {
        let trials = 300;
        let k = 23.0;
        let h: Vec<f64> = (0..n).map(|i| 0.8 + 0.9 * i as f64 / n as f64).collect();
        let (mut slopes, mut errors, mut covered) = (Vec::new(), Vec::new(), 0);
        for _ in 0..trials {
            let white: Vec<f64> = (0..n + 2 * half).map(|_| normal(&mut rng)).collect();
            let noise: Vec<f64> = (0..n)
                .map(|i| (0..kernel.len()).map(|j| kernel[j] * white[i + j]).sum())
                .collect();
            let p: Vec<f64> = h.iter().zip(&noise).map(|(x, e)| k * x + 4.0 + e).collect();
            let fit = fit_line(&h, &p).unwrap();
            covered += ((fit.slope - k).abs() <= 2.0 * fit.slope_stderr) as usize;
            slopes.push(fit.slope);
            errors.push(fit.slope_stderr);
        }
        let mean = slopes.iter().sum::<f64>() / trials as f64;
        let scatter =
            (slopes.iter().map(|s| (s - mean).powi(2)).sum::<f64>() / (trials as f64 - 1.0)).sqrt();
        let ratio = errors.iter().sum::<f64>() / trials as f64 / scatter;
        let coverage = covered as f64 / trials as f64;
        println!("n = {n}: mean σ̂ / scatter = {ratio:.2}, ±2σ̂ coverage {coverage:.3}");
        assert!((0.8..=2.2).contains(&ratio), "n = {n}: σ̂/scatter {ratio}");
        assert!(coverage >= 0.90, "n = {n}: ±2σ̂ coverage {coverage}");
    }
}
