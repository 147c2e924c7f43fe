//! The MALT curve against independent high-precision values (tests/data/theory/, provenance in
//! the file): 1e-9 relative in K, 1e-9 in φ, the finite η → 0 limit of A, and the range errors.

use kphi::analysis::malt::{a_function, k_of_phi_deg, phi_of_k_deg, TheoryError};

fn reference() -> Vec<(String, f64, f64)> {
    std::fs::read_to_string("tests/data/theory/malt_reference.csv")
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (
                f[0].to_string(),
                f[1].parse().unwrap(),
                f[2].parse().unwrap(),
            )
        })
        .collect()
}

#[test]
fn theory_matches_independent_reference_values() {
    for (quantity, argument, expected) in reference() {
        match quantity.as_str() {
            "k_of_phi_deg" => {
                let k = k_of_phi_deg(argument).unwrap();
                // K(50°) is quoted to 5 digits only.
                let tolerance = if argument == 50.0 { 1e-4 } else { 1e-9 };
                assert!(
                    ((k - expected) / expected).abs() < tolerance,
                    "K({argument}°) = {k:.13}, reference {expected}"
                );
            }
            "phi_deg_of_k" => {
                let phi = phi_of_k_deg(argument).unwrap();
                assert!(
                    (phi - expected).to_radians().abs() < 1e-9,
                    "φ(K = {argument}) = {phi:.12}°, reference {expected}"
                );
            }
            "a_at_eta0_phi_deg" => {
                let a = a_function(1e-14, argument.to_radians());
                assert!(
                    ((a - expected) / expected).abs() < 1e-9,
                    "A(η→0, {argument}°) = {a:.12}, reference {expected}"
                );
            }
            other => panic!("unknown quantity {other}"),
        }
    }
}

#[test]
fn water_limit_round_trip_and_range_errors() {
    assert_eq!(k_of_phi_deg(0.0).unwrap(), 1.0);
    for phi in [1.0, 5.0, 15.0, 27.0, 40.0, 49.0] {
        let k = k_of_phi_deg(phi).unwrap();
        let back = phi_of_k_deg(k).unwrap();
        assert!(
            (back - phi).to_radians().abs() < 1e-9,
            "φ({k}) = {back} ≠ {phi}"
        );
    }
    // monotone
    let ks: Vec<f64> = (0..=10)
        .map(|i| k_of_phi_deg(5.0 * i as f64).unwrap())
        .collect();
    assert!(ks.windows(2).all(|w| w[1] > w[0]));
    assert!(matches!(
        phi_of_k_deg(0.5),
        Err(TheoryError::KOutOfRange { .. })
    ));
    assert!(matches!(
        phi_of_k_deg(5000.0),
        Err(TheoryError::KOutOfRange { .. })
    ));
    assert!(matches!(
        k_of_phi_deg(60.0),
        Err(TheoryError::PhiOutOfRange { .. })
    ));
    let message = phi_of_k_deg(0.5).unwrap_err().to_string();
    assert!(message.contains("[1, 18"), "{message}");
}
