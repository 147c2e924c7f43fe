//! The unified FDR model (eqs 12–16) against independent reference curves for both readings of
//! eq 14 (with and without the clamp below h̃_A), and its fit.

use kphi::analysis::unified_fit::{fit_unified, Reading, Tie, UnifiedParams};

struct Reference {
    columns: Vec<String>,
    rows: Vec<Vec<f64>>,
}

fn reference() -> Reference {
    let text = std::fs::read_to_string("tests/data/theory/fdr_unified_reference.csv").unwrap();
    let mut lines = text.lines().filter(|l| !l.starts_with('#'));
    let columns = lines
        .next()
        .unwrap()
        .split(',')
        .map(|s| s.to_string())
        .collect();
    let rows = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    Reference { columns, rows }
}

fn column(r: &Reference, name: &str) -> Vec<f64> {
    let i = r.columns.iter().position(|c| c == name).unwrap();
    r.rows.iter().map(|row| row[i]).collect()
}

/// A start away from the reference parameters, as a fit of real data would have.
fn rough_start() -> UnifiedParams {
    UnifiedParams {
        h_a: 0.2,
        h_b: 0.7,
        k_a: 30.0,
        k: 20.0,
        delta: 0.05,
        h_ss: 1.6,
        p_start: 0.5,
        reading: Reading::Printed,
        clamped: false,
    }
}

fn paper_params(reading: Reading, clamped: bool) -> UnifiedParams {
    UnifiedParams {
        h_a: 0.16,
        h_b: 0.61,
        k_a: 40.0,
        k: 23.0,
        delta: 0.02,
        h_ss: 1.6295582156906885,
        p_start: 0.0,
        reading,
        clamped,
    }
}

#[test]
fn model_reproduces_the_reference_curves_to_1e_12() {
    let r = reference();
    let h = column(&r, "h");
    for (reading, clamped, suffix) in [
        (Reading::Printed, false, "asis"),
        (Reading::PlusK, false, "plusK"),
        (Reading::Printed, true, "asis_clamped"),
        (Reading::PlusK, true, "plusK_clamped"),
    ] {
        let model = paper_params(reading, clamped);
        let slope = column(&r, &format!("dpdh_{suffix}"));
        let expected = column(&r, &format!("p_{suffix}"));
        for (x, s) in h.iter().zip(&slope) {
            assert!(
                (model.slope(*x) - s).abs() < 1e-10 * s.abs().max(1.0),
                "{suffix}: slope at {x}"
            );
        }
        let curve = model.curve(&h);
        let worst = curve
            .iter()
            .zip(&expected)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(worst < 1e-12, "{suffix}: max |Δp̃| = {worst:e}");
    }
}

#[test]
fn fit_recovers_the_parameters_and_prefers_the_right_reading() {
    let r = reference();
    let h: Vec<f64> = column(&r, "h").into_iter().skip(1).collect();
    let p: Vec<f64> = column(&r, "p_asis").into_iter().skip(1).collect();
    let start = rough_start();
    let mut right_rms = f64::NAN;
    for tie in [Tie::KFree, Tie::Phi(26.928177572833192)] {
        let fit = fit_unified(&h, &p, Reading::Printed, tie, start).expect("fit");
        if tie == Tie::KFree {
            right_rms = fit.rms_residual;
        }
        let q = fit.params;
        assert!(
            (q.h_a - 0.16).abs() < 1e-4 && (q.h_b - 0.61).abs() < 1e-4,
            "{tie:?}: h_A {} h_B {}",
            q.h_a,
            q.h_b
        );
        assert!(
            (q.k - 23.0).abs() < 1e-4
                && (q.k_a - 40.0).abs() < 1e-3
                && (q.delta - 0.02).abs() < 1e-4,
            "{tie:?}: {q:?}"
        );
        assert!(fit.rms_residual < 1e-6, "{tie:?}: rms {}", fit.rms_residual);
    }
    let wrong = fit_unified(&h, &p, Reading::PlusK, Tie::KFree, start).expect("fit");
    assert!(
        wrong.rms_residual > 100.0 * right_rms,
        "the +K reading must fit the printed curve worse"
    );
}

/// The fit's error bars on curves with a known answer: the paper's printed-reading curve plus
/// noise, 40 realisations each. With white noise the covariance error of K covers the true 23 at
/// about the nominal rate; with noise correlated over ≈ 10 samples (AR(1), ρ = 0.9, as FDR
/// residuals are) the white error undercovers and the correlation-aware one, which is what
/// kphi stores as `k_phi_stderr`, covers as it should.
#[test]
fn the_k_error_covers_the_true_k_for_white_and_correlated_noise() {
    use rand::{Rng, SeedableRng};
    let r = reference();
    let h: Vec<f64> = column(&r, "h").into_iter().skip(1).collect();
    let clean: Vec<f64> = column(&r, "p_asis").into_iter().skip(1).collect();
    let phi = 26.928177572833192;
    let start = rough_start();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let mut gaussian = move || {
        let (u, v): (f64, f64) = (rng.gen::<f64>().max(1e-300), rng.gen());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    };
    let trials = 40;
    for (rho, label) in [(0.0, "white"), (0.9, "AR(1) 0.9")] {
        let (mut covered_white, mut covered_hac, mut fitted) = (0, 0, 0);
        for _ in 0..trials {
            let mut e = 0.0;
            let p: Vec<f64> = clean
                .iter()
                .map(|c| {
                    e = rho * e + (1.0f64 - rho * rho).sqrt() * 0.05 * gaussian();
                    c + e
                })
                .collect();
            let Some(fit) = fit_unified(&h, &p, Reading::Printed, Tie::KFreeHss(phi), start) else {
                continue;
            };
            fitted += 1;
            let miss = (fit.params.k - 23.0).abs();
            let white = fit.errors.k.unwrap();
            let hac = fit.k_stderr.unwrap();
            assert!(white > 0.0 && hac > 0.0 && fit.termination.contains("Converged"));
            covered_white += (miss < 2.0 * white) as usize;
            covered_hac += (miss < 2.0 * hac) as usize;
        }
        assert!(
            fitted >= trials - 2,
            "{label}: {fitted} of {trials} fits converged"
        );
        let white = covered_white as f64 / fitted as f64;
        let hac = covered_hac as f64 / fitted as f64;
        eprintln!("{label}: ±2σ coverage white {white:.2}, correlation-aware {hac:.2}");
        assert!(hac >= 0.85, "{label}: correlation-aware coverage {hac}");
        if rho == 0.0 {
            assert!(white >= 0.85, "white noise: covariance coverage {white}");
        } else {
            assert!(
                white < 0.75,
                "correlated noise: the white error should undercover ({white})"
            );
        }
    }
}
