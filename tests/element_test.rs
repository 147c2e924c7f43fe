//! The triaxial element test in CI: 1 000 grains, frictionless and μ = 0.5, to 10 % axial strain.
//! The walls' stress must equal the coarse-grained stress averaged over whole cross-sections of
//! the interior (last 2 % of strain) within 2 %, the inertial number is recorded, and the
//! frictional sample is clearly stronger and dilatant.

mod common;
use kphi::dem::triaxial::TriaxialSpec;
use kphi::pipeline::element::{run_element_test, ElementAnalysis, ElementRecord};

fn run(friction: f64, threads: usize) -> ElementRecord {
    let spec = TriaxialSpec {
        grains: 1000,
        diameter: 3e-3,
        size_spread: 0.05,
        contact: common::contact(common::material(1e6, 0.8), friction, 0.0),
        preparation_friction: 0.0,
        confining_stress: 5e3,
        inertial_number: 1e-3,
        final_axial_strain: 0.10,
        sample_strain: 0.002,
        dt_fraction: 0.2,
        max_preparation_steps: 100_000,
        seed: 7,
    };
    run_element_test(
        &spec,
        &ElementAnalysis::default(),
        threads,
        &mut |_, _, _| true,
    )
    .unwrap()
}

fn check_walls_against_coarse_graining(record: &ElementRecord) {
    let s = record.summary.as_ref().unwrap();
    for (axis, ratio) in ["z", "x", "y"].iter().zip(s.coarse_over_wall) {
        assert!(
            (ratio - 1.0).abs() < 0.02,
            "coarse-grained / wall stress along {axis} = {ratio}"
        );
    }
    assert!(record.outcome.compression.converged && record.outcome.relaxation.converged);
    // The measured inertial number (with the mean pressure) sits near the prescribed 10⁻³.
    assert!(
        (s.inertial_number_measured / 1e-3 - 1.0).abs() < 0.3,
        "I = {}",
        s.inertial_number_measured
    );
    assert!(record.comparisons.len() >= 30);
}

#[test]
fn frictionless_and_frictional_boxes_agree_with_their_walls() {
    let frictionless = run(0.0, 2);
    let frictional = run(0.5, 2);
    check_walls_against_coarse_graining(&frictionless);
    check_walls_against_coarse_graining(&frictional);
    let (a, b) = (
        frictionless.summary.as_ref().unwrap(),
        frictional.summary.as_ref().unwrap(),
    );
    eprintln!("μ = 0: {a:?}\nμ = 0.5: {b:?}");
    // Frictionless spheres: small macroscopic friction, no dilatancy to speak of.
    assert!(a.phi_critical.value > 2.0 && a.phi_critical.value < 10.0);
    assert!(
        a.max_dilation < 0.001,
        "μ = 0 dilates by {}",
        a.max_dilation
    );
    // Frictional grains from a dense (μ_prep = 0) packing: much stronger, and dilatant.
    assert!(b.phi_critical.value > a.phi_critical.value + 8.0);
    assert!(
        b.max_dilation > 0.002,
        "μ = 0.5 dilates by {}",
        b.max_dilation
    );
    assert!(b.final_volumetric_strain < 0.0);
    // The same material and seed give the same bits on one thread.
    assert_eq!(frictionless.outcome, run(0.0, 1).outcome);
}
